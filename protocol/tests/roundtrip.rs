//! Property tests: valid messages survive a round trip unchanged, and no
//! input, random or hostile, makes a decoder panic or return a value that
//! breaks the protocol's rules.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

mod common;

use std::time::Duration;

use proptest::collection::vec;
use proptest::prelude::*;
use prost::Message as _;
use protocol::{
    Announce, Assistance, Command, ControlAction, ControlMode, ControlReply, ControlRequest, Echo,
    Guidance, Heartbeat, Id, LeaseToken, Message, PartArrival, Point2, Pose2, ReplyStatus, Role,
    Safeguards, SafetyState, StationStamp, Trajectory, TrajectoryPoint, VehicleStamp, VehicleState,
    VideoFrame, VideoRate, VideoReport, wire,
};

fn ids() -> impl Strategy<Value = Id> {
    "[A-Za-z0-9_-]{1,64}".prop_map(|s| Id::new(s).unwrap())
}

fn modes() -> impl Strategy<Value = ControlMode> {
    prop_oneof![Just(ControlMode::Dc), Just(ControlMode::Ptgc)]
}

fn safety_states() -> impl Strategy<Value = SafetyState> {
    prop_oneof![
        Just(SafetyState::Idle),
        Just(SafetyState::Nominal),
        Just(SafetyState::Degraded),
        Just(SafetyState::MinimalRiskStop),
        Just(SafetyState::EStop),
    ]
}

prop_compose! {
    fn commands()(
        station_id in ids(),
        seq in any::<u64>(),
        stamp in any::<u64>(),
        steering in -1.0..=1.0f64,
        throttle in 0.0..=1.0f64,
        brake in 0.0..=1.0f64,
        echo in proptest::option::of((any::<u64>(), 0..=60_000_000_000u64)),
        e_stop in any::<bool>(),
        deadman in any::<bool>(),
        lease in any::<u64>(),
    ) -> Command {
        Command {
            station_id,
            seq,
            station_stamp: StationStamp::from_nanos(stamp),
            steering,
            throttle,
            brake,
            echo: echo.map(|(v, held)| Echo {
                vehicle_stamp: VehicleStamp::from_nanos(v),
                held: Duration::from_nanos(held),
            }),
            e_stop,
            deadman,
            lease: LeaseToken::new(lease),
            reverse: false,
        }
    }
}

prop_compose! {
    fn vehicle_states()(
        vehicle_id in ids(),
        seq in any::<u64>(),
        stamp in any::<u64>(),
        x in -1e6..1e6f64,
        y in -1e6..1e6f64,
        yaw in -10.0..10.0f64,
        speed in -100.0..=100.0f64,
        yaw_rate in -10.0..=10.0f64,
        accel in -100.0..=100.0f64,
        steering_angle in -1.5..=1.5f64,
        mode in modes(),
        safety in safety_states(),
        delay in proptest::option::of(any::<u64>()),
        controller_id in proptest::option::of(ids()),
        boot_id in any::<u64>(),
        holder_refusals in any::<u64>(),
        holder_refusal in "[ -~]{0,64}",
        offered_to in proptest::option::of(ids()),
        assistance in proptest::option::of(assistances()),
        safeguards in safeguards(),
    ) -> VehicleState {
        VehicleState {
            vehicle_id,
            seq,
            stamp: VehicleStamp::from_nanos(stamp),
            world_from_vehicle: Pose2 { x, y, yaw },
            speed,
            yaw_rate,
            accel,
            steering_angle,
            mode,
            safety,
            measured_delay: delay.map(Duration::from_nanos),
            controller_id,
            boot_id,
            holder_refusals,
            holder_refusal,
            offered_to,
            assistance,
            safeguards,
        }
    }
}

prop_compose! {
    fn safeguards()(
        counts in proptest::array::uniform9(any::<u64>()),
        braking in "[ -~]{0,256}",
    ) -> Safeguards {
        let [steer_rate, lateral_jerk, lateral_accel, longitudinal_accel, longitudinal_jerk,
            preview_jumps, heading_jumps, sharp_plans, emergency_brakes] = counts;
        Safeguards {
            steer_rate, lateral_jerk, lateral_accel, longitudinal_accel, longitudinal_jerk,
            preview_jumps, heading_jumps, sharp_plans, emergency_brakes, braking,
        }
    }
}

prop_compose! {
    fn assistances()(reason in "[ -~]{1,256}", waited in any::<u64>()) -> Assistance {
        Assistance { reason, waited: Duration::from_nanos(waited) }
    }
}

prop_compose! {
    fn announcements()(
        vehicle_id in ids(),
        model in "[ -~]{0,64}",
        boot_id in any::<u64>(),
        seq in any::<u64>(),
        stamp in any::<u64>(),
        controller_id in proptest::option::of(ids()),
        offered_to in proptest::option::of(ids()),
        mode in modes(),
        safety in safety_states(),
        speed in -100.0..=100.0f64,
        assistance in proptest::option::of(assistances()),
    ) -> Announce {
        Announce {
            vehicle_id,
            model,
            boot_id,
            seq,
            stamp: VehicleStamp::from_nanos(stamp),
            controller_id,
            offered_to,
            mode,
            safety,
            speed,
            assistance,
        }
    }
}

prop_compose! {
    fn video_frames()(
        payload in vec(any::<u8>(), 1..4096),
        seq in any::<u64>(),
        key_frame in any::<bool>(),
        width in 1..=8192u32,
        height in 1..=8192u32,
        (part, parts) in (1..=4096u32).prop_flat_map(|parts| (0..parts, Just(parts))),
        rate in proptest::option::of((any::<u32>(), any::<u32>(), 1..=64u32, any::<u32>())),
    ) -> VideoFrame {
        let mut frame = common::video_frame(1);
        frame.part = part;
        frame.parts = parts;
        frame.rate = rate.map(|(link_estimate_bps, target_bps, rungs, queue_delay_ms)| VideoRate {
            link_estimate_bps,
            target_bps,
            rung: rungs - 1,
            rungs,
            queue_delay_ms,
        });
        frame.payload = payload;
        frame.seq = seq;
        frame.key_frame = key_frame;
        frame.width = width;
        frame.height = height;
        frame.intrinsics.cx = f64::from(width) / 2.0;
        frame.intrinsics.cy = f64::from(height) / 2.0;
        frame
    }
}

prop_compose! {
    fn trajectory()(n in 1..40usize, dt in 0.01..0.5f64, v in 0.0..30.0f64, w in -1.0..1.0f64)
        -> Vec<TrajectoryPoint>
    {
        (1..=n)
            .map(|k| {
                let t = k as f64 * dt;
                TrajectoryPoint { t, x: v * t, y: w * t * t, yaw: w * t, speed: v }
            })
            .collect()
    }
}

prop_compose! {
    fn guidances()(
        trajectories in vec((0.01..1.0f64, trajectory()), 1..8),
        chosen_seed in any::<usize>(),
        seq in any::<u64>(),
        anchor in any::<u64>(),
        preview in (-50.0..50.0f64, -50.0..50.0f64),
        delay_ms in 0..2000u64,
    ) -> Guidance {
        let total: f64 = trajectories.iter().map(|(w, _)| w).sum();
        let chosen = chosen_seed % trajectories.len();
        Guidance {
            seq,
            anchor: VehicleStamp::from_nanos(anchor),
            trajectories: trajectories
                .into_iter()
                .map(|(w, points)| Trajectory { probability: w / total, points })
                .collect(),
            chosen,
            preview_point: Point2 { x: preview.0, y: preview.1 },
            delay: Duration::from_millis(delay_ms),
        }
    }
}

fn control_requests() -> impl Strategy<Value = ControlRequest> {
    let actions = prop_oneof![
        Just(ControlAction::Claim),
        Just(ControlAction::Release),
        modes().prop_map(ControlAction::SetMode),
        Just(ControlAction::EngageEStop),
        Just(ControlAction::ReleaseEStop),
        ids().prop_map(|camera_id| ControlAction::RequestKeyFrame { camera_id }),
        Just(ControlAction::ResetToStart),
        (ids(), 100..=60_000u64).prop_map(|(to, ms)| ControlAction::OfferControl {
            to,
            timeout: Duration::from_millis(ms),
        }),
        Just(ControlAction::AcceptControl),
        "[ -~]{1,256}".prop_map(|reason| ControlAction::RequestAssistance { reason }),
    ];
    (ids(), any::<u64>(), actions, any::<u64>()).prop_map(
        |(station_id, request_id, action, lease)| ControlRequest {
            station_id,
            request_id,
            action,
            lease: LeaseToken::new(lease),
        },
    )
}

prop_compose! {
    fn control_replies()(
        request_id in any::<u64>(),
        accepted in any::<bool>(),
        reason in "[ -~]{0,256}",
        controller_id in proptest::option::of(ids()),
        mode in modes(),
        safety in safety_states(),
        lease in any::<u64>(),
        lapses_in in proptest::option::of(any::<u64>()),
    ) -> ControlReply {
        ControlReply {
            request_id,
            status: if accepted { ReplyStatus::Accepted } else { ReplyStatus::Rejected },
            reason,
            controller_id,
            mode,
            safety,
            lease: LeaseToken::new(lease),
            lease_lapses_in: lapses_in.map(Duration::from_nanos),
        }
    }
}

prop_compose! {
    fn heartbeats()(sender_id in ids(), station in any::<bool>(), seq in any::<u64>(), stamp_ns in any::<u64>())
        -> Heartbeat
    {
        Heartbeat {
            sender_id,
            role: if station { Role::Station } else { Role::Vehicle },
            seq,
            stamp_ns,
        }
    }
}

prop_compose! {
    fn video_reports()(
        station_id in ids(),
        camera_id in ids(),
        lease in any::<u64>(),
        arrivals in vec((any::<u64>(), 0..4096u32, any::<u64>(), 1..=(4u32 << 20)), 1..=1024),
    ) -> VideoReport {
        VideoReport {
            station_id,
            camera_id,
            lease: LeaseToken::new(lease),
            arrivals: arrivals
                .into_iter()
                .map(|(seq, part, at, bytes)| PartArrival {
                    seq,
                    part,
                    arrival: StationStamp::from_nanos(at),
                    bytes,
                })
                .collect(),
        }
    }
}

fn round_trip<M: Message + PartialEq + std::fmt::Debug>(message: &M) -> Result<(), TestCaseError> {
    let bytes = message
        .encode()
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(
        &M::decode(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?,
        message
    );
    Ok(())
}

/// Decodes `bytes` as every message; only `Ok` or `Err` may come back.
fn decode_all(bytes: &[u8]) {
    let _ = Command::decode(bytes);
    let _ = VehicleState::decode(bytes);
    let _ = VideoFrame::decode(bytes);
    let _ = Guidance::decode(bytes);
    let _ = ControlRequest::decode(bytes);
    let _ = ControlReply::decode(bytes);
    let _ = Heartbeat::decode(bytes);
    let _ = VideoReport::decode(bytes);
    let _ = Announce::decode(bytes);
}

proptest! {
    #[test]
    fn commands_round_trip(m in commands()) { round_trip(&m)?; }

    #[test]
    fn vehicle_states_round_trip(m in vehicle_states()) { round_trip(&m)?; }

    #[test]
    fn video_frames_round_trip(m in video_frames()) { round_trip(&m)?; }

    #[test]
    fn video_reports_round_trip(m in video_reports()) { round_trip(&m)?; }

    #[test]
    fn guidances_round_trip(m in guidances()) { round_trip(&m)?; }

    #[test]
    fn control_requests_round_trip(m in control_requests()) { round_trip(&m)?; }

    #[test]
    fn control_replies_round_trip(m in control_replies()) { round_trip(&m)?; }

    #[test]
    fn heartbeats_round_trip(m in heartbeats()) { round_trip(&m)?; }

    #[test]
    fn announcements_round_trip(m in announcements()) { round_trip(&m)?; }

    #[test]
    fn random_bytes_never_panic(bytes in vec(any::<u8>(), 0..512)) {
        decode_all(&bytes);
    }

    #[test]
    fn corrupted_messages_never_panic(
        position in any::<prop::sample::Index>(),
        value in any::<u8>(),
        cut in any::<prop::sample::Index>(),
    ) {
        for valid in [
            common::command().encode().unwrap(),
            common::vehicle_state().encode().unwrap(),
            common::guidance().encode().unwrap(),
            common::video_frame(64).encode().unwrap(),
        ] {
            let mut bytes = valid.clone();
            bytes[position.index(valid.len())] = value;
            decode_all(&bytes);
            decode_all(&valid[..cut.index(valid.len())]);
        }
    }

    /// Whatever numbers a peer puts on the wire, a decoded command obeys the
    /// protocol's ranges.
    #[test]
    fn decoded_commands_are_always_in_range(
        steering in any::<f64>(),
        throttle in any::<f64>(),
        brake in any::<f64>(),
        held_ns in any::<u64>(),
    ) {
        let mut raw = common::command().encode().map(|b| wire::Envelope::decode(b.as_slice()).unwrap()).unwrap();
        let Some(wire::envelope::Body::Command(command)) = raw.body.as_mut() else { unreachable!() };
        command.steering = steering;
        command.throttle = throttle;
        command.brake = brake;
        if let Some(echo) = command.echo.as_mut() { echo.held_ns = held_ns; }
        if let Ok(decoded) = Command::decode(&raw.encode_to_vec()) {
            prop_assert!((-1.0..=1.0).contains(&decoded.steering));
            prop_assert!((0.0..=1.0).contains(&decoded.throttle));
            prop_assert!((0.0..=1.0).contains(&decoded.brake));
            prop_assert!(decoded.echo.is_some_and(|e| e.held <= Duration::from_secs(60)));
        }
    }
}

/// A part beyond the frame's parts, too many parts, a rung beyond the
/// ladder and an empty report are refused, naming the field; a frame from
/// a 1.1 sender (no parts on the wire) is one whole part.
#[test]
fn bad_parts_and_reports_are_refused_by_field() {
    let with = |edit: &dyn Fn(&mut wire::VideoFrame)| {
        let bytes = common::video_frame_part().encode().unwrap();
        let mut raw = wire::Envelope::decode(bytes.as_slice()).unwrap();
        let Some(wire::envelope::Body::VideoFrame(frame)) = raw.body.as_mut() else {
            unreachable!()
        };
        edit(frame);
        VideoFrame::decode(&raw.encode_to_vec())
    };
    for (edit, field) in [
        (
            &(|f: &mut wire::VideoFrame| f.part = 3) as &dyn Fn(&mut wire::VideoFrame),
            "video_frame.part",
        ),
        (
            &|f: &mut wire::VideoFrame| f.parts = 5000,
            "video_frame.parts",
        ),
        (
            &|f: &mut wire::VideoFrame| f.rate.as_mut().unwrap().rung = 5,
            "video_frame.rate.rung",
        ),
        (
            &|f: &mut wire::VideoFrame| f.rate.as_mut().unwrap().rungs = 0,
            "video_frame.rate.rungs",
        ),
    ] {
        let error = with(edit).unwrap_err().to_string();
        assert!(error.contains(field), "{field}: {error}");
    }
    let whole = with(&|f| {
        f.part = 0;
        f.parts = 0;
    })
    .unwrap();
    assert_eq!((whole.part, whole.parts), (0, 1));

    let mut report = common::video_report();
    report.arrivals.clear();
    assert!(
        report
            .encode()
            .unwrap_err()
            .to_string()
            .contains("video_report.arrivals")
    );
    report.arrivals = vec![common::video_report().arrivals[0]; 1025];
    assert!(report.encode().is_err());
    report.arrivals.truncate(1);
    report.arrivals[0].bytes = 0;
    assert!(
        report
            .encode()
            .unwrap_err()
            .to_string()
            .contains("video_report.arrivals[0].bytes")
    );
}

#[test]
fn offers_and_requests_for_help_out_of_bounds_are_refused_by_field() {
    let with = |edit: &dyn Fn(&mut wire::control_request::Action)| {
        let bytes = common::control_requests()[7].encode().unwrap();
        let mut raw = wire::Envelope::decode(bytes.as_slice()).unwrap();
        let Some(wire::envelope::Body::ControlRequest(request)) = raw.body.as_mut() else {
            unreachable!()
        };
        edit(request.action.as_mut().unwrap());
        ControlRequest::decode(&raw.encode_to_vec())
    };
    let timeout = |ms: u32| {
        move |a: &mut wire::control_request::Action| {
            *a = wire::control_request::Action::OfferControl(wire::OfferControl {
                to_station_id: "station-2".into(),
                timeout_ms: ms,
            });
        }
    };
    for ms in [0, 99, 60_001, u32::MAX] {
        let error = with(&timeout(ms)).unwrap_err().to_string();
        assert!(
            error.contains("control_request.offer_control.timeout_ms"),
            "{ms}: {error}"
        );
    }
    assert!(with(&timeout(100)).is_ok() && with(&timeout(60_000)).is_ok());
    let nobody = |a: &mut wire::control_request::Action| {
        *a = wire::control_request::Action::OfferControl(wire::OfferControl {
            to_station_id: "no one/".into(),
            timeout_ms: 1000,
        });
    };
    let error = with(&nobody).unwrap_err().to_string();
    assert!(
        error.contains("control_request.offer_control.to_station_id"),
        "{error}"
    );
    for reason in [String::new(), "x".repeat(257)] {
        let help = move |a: &mut wire::control_request::Action| {
            *a = wire::control_request::Action::RequestAssistance(wire::RequestAssistance {
                reason: reason.clone(),
            });
        };
        let error = with(&help).unwrap_err().to_string();
        assert!(
            error.contains("control_request.request_assistance.reason"),
            "{error}"
        );
    }
}
