//! The live view: an independent Foxglove WebSocket client
//! (`tests/python/foxglove_client.py`: `websockets` and Google's
//! `protobuf`, the protocol from its spec) connects to a running vehicle
//! (camera on) and to the station driving it, subscribes to every channel
//! and decodes at least one message of each with the schema the server
//! advertised; the layout for Foxglove (`docs/foxglove-layout.json`) shows
//! only topics and fields the vehicle serves.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::net::SocketAddr;
use std::process::{Child, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use operator_station::session::{self, SessionOptions};
use protocol::Id;
use protocol::keys::VehicleKeys;
use protocol::session::Endpoints;
use ptgc_tests::{Vehicle, foxglove_client, free_port, python, station_options, wait_for_listener};
use vehicle_agent::node::NodeOptions;

fn client(addr: SocketAddr, expect: &[String]) -> Child {
    foxglove_client(addr)
        .args(["--timeout", "60", "--expect"])
        .args(expect)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}; run scripts/setup.sh", python().display()))
}

fn decoded(child: Child, side: &str) -> serde_json::Value {
    let output = child.wait_with_output().unwrap();
    assert!(
        output.status.success(),
        "{side}: {}\n{}",
        String::from_utf8_lossy(&output.stderr),
        String::from_utf8_lossy(&output.stdout)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

/// Every topic `docs/foxglove-layout.json` shows, and every field it
/// plots, is one the vehicle's live view served.
fn layout_names_what_the_vehicle_serves(seen: &serde_json::Value) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/foxglove-layout.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut shown = Vec::new();
    for panel in layout["configById"].as_object().unwrap().values() {
        for key in ["imageTopic", "calibrationTopic"] {
            if let Some(t) = panel["imageMode"][key].as_str() {
                shown.push((t.to_owned(), None));
            }
        }
        if let Some(topics) = panel["topics"].as_object() {
            shown.extend(topics.keys().map(|t| (t.clone(), None)));
        }
        for plotted in panel["paths"].as_array().into_iter().flatten() {
            let (topic, field) = plotted["value"].as_str().unwrap().split_once('.').unwrap();
            shown.push((topic.to_owned(), Some(field.to_owned())));
        }
    }
    assert!(shown.len() >= 8, "{shown:?}");
    for (topic, field) in shown {
        let t = &seen["topics"][&topic];
        assert!(
            t["decoded"].as_u64().unwrap_or(0) >= 1,
            "the layout's {topic}: {t}"
        );
        if let Some(field) = field {
            let fields = t["first_fields"].as_array().unwrap();
            assert!(
                fields.iter().any(|f| f == field.as_str()),
                "the layout plots {topic}.{field}; the vehicle sends {fields:?}"
            );
        }
    }
}

fn topics(list: &[&str]) -> Vec<String> {
    list.iter().map(|t| (*t).to_owned()).collect()
}

#[test]
fn a_foxglove_client_decodes_every_channel_of_the_vehicle_and_the_station() {
    let port = free_port();
    let vehicle_view: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    let station_view: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    let vehicle = Vehicle::with(NodeOptions {
        camera: true,
        foxglove: Some(vehicle_view),
        duration: Some(Duration::from_secs(120)),
        ..Vehicle::options("car1", port)
    });
    wait_for_listener(port);
    wait_for_listener(vehicle_view.port());
    let keys = VehicleKeys::new(&Id::new("car1").unwrap());
    let camera = Id::new("front").unwrap();
    let mut on_vehicle = topics(&[
        "/tf",
        "/status",
        "/lidar",
        "/plans",
        "/steps",
        "/guidance",
        "/camera",
        "/camera/calibration",
    ]);
    // The vehicle's client is there before the station claims control.
    on_vehicle.extend([
        keys.state(),
        keys.command(),
        keys.control(),
        keys.guidance(),
        keys.video(&camera),
        keys.video_report(&camera),
    ]);
    let vehicle_client = client(vehicle_view, &on_vehicle);
    // Time for the client to connect before the session begins.
    std::thread::sleep(Duration::from_secs(3));

    let options = SessionOptions {
        foxglove: Some(station_view),
        ..station_options(
            "car1",
            Endpoints {
                connect: vec![format!("tcp/127.0.0.1:{port}")],
                ..Endpoints::default()
            },
        )
    };
    let station = std::thread::spawn(move || session::run(&options, &AtomicBool::new(false)));
    wait_for_listener(station_view.port());
    // The station claimed control as it started, before a client could
    // connect: its control channel is not expected (the vehicle's is).
    let mut on_station = topics(&[
        "/tf",
        "/status",
        "/guidance",
        "/camera",
        "/camera/calibration",
    ]);
    on_station.extend([
        keys.state(),
        keys.command(),
        keys.guidance(),
        keys.video(&camera),
        keys.video_report(&camera),
    ]);
    let station_client = client(station_view, &on_station);

    let seen = decoded(vehicle_client, "the vehicle's live view");
    let seen_at_station = decoded(station_client, "the station's live view");
    for (seen, expected) in [(&seen, &on_vehicle), (&seen_at_station, &on_station)] {
        for topic in expected {
            let t = &seen["topics"][topic];
            assert!(
                t["decoded"].as_u64().unwrap_or(0) >= 1,
                "{topic}: {t} in {seen}"
            );
        }
    }
    assert_eq!(
        seen["topics"]["/camera"]["schemaName"],
        "foxglove.CompressedVideo"
    );
    assert_eq!(
        seen["topics"]["/lidar"]["schemaName"],
        "foxglove.PointCloud"
    );
    assert_eq!(
        seen["topics"][keys.state()]["schemaName"],
        "ptgc.v1.Envelope"
    );
    assert_eq!(seen["server"]["name"], "vehicle car1");
    // The vehicle's black box: frames for the recording (and the live view)
    // before any station watched.
    let first = |topic: &str| seen["topics"][topic]["first_log_time_ns"].as_u64().unwrap();
    assert!(
        first("/camera") < first(&keys.command()),
        "no frame before the station came: {seen}"
    );
    layout_names_what_the_vehicle_serves(&seen);
    let summary = station.join().unwrap().unwrap();
    assert_eq!(summary.laps.len(), 1, "the lap driven while watched");
    vehicle.stop();
}
