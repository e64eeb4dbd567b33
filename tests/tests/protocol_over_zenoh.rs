//! The wire format, key expressions and QoS table carried by a real Zenoh
//! link: two peer sessions on loopback with explicit endpoints and multicast
//! scouting off, as the binaries will run them.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::time::Duration;

use protocol::keys::{Channel, VehicleKeys};
use protocol::{
    Command, ControlMode, Id, Message, Pose2, SafetyState, StationStamp, VehicleStamp, VehicleState,
};
use ptgc_tests::free_port;
use tokio::time::timeout;

const STEP: Duration = Duration::from_secs(10);

fn config(listen: &[String], connect: &[String]) -> zenoh::Config {
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", r#""peer""#).unwrap();
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    let json = |endpoints: &[String]| format!("{endpoints:?}");
    config
        .insert_json5("listen/endpoints", &json(listen))
        .unwrap();
    config
        .insert_json5("connect/endpoints", &json(connect))
        .unwrap();
    config
}

fn command(seq: u64) -> Command {
    Command {
        station_id: Id::new("station-1").unwrap(),
        seq,
        station_stamp: StationStamp::from_nanos(1_000 + seq),
        steering: 0.5,
        throttle: 0.25,
        brake: 0.0,
        echo: None,
        e_stop: false,
        deadman: true,
        lease: None,
        reverse: false,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commands_and_states_cross_a_zenoh_link_with_their_qos() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let vehicle = timeout(
        STEP,
        zenoh::open(config(std::slice::from_ref(&endpoint), &[])),
    )
    .await
    .unwrap()
    .unwrap();
    let station = timeout(STEP, zenoh::open(config(&[], &[endpoint])))
        .await
        .unwrap()
        .unwrap();
    let keys = VehicleKeys::new(&Id::new("car1").unwrap());

    let commands = vehicle.declare_subscriber(keys.command()).await.unwrap();
    let states = station.declare_subscriber(keys.state()).await.unwrap();
    let qos = Channel::Command.qos();
    let publisher = station
        .declare_publisher(keys.command())
        .priority(qos.priority.into())
        .congestion_control(qos.congestion.into())
        .express(qos.express)
        .await
        .unwrap();

    // Subscriptions propagate asynchronously: publish until the first arrives.
    let sample = timeout(STEP, async {
        let mut seq = 0;
        loop {
            publisher.put(command(seq).encode().unwrap()).await.unwrap();
            seq += 1;
            if let Ok(Ok(sample)) = timeout(Duration::from_millis(100), commands.recv_async()).await
            {
                break sample;
            }
        }
    })
    .await
    .expect("no command arrived");
    assert_eq!(sample.key_expr().as_str(), "teleop/car1/cmd");
    assert_eq!(sample.priority(), zenoh::qos::Priority::RealTime);
    assert_eq!(
        sample.congestion_control(),
        zenoh::qos::CongestionControl::Drop
    );
    assert!(sample.express());
    let received = Command::decode(&sample.payload().to_bytes()).unwrap();
    assert_eq!(received, command(received.seq));

    let state = VehicleState {
        vehicle_id: Id::new("car1").unwrap(),
        seq: 1,
        stamp: VehicleStamp::from_nanos(77),
        world_from_vehicle: Pose2 {
            x: 1.0,
            y: 2.0,
            yaw: 0.5,
        },
        speed: 3.0,
        yaw_rate: 0.0,
        accel: 0.0,
        steering_angle: 0.0,
        mode: ControlMode::Dc,
        safety: SafetyState::Nominal,
        measured_delay: None,
        controller_id: Some(received.station_id.clone()),
        boot_id: 0,
        holder_refusals: 0,
        holder_refusal: String::new(),
        offered_to: None,
        assistance: None,
        safeguards: protocol::Safeguards::default(),
    };
    let qos = Channel::State.qos();
    vehicle
        .put(keys.state(), state.encode().unwrap())
        .priority(qos.priority.into())
        .congestion_control(qos.congestion.into())
        .express(qos.express)
        .await
        .unwrap();
    let sample = timeout(STEP, states.recv_async()).await.unwrap().unwrap();
    assert_eq!(
        VehicleState::decode(&sample.payload().to_bytes()).unwrap(),
        state
    );

    timeout(STEP, station.close()).await.unwrap().unwrap();
    timeout(STEP, vehicle.close()).await.unwrap().unwrap();
}
