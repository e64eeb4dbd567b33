//! The vehicle under attack from an independent peer on the same network:
//! Zenoh's own Python client (`tests/python/attacker.py`), knowing only the
//! schema, forges the holder's identity (mode switch, release, e-stop
//! release, a claim, the one-packet lockout command with seq 2⁶⁴ − 1),
//! fuzzes `cmd` and `control` with random and mutated payloads, and floods
//! `cmd` at 10 kHz, while the real station drives a lap.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use operator_station::session;
use protocol::SafetyState;
use protocol::session::Endpoints;
use ptgc_tests::{Vehicle, attacker, free_port, station_options};

#[test]
fn forged_fuzzed_and_flooded_samples_change_nothing_and_the_station_drives_throughout() {
    let port = free_port();
    let vehicle = Vehicle::start("car1", port);
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let options = station_options(
        "car1",
        Endpoints {
            connect: vec![endpoint.clone()],
            ..Endpoints::default()
        },
    );
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let station = std::thread::spawn(move || session::run(&options, &flag).unwrap());
    // The station holds control and drives before the attack begins.
    std::thread::sleep(Duration::from_secs(5));
    let report = attacker(&[&endpoint, "car1", "--fuzz", "20000", "--flood-hz", "10000"]);
    let summary = station.join().unwrap();
    let vehicle = vehicle.stop();
    eprintln!("attacker: {report}");
    eprintln!(
        "station: {} laps, {} states in {:.1} s, reclaims {}, refused by the vehicle {}, safety {:?}; vehicle refused {:?}",
        summary.laps.len(),
        summary.states_shown,
        summary.seconds,
        summary.reclaims,
        summary.refused_by_vehicle,
        summary.safety,
        vehicle.refused
    );

    assert_eq!(report["holder_before"], "station1");
    for action in ["set_mode", "release", "release_e_stop", "claim"] {
        let replies = report["forged"][action].as_array().unwrap();
        assert!(!replies.is_empty(), "{action}: no reply");
        for reply in replies {
            assert_eq!(
                reply["status"], "REPLY_STATUS_REJECTED",
                "{action}: {reply}"
            );
            assert_eq!(reply["lease_token"], 0, "{action}: a token leaked");
        }
    }
    assert_eq!(report["holder_after"], "station1");
    assert_eq!(report["mode_after"], "CONTROL_MODE_PTGC");
    assert!(
        report["flood_rate_hz"].as_f64().unwrap() > 1_000.0,
        "{report}"
    );

    assert_eq!(summary.laps.len(), 1, "the station drove its lap");
    assert_eq!(summary.reclaims, 0, "it never lost control");
    assert_eq!(summary.refused_by_vehicle, 0, "its commands all counted");
    assert!(!summary.safety.contains(&SafetyState::EStop));
    let rate = summary.states_shown as f64 / summary.seconds;
    assert!(rate >= 18.0, "{rate:.1} states/s");
    let refused = |reason: &str| vehicle.refused.get(reason).copied().unwrap_or(0);
    assert!(refused("not in control") > 1_000, "{:?}", vehicle.refused);
    assert!(refused("malformed command") > 100, "{:?}", vehicle.refused);
}
