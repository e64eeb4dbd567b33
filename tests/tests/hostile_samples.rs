//! Bad input from the network, end to end: a Zenoh session that holds the
//! control lease sends the networked vehicle malformed, oversized, NaN,
//! out-of-range, stale, duplicated, replayed and otherwise wrong commands,
//! and an intruder without the lease sends a valid one; forged and malformed
//! video reports (which would steer the video's rate) come too. Each is
//! refused and counted by its reason, the vehicle keeps running, and valid
//! commands before and after are accepted.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::time::{Duration, Instant};

use protocol::keys::VehicleKeys;
use protocol::session::Endpoints;
use protocol::{
    Command, ControlAction, ControlMode, ControlReply, ControlRequest, Echo, Id, LeaseToken,
    MAX_MESSAGE_BYTES, Message, PartArrival, ReplyStatus, SafetyState, StationStamp, VehicleStamp,
    VehicleState, VideoReport,
};
use ptgc_tests::{Vehicle, free_port};
use zenoh::Wait as _;
use zenoh::qos::CongestionControl;

/// Distinctive values, so their 8 bytes can be found in an encoding.
const THROTTLE: f64 = 0.123_456_789;
const STEERING: f64 = 0.987_654_321;

fn command(
    station: &str,
    seq: u64,
    echo: Option<VehicleStamp>,
    lease: Option<LeaseToken>,
) -> Command {
    Command {
        station_id: Id::new(station).unwrap(),
        seq,
        station_stamp: StationStamp::from_nanos(seq.saturating_mul(1_000_000)),
        steering: STEERING,
        throttle: THROTTLE,
        brake: 0.0,
        echo: echo.map(|vehicle_stamp| Echo {
            vehicle_stamp,
            held: Duration::ZERO,
        }),
        e_stop: false,
        deadman: true,
        lease,
        reverse: false,
    }
}

/// `bytes` with the encoding of `from` replaced by that of `to`, as a peer
/// that skips validation would send it.
fn patched(bytes: &[u8], from: f64, to: f64) -> Vec<u8> {
    let needle = from.to_le_bytes();
    let at = bytes
        .windows(8)
        .position(|w| w == needle)
        .expect("the value is in the encoding");
    let mut out = bytes.to_vec();
    out[at..at + 8].copy_from_slice(&to.to_le_bytes());
    out
}

/// Sends `action` as station1 with `lease`; the vehicle's reply, if one
/// came within 2 s.
fn query(
    session: &zenoh::Session,
    keys: &VehicleKeys,
    action: ControlAction,
    lease: Option<LeaseToken>,
) -> Option<ControlReply> {
    let request = ControlRequest {
        station_id: Id::new("station1").unwrap(),
        request_id: 7,
        action,
        lease,
    };
    let replies = session
        .get(keys.control())
        .payload(request.encode().unwrap())
        .timeout(Duration::from_secs(2))
        .wait()
        .unwrap();
    let sample = replies.recv().ok()?.into_result().ok()?;
    Some(ControlReply::decode(&sample.payload().to_bytes()).unwrap())
}

/// The same, where the vehicle must answer.
fn ask(
    session: &zenoh::Session,
    keys: &VehicleKeys,
    action: ControlAction,
    lease: Option<LeaseToken>,
) -> ControlReply {
    query(session, keys, action, lease).expect("the vehicle answers")
}

/// Claims control as station1 (waiting for the vehicle to come up); the
/// lease token.
fn claim(session: &zenoh::Session, keys: &VehicleKeys) -> Option<LeaseToken> {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(reply) = query(session, keys, ControlAction::Claim, None) {
            assert_eq!(reply.status, ReplyStatus::Accepted, "{}", reply.reason);
            assert!(reply.lease.is_some(), "a granted claim carries the token");
            return reply.lease;
        }
        assert!(Instant::now() < deadline, "the vehicle never answered");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn every_kind_of_bad_command_is_refused_and_counted_and_the_vehicle_keeps_running() {
    let port = free_port();
    let vehicle = Vehicle::start("car1", port);
    let session = zenoh::open(
        Endpoints {
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            ..Endpoints::default()
        }
        .config()
        .unwrap(),
    )
    .wait()
    .unwrap();
    let keys = VehicleKeys::new(&Id::new("car1").unwrap());
    let states = session.declare_subscriber(keys.state()).wait().unwrap();
    let lease = claim(&session, &keys);
    let newest_state = || loop {
        let sample = states
            .recv_timeout(Duration::from_secs(5))
            .unwrap()
            .unwrap();
        if states.is_empty() {
            return VehicleState::decode(&sample.payload().to_bytes()).unwrap();
        }
    };
    // Every sample waits its turn (nothing dropped on the way), in order.
    let send = |bytes: Vec<u8>| {
        session
            .put(keys.command(), bytes)
            .congestion_control(CongestionControl::Block)
            .wait()
            .unwrap();
    };
    let good = |seq: u64, echo: VehicleStamp| {
        command("station1", seq, Some(echo), lease)
            .encode()
            .unwrap()
    };

    let shown = newest_state().stamp;
    send(good(1, shown));
    send(good(1, shown)); // duplicate
    let first = good(2, shown);
    send(good(3, shown));
    send(first); // replayed: older than the newest seq
    send(b"\x08\x01 certainly not protobuf \xff\xff\xff".to_vec()); // malformed
    send(vec![0; MAX_MESSAGE_BYTES + 1]); // oversized
    let valid = good(4, shown);
    send(patched(&valid, THROTTLE, f64::NAN)); // NaN
    send(patched(&valid, STEERING, 5.0)); // out of range
    send(command("station1", 5, None, lease).encode().unwrap()); // no echo
    let future = VehicleStamp::from_nanos(shown.as_nanos() + 3_600_000_000_000);
    send(good(6, future)); // an echo the vehicle has not stamped yet
    send(command("intruder", 1, Some(shown), None).encode().unwrap()); // no lease
    // The holder's name without its token, and the largest seq: once, this
    // locked the holder out until the vehicle restarted.
    let forged = command("station1", u64::MAX, Some(shown), None);
    send(forged.encode().unwrap());
    // The holder's own token, but a seq far ahead: refused, not adopted.
    send(good(5_000, shown));
    std::thread::sleep(Duration::from_millis(1600));
    send(good(7, shown)); // answers a state 1.6 s old: stale
    send(good(8, newest_state().stamp));
    // Video reports steer the video's rate: only the holder's, with its
    // token, are taken; the rest are refused (a malformed one too).
    let report = |station: &str, lease: Option<LeaseToken>| {
        VideoReport {
            station_id: Id::new(station).unwrap(),
            camera_id: Id::new("front").unwrap(),
            lease,
            arrivals: vec![PartArrival {
                seq: 1,
                part: 0,
                arrival: StationStamp::from_nanos(1),
                bytes: 1000,
            }],
        }
        .encode()
        .unwrap()
    };
    let front = keys.video_report(&Id::new("front").unwrap());
    for bytes in [
        report("intruder", None),
        report("station1", None),
        b"\x0a\xff not a report".to_vec(),
    ] {
        session
            .put(&front, bytes)
            .congestion_control(CongestionControl::Block)
            .wait()
            .unwrap();
    }
    std::thread::sleep(Duration::from_millis(500));

    // Anyone may stop the car (the documented policy); only the holder,
    // with its token, may release the stop or switch the mode.
    let engaged = ask(&session, &keys, ControlAction::EngageEStop, None);
    assert_eq!(engaged.status, ReplyStatus::Accepted);
    let forged = ask(&session, &keys, ControlAction::ReleaseEStop, None);
    assert_eq!(
        (forged.status, forged.safety, forged.reason.as_str()),
        (
            ReplyStatus::Rejected,
            SafetyState::EStop,
            "no valid lease token"
        )
    );
    let forged = ask(
        &session,
        &keys,
        ControlAction::SetMode(ControlMode::Dc),
        None,
    );
    assert_eq!(
        (forged.status, forged.mode),
        (ReplyStatus::Rejected, ControlMode::Ptgc)
    );
    let released = ask(&session, &keys, ControlAction::ReleaseEStop, lease);
    assert_eq!(released.status, ReplyStatus::Accepted);
    assert_ne!(released.safety, SafetyState::EStop);

    let summary = vehicle.stop();
    let refused = |reason: &str| summary.refused.get(reason).copied().unwrap_or(0);
    assert_eq!(refused("duplicate"), 1, "{:?}", summary.refused);
    assert_eq!(refused("out of order"), 1, "{:?}", summary.refused);
    assert_eq!(refused("malformed command"), 1, "{:?}", summary.refused);
    assert_eq!(refused("oversized command"), 1, "{:?}", summary.refused);
    assert_eq!(
        refused("invalid command"),
        2,
        "NaN, out of range: {:?}",
        summary.refused
    );
    assert_eq!(refused("no echo"), 1, "{:?}", summary.refused);
    assert_eq!(refused("future echo"), 1, "{:?}", summary.refused);
    assert_eq!(
        refused("not in control"),
        2,
        "intruder, forged: {:?}",
        summary.refused
    );
    assert_eq!(refused("seq jump"), 1, "{:?}", summary.refused);
    assert_eq!(refused("stale"), 1, "{:?}", summary.refused);
    assert_eq!(
        refused("video report not from the holder"),
        2,
        "{:?}",
        summary.refused
    );
    assert_eq!(
        refused("malformed video report"),
        1,
        "{:?}",
        summary.refused
    );
    assert_eq!(
        summary.refused.values().sum::<u64>(),
        15,
        "nothing else refused: {:?}",
        summary.refused
    );
    assert_eq!(summary.commands, 3, "seq 1, 3 and 8 accepted");
}
