//! Capacity over time through real sockets: bulk TCP through a stepped link, a
//! Mahimahi-traced link and a rate changed through the control interface, the
//! delivered bytes per window checked against the schedule (127.0.0.1 only, every
//! blocking call under a timeout). Also replays Debian's recorded Mahimahi cellular
//! traces through the rate core when they are installed.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: failed setup should panic"
)]

mod common;

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use common::link;
use netem::control::request;
use netem::mahimahi::DeliveryTrace;
use netem::rate::{Capacity, RateLimiter, RateSpec};
use netem::{ControlServer, Proto, Relay, RelayConfig};

const T: Duration = Duration::from_secs(10);
/// Allowed relative error of the bytes delivered in a window.
const TOLERANCE: f64 = 0.10;

/// A bulk transfer through the relay: a writer that sends as fast as the relay takes
/// it, and a reader at the sink that timestamps what arrives.
struct Bulk {
    stop: Arc<AtomicBool>,
    arrivals: Arc<Mutex<Vec<(Instant, usize)>>>,
    threads: Vec<JoinHandle<()>>,
}

impl Bulk {
    fn start(relay_listen: SocketAddr, sink: &TcpListener) -> Self {
        let mut client = TcpStream::connect_timeout(&relay_listen, T).unwrap();
        client.set_write_timeout(Some(T)).unwrap();
        let (mut server, _) = sink.accept().unwrap();
        server
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let arrivals = Arc::new(Mutex::new(Vec::new()));
        let writer = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let data = vec![0x5au8; 64 * 1024];
                while !stop.load(Ordering::Relaxed) {
                    if client.write_all(&data).is_err() {
                        return;
                    }
                }
            })
        };
        let reader = {
            let (stop, arrivals) = (stop.clone(), arrivals.clone());
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 64 * 1024];
                while !stop.load(Ordering::Relaxed) {
                    match server.read(&mut buf) {
                        Ok(0) => return,
                        Ok(n) => arrivals.lock().unwrap().push((Instant::now(), n)),
                        Err(_) => {} // read timeout: look at the stop flag
                    }
                }
            })
        };
        Self {
            stop,
            arrivals,
            threads: vec![writer, reader],
        }
    }

    /// Bytes that arrived in `[from, to)`.
    fn bytes_between(&self, from: Instant, to: Instant) -> u64 {
        self.arrivals
            .lock()
            .unwrap()
            .iter()
            .filter(|(t, _)| *t >= from && *t < to)
            .map(|(_, n)| *n as u64)
            .sum()
    }
}

impl Drop for Bulk {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // The writer may be blocked on a full socket; the relay's shutdown (dropped
        // after this) closes the connection and unblocks it, so do not join it here.
        if let Some(reader) = self.threads.pop() {
            let _ = reader.join();
        }
    }
}

/// Check the bytes delivered per window against the expected ones; returns the
/// relative errors, and prints them (`cargo test -- --nocapture` shows them).
fn check_windows(name: &str, windows: &[(f64, f64, f64)], got: impl Fn(f64, f64) -> u64) -> f64 {
    let mut worst: f64 = 0.0;
    for &(from_s, to_s, want) in windows {
        let bytes = got(from_s, to_s) as f64;
        let err = (bytes - want) / want;
        println!(
            "{name}: [{from_s:.1}, {to_s:.1}) s: {:.0} kbit/s delivered, {:.0} expected ({:+.2} %)",
            bytes * 8.0 / (to_s - from_s) / 1e3,
            want * 8.0 / (to_s - from_s) / 1e3,
            err * 100.0
        );
        assert!(
            err.abs() <= TOLERANCE,
            "{name}: [{from_s}, {to_s}) s delivered {bytes} B, expected {want} B ({:+.1} %)",
            err * 100.0
        );
        worst = worst.max(err.abs());
    }
    worst
}

fn sleep_until(t: Instant) {
    if let Some(d) = t.checked_duration_since(Instant::now()) {
        std::thread::sleep(d);
    }
}

#[test]
fn tcp_through_rate_steps_delivers_each_step_per_second() {
    let sink = TcpListener::bind("127.0.0.1:0").unwrap();
    // A step every second: 8000 kbit/s (1 MB/s), 2000, 8000, 4000 (the last holds).
    let steps = "rate_steps = [{ at_s = 0, kbit = 8000 }, { at_s = 1, kbit = 2000 }, { at_s = 2, kbit = 8000 }, { at_s = 3, kbit = 4000 }]\nqueue_bytes = 16000";
    let relay = Relay::start(RelayConfig {
        links: vec![link("s", Proto::Tcp, sink.local_addr().unwrap(), steps, "")],
        ..Default::default()
    })
    .unwrap();
    let epoch = relay.handle().epoch();
    let bulk = Bulk::start(relay.handle().listen_addr("s").unwrap(), &sink);
    let at = |s: f64| epoch + Duration::from_secs_f64(s);
    sleep_until(at(3.95));
    let stats = relay.handle().stats().links[0].forward.clone();
    sleep_until(at(4.05));
    let kb = |kbit: f64| kbit * 1e3 / 8.0;
    let windows: Vec<(f64, f64, f64)> = [8000.0, 2000.0, 8000.0, 4000.0]
        .iter()
        .enumerate()
        .map(|(s, kbit)| (s as f64, s as f64 + 1.0, kb(*kbit)))
        .collect();
    let worst = check_windows("steps", &windows, |a, b| bulk.bytes_between(at(a), at(b)));
    println!("steps: worst per-second error {:.2} %", worst * 100.0);
    // The stats show the capacity now and what was delivered in the last second.
    assert_eq!(stats.capacity_kbit, Some(4000.0));
    let d = stats.delivered_kbit_1s; // [2.9, 3.9) s: 0.1 s at 8000, 0.9 s at 4000
    assert!(
        (d - 4400.0).abs() / 4400.0 <= TOLERANCE,
        "delivered_kbit_1s {d}"
    );
    assert!(
        stats
            .profile
            .contains("steps 8000@0s, 2000@1s, 8000@2s, 4000@3s kbit/s queue 16000 B"),
        "{}",
        stats.profile
    );
    assert_eq!(
        stats.drops_queue + stats.drops_loss + stats.drops_overflow,
        0
    );
    drop(bulk);
}

fn shipped_trace(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("traces")
        .join(name)
}

#[test]
fn tcp_through_the_shipped_cellular_trace_follows_it_per_second() {
    let path = shipped_trace("cellular-example.down");
    let trace = DeliveryTrace::load(&path).unwrap();
    let sink = TcpListener::bind("127.0.0.1:0").unwrap();
    let profile = format!(
        "rate_trace = {:?}\nqueue_bytes = 16000",
        path.display().to_string()
    );
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "c",
            Proto::Tcp,
            sink.local_addr().unwrap(),
            &profile,
            "",
        )],
        ..Default::default()
    })
    .unwrap();
    let epoch = relay.handle().epoch();
    let bulk = Bulk::start(relay.handle().listen_addr("c").unwrap(), &sink);
    let at = |s: f64| epoch + Duration::from_secs_f64(s);
    let seconds = 4;
    sleep_until(at(seconds as f64 + 0.05));
    // The trace's capacity in each second: its opportunities in [s, s + 1) × 1500 B.
    let windows: Vec<(f64, f64, f64)> = (0..seconds)
        .map(|s| {
            let t = Duration::from_secs(s);
            let n =
                trace.first_at_or_after(t + Duration::from_secs(1)) - trace.first_at_or_after(t);
            (s as f64, s as f64 + 1.0, (n * 1500) as f64)
        })
        .collect();
    let worst = check_windows("trace", &windows, |a, b| bulk.bytes_between(at(a), at(b)));
    println!("trace: worst per-second error {:.2} %", worst * 100.0);
    // The capacity it varies over in those seconds, so the test follows a changing link.
    let (lo, hi) = windows
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), w| (l.min(w.2), h.max(w.2)));
    assert!(
        hi > 1.3 * lo,
        "the trace's first {seconds} s hardly vary: {lo}..{hi} B/s"
    );
    drop(bulk);
}

#[test]
fn rate_set_through_control_applies_from_the_request_on() {
    let sink = TcpListener::bind("127.0.0.1:0").unwrap();
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "r",
            Proto::Tcp,
            sink.local_addr().unwrap(),
            "rate_kbit = 8000\nqueue_bytes = 16000\ndelay = { kind = \"constant\", ms = 5 }",
            "",
        )],
        ..Default::default()
    })
    .unwrap();
    let control =
        ControlServer::start("127.0.0.1:0".parse().unwrap(), relay.handle().clone()).unwrap();
    let ctl = control.addr();
    let bulk = Bulk::start(relay.handle().listen_addr("r").unwrap(), &sink);
    let start = Instant::now();
    let s = |secs: f64| Duration::from_secs_f64(secs);
    sleep_until(start + s(1.0));

    // A constant rate from now, through the query.
    let (status, body) = request(ctl, "PUT", "/links/r/forward/rate?kbit=2000", "").unwrap();
    let t1 = Instant::now();
    assert_eq!(status, 200, "{body}");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(v["rate"]["forward"], "2000 kbit/s queue 16000 B", "{body}");
    sleep_until(t1 + s(1.2));

    // Steps from now, through a JSON body: 4000 kbit/s for 1 s, then 8000.
    let (status, body) = request(
        ctl,
        "POST",
        "/links/r/forward/rate",
        r#"{"rate_steps": [{"at_s": 0, "kbit": 4000}, {"at_s": 1, "kbit": 8000}]}"#,
    )
    .unwrap();
    let t2 = Instant::now();
    assert_eq!(status, 200, "{body}");
    sleep_until(t2 + s(2.05));
    let stats = relay.handle().stats().links[0].forward.clone();

    // The windows start after the queue admitted under the old rate (16 kB: 16 ms at
    // 8000, 64 ms at 2000 kbit/s) and the 5 ms delay have passed.
    let kb = |kbit: f64, secs: f64| kbit * 1e3 / 8.0 * secs;
    let windows = [
        (t1, 0.1, 1.1, kb(2000.0, 1.0)),
        (t2, 0.1, 0.95, kb(4000.0, 0.85)),
        (t2, 1.05, 2.0, kb(8000.0, 0.95)),
    ];
    for (base, a, b, want) in windows {
        check_windows("control", &[(a, b, want)], |a, b| {
            bulk.bytes_between(base + s(a), base + s(b))
        });
    }
    // The rest of the profile is kept; the stats show the new capacity.
    assert_eq!(stats.capacity_kbit, Some(8000.0));
    assert!(
        stats.profile.starts_with("constant 5 ms")
            && stats.profile.contains("steps 4000@0s, 8000@1s"),
        "{}",
        stats.profile
    );
    drop(bulk);

    let cases = [
        (
            "PUT",
            "/links/r/forward/rate?kbit=abc",
            "",
            400,
            "not a number",
        ),
        ("PUT", "/links/r/forward/rate?kbit=0", "", 400, "1 ≤ kbit/s"),
        (
            "PUT",
            "/links/r/forward/rate?kbit=10",
            "rate_kbit = 3",
            400,
            "not both",
        ),
        (
            "PUT",
            "/links/r/forward/rate",
            "",
            400,
            "give one of rate_kbit, rate_steps, rate_trace",
        ),
        (
            "PUT",
            "/links/r/forward/rate",
            "rate_kbit = 5\nrate_steps = [{ at_s = 0, kbit = 1 }]",
            400,
            "cannot be combined with rate_kbit",
        ),
        (
            "PUT",
            "/links/r/both/rate",
            "rate_steps = [{ at_s = 2, kbit = 100 }]",
            400,
            "rate.rate_steps[0].at_s",
        ),
        (
            "PUT",
            "/links/r/forward/rate",
            "rate_trace = \"/nonexistent/x.up\"",
            400,
            "/nonexistent/x.up",
        ),
        (
            "PUT",
            "/links/nope/forward/rate?kbit=5",
            "",
            404,
            "known links: r",
        ),
        ("GET", "/links/r/forward/rate", "", 405, "rate: PUT or POST"),
    ];
    for (m, path, body, code, needle) in cases {
        let (status, resp) = request(ctl, m, path, body).unwrap();
        assert_eq!(status, code, "{m} {path}: {resp}");
        assert!(resp.contains(needle), "{m} {path}: {resp}");
    }
    // Both directions at once, and the reverse direction gets the default queue.
    let (status, body) = request(ctl, "PUT", "/links/r/both/rate", "rate_kbit = 300").unwrap();
    assert_eq!(status, 200, "{body}");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(v["rate"]["forward"], "300 kbit/s queue 16000 B");
    assert_eq!(v["rate"]["reverse"], "300 kbit/s queue 262144 B");
}

/// Where Debian's `mahimahi-traces` package puts its traces (overridable for a copy
/// unpacked elsewhere).
fn mahimahi_traces() -> Option<PathBuf> {
    let dir = std::env::var_os("NETEM_MAHIMAHI_TRACES").map_or_else(
        || PathBuf::from("/usr/share/mahimahi/traces"),
        PathBuf::from,
    );
    dir.is_dir().then_some(dir)
}

#[test]
fn recorded_mahimahi_traces_replay_if_installed() {
    let Some(dir) = mahimahi_traces() else {
        eprintln!(
            "skipped: no /usr/share/mahimahi/traces (Debian package mahimahi-traces, in bullseye; \
             or set NETEM_MAHIMAHI_TRACES to a folder of .up/.down traces)"
        );
        return;
    };
    let mut names: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "up" || e == "down"))
        .collect();
    names.sort();
    assert!(
        !names.is_empty(),
        "no .up/.down traces in {}",
        dir.display()
    );
    for path in &names {
        let trace = DeliveryTrace::load(path).unwrap();
        println!(
            "{}: {} opportunities, period {:.1} s, mean {:.0} kbit/s",
            path.display(),
            trace.len(),
            trace.period().as_secs_f64(),
            trace.mean_bits_per_s() / 1e3
        );
        // The short traces: saturated with MTU packets, a whole period, the bytes
        // delivered each second are exactly the opportunities of that second.
        let name = path.file_name().unwrap().to_string_lossy();
        if name.contains("short") {
            replay_saturated(&trace);
        }
    }
}

/// Saturate a limiter on `trace` with 1500-byte packets for one period; each second
/// delivers exactly its opportunities' bytes.
fn replay_saturated(trace: &Arc<DeliveryTrace>) {
    let mut r = RateLimiter::new(RateSpec {
        capacity: Capacity::Trace(trace.clone()),
        queue_bytes: 15_000,
    });
    let period = trace.period();
    let seconds = period.as_secs() as usize;
    let mut per_second = vec![0u64; seconds + 1];
    let mut now = Duration::ZERO;
    while now < period {
        match r.offer(now, 1500) {
            Ok(release) => {
                if let Some(b) = per_second.get_mut(release.as_secs() as usize) {
                    *b += 1500;
                }
            }
            Err(full) => now = full.retry_at,
        }
    }
    for (s, bytes) in per_second.iter().enumerate().take(seconds) {
        let t = Duration::from_secs(s as u64);
        let n = trace.first_at_or_after(t + Duration::from_secs(1)) - trace.first_at_or_after(t);
        assert_eq!(*bytes, n * 1500, "{} second {s}", trace.name());
    }
}
