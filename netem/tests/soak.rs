//! Memory soak of the `netem` binary at its rate limit (ignored by default: 10 min).
//!
//! `cargo test -p netem --test soak -- --ignored --nocapture`
//! (`NETEM_SOAK_SECS` overrides the 600 s duration). A TCP link (radio delay,
//! 20 Mbit/s, 256 KiB queue) is fed as fast as it accepts (back-pressure) and a UDP
//! link (radio delay, 20 Mbit/s) is offered ~40 Mbit/s (tail drop). The relay's RSS
//! is sampled every 10 s; it must not grow after the first minute.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: failed setup should panic"
)]

mod common;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use common::{Child, free_tcp_port, free_udp_port};

fn rss_kib(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = s.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
#[ignore = "10-minute soak; run explicitly"]
fn soak_memory_stays_bounded_at_rate_limit() {
    let secs: u64 = std::env::var("NETEM_SOAK_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600);
    let tcp_sink = TcpListener::bind("127.0.0.1:0").unwrap();
    let udp_sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    udp_sink
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let (tcp_port, udp_port, ctl_port) = (free_tcp_port(), free_udp_port(), free_tcp_port());
    let dir = tempfile::tempdir().unwrap();
    let profile = dir.path().join("soak.toml");
    std::fs::write(
        &profile,
        format!(
            "control = \"127.0.0.1:{ctl_port}\"\n[defaults]\npreset = \"radio\"\nrate_kbit = 20000\nqueue_bytes = 262144\n\
             [[link]]\nname = \"t\"\nproto = \"tcp\"\nlisten = \"127.0.0.1:{tcp_port}\"\nupstream = \"{}\"\n\
             [[link]]\nname = \"u\"\nproto = \"udp\"\nlisten = \"127.0.0.1:{udp_port}\"\nupstream = \"{}\"\n",
            tcp_sink.local_addr().unwrap(),
            udp_sink.local_addr().unwrap()
        ),
    )
    .unwrap();
    let child = Child(
        Command::new(env!("CARGO_BIN_EXE_netem"))
            .arg("--profile")
            .arg(&profile)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let pid = child.0.id();
    let ctl = format!("127.0.0.1:{ctl_port}").parse().unwrap();
    let t0 = Instant::now();
    while netem::control::request(ctl, "GET", "/links", "").is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "netem did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let stop = Arc::new(AtomicBool::new(false));
    let received = Arc::new(AtomicU64::new(0));
    let mut threads = Vec::new();
    // TCP: write as fast as the relay accepts; drain at the sink.
    let mut client = TcpStream::connect(format!("127.0.0.1:{tcp_port}")).unwrap();
    client
        .set_write_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let (mut server, _) = tcp_sink.accept().unwrap();
    server
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    {
        let stop = stop.clone();
        threads.push(std::thread::spawn(move || {
            let buf = vec![0x5a; 64 * 1024];
            while !stop.load(Ordering::Relaxed) {
                if client.write_all(&buf).is_err() && !stop.load(Ordering::Relaxed) {
                    // A 5 s write timeout under back-pressure is fine; keep pushing.
                }
            }
        }));
    }
    {
        let (stop, received) = (stop.clone(), received.clone());
        threads.push(std::thread::spawn(move || {
            let mut buf = vec![0; 64 * 1024];
            while !stop.load(Ordering::Relaxed) {
                if let Ok(n) = server.read(&mut buf) {
                    received.fetch_add(n as u64, Ordering::Relaxed);
                }
            }
        }));
    }
    // UDP: ~40 Mbit/s offered into a 20 Mbit/s link.
    {
        let stop = stop.clone();
        threads.push(std::thread::spawn(move || {
            let c = UdpSocket::bind("127.0.0.1:0").unwrap();
            let to = format!("127.0.0.1:{udp_port}");
            let d = [0u8; 1000];
            while !stop.load(Ordering::Relaxed) {
                for _ in 0..10 {
                    let _ = c.send_to(&d, &to);
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }));
    }
    {
        let stop = stop.clone();
        threads.push(std::thread::spawn(move || {
            let mut b = [0u8; 2000];
            while !stop.load(Ordering::Relaxed) {
                let _ = udp_sink.recv(&mut b);
            }
        }));
    }
    let mut samples = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(secs) {
        std::thread::sleep(Duration::from_secs(10));
        let r = rss_kib(pid);
        eprintln!(
            "t {:>4} s  rss {r} KiB  tcp delivered {} MB",
            start.elapsed().as_secs(),
            received.load(Ordering::Relaxed) / 1_000_000
        );
        samples.push((start.elapsed().as_secs(), r));
    }
    let (_, stats) = netem::control::request(ctl, "GET", "/stats", "").unwrap();
    stop.store(true, Ordering::Relaxed);
    drop(child);
    for t in threads {
        let _ = t.join();
    }
    let v: serde_json::Value = serde_json::from_str(&stats).unwrap();
    let t = &v["links"][0]["forward"];
    let u = &v["links"][1]["forward"];
    eprintln!(
        "tcp: {} bytes out, applied delay p50 {} p99 {} ms; udp: {} in, {} out, {} queue drops",
        t["bytes_out"],
        t["applied_delay"]["p50_ms"],
        t["applied_delay"]["p99_ms"],
        u["packets_in"],
        u["packets_out"],
        u["drops_queue"]
    );
    let rate = t["bytes_out"].as_f64().unwrap() * 8.0 / secs as f64;
    assert!(
        rate > 15e6 && rate < 20.5e6,
        "tcp rate {rate} bit/s, limit 20 Mbit/s"
    );
    assert!(
        u["drops_queue"].as_u64().unwrap() > 0,
        "udp never hit the queue limit"
    );
    let warm: Vec<u64> = samples
        .iter()
        .filter(|(t, _)| *t >= 60)
        .map(|s| s.1)
        .collect();
    let (first, last, max) = (warm[0], *warm.last().unwrap(), *warm.iter().max().unwrap());
    eprintln!("rss after 60 s {first} KiB, end {last} KiB, max {max} KiB over {secs} s");
    assert!(max <= first + 4096, "RSS grew from {first} to {max} KiB");
}
