//! One sample of every message, shared by the golden, round-trip and
//! cross-language tests.

#![allow(dead_code, reason = "each test binary uses a part of the samples")]
#![allow(
    clippy::unwrap_used,
    reason = "test code: a panic is the failure report"
)]

use std::time::Duration;

use protocol::{
    Announce, Assistance, CameraIntrinsics, Command, ControlAction, ControlMode, ControlReply,
    ControlRequest, Echo, Guidance, Heartbeat, Id, LeaseToken, PartArrival, Point2, Pose2, Pose3,
    ReplyStatus, Role, Safeguards, SafetyState, StationStamp, Trajectory, TrajectoryPoint,
    VehicleStamp, VehicleState, VideoCodec, VideoFrame, VideoRate, VideoReport,
};

pub fn id(name: &str) -> Id {
    Id::new(name).unwrap()
}

pub fn command() -> Command {
    Command {
        station_id: id("station-1"),
        seq: 42,
        station_stamp: StationStamp::from_nanos(1_234_567_890),
        steering: -0.25,
        throttle: 0.5,
        brake: 0.125,
        echo: Some(Echo {
            vehicle_stamp: VehicleStamp::from_nanos(987_654_321),
            held: Duration::from_millis(35),
        }),
        e_stop: false,
        deadman: true,
        lease: LeaseToken::new(0x0123_4567_89ab_cdef),
        reverse: false,
    }
}

/// The command of an operator backing up (protocol 1.6).
pub fn reversing_command() -> Command {
    Command {
        seq: 43,
        steering: 0.5,
        throttle: 0.25,
        brake: 0.0,
        reverse: true,
        ..command()
    }
}

pub fn first_command() -> Command {
    Command {
        station_id: id("station-1"),
        seq: 0,
        station_stamp: StationStamp::from_nanos(0),
        steering: 0.0,
        throttle: 0.0,
        brake: 1.0,
        echo: None,
        e_stop: true,
        deadman: false,
        lease: None,
        reverse: false,
    }
}

pub fn vehicle_state() -> VehicleState {
    VehicleState {
        vehicle_id: id("car1"),
        seq: 7,
        stamp: VehicleStamp::from_nanos(5_000_000_000),
        world_from_vehicle: Pose2 {
            x: 12.5,
            y: -3.75,
            yaw: 1.5,
        },
        speed: 8.25,
        yaw_rate: 0.0625,
        accel: -0.5,
        steering_angle: 0.03125,
        mode: ControlMode::Ptgc,
        safety: SafetyState::Nominal,
        measured_delay: Some(Duration::from_millis(412)),
        controller_id: Some(id("station-1")),
        boot_id: 0xfeed_f00d_dead_beef,
        holder_refusals: 3,
        holder_refusal: "stale: loop delay 1.6s is above 1.5s".to_owned(),
        offered_to: None,
        assistance: None,
        safeguards: Safeguards::default(),
    }
}

/// A state of 1.5's safety envelope: clamps and refusals counted, the
/// emergency brake holding.
pub fn vehicle_state_safeguards() -> VehicleState {
    VehicleState {
        safeguards: Safeguards {
            steer_rate: 120,
            lateral_jerk: 33,
            lateral_accel: 7,
            longitudinal_accel: 0,
            longitudinal_jerk: 410,
            preview_jumps: 2,
            heading_jumps: 1,
            sharp_plans: 0,
            emergency_brakes: 1,
            braking: "AEB: object 9.8 m ahead on the path at 36.0 km/h".to_owned(),
        },
        ..vehicle_state()
    }
}

/// A state of 1.4's fleet: an offer of control standing, help asked for.
pub fn vehicle_state_fleet() -> VehicleState {
    VehicleState {
        offered_to: Some(id("station-2")),
        assistance: Some(assistance()),
        ..vehicle_state()
    }
}

pub fn assistance() -> Assistance {
    Assistance {
        reason: "minimal-risk stop: no commands from station-1".to_owned(),
        waited: Duration::from_millis(2_250),
    }
}

pub fn announce() -> Announce {
    Announce {
        vehicle_id: id("car1"),
        model: "sim-sedan".to_owned(),
        boot_id: 0xfeed_f00d_dead_beef,
        seq: 12,
        stamp: VehicleStamp::from_nanos(6_000_000_000),
        controller_id: Some(id("station-1")),
        offered_to: Some(id("station-2")),
        mode: ControlMode::Ptgc,
        safety: SafetyState::Nominal,
        speed: 8.25,
        assistance: Some(assistance()),
    }
}

pub fn video_frame(payload_len: usize) -> VideoFrame {
    VideoFrame {
        camera_id: id("front"),
        seq: 3,
        capture_stamp: VehicleStamp::from_nanos(5_050_000_000),
        codec: VideoCodec::H264,
        key_frame: true,
        width: 800,
        height: 600,
        intrinsics: CameraIntrinsics {
            fx: 400.0,
            fy: 400.0,
            cx: 400.0,
            cy: 300.0,
        },
        vehicle_from_camera: Pose3 {
            x: 0.5,
            y: 0.0,
            z: 1.25,
            roll: 0.0,
            pitch: 0.0625,
            yaw: 0.0,
        },
        payload: (0..payload_len).map(|i| (i % 251) as u8).collect(),
        part: 0,
        parts: 1,
        rate: None,
    }
}

/// The second of three parts of a frame, with what the congestion control
/// decided.
pub fn video_frame_part() -> VideoFrame {
    VideoFrame {
        part: 1,
        parts: 3,
        rate: Some(VideoRate {
            link_estimate_bps: 1_200_000,
            target_bps: 700_000,
            rung: 2,
            rungs: 5,
            queue_delay_ms: 12,
        }),
        ..video_frame(16)
    }
}

pub fn video_report() -> VideoReport {
    VideoReport {
        station_id: id("station-1"),
        camera_id: id("front"),
        lease: LeaseToken::new(0x5eed),
        arrivals: vec![
            PartArrival {
                seq: 3,
                part: 0,
                arrival: StationStamp::from_nanos(7_000_000_000),
                bytes: 1200,
            },
            PartArrival {
                seq: 3,
                part: 1,
                arrival: StationStamp::from_nanos(7_009_600_000),
                bytes: 1200,
            },
        ],
    }
}

pub fn guidance() -> Guidance {
    let points = |curvature: f64| {
        (1..=4)
            .map(|k| {
                let t = f64::from(k) * 0.5;
                TrajectoryPoint {
                    t,
                    x: 8.0 * t,
                    y: curvature * t * t,
                    yaw: curvature * t,
                    speed: 8.0,
                }
            })
            .collect()
    };
    Guidance {
        seq: 11,
        anchor: VehicleStamp::from_nanos(4_600_000_000),
        trajectories: vec![
            Trajectory {
                probability: 0.75,
                points: points(0.25),
            },
            Trajectory {
                probability: 0.25,
                points: points(-0.5),
            },
        ],
        chosen: 0,
        preview_point: Point2 { x: 3.5, y: 0.25 },
        delay: Duration::from_millis(412),
    }
}

pub fn control_requests() -> Vec<ControlRequest> {
    [
        ControlAction::Claim,
        ControlAction::Release,
        ControlAction::SetMode(ControlMode::Dc),
        ControlAction::EngageEStop,
        ControlAction::ReleaseEStop,
        ControlAction::RequestKeyFrame {
            camera_id: id("front"),
        },
        ControlAction::ResetToStart,
        ControlAction::OfferControl {
            to: id("station-2"),
            timeout: Duration::from_secs(5),
        },
        ControlAction::AcceptControl,
        ControlAction::RequestAssistance {
            reason: "asked by the operator".to_owned(),
        },
    ]
    .into_iter()
    .enumerate()
    .map(|(i, action)| ControlRequest {
        station_id: id("station-1"),
        request_id: i as u64 + 1,
        action,
        // The claim of a free vehicle carries no token; the others do.
        lease: LeaseToken::new(i as u64 * 0x1111),
    })
    .collect()
}

/// The reply that grants a claim: the only one with a token.
pub fn granted_claim() -> ControlReply {
    ControlReply {
        request_id: 1,
        status: ReplyStatus::Accepted,
        reason: String::new(),
        controller_id: Some(id("station-1")),
        mode: ControlMode::Ptgc,
        safety: SafetyState::Idle,
        lease: LeaseToken::new(0x0123_4567_89ab_cdef),
        lease_lapses_in: None,
    }
}

/// A claim refused for a live lease: when that lease lapses.
pub fn refused_claim() -> ControlReply {
    ControlReply {
        reason: "station-1 holds control; claiming it again needs that lease's token".to_owned(),
        controller_id: Some(id("station-1")),
        lease_lapses_in: Some(Duration::from_millis(3_200)),
        ..control_reply()
    }
}

pub fn control_reply() -> ControlReply {
    ControlReply {
        request_id: 1,
        status: ReplyStatus::Rejected,
        reason: "station-2 holds control".to_owned(),
        controller_id: Some(id("station-2")),
        mode: ControlMode::Dc,
        safety: SafetyState::Idle,
        lease: None,
        lease_lapses_in: None,
    }
}

pub fn heartbeat() -> Heartbeat {
    Heartbeat {
        sender_id: id("car1"),
        role: Role::Vehicle,
        seq: 99,
        stamp_ns: 5_100_000_000,
    }
}
