//! What the live view costs the vehicle: a lap on the small loop with the
//! camera on and the session recorded, the station beside it on loopback,
//! (a) with no live view, (b) with `--foxglove` and a viewer that reads and
//! decodes every channel at full rate (`tests/python/foxglove_client.py
//! --read-for`), (c) with a viewer that subscribes to everything and then
//! stops reading (`--stall`). Per run: the lateness of the vehicle's
//! physics steps (from the recording's `/steps`: when each ran against
//! when it was due), the loop delay the vehicle measured, and this
//! process's resident memory (vehicle and station both run in it) — its
//! peak, and in (c) its growth over the stall.
//! `cargo bench -p ptgc-tests --profile dev --bench live_view`.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "a bench binary: a panic is the failure report"
)]

use std::net::SocketAddr;
use std::process::{Child, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use operator_station::session;
use protocol::session::Endpoints;
use ptgc_tests::{Vehicle, foxglove_client, free_port, station_options, wait_for_listener};
use recording::read::Readout;
use station_core::metrics::percentile;
use vehicle_agent::node::NodeOptions;

/// The viewer of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Viewer {
    /// No live view at all.
    None,
    /// A viewer reading everything.
    Reading,
    /// A viewer that stops reading for this long.
    Stalled(u32),
}

fn viewer(addr: SocketAddr, viewer: Viewer) -> Option<Child> {
    let mode: Vec<String> = match viewer {
        Viewer::None => return None,
        Viewer::Reading => vec!["--read-for".into(), "60".into()],
        Viewer::Stalled(s) => vec!["--stall".into(), s.to_string()],
    };
    Some(
        foxglove_client(addr)
            .args([
                "--timeout",
                "30",
                "--expect",
                "/camera",
                "/lidar",
                "/tf",
                "/status",
            ])
            .args(mode)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

/// Each step's lateness, ms, from the recording's `/steps`.
fn lateness_ms(record: &std::path::Path, physics_hz: u64) -> Vec<f64> {
    let readout = Readout::of(record).unwrap();
    let dt = 1_000_000_000 / physics_hz;
    let mut late = Vec::new();
    for m in readout.on_topic(recording::topics::STEPS) {
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let first = v["first"].as_u64().unwrap();
        for (i, t) in v["now_ns"].as_array().unwrap().iter().enumerate() {
            let due = 1_000_000_000 + (first + i as u64) * dt;
            late.push(t.as_u64().unwrap().saturating_sub(due) as f64 * 1e-6);
        }
    }
    late
}

fn run(kind: Viewer) {
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("vehicle.mcap");
    let port = free_port();
    let view: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    let vehicle = Vehicle::with(NodeOptions {
        camera: true,
        record: Some(record.clone()),
        foxglove: (kind != Viewer::None).then_some(view),
        duration: Some(Duration::from_secs(120)),
        ..Vehicle::options("car1", port)
    });
    wait_for_listener(port);
    let client = viewer(view, kind);
    // Memory sampled every 100 ms: the peak, and the samples.
    let sampling = Arc::new(AtomicBool::new(true));
    let peak = Arc::new(AtomicU64::new(0));
    let sampler = {
        let (sampling, peak) = (sampling.clone(), peak.clone());
        std::thread::spawn(move || {
            let mut samples = Vec::new();
            while sampling.load(Ordering::Relaxed) {
                let rss = ptgc_tests::rss_kib("self");
                peak.fetch_max(rss, Ordering::Relaxed);
                samples.push(rss);
                std::thread::sleep(Duration::from_millis(100));
            }
            samples
        })
    };
    std::thread::sleep(Duration::from_secs(2));
    let options = station_options(
        "car1",
        Endpoints {
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            ..Endpoints::default()
        },
    );
    let summary = session::run(&options, &AtomicBool::new(false)).unwrap();
    let node = vehicle.stop();
    sampling.store(false, Ordering::Relaxed);
    let samples = sampler.join().unwrap();
    if let Some(mut c) = client {
        let _ = c.kill();
        let _ = c.wait();
    }
    let late = lateness_ms(&record, 200);
    let delays: Vec<f64> = summary.delays_ms.iter().skip(20).copied().collect();
    let q = |v: &[f64], p: f64| percentile(v, p).unwrap_or(f64::NAN);
    // Growth from 5 s into the session (the viewer subscribed) to its end.
    let growth = match (samples.get(70), samples.iter().rev().nth(5)) {
        (Some(a), Some(b)) => *b as i64 - *a as i64,
        _ => 0,
    };
    println!(
        "{:<12} steps {}: lateness p50 {:.3} ms, p95 {:.3} ms, p99 {:.3} ms, max {:.1} ms, {} late by more than a step; loop delay p50 {:.1} ms, p95 {:.1} ms; memory peak {} MiB, growth over the lap {:+} MiB",
        match kind {
            Viewer::None => "no viewer".to_owned(),
            Viewer::Reading => "reading".to_owned(),
            Viewer::Stalled(s) => format!("stalled {s} s"),
        },
        late.len(),
        q(&late, 0.5),
        q(&late, 0.95),
        q(&late, 0.99),
        q(&late, 1.0),
        node.late_steps,
        q(&delays, 0.5),
        q(&delays, 0.95),
        peak.load(Ordering::Relaxed) / 1024,
        growth / 1024,
    );
}

fn main() {
    for kind in [
        Viewer::None,
        Viewer::Reading,
        Viewer::Stalled(25),
        Viewer::None,
        Viewer::Reading,
    ] {
        run(kind);
    }
}
