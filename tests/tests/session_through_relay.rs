//! Whole sessions over Zenoh through the netem relay, in one process: the
//! networked vehicle (`vehicle_agent::node`), the relay and a headless
//! station with the simulated operator (`operator_station::headless`), on
//! a short loop.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use operator_station::session::{self, SessionOptions, SessionSummary};
use predictor::{Choice, Kind};
use prost::Message as _;
use protocol::session::Endpoints;
use protocol::wire::Envelope;
use protocol::{ControlMode, SafetyState};
use ptgc_tests::{LINK, Vehicle, free_port, python, relay, station_options};
use station_core::metrics::percentile;
use vehicle_agent::node::NodeOptions;

fn station(id: &str, relay: SocketAddr, mode: ControlMode) -> SessionOptions {
    SessionOptions {
        mode,
        time_limit: Duration::from_secs(120),
        ..station_options(
            id,
            Endpoints {
                connect: vec![format!("tcp/{relay}")],
                ..Endpoints::default()
            },
        )
    }
}

fn report(mode: ControlMode, s: &SessionSummary) {
    for lap in &s.laps {
        println!(
            "{mode:?}: TCT {:.1} s, D2C {:.1} m², SE {:.2}°, loop delay p50 {:.0} ms, p95 {:.0} ms",
            lap.tct,
            lap.d2c,
            lap.se,
            percentile(&s.delays_ms, 0.5).unwrap(),
            percentile(&s.delays_ms, 0.95).unwrap()
        );
    }
}

/// Messages per topic, read with the mcap crate; every protocol message
/// decodes.
fn read_back(path: &std::path::Path) -> BTreeMap<String, u64> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let mut counts = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        if message.channel.topic.starts_with("teleop/") {
            let schema = message.channel.schema.as_ref().unwrap();
            assert_eq!(schema.name, protocol::ENVELOPE_NAME);
            assert!(
                Envelope::decode(message.data.as_ref()).is_ok(),
                "{}",
                message.channel.topic
            );
        }
        *counts.entry(message.channel.topic.clone()).or_insert(0) += 1;
    }
    let total: u64 = counts.values().sum();
    assert_eq!(summary.stats.unwrap().message_count, total);
    counts
}

/// The same, read by Foxglove's Python reader decoding every message by the
/// schema in the file.
fn read_back_in_python(path: &std::path::Path) -> BTreeMap<String, u64> {
    let python = python();
    let output = std::process::Command::new(&python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/python/read_mcap.py"))
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}; run scripts/setup.sh", python.display()));
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    json["channels"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(topic, c)| (topic.clone(), c["count"].as_u64().unwrap()))
        .collect()
}

#[test]
fn headless_sessions_through_the_radio_relay_complete_a_lap_in_ptgc_with_ctra_and_mc_and_in_dc() {
    let dir = tempfile::tempdir().unwrap();
    // PTGC with CTRA and with the shipped MC (which reads the LiDAR's BEV), and DC.
    let sessions: Vec<_> = [
        (ControlMode::Ptgc, "car-ptgc", Choice::Ctra),
        (ControlMode::Ptgc, "car-mc", Choice::Learned(Kind::Mc)),
        (ControlMode::Dc, "car-dc", Choice::Ctra),
    ]
    .into_iter()
    .map(|(mode, id, predictor)| {
        let vehicle_file = dir.path().join(format!("{id}-vehicle.mcap"));
        let station_file = dir.path().join(format!("{id}-station.mcap"));
        std::thread::spawn(move || {
            let port = free_port();
            let vehicle = Vehicle::with(NodeOptions {
                record: Some(vehicle_file),
                predictor,
                ..Vehicle::options(id, port)
            });
            let relay = relay(
                "127.0.0.1:0".parse().unwrap(),
                format!("127.0.0.1:{port}").parse().unwrap(),
                "radio",
            );
            let addr = relay.handle().listen_addr(LINK).unwrap();
            let stop = Arc::new(AtomicBool::new(false));
            let options = SessionOptions {
                record: Some(station_file),
                ..station(id, addr, mode)
            };
            let summary = session::run(&options, &stop).unwrap();
            (mode, id, summary, vehicle.stop())
        })
    })
    .collect();
    for session in sessions {
        let (mode, id, summary, vehicle) = session.join().unwrap();
        println!("{id}:");
        report(mode, &summary);
        assert_eq!(summary.laps.len(), 1, "{mode:?}: {summary:?}");
        assert_eq!(summary.malformed, 0);
        // The radio preset: 180–550 ms round trip, plus the station's hold.
        let p50 = percentile(&summary.delays_ms, 0.5).unwrap();
        assert!((180.0..=650.0).contains(&p50), "{mode:?}: p50 {p50} ms");
        assert!(vehicle.commands > 500, "{vehicle:?}");
        if id == "car-mc" {
            // MC planned most of the lap; CTRA the lease's first seconds
            // (no full history yet) and the standing start.
            assert!(
                vehicle.fallbacks > 0 && vehicle.fallbacks * 4 < vehicle.commands,
                "{vehicle:?}"
            );
        } else {
            assert_eq!(vehicle.fallbacks, 0, "{vehicle:?}");
        }
        assert!(
            vehicle.refused.is_empty(),
            "{mode:?}: {:?}",
            vehicle.refused
        );

        // Both recordings hold what was said, and two readers agree.
        let state = format!("teleop/{id}/state");
        let command = format!("teleop/{id}/cmd");
        let v = vehicle.recording.unwrap();
        let s = summary.recording.clone().unwrap();
        let vehicle_counts = read_back(&v.path);
        let station_counts = read_back(&s.path);
        println!("{id} vehicle recording: {vehicle_counts:?}");
        println!("{id} station recording: {station_counts:?}");
        assert_eq!(vehicle_counts[&state], vehicle.states);
        assert_eq!(vehicle_counts[&command], vehicle.commands);
        assert_eq!(station_counts[&command], summary.commands);
        assert_eq!(
            station_counts[&state],
            summary.states_shown + summary.states_stale
        );
        for topic in [
            "/tf",
            "/guidance",
            "/lidar",
            &format!("teleop/{id}/guidance"),
        ] {
            assert!(
                vehicle_counts.get(topic).copied().unwrap_or(0) > 100,
                "{topic}"
            );
        }
        assert_eq!(vehicle_counts["/tf"], vehicle.states);
        // One scan at each state serves the recording (and a learned predictor's BEV).
        assert_eq!(vehicle_counts["/lidar"], vehicle.states);
        assert_eq!(vehicle_counts, v.messages.into_iter().collect());
        assert_eq!(read_back_in_python(&v.path), vehicle_counts);
        assert_eq!(read_back_in_python(&s.path), station_counts);
    }
}

#[test]
fn killing_the_relay_stops_the_car_safely_and_the_session_resumes() {
    let port = free_port();
    let vehicle = Vehicle::start("car-outage", port);
    let upstream: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let listen: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    let mut first = relay(listen, upstream, "rtt-200");
    let options = station("car-outage", listen, ControlMode::Ptgc);
    let stop = Arc::new(AtomicBool::new(false));
    let session = std::thread::spawn(move || session::run(&options, &stop).unwrap());
    // Drive for a while, then the link dies for longer than the lease.
    std::thread::sleep(Duration::from_secs(10));
    first.shutdown();
    drop(first);
    std::thread::sleep(Duration::from_secs(8));
    let _second = relay(listen, upstream, "rtt-200");
    let summary = session.join().unwrap();
    let vehicle = vehicle.stop();
    report(ControlMode::Ptgc, &summary);
    println!("stops: {:?}, reclaims {}", vehicle.stops, summary.reclaims);
    assert_eq!(summary.laps.len(), 1, "resumed and finished: {summary:?}");
    assert!(summary.reclaims >= 1, "{summary:?}");
    assert!(
        summary.safety.contains(&SafetyState::Idle),
        "{:?}",
        summary.safety
    );
    let stop = vehicle.stops.first().expect("the car stopped");
    assert!(stop.speed > 3.0, "it was driving: {stop:?}");
    assert!(stop.distance <= stop.bound, "{stop:?}");
}
