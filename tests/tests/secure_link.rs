//! The secure mode, tried as an attacker on the same network would with
//! Zenoh's own Python client (`tests/python/attacker.py`): every link is
//! mutual TLS with certificates from the project's test CA
//! (`scripts/make-test-pki.sh`), and the vehicle's access control lets only
//! the station principal drive. Without a certificate the attacker cannot
//! connect (its session has no neighbour); with a valid certificate that is
//! not a station's it can neither claim, command, switch the mode nor
//! release an e-stop, and forged identities and seq numbers never reach the
//! agent; the authorised station drives its lap throughout.
//!
//! These tests found Zenoh's TLS link racing its reading and its writing
//! task on one rustls connection (eclipse-zenoh/zenoh#2557): about one run
//! in five died of SIGILL in a `tx-N` thread. The workspace patches that
//! crate (`third_party/zenoh-link-tls/PATCHED.md`).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use operator_station::session;
use protocol::session::Endpoints;
use protocol::{Id, SafetyState};
use ptgc_tests::{LINK, Vehicle, attacker, free_port, relay, secure_example, station_options};
use serde_json::Value;
use zenoh::Wait as _;

fn make_pki(dir: &Path) {
    let status = std::process::Command::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scripts/make-test-pki.sh"
    ))
    .arg(dir)
    .args(["car1", "station1", "rogue", "router"])
    .status()
    .unwrap();
    assert!(status.success());
}

/// The attacker on vehicle `vehicle`, blind (it may never see a state),
/// with `tls` arguments.
fn attack(endpoint: &str, vehicle: &str, tls: &[&str]) -> Value {
    let mut args = vec![endpoint, vehicle, "--blind", "--fuzz", "2000"];
    args.extend(["--flood-hz", "2000", "--flood-seconds", "2"]);
    args.extend(tls);
    attacker(&args)
}

/// Station1 driving a lap of car1 through `endpoint` (as a Zenoh client of
/// a router there with `client`), in a thread.
fn station(
    endpoint: &str,
    pki: &Path,
    client: bool,
) -> std::thread::JoinHandle<session::SessionSummary> {
    let options = station_options(
        "car1",
        Endpoints {
            connect: vec![endpoint.to_owned()],
            secure: Some(pki.to_owned()),
            principal: Some("station1".into()),
            client,
            ..Endpoints::default()
        },
    );
    let stop = Arc::new(AtomicBool::new(false));
    std::thread::spawn(move || session::run(&options, &stop).unwrap())
}

/// Vehicle `id` in the secure mode (presenting car1's certificate),
/// listening on a free TLS port, letting only `station` drive; and that
/// endpoint.
fn secure_vehicle(id: &str, pki: &Path, station: &str) -> (Vehicle, String) {
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let mut options = Vehicle::options(id, port);
    options.endpoints = Endpoints {
        listen: vec![endpoint.clone()],
        secure: Some(pki.to_owned()),
        principal: Some("car1".into()),
        ..Endpoints::default()
    };
    options.stations = vec![station.to_owned()];
    (Vehicle::with(options), endpoint)
}

/// The examples for the vehicle and the station (`config/secure/`)
/// configure Zenoh exactly as the README's `--secure` flags do.
#[test]
fn the_secure_examples_configure_what_the_flags_do() {
    let pki = tempfile::tempdir().unwrap();
    for name in [
        "ca.pem",
        "car1.pem",
        "car1.key",
        "station1.pem",
        "station1.key",
    ] {
        std::fs::write(pki.path().join(name), "x").unwrap();
    }
    let flags = |principal: &str, listen: &[&str], connect: &[&str]| Endpoints {
        listen: listen.iter().map(|e| (*e).to_owned()).collect(),
        connect: connect.iter().map(|e| (*e).to_owned()).collect(),
        secure: Some(pki.path().to_owned()),
        principal: Some(principal.to_owned()),
        ..Endpoints::default()
    };
    let mut vehicle = flags("car1", &["tls/10.0.0.1:7447"], &[]).config().unwrap();
    let car1 = Id::new("car1").unwrap();
    protocol::session::vehicle_access_control(&mut vehicle, &car1, &["station1".into()]).unwrap();
    assert_eq!(
        format!("{}", secure_example("vehicle.json5", pki.path(), &[])),
        format!("{vehicle}"),
        "config/secure/vehicle.json5 against vehicle-agent run --secure …"
    );
    let station = flags("station1", &[], &["tls/10.0.0.2:7448"])
        .config()
        .unwrap();
    assert_eq!(
        format!("{}", secure_example("station.json5", pki.path(), &[])),
        format!("{station}"),
        "config/secure/station.json5 against operator-station --secure …"
    );
}

/// No reply of any kind to any forged request, and no state seen.
fn reached_nothing(report: &Value) -> bool {
    let forged = &report["forged"];
    let no_replies = ["set_mode", "release", "release_e_stop", "claim"]
        .iter()
        .all(|a| forged[a].as_array().is_some_and(Vec::is_empty));
    report["connected"] == false || (no_replies && report["states_seen"] == 0)
}

#[test]
fn only_the_authenticated_station_can_drive_and_the_attacker_reaches_nothing() {
    let pki = tempfile::tempdir().unwrap();
    make_pki(pki.path());
    let (vehicle, endpoint) = secure_vehicle("car1", pki.path(), "station1");
    let station = station(&endpoint, pki.path(), false);
    std::thread::sleep(Duration::from_secs(5));

    let dir = pki.path().to_str().unwrap();
    let anonymous = attack(&endpoint, "car1", &["--tls-dir", dir]);
    let rogue = attack(
        &endpoint,
        "car1",
        &["--tls-dir", dir, "--principal", "rogue"],
    );
    let summary = station.join().unwrap();
    let vehicle = vehicle.stop();
    eprintln!("without a certificate: {anonymous}");
    eprintln!("with the rogue's certificate: {rogue}");
    eprintln!(
        "station: {} laps, {} states in {:.1} s, reclaims {}; vehicle accepted {} commands, refused {:?}",
        summary.laps.len(),
        summary.states_shown,
        summary.seconds,
        summary.reclaims,
        vehicle.commands,
        vehicle.refused
    );
    assert_eq!(
        anonymous["connected"], false,
        "without a certificate the handshake is refused: {anonymous}"
    );
    assert!(reached_nothing(&anonymous), "{anonymous}");
    assert_eq!(rogue["connected"], true, "a valid certificate connects");
    assert!(reached_nothing(&rogue), "{rogue}");
    // Nothing of theirs reached the agent: not even a refusal was counted.
    assert!(vehicle.refused.is_empty(), "{:?}", vehicle.refused);
    assert_eq!(summary.laps.len(), 1, "the station drove its lap");
    assert_eq!(summary.reclaims, 0);
    assert!(!summary.safety.contains(&SafetyState::EStop));
}

/// The control: the same certificate on a vehicle whose access control
/// names it as a station does reach the agent, so it is the access control,
/// not a broken handshake, that kept it out above.
#[test]
fn the_same_certificate_reaches_a_vehicle_that_lets_it_drive() {
    let pki = tempfile::tempdir().unwrap();
    make_pki(pki.path());
    let (vehicle, endpoint) = secure_vehicle("car2", pki.path(), "rogue");
    let dir = pki.path().to_str().unwrap();
    let report = attack(
        &endpoint,
        "car2",
        &["--tls-dir", dir, "--principal", "rogue"],
    );
    let refused = vehicle.stop().refused;
    eprintln!("allowed: {report}; the vehicle refused {refused:?}");
    assert_eq!(
        report["forged"]["claim"][0]["status"],
        "REPLY_STATUS_ACCEPTED"
    );
    assert!(report["states_seen"].as_u64().unwrap() > 0, "{report}");
    assert!(
        refused.get("malformed command").is_some_and(|n| *n > 0),
        "{refused:?}"
    );
}

/// A deployment with a router at the operator centre: station → router →
/// radio relay (netem, relaying the TLS bytes untouched) → vehicle, every
/// link mutual TLS, station and vehicle Zenoh clients of the router (the
/// vehicle dials out through the radio). The vehicle lets only the router
/// (its one neighbour) in; the router lets only the station and the vehicle
/// in, so a rogue that reaches the router reaches nothing beyond it.
#[test]
fn a_station_drives_through_a_router_and_the_radio_relay_over_mutual_tls() {
    let pki = tempfile::tempdir().unwrap();
    make_pki(pki.path());
    let secure = |principal: &str| Endpoints {
        secure: Some(pki.path().to_owned()),
        principal: Some(principal.into()),
        ..Endpoints::default()
    };
    let (station_side, vehicle_side) = (free_port(), free_port());
    let router = zenoh::open(secure_example(
        "router.json5",
        pki.path(),
        &[
            format!("tls/127.0.0.1:{station_side}"),
            format!("tls/127.0.0.1:{vehicle_side}"),
        ],
    ))
    .wait()
    .unwrap();
    let radio = relay(
        "127.0.0.1:0".parse().unwrap(),
        format!("127.0.0.1:{vehicle_side}").parse().unwrap(),
        "rtt-200",
    );
    let mut options = Vehicle::options("car1", 0);
    options.endpoints = Endpoints {
        connect: vec![format!("tls/{}", radio.handle().listen_addr(LINK).unwrap())],
        client: true,
        ..secure("car1")
    };
    options.stations = vec!["router".into()];
    let vehicle = Vehicle::with(options);
    let endpoint = format!("tls/127.0.0.1:{station_side}");
    let station = station(&endpoint, pki.path(), true);
    std::thread::sleep(Duration::from_secs(5));
    let dir = pki.path().to_str().unwrap();
    let rogue = attack(
        &endpoint,
        "car1",
        &["--tls-dir", dir, "--principal", "rogue"],
    );
    let summary = station.join().unwrap();
    let vehicle = vehicle.stop();
    router.close().wait().unwrap();
    let p50 = station_core::metrics::percentile(&summary.delays_ms, 0.5);
    eprintln!("rogue at the router: {rogue}");
    eprintln!(
        "station through the router: {} laps, {} states in {:.1} s, loop delay p50 {p50:?} ms; vehicle refused {:?}",
        summary.laps.len(),
        summary.states_shown,
        summary.seconds,
        vehicle.refused
    );
    assert!(reached_nothing(&rogue), "{rogue}");
    assert!(vehicle.refused.is_empty(), "{:?}", vehicle.refused);
    assert_eq!(summary.laps.len(), 1, "the station drove its lap");
    let p50 = p50.unwrap();
    assert!(
        (200.0..300.0).contains(&p50),
        "through the relay: p50 {p50} ms"
    );
}
