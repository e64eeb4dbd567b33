//! Stack overhead on the state/command path: the loop delay the vehicle
//! measures minus the round trip the relay injects (constant, rtt-200), for
//! a 20 s headless session on loopback, with the camera off and on.
//! `cargo bench -p ptgc-tests --bench stack_overhead`.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "a bench binary: a panic is the failure report"
)]

use std::net::TcpListener;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use netem::{LinkConfig, Proto, RawProfile, Relay, RelayConfig};
use operator_station::headless::{self, HeadlessOptions};
use operator_station::operator::Cohort;
use protocol::session::Endpoints;
use protocol::{ControlMode, Id};
use vehicle_agent::node::{self, NodeOptions};

const INJECTED_MS: f64 = 200.0;

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn percentile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * q).round() as usize]
}

fn session(camera: bool) {
    let port = free_port();
    let stop = Arc::new(AtomicBool::new(false));
    let vehicle_options = NodeOptions {
        road: None,
        start_lane: 0,
        vehicle_id: Id::new("bench-car").unwrap(),
        endpoints: Endpoints {
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            ..Endpoints::default()
        },
        mode: ControlMode::Ptgc,
        duration: Some(Duration::from_secs(60)),
        record: None,
        camera,
    };
    let flag = stop.clone();
    let vehicle = std::thread::spawn(move || node::run(&vehicle_options, &flag).unwrap());
    let profile = RawProfile::parse("preset = \"rtt-200\"")
        .unwrap()
        .validate("bench")
        .unwrap();
    let relay = Relay::start(RelayConfig {
        links: vec![LinkConfig {
            name: "link".into(),
            proto: Proto::Tcp,
            listen: "127.0.0.1:0".parse().unwrap(),
            upstream: format!("127.0.0.1:{port}").parse().unwrap(),
            forward: profile.clone(),
            reverse: profile,
            seed: 1,
        }],
        control: None,
        log: None,
    })
    .unwrap();
    let station = HeadlessOptions {
        road: None,
        lane: 0,
        vehicle_id: Id::new("bench-car").unwrap(),
        station_id: Id::new("bench-station").unwrap(),
        endpoints: Endpoints {
            connect: vec![format!("tcp/{}", relay.listen_addr("link").unwrap())],
            ..Endpoints::default()
        },
        participant: Cohort::default_cohort().participants[0].clone(),
        mode: ControlMode::Ptgc,
        laps: 1,
        time_limit: Duration::from_secs(20),
        seed: 1,
        status: false,
        record: None,
    };
    let summary = headless::run(&station, &Arc::new(AtomicBool::new(false))).unwrap();
    stop.store(true, Ordering::Relaxed);
    let vehicle = vehicle.join().unwrap();
    // The first states echo no command yet.
    let mut overhead: Vec<f64> = summary
        .delays_ms
        .iter()
        .skip(20)
        .map(|d| d - INJECTED_MS)
        .collect();
    println!(
        "camera {}: {} states, {} frames; overhead p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms",
        if camera { "on " } else { "off" },
        overhead.len(),
        vehicle.frames,
        percentile(&mut overhead, 0.5),
        percentile(&mut overhead, 0.95),
        percentile(&mut overhead, 1.0),
    );
}

fn main() {
    session(false);
    session(true);
}
