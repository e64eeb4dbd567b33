//! Stack overhead: the loop delay the vehicle measures minus the round trip
//! the relay injects (constant, rtt-200), for a 20 s headless session on
//! loopback. On the state/command path (commands echo the state) with the
//! camera off and on, and on the video path (commands echo the frame on the
//! screen: capture, render, encode, send, decode, show and answer); and the
//! state/command path again in the secure mode (mutual TLS on both links,
//! the vehicle's access control on), to give what TLS costs.
//! `cargo bench -p ptgc-tests --bench stack_overhead`.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "a bench binary: a panic is the failure report"
)]

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use operator_station::session::{self, Driver, SessionOptions};
use protocol::session::Endpoints;
use protocol::{ControlMode, Id};
use ptgc_tests::{LINK, free_port, relay};
use station_core::cohort::Cohort;
use station_core::metrics::percentile;
use station_core::station::EchoSource;
use vehicle_agent::node::{self, NodeOptions};

const INJECTED_MS: f64 = 200.0;

/// The secure mode's test certificates, or none.
fn secure(pki: Option<&std::path::Path>, principal: &str) -> Endpoints {
    Endpoints {
        secure: pki.map(std::path::Path::to_owned),
        principal: pki.map(|_| principal.to_owned()),
        ..Endpoints::default()
    }
}

fn session(camera: bool, echo: EchoSource, pki: Option<&std::path::Path>) {
    let port = free_port();
    let scheme = if pki.is_some() { "tls" } else { "tcp" };
    let stop = Arc::new(AtomicBool::new(false));
    let vehicle_options = NodeOptions {
        road: None,
        start_lane: 0,
        vehicle_id: Id::new("bench-car").unwrap(),
        endpoints: Endpoints {
            listen: vec![format!("{scheme}/127.0.0.1:{port}")],
            ..secure(pki, "car1")
        },
        mode: ControlMode::Ptgc,
        duration: Some(Duration::from_secs(60)),
        record: None,
        camera,
        priority: realtime::Priority::Auto,
        stations: vec!["station1".to_owned()],
        predictor: predictor::Choice::Ctra,
        weights: None,
        foxglove: None,
        model: "sim-sedan".to_owned(),
    };
    let flag = stop.clone();
    let vehicle = std::thread::spawn(move || node::run(&vehicle_options, &flag).unwrap());
    let relay = relay(
        "127.0.0.1:0".parse().unwrap(),
        format!("127.0.0.1:{port}").parse().unwrap(),
        "rtt-200",
    );
    let station = SessionOptions {
        road: None,
        lane: 0,
        vehicle_id: Id::new("bench-car").unwrap(),
        station_id: Id::new("station1").unwrap(),
        endpoints: Endpoints {
            connect: vec![format!(
                "{scheme}/{}",
                relay.handle().listen_addr(LINK).unwrap()
            )],
            ..secure(pki, "station1")
        },
        driver: Driver::Simulated {
            participant: Cohort::default_cohort().participants[0].clone(),
            seed: 1,
            window: None,
        },
        mode: ControlMode::Ptgc,
        laps: Some(1),
        time_limit: Duration::from_secs(20),
        status: false,
        record: None,
        foxglove: None,
        priority: realtime::Priority::Auto,
        echo,
        run_start: None,
        handover: None,
    };
    let summary = session::run(&station, &Arc::new(AtomicBool::new(false))).unwrap();
    stop.store(true, Ordering::Relaxed);
    let vehicle = vehicle.join().unwrap();
    // The first states echo no command yet.
    let overhead: Vec<f64> = summary
        .delays_ms
        .iter()
        .skip(20)
        .map(|d| d - INJECTED_MS)
        .collect();
    println!(
        "{} {:?} path, camera {}: {} states, {} frames sent, {} shown, {} superseded; overhead p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms",
        scheme,
        echo,
        if camera { "on " } else { "off" },
        overhead.len(),
        vehicle.frames,
        summary.frames_shown,
        summary.frames_superseded,
        percentile(&overhead, 0.5).unwrap(),
        percentile(&overhead, 0.95).unwrap(),
        percentile(&overhead, 1.0).unwrap(),
    );
}

fn main() {
    session(false, EchoSource::State, None);
    session(true, EchoSource::State, None);
    session(true, EchoSource::Video, None);
    let pki = tempfile::tempdir().unwrap();
    let made = std::process::Command::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scripts/make-test-pki.sh"
    ))
    .arg(pki.path())
    .args(["car1", "station1"])
    .status()
    .unwrap();
    assert!(made.success());
    session(false, EchoSource::State, Some(pki.path()));
    session(false, EchoSource::State, None);
}
