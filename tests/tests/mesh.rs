//! Two sites joined by Zenoh routers (`ptgc-router`), in the secure mode,
//! as the README's "Deploying" section sets them up (`config/mesh/`): the
//! operations centre's router, with the stations as its clients, and the
//! vehicle depot's router, with the vehicle as its client, dialling the
//! centre over an inter-site link that netem gives the radio profile. Every link is
//! mutual TLS, and the access control names which stations may drive which
//! vehicles and lets a station see the fleet but not forge it. The fleet's
//! list at the centre shows the depot's vehicle, and none of what an
//! authenticated station forged in it; station1 drives the car and hands
//! control to station2, with no gap.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::too_many_lines,
    reason = "test code: a panic is the failure report; the test reads as one scenario"
)]

use std::path::Path;
use std::time::Duration;

use protocol::session::Endpoints;
use protocol::{Message as _, SafetyState};
use ptgc_tests::fleet::{Proc, Recorded};
use ptgc_tests::{LINK, Vehicle, config_example_file, free_port, relay, wait_for_listener};
use zenoh::Wait as _;

fn make_pki(dir: &Path) {
    let status = std::process::Command::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scripts/make-test-pki.sh"
    ))
    .arg(dir)
    .args(["car1", "station1", "station2", "centre", "depot", "rogue"])
    .status()
    .unwrap();
    assert!(status.success());
}

#[test]
fn stations_at_the_centre_drive_and_hand_over_a_depot_vehicle_across_two_secure_routers() {
    let pki = tempfile::tempdir().unwrap();
    make_pki(pki.path());
    let (stations_port, inter_site_port, vehicles_port) = (free_port(), free_port(), free_port());
    // Each site's router as a user runs it: `ptgc-router --zenoh-config`.
    let router = |file: &str, endpoints: &[(&str, String)]| {
        let config = config_example_file(file, pki.path());
        let mut args = vec!["--zenoh-config".to_owned(), config.display().to_string()];
        for (flag, endpoint) in endpoints {
            args.extend([(*flag).to_owned(), endpoint.clone()]);
        }
        Proc::spawn("ptgc-router", &args)
    };
    let centre = router(
        "mesh/centre.json5",
        &[
            ("--listen", format!("tls/127.0.0.1:{stations_port}")),
            ("--listen", format!("tls/127.0.0.1:{inter_site_port}")),
        ],
    );
    wait_for_listener(inter_site_port);
    // The inter-site link: the radio profile each way.
    let link = relay(
        "127.0.0.1:0".parse().unwrap(),
        format!("127.0.0.1:{inter_site_port}").parse().unwrap(),
        "radio",
    );
    let depot = router(
        "mesh/depot.json5",
        &[
            ("--listen", format!("tls/127.0.0.1:{vehicles_port}")),
            (
                "--connect",
                format!("tls/{}", link.handle().listen_addr(LINK).unwrap()),
            ),
        ],
    );
    wait_for_listener(vehicles_port);
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("car1.mcap");
    let mut options = Vehicle::options("car1", 0);
    options.endpoints = Endpoints {
        connect: vec![format!("tls/127.0.0.1:{vehicles_port}")],
        client: true,
        secure: Some(pki.path().to_owned()),
        principal: Some("car1".into()),
        ..Endpoints::default()
    };
    // Its one neighbour is the depot's router.
    options.stations = vec!["depot".into()];
    options.record = Some(record.clone());
    let car1 = Vehicle::with(options);

    // A station's command as a user at the centre runs it.
    let at_centre = |args: &[&str], principal: &str| {
        let connect = format!("tls/127.0.0.1:{stations_port}");
        let dir = pki.path().to_str().unwrap();
        let mut all = args.to_vec();
        all.extend([
            "--secure",
            dir,
            "--principal",
            principal,
            "--client",
            "--connect",
            &connect,
        ]);
        Proc::spawn("operator-station", &all)
    };
    let fleet = at_centre(&["fleet", "--seconds", "40"], "station2");
    let road = ptgc_tests::small_loop();
    let road = road.to_str().unwrap();
    let station2 = at_centre(
        &[
            "--headless",
            "--road",
            road,
            "--vehicle-id",
            "car1",
            "--station-id",
            "station2",
            "--operator",
            "P2",
            "--await-offer",
            "--time-limit",
            "60",
            "--quiet",
        ],
        "station2",
    );
    let station1 = at_centre(
        &[
            "--headless",
            "--road",
            road,
            "--vehicle-id",
            "car1",
            "--station-id",
            "station1",
            "--offer-to",
            "station2",
            "--offer-after",
            "10",
            "--offer-timeout",
            "5",
            "--time-limit",
            "60",
        ],
        "station1",
    );
    // An authenticated station that forges: a call for help in car1's
    // name, a vehicle that is not there. The centre's access control lets
    // a station subscribe to the fleet, never publish in it.
    let forger = zenoh::open(
        Endpoints {
            connect: vec![format!("tls/127.0.0.1:{stations_port}")],
            client: true,
            secure: Some(pki.path().to_owned()),
            principal: Some("station1".into()),
            ..Endpoints::default()
        }
        .config()
        .unwrap(),
    )
    .wait()
    .unwrap();
    // Refused at the router, or by the session itself: either way nobody
    // may see it.
    let _ghost = forger
        .liveliness()
        .declare_token("teleop/car9/alive")
        .wait();
    let forged = protocol::Announce {
        vehicle_id: protocol::Id::new("car1").unwrap(),
        model: "forged".into(),
        boot_id: 1,
        seq: u64::MAX,
        stamp: protocol::VehicleStamp::from_nanos(1),
        controller_id: None,
        offered_to: None,
        mode: protocol::ControlMode::Dc,
        safety: SafetyState::Idle,
        speed: 0.0,
        assistance: Some(protocol::Assistance {
            reason: "forged".into(),
            waited: Duration::from_secs(99),
        }),
    };
    for _ in 0..40 {
        let _ = forger
            .put("teleop/car1/announce", forged.encode().unwrap())
            .wait();
        std::thread::sleep(Duration::from_millis(100));
    }
    let (code1, text1) = station1.finish();
    station2.wait_for("accepted control of car1", Duration::from_secs(5));
    std::thread::sleep(Duration::from_secs(3));
    let (_, text2) = station2.terminate();
    let (_, fleet_text) = fleet.terminate();
    forger.close().wait().unwrap();
    let vehicle = car1.stop();
    let (depot_code, depot_text) = depot.terminate();
    drop(link);
    let (centre_code, centre_text) = centre.terminate();
    assert_eq!(
        (depot_code, centre_code),
        (Some(0), Some(0)),
        "the routers stop cleanly on SIGTERM:\n{depot_text}\n{centre_text}"
    );
    eprintln!("--- station1:\n{text1}\n--- station2:\n{text2}\n--- fleet:\n{fleet_text}");
    eprintln!("vehicle refused {:?}", vehicle.refused);
    assert_eq!(code1, Some(0), "{text1}");
    assert!(text1.contains("control handed over"), "{text1}");
    // The centre's list showed the depot's vehicle, held by one station
    // and then the other.
    let lines: Vec<&str> = fleet_text
        .lines()
        .filter(|l| l.starts_with("car1 "))
        .collect();
    assert!(
        lines.iter().any(|l| l.contains("held by station1")),
        "{fleet_text}"
    );
    assert!(
        lines.iter().any(|l| l.contains("held by station2")),
        "{fleet_text}"
    );
    let recorded = Recorded::read(&record, "car1");
    assert_eq!(
        recorded.holders(),
        [None, Some("station1".into()), Some("station2".into()), None]
    );
    // Loop delays through two routers and the radio between them.
    let delays: Vec<f64> = recorded
        .states
        .iter()
        .filter_map(|(_, s)| s.measured_delay)
        .map(|d| d.as_secs_f64() * 1e3)
        .collect();
    let p50 = station_core::metrics::percentile(&delays, 0.5).unwrap();
    eprintln!(
        "loop delay through the mesh: p50 {p50:.0} ms over {} states",
        delays.len()
    );
    assert!((180.0..600.0).contains(&p50), "{p50}");
    let switch = recorded.first_held_by("station2").unwrap();
    assert!(
        recorded.states[switch.saturating_sub(20)..switch + 20]
            .iter()
            .all(|(_, s)| s.safety == SafetyState::Nominal),
        "no gap in control at the hand-over"
    );
}
