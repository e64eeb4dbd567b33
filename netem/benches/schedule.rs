//! Release accuracy under a delay schedule at 20 Mbit/s (plain bench binary).
//!
//! `cargo bench -p netem --bench schedule` (`NETEM_BENCH_SECS`, default 10 per case).
//! A sender paces 1250-byte messages at 20 Mbit/s (one per 0.5 ms), each stamped with
//! its send time, through a link whose delay follows a schedule (the `radio` process
//! or a stepping trace). The receiver computes each message's one-way delay; the
//! scheduled delay is recomputed from the same seeded process at the send time with
//! the relay's order rule. Printed: deviation (measured − scheduled) percentiles.
//!
//! Each case runs with the relay's threads time-shared (`--priority normal`) and
//! real-time (`auto`, where permitted), on an idle host and with one spinning
//! time-shared thread per core (a host busy with the station, vehicle or a build).
//! The sender and the receiver are scheduled like the relay in each row.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: failed setup should panic"
)]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::time::{Duration, Instant};

use netem::delay::DelayProcess;
use netem::{LinkConfig, Priority, Proto, RawProfile, Relay, RelayConfig};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

const MSG: usize = 1250;
const EVERY: Duration = Duration::from_micros(500);

fn main() {
    let secs: u64 = std::env::var("NETEM_BENCH_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let dir = std::env::temp_dir().join(format!("netem-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let trace = dir.join("steps.csv");
    std::fs::write(
        &trace,
        "t_ms,delay_ms\n0,50\n700,120\n1400,80\n2100,200\n2800,90\n3500,150\n",
    )
    .unwrap();
    let trace_profile = format!(
        "delay = {{ kind = \"trace\", path = {:?} }}",
        trace.display().to_string()
    );
    let cases = [
        ("tcp", "radio", "preset = \"radio\"".to_string()),
        ("tcp", "trace", trace_profile),
        ("udp", "radio", "preset = \"radio\"".to_string()),
    ];
    println!(
        "machine: {} cores, {}",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        std::env::consts::ARCH
    );
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    for hogs in [0, cores] {
        let load = Hogs::start(hogs);
        println!("-- {hogs} spinning threads");
        baseline();
        for priority in [Priority::Normal, Priority::Auto] {
            for (proto, name, text) in &cases {
                let (proto, name, text) = (*proto, *name, text.clone());
                std::thread::spawn(move || {
                    // The endpoints are scheduled like the relay, so a real-time row
                    // is not charged for time-shared wake-ups of the sender or receiver.
                    priority.resolve().unwrap().scheduling.apply();
                    run(proto, name, &text, priority, Duration::from_secs(secs));
                })
                .join()
                .unwrap();
            }
        }
        drop(load);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Time-shared threads that spin until dropped.
struct Hogs {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Hogs {
    fn start(n: usize) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..n)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        std::hint::spin_loop();
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// The machine's floor: how late a bare `thread::sleep(0.5 ms)` wakes up. No relay can
/// release more accurately than its threads are scheduled.
fn baseline() {
    let mut late: Vec<f64> = (0..4000)
        .map(|_| {
            let t = Instant::now();
            std::thread::sleep(EVERY);
            (t.elapsed() - EVERY).as_secs_f64() * 1e3
        })
        .collect();
    println!(
        "baseline thread::sleep(0.5 ms) oversleep ms: p50 {:.3} p95 {:.3} p99 {:.3} max {:.3}",
        pct(&mut late, 0.5),
        pct(&mut late, 0.95),
        pct(&mut late, 0.99),
        pct(&mut late, 1.0)
    );
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[(((v.len() as f64) * p).ceil() as usize).clamp(1, v.len()) - 1]
}

fn run(proto: &str, name: &str, text: &str, priority: Priority, dur: Duration) {
    let profile = RawProfile::parse(text).unwrap().validate("bench").unwrap();
    let udp = proto == "udp";
    let tcp_sink = TcpListener::bind("127.0.0.1:0").unwrap();
    let udp_sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    let upstream: SocketAddr = if udp {
        udp_sink.local_addr().unwrap()
    } else {
        tcp_sink.local_addr().unwrap()
    };
    let relay = Relay::start(RelayConfig {
        links: vec![LinkConfig {
            name: "s".into(),
            proto: if udp { Proto::Udp } else { Proto::Tcp },
            listen: "127.0.0.1:0".parse().unwrap(),
            upstream,
            forward: profile.clone(),
            reverse: profile.clone(),
            seed: 1,
        }],
        priority,
        ..Default::default()
    })
    .unwrap();
    let epoch = relay.handle().epoch();
    let base = Instant::now();
    let to = relay.handle().listen_addr("s").unwrap();
    let n = (dur.as_micros() / EVERY.as_micros()) as u64;
    let sender = std::thread::spawn(move || {
        let mut msg = [0u8; MSG];
        let mut tcp = (!udp).then(|| TcpStream::connect(to).unwrap());
        if let Some(t) = &tcp {
            t.set_nodelay(true).unwrap();
        }
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let start = Instant::now();
        for i in 0..n {
            let due = start + EVERY * i as u32;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            msg[..8].copy_from_slice(&i.to_le_bytes());
            msg[8..16].copy_from_slice(&(base.elapsed().as_nanos() as u64).to_le_bytes());
            match &mut tcp {
                Some(t) => t.write_all(&msg).unwrap(),
                None => {
                    sock.send_to(&msg, to).unwrap();
                }
            }
        }
        std::thread::sleep(Duration::from_millis(800));
    });
    let mut got: Vec<(u64, Duration, Duration)> = Vec::with_capacity(n as usize);
    let mut buf = vec![0u8; 64 * 1024];
    if udp {
        udp_sink
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        while let Ok(k) = udp_sink.recv(&mut buf) {
            let now = base.elapsed();
            assert_eq!(k, MSG);
            let seq = u64::from_le_bytes(buf[..8].try_into().unwrap());
            let sent = Duration::from_nanos(u64::from_le_bytes(buf[8..16].try_into().unwrap()));
            got.push((seq, sent, now));
            if seq + 1 == n {
                break;
            }
        }
    } else {
        let (mut s, _) = tcp_sink.accept().unwrap();
        s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let mut pending: Vec<u8> = Vec::new();
        while (got.len() as u64) < n {
            let k = match s.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(k) => k,
            };
            let now = base.elapsed();
            pending.extend_from_slice(&buf[..k]);
            let whole = pending.len() / MSG * MSG;
            for m in pending[..whole].chunks(MSG) {
                let seq = u64::from_le_bytes(m[..8].try_into().unwrap());
                let sent = Duration::from_nanos(u64::from_le_bytes(m[8..16].try_into().unwrap()));
                got.push((seq, sent, now));
            }
            pending.drain(..whole);
        }
    }
    let _ = sender.join();
    // Scheduled delay: same process, same seed (link seed 1 → forward seed 2), order rule.
    let mut p = DelayProcess::new(&profile.delay, 2);
    let mut prev = Duration::ZERO;
    let mut dev = Vec::with_capacity(got.len());
    for (_, sent, recv) in &got {
        let t = (base + *sent).saturating_duration_since(epoch);
        let release = (t + p.sample(t).delay).max(prev);
        prev = release;
        let scheduled = (release - t).as_secs_f64() * 1e3;
        let measured = (*recv - *sent).as_secs_f64() * 1e3;
        dev.push(measured - scheduled);
    }
    let snapshot = relay.handle().stats();
    let stats = snapshot.links[0].forward.clone();
    let mut abs: Vec<f64> = dev.iter().map(|d| d.abs()).collect();
    println!(
        "{proto} {name:<5} {:<8} 20 Mbit/s {:>5.1} s: n {} of {n}, deviation measured−scheduled ms: p50 {:+.3} p95 {:+.3} p99 {:+.3} max {:+.3}; |dev| p99 {:.3}; relay send lateness p50 {:.3} p99 {:.3} ms; applied delay p50 {:.1} p99 {:.1} ms",
        format!("{:?}", snapshot.scheduling).to_lowercase(),
        dur.as_secs_f64(),
        got.len(),
        pct(&mut dev.clone(), 0.5),
        pct(&mut dev.clone(), 0.95),
        pct(&mut dev.clone(), 0.99),
        pct(&mut dev, 1.0),
        pct(&mut abs, 0.99),
        stats.send_lateness.p50_ms,
        stats.send_lateness.p99_ms,
        stats.applied_delay.p50_ms,
        stats.applied_delay.p99_ms,
    );
}
