//! The validated messages and their conversion to and from the wire types.
//!
//! Each message has `from_wire` (structure: required fields, enums,
//! identifiers) and `validate` (ranges and consistency). Decode runs both;
//! encode runs `validate`, so the same rules hold on both sides.

use std::time::Duration;

use crate::validate::{
    at_most, enum_field, field, finite, id, in_range, int_in_range, length, optional_id, required,
};
use crate::{FieldError, Id, StationStamp, VehicleStamp, wire};

/// Longest time a station may report holding a frame before sampling a command.
const MAX_ECHO_HELD: Duration = Duration::from_secs(60);
/// Largest video frame edge, in pixels.
const MAX_FRAME_EDGE: u32 = 8192;
/// Most trajectories in one [`Guidance`].
const MAX_TRAJECTORIES: usize = 32;
/// Most points in one [`Trajectory`].
const MAX_TRAJECTORY_POINTS: usize = 512;
/// Longest prediction horizon, in seconds.
const MAX_HORIZON_S: f64 = 30.0;
/// How far probabilities may sum from 1.
const PROBABILITY_SUM_TOLERANCE: f64 = 1e-3;
/// Longest rejection reason in a [`ControlReply`], in bytes.
const MAX_REASON_BYTES: usize = 256;
/// Largest planar coordinate, in metres (keeps geometry well conditioned).
const MAX_COORDINATE_M: f64 = 1.0e7;

fn nanos(duration: Duration) -> u64 {
    u64::try_from(duration.as_nanos()).unwrap_or(u64::MAX)
}

/// A control lease's token: random per lease, given only to the station
/// whose claim was accepted, and carried by every command and request of
/// that lease. Its `Debug` form hides the value, so logs do not leak it.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct LeaseToken(std::num::NonZeroU64);

impl LeaseToken {
    /// The token `raw`; None for 0, which means "no token" on the wire.
    pub fn new(raw: u64) -> Option<Self> {
        std::num::NonZeroU64::new(raw).map(Self)
    }

    /// The token's value.
    pub fn get(self) -> u64 {
        self.0.get()
    }
}

impl std::fmt::Debug for LeaseToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LeaseToken(…)")
    }
}

fn token_to_wire(token: Option<LeaseToken>) -> u64 {
    token.map_or(0, LeaseToken::get)
}

/// The station's command to the vehicle, sampled at >= 20 Hz.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// Who sent it.
    pub station_id: Id,
    /// Increases by one per command sent by this station.
    pub seq: u64,
    /// When the operator's input was sampled, on the station's clock.
    pub station_stamp: StationStamp,
    /// Normalised steering, -1 (full right) ..= 1 (full left).
    pub steering: f64,
    /// Throttle, 0 ..= 1.
    pub throttle: f64,
    /// Brake, 0 ..= 1.
    pub brake: f64,
    /// The newest state or frame the station had shown; `None` before the first.
    pub echo: Option<Echo>,
    /// The operator pressed the emergency stop.
    pub e_stop: bool,
    /// The operator's dead-man switch is held.
    pub deadman: bool,
    /// The token of the lease the station holds; `None` before a claim.
    pub lease: Option<LeaseToken>,
}

/// What the station had shown when it sampled a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Echo {
    /// The vehicle stamp of the state or frame shown.
    pub vehicle_stamp: VehicleStamp,
    /// How long it had been on screen (at most 60 s).
    pub held: Duration,
}

impl Command {
    pub(crate) fn from_wire(raw: wire::Command) -> Result<Self, FieldError> {
        Ok(Self {
            station_id: id("command.station_id", raw.station_id)?,
            seq: raw.seq,
            station_stamp: StationStamp::from_nanos(raw.station_stamp_ns),
            steering: raw.steering,
            throttle: raw.throttle,
            brake: raw.brake,
            echo: raw.echo.map(|echo| Echo {
                vehicle_stamp: VehicleStamp::from_nanos(echo.vehicle_stamp_ns),
                held: Duration::from_nanos(echo.held_ns),
            }),
            e_stop: raw.e_stop,
            deadman: raw.deadman,
            lease: LeaseToken::new(raw.lease_token),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        in_range("command.steering", self.steering, -1.0, 1.0)?;
        in_range("command.throttle", self.throttle, 0.0, 1.0)?;
        in_range("command.brake", self.brake, 0.0, 1.0)?;
        if let Some(echo) = &self.echo {
            int_in_range(
                "command.echo.held_ns",
                nanos(echo.held),
                0,
                nanos(MAX_ECHO_HELD),
            )?;
        }
        Ok(())
    }

    pub(crate) fn to_wire(&self) -> wire::Command {
        wire::Command {
            station_id: self.station_id.to_string(),
            seq: self.seq,
            station_stamp_ns: self.station_stamp.as_nanos(),
            steering: self.steering,
            throttle: self.throttle,
            brake: self.brake,
            echo: self.echo.map(|echo| wire::Echo {
                vehicle_stamp_ns: echo.vehicle_stamp.as_nanos(),
                held_ns: nanos(echo.held),
            }),
            e_stop: self.e_stop,
            deadman: self.deadman,
            lease_token: token_to_wire(self.lease),
        }
    }
}

/// Which control framework drives the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ControlMode {
    /// Direct control: the operator's delayed commands drive the vehicle.
    Dc,
    /// Predicted-trajectory guidance control.
    Ptgc,
}

impl ControlMode {
    fn from_wire(path: &str, raw: i32) -> Result<Self, FieldError> {
        enum_field(path, raw, |mode| match mode {
            wire::ControlMode::Dc => Some(Self::Dc),
            wire::ControlMode::Ptgc => Some(Self::Ptgc),
            wire::ControlMode::Unspecified => None,
        })
    }

    fn to_wire(self) -> i32 {
        match self {
            Self::Dc => wire::ControlMode::Dc,
            Self::Ptgc => wire::ControlMode::Ptgc,
        }
        .into()
    }
}

/// What the vehicle's safety gate is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SafetyState {
    /// No station holds control; the vehicle holds still.
    Idle,
    /// Commands arrive in time; the vehicle follows them.
    Nominal,
    /// Commands are late; speed is capped.
    Degraded,
    /// Commands stopped; the vehicle is braking to a stop.
    MinimalRiskStop,
    /// Emergency stop latched; only a deliberate release clears it.
    EStop,
}

impl SafetyState {
    fn from_wire(path: &str, raw: i32) -> Result<Self, FieldError> {
        use wire::SafetyState as W;
        enum_field(path, raw, |state| match state {
            W::Idle => Some(Self::Idle),
            W::Nominal => Some(Self::Nominal),
            W::Degraded => Some(Self::Degraded),
            W::MinimalRiskStop => Some(Self::MinimalRiskStop),
            W::EStop => Some(Self::EStop),
            W::Unspecified => None,
        })
    }

    fn to_wire(self) -> i32 {
        use wire::SafetyState as W;
        match self {
            Self::Idle => W::Idle,
            Self::Nominal => W::Nominal,
            Self::Degraded => W::Degraded,
            Self::MinimalRiskStop => W::MinimalRiskStop,
            Self::EStop => W::EStop,
        }
        .into()
    }
}

/// A planar pose: position in metres, yaw in radians counter-clockwise from x.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2 {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Yaw, rad.
    pub yaw: f64,
}

impl Pose2 {
    fn validate(&self, path: &str) -> Result<(), FieldError> {
        in_range(
            &field(path, "x_m"),
            self.x,
            -MAX_COORDINATE_M,
            MAX_COORDINATE_M,
        )?;
        in_range(
            &field(path, "y_m"),
            self.y,
            -MAX_COORDINATE_M,
            MAX_COORDINATE_M,
        )?;
        finite(&field(path, "yaw_rad"), self.yaw)
    }
}

/// The vehicle's state, published at >= 20 Hz.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleState {
    /// Which vehicle.
    pub vehicle_id: Id,
    /// Increases by one per state published.
    pub seq: u64,
    /// When the state was sampled, on the vehicle's clock.
    pub stamp: VehicleStamp,
    /// The vehicle's pose in the world.
    pub world_from_vehicle: Pose2,
    /// Speed, m/s (negative when reversing), -100 ..= 100.
    pub speed: f64,
    /// Yaw rate, rad/s, -10 ..= 10.
    pub yaw_rate: f64,
    /// Longitudinal acceleration, m/s², -100 ..= 100.
    pub accel: f64,
    /// Road-wheel steering angle, rad, -1.5 ..= 1.5.
    pub steering_angle: f64,
    /// The control framework in use.
    pub mode: ControlMode,
    /// What the safety gate is doing.
    pub safety: SafetyState,
    /// The loop delay t_d measured for the last applied command.
    pub measured_delay: Option<Duration>,
    /// Which station holds the control lease.
    pub controller_id: Option<Id>,
    /// Random per start of the vehicle's software (0: not given): a new one
    /// means a new vehicle clock and a new session.
    pub boot_id: u64,
    /// The lease holder's commands and requests refused in this lease.
    pub holder_refusals: u64,
    /// Why the last of them was refused (at most 256 bytes; empty: none).
    pub holder_refusal: String,
}

impl VehicleState {
    pub(crate) fn from_wire(raw: wire::VehicleState) -> Result<Self, FieldError> {
        let pose = required("vehicle_state.world_from_vehicle", raw.world_from_vehicle)?;
        Ok(Self {
            vehicle_id: id("vehicle_state.vehicle_id", raw.vehicle_id)?,
            seq: raw.seq,
            stamp: VehicleStamp::from_nanos(raw.vehicle_stamp_ns),
            world_from_vehicle: Pose2 {
                x: pose.x_m,
                y: pose.y_m,
                yaw: pose.yaw_rad,
            },
            speed: raw.speed_mps,
            yaw_rate: raw.yaw_rate_radps,
            accel: raw.accel_mps2,
            steering_angle: raw.steering_angle_rad,
            mode: ControlMode::from_wire("vehicle_state.mode", raw.mode)?,
            safety: SafetyState::from_wire("vehicle_state.safety", raw.safety)?,
            measured_delay: raw.measured_delay_ns.map(Duration::from_nanos),
            controller_id: optional_id("vehicle_state.controller_id", raw.controller_id)?,
            boot_id: raw.boot_id,
            holder_refusals: raw.holder_refusals,
            holder_refusal: raw.holder_refusal,
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.world_from_vehicle
            .validate("vehicle_state.world_from_vehicle")?;
        in_range("vehicle_state.speed_mps", self.speed, -100.0, 100.0)?;
        in_range("vehicle_state.yaw_rate_radps", self.yaw_rate, -10.0, 10.0)?;
        in_range("vehicle_state.accel_mps2", self.accel, -100.0, 100.0)?;
        in_range(
            "vehicle_state.steering_angle_rad",
            self.steering_angle,
            -1.5,
            1.5,
        )?;
        at_most(
            "vehicle_state.holder_refusal",
            self.holder_refusal.len(),
            MAX_REASON_BYTES,
        )
    }

    pub(crate) fn to_wire(&self) -> wire::VehicleState {
        wire::VehicleState {
            vehicle_id: self.vehicle_id.to_string(),
            seq: self.seq,
            vehicle_stamp_ns: self.stamp.as_nanos(),
            world_from_vehicle: Some(wire::Pose2 {
                x_m: self.world_from_vehicle.x,
                y_m: self.world_from_vehicle.y,
                yaw_rad: self.world_from_vehicle.yaw,
            }),
            speed_mps: self.speed,
            yaw_rate_radps: self.yaw_rate,
            accel_mps2: self.accel,
            steering_angle_rad: self.steering_angle,
            mode: self.mode.to_wire(),
            safety: self.safety.to_wire(),
            measured_delay_ns: self.measured_delay.map(nanos),
            controller_id: self
                .controller_id
                .as_ref()
                .map(Id::to_string)
                .unwrap_or_default(),
            boot_id: self.boot_id,
            holder_refusals: self.holder_refusals,
            holder_refusal: self.holder_refusal.clone(),
        }
    }
}

/// How a video frame's payload is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VideoCodec {
    /// H.264, Annex-B byte stream, one access unit per frame.
    H264,
}

/// A pinhole camera model, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraIntrinsics {
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

/// A pose in 3-D: position in metres, roll/pitch/yaw in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose3 {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// z, m.
    pub z: f64,
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Yaw, rad.
    pub yaw: f64,
}

/// One encoded camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoFrame {
    /// Which camera.
    pub camera_id: Id,
    /// Increases by one per frame of this camera.
    pub seq: u64,
    /// When the image was captured, on the vehicle's clock.
    pub capture_stamp: VehicleStamp,
    /// The payload's encoding.
    pub codec: VideoCodec,
    /// The frame decodes on its own (an IDR frame).
    pub key_frame: bool,
    /// Width, pixels, 1 ..= 8192.
    pub width: u32,
    /// Height, pixels, 1 ..= 8192.
    pub height: u32,
    /// The camera model.
    pub intrinsics: CameraIntrinsics,
    /// Where the camera sits on the vehicle.
    pub vehicle_from_camera: Pose3,
    /// The encoded frame, 1 byte ..= [`crate::MAX_VIDEO_PAYLOAD_BYTES`];
    /// where the frame is sent in parts, this part's bytes.
    pub payload: Vec<u8>,
    /// Which part of the frame this is, `0 ..< parts`.
    pub part: u32,
    /// How many parts the frame is sent in, 1 ..= [`MAX_VIDEO_PARTS`].
    pub parts: u32,
    /// How the vehicle sends its video now, where it says.
    pub rate: Option<VideoRate>,
}

/// The most parts a video frame is sent in.
pub const MAX_VIDEO_PARTS: u32 = 4096;

/// What the vehicle's congestion control decided for its video.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VideoRate {
    /// What it estimates the link delivers, bit/s (0: not yet known).
    pub link_estimate_bps: u32,
    /// The encoder's target, bit/s.
    pub target_bps: u32,
    /// The rung of the ladder in use, 0 the lowest, `< rungs`.
    pub rung: u32,
    /// How many rungs the ladder has.
    pub rungs: u32,
    /// The queueing delay it estimates towards the station, ms.
    pub queue_delay_ms: u32,
}

impl VideoFrame {
    pub(crate) fn from_wire(raw: wire::VideoFrame) -> Result<Self, FieldError> {
        let codec = enum_field("video_frame.codec", raw.codec, |codec| match codec {
            wire::VideoCodec::H264 => Some(VideoCodec::H264),
            wire::VideoCodec::Unspecified => None,
        })?;
        let k = required("video_frame.intrinsics", raw.intrinsics)?;
        let p = required("video_frame.vehicle_from_camera", raw.vehicle_from_camera)?;
        Ok(Self {
            camera_id: id("video_frame.camera_id", raw.camera_id)?,
            seq: raw.seq,
            capture_stamp: VehicleStamp::from_nanos(raw.capture_stamp_ns),
            codec,
            key_frame: raw.key_frame,
            width: raw.width,
            height: raw.height,
            intrinsics: CameraIntrinsics {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
            },
            vehicle_from_camera: Pose3 {
                x: p.x_m,
                y: p.y_m,
                z: p.z_m,
                roll: p.roll_rad,
                pitch: p.pitch_rad,
                yaw: p.yaw_rad,
            },
            payload: raw.payload,
            part: raw.part,
            // A 1.0 or 1.1 sender sends whole frames.
            parts: raw.parts.max(1),
            rate: raw.rate.map(|r| VideoRate {
                link_estimate_bps: r.link_estimate_bps,
                target_bps: r.target_bps,
                rung: r.rung,
                rungs: r.rungs,
                queue_delay_ms: r.queue_delay_ms,
            }),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        int_in_range(
            "video_frame.parts",
            self.parts.into(),
            1,
            MAX_VIDEO_PARTS.into(),
        )?;
        int_in_range(
            "video_frame.part",
            self.part.into(),
            0,
            u64::from(self.parts) - 1,
        )?;
        if let Some(rate) = &self.rate {
            int_in_range("video_frame.rate.rungs", rate.rungs.into(), 1, 64)?;
            int_in_range(
                "video_frame.rate.rung",
                rate.rung.into(),
                0,
                u64::from(rate.rungs) - 1,
            )?;
        }
        let edge = u64::from(MAX_FRAME_EDGE);
        int_in_range("video_frame.width", self.width.into(), 1, edge)?;
        int_in_range("video_frame.height", self.height.into(), 1, edge)?;
        let k = &self.intrinsics;
        let max_focal = 100.0 * f64::from(MAX_FRAME_EDGE);
        in_range(
            "video_frame.intrinsics.fx",
            k.fx,
            f64::MIN_POSITIVE,
            max_focal,
        )?;
        in_range(
            "video_frame.intrinsics.fy",
            k.fy,
            f64::MIN_POSITIVE,
            max_focal,
        )?;
        in_range(
            "video_frame.intrinsics.cx",
            k.cx,
            0.0,
            f64::from(self.width),
        )?;
        in_range(
            "video_frame.intrinsics.cy",
            k.cy,
            0.0,
            f64::from(self.height),
        )?;
        let p = &self.vehicle_from_camera;
        for (name, value) in [("x_m", p.x), ("y_m", p.y), ("z_m", p.z)] {
            in_range(
                &field("video_frame.vehicle_from_camera", name),
                value,
                -100.0,
                100.0,
            )?;
        }
        for (name, value) in [
            ("roll_rad", p.roll),
            ("pitch_rad", p.pitch),
            ("yaw_rad", p.yaw),
        ] {
            finite(&field("video_frame.vehicle_from_camera", name), value)?;
        }
        length(
            "video_frame.payload",
            self.payload.len(),
            crate::MAX_VIDEO_PAYLOAD_BYTES,
        )
    }

    pub(crate) fn to_wire(&self) -> wire::VideoFrame {
        let k = &self.intrinsics;
        let p = &self.vehicle_from_camera;
        wire::VideoFrame {
            camera_id: self.camera_id.to_string(),
            seq: self.seq,
            capture_stamp_ns: self.capture_stamp.as_nanos(),
            codec: match self.codec {
                VideoCodec::H264 => wire::VideoCodec::H264.into(),
            },
            key_frame: self.key_frame,
            width: self.width,
            height: self.height,
            intrinsics: Some(wire::CameraIntrinsics {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
            }),
            vehicle_from_camera: Some(wire::Pose3 {
                x_m: p.x,
                y_m: p.y,
                z_m: p.z,
                roll_rad: p.roll,
                pitch_rad: p.pitch,
                yaw_rad: p.yaw,
            }),
            payload: self.payload.clone(),
            part: self.part,
            parts: self.parts,
            rate: self.rate.map(|r| wire::VideoRate {
                link_estimate_bps: r.link_estimate_bps,
                target_bps: r.target_bps,
                rung: r.rung,
                rungs: r.rungs,
                queue_delay_ms: r.queue_delay_ms,
            }),
        }
    }
}

/// When one part of a video frame reached the station.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PartArrival {
    /// The frame's sequence number.
    pub seq: u64,
    /// The part.
    pub part: u32,
    /// When it arrived, on the station's clock.
    pub arrival: StationStamp,
    /// Its payload length, bytes.
    pub bytes: u32,
}

/// The most arrivals one [`VideoReport`] carries.
pub const MAX_REPORT_ARRIVALS: usize = 1024;

/// Station → vehicle: when the parts of the video arrived, so the vehicle
/// can tell what the link delivers.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoReport {
    /// Who sends it.
    pub station_id: Id,
    /// Which camera's video.
    pub camera_id: Id,
    /// The token of the lease the station holds, if any.
    pub lease: Option<LeaseToken>,
    /// 1 ..= [`MAX_REPORT_ARRIVALS`] parts.
    pub arrivals: Vec<PartArrival>,
}

impl VideoReport {
    pub(crate) fn from_wire(raw: wire::VideoReport) -> Result<Self, FieldError> {
        Ok(Self {
            station_id: id("video_report.station_id", raw.station_id)?,
            camera_id: id("video_report.camera_id", raw.camera_id)?,
            lease: LeaseToken::new(raw.lease_token),
            arrivals: raw
                .arrivals
                .into_iter()
                .map(|a| PartArrival {
                    seq: a.seq,
                    part: a.part,
                    arrival: StationStamp::from_nanos(a.arrival_ns),
                    bytes: a.bytes,
                })
                .collect(),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        length(
            "video_report.arrivals",
            self.arrivals.len(),
            MAX_REPORT_ARRIVALS,
        )?;
        for (i, a) in self.arrivals.iter().enumerate() {
            let at = format!("video_report.arrivals[{i}]");
            int_in_range(
                &field(&at, "part"),
                a.part.into(),
                0,
                u64::from(MAX_VIDEO_PARTS) - 1,
            )?;
            int_in_range(
                &field(&at, "bytes"),
                a.bytes.into(),
                1,
                crate::MAX_VIDEO_PAYLOAD_BYTES as u64,
            )?;
        }
        Ok(())
    }

    pub(crate) fn to_wire(&self) -> wire::VideoReport {
        wire::VideoReport {
            station_id: self.station_id.to_string(),
            camera_id: self.camera_id.to_string(),
            lease_token: token_to_wire(self.lease),
            arrivals: self
                .arrivals
                .iter()
                .map(|a| wire::PartArrival {
                    seq: a.seq,
                    part: a.part,
                    arrival_ns: a.arrival.as_nanos(),
                    bytes: a.bytes,
                })
                .collect(),
        }
    }
}

/// A point of a predicted trajectory, in the vehicle frame at the anchor stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryPoint {
    /// Time after the anchor, s, 0 ..= 30.
    pub t: f64,
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Yaw, rad.
    pub yaw: f64,
    /// Speed, m/s.
    pub speed: f64,
}

/// One predicted trajectory with its probability.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Probability of this mode, 0 ..= 1.
    pub probability: f64,
    /// 1 ..= 512 points in increasing time.
    pub points: Vec<TrajectoryPoint>,
}

/// A point in the plane, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point2 {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
}

/// The predictor's output, for the station's overlay.
#[derive(Debug, Clone, PartialEq)]
pub struct Guidance {
    /// Increases by one per guidance published.
    pub seq: u64,
    /// The vehicle stamp of the state the trajectories start from.
    pub anchor: VehicleStamp,
    /// 1 ..= 32 trajectories whose probabilities sum to 1.
    pub trajectories: Vec<Trajectory>,
    /// Index of the trajectory the tracker follows.
    pub chosen: usize,
    /// The preview point w_td, in the anchor's vehicle frame.
    pub preview_point: Point2,
    /// The loop delay t_d cut from the start of the chosen trajectory.
    pub delay: Duration,
}

impl Guidance {
    pub(crate) fn from_wire(raw: wire::Guidance) -> Result<Self, FieldError> {
        let preview = required("guidance.preview_point", raw.preview_point)?;
        Ok(Self {
            seq: raw.seq,
            anchor: VehicleStamp::from_nanos(raw.anchor_vehicle_stamp_ns),
            trajectories: raw
                .trajectories
                .into_iter()
                .map(|t| Trajectory {
                    probability: t.probability,
                    points: t
                        .points
                        .into_iter()
                        .map(|p| TrajectoryPoint {
                            t: p.t_s,
                            x: p.x_m,
                            y: p.y_m,
                            yaw: p.yaw_rad,
                            speed: p.speed_mps,
                        })
                        .collect(),
                })
                .collect(),
            chosen: usize::try_from(raw.chosen).unwrap_or(usize::MAX),
            preview_point: Point2 {
                x: preview.x_m,
                y: preview.y_m,
            },
            delay: Duration::from_nanos(raw.delay_ns),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        length(
            "guidance.trajectories",
            self.trajectories.len(),
            MAX_TRAJECTORIES,
        )?;
        let mut total = 0.0;
        for (i, trajectory) in self.trajectories.iter().enumerate() {
            let path = format!("guidance.trajectories[{i}]");
            in_range(
                &field(&path, "probability"),
                trajectory.probability,
                0.0,
                1.0,
            )?;
            total += trajectory.probability;
            let points_path = field(&path, "points");
            length(&points_path, trajectory.points.len(), MAX_TRAJECTORY_POINTS)?;
            let mut previous_t = f64::NEG_INFINITY;
            for (j, point) in trajectory.points.iter().enumerate() {
                let point_path = format!("{points_path}[{j}]");
                let t_path = field(&point_path, "t_s");
                in_range(&t_path, point.t, 0.0, MAX_HORIZON_S)?;
                if point.t <= previous_t {
                    return Err(FieldError::Inconsistent {
                        field: t_path,
                        reason: format!("time {} does not follow {previous_t}", point.t),
                    });
                }
                previous_t = point.t;
                let c = MAX_COORDINATE_M;
                in_range(&field(&point_path, "x_m"), point.x, -c, c)?;
                in_range(&field(&point_path, "y_m"), point.y, -c, c)?;
                finite(&field(&point_path, "yaw_rad"), point.yaw)?;
                in_range(&field(&point_path, "speed_mps"), point.speed, -100.0, 100.0)?;
            }
        }
        if (total - 1.0).abs() > PROBABILITY_SUM_TOLERANCE {
            return Err(FieldError::Inconsistent {
                field: "guidance.trajectories".to_owned(),
                reason: format!("probabilities sum to {total}, not 1"),
            });
        }
        if self.chosen >= self.trajectories.len() {
            return Err(FieldError::OutOfRange {
                field: "guidance.chosen".to_owned(),
                value: self.chosen as f64,
                min: 0.0,
                max: (self.trajectories.len() - 1) as f64,
            });
        }
        let c = MAX_COORDINATE_M;
        in_range("guidance.preview_point.x_m", self.preview_point.x, -c, c)?;
        in_range("guidance.preview_point.y_m", self.preview_point.y, -c, c)?;
        int_in_range(
            "guidance.delay_ns",
            nanos(self.delay),
            0,
            nanos(Duration::from_secs_f64(MAX_HORIZON_S)),
        )
    }

    pub(crate) fn to_wire(&self) -> wire::Guidance {
        wire::Guidance {
            seq: self.seq,
            anchor_vehicle_stamp_ns: self.anchor.as_nanos(),
            trajectories: self
                .trajectories
                .iter()
                .map(|t| wire::Trajectory {
                    probability: t.probability,
                    points: t
                        .points
                        .iter()
                        .map(|p| wire::TrajectoryPoint {
                            t_s: p.t,
                            x_m: p.x,
                            y_m: p.y,
                            yaw_rad: p.yaw,
                            speed_mps: p.speed,
                        })
                        .collect(),
                })
                .collect(),
            chosen: u32::try_from(self.chosen).unwrap_or(u32::MAX),
            preview_point: Some(wire::Point2 {
                x_m: self.preview_point.x,
                y_m: self.preview_point.y,
            }),
            delay_ns: nanos(self.delay),
        }
    }
}

/// What a station asks of the vehicle through the control queryable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ControlAction {
    /// Take the control lease.
    Claim,
    /// Give the control lease back.
    Release,
    /// Switch between DC and PTGC.
    SetMode(ControlMode),
    /// Latch the emergency stop.
    EngageEStop,
    /// Clear a latched emergency stop (deliberately).
    ReleaseEStop,
    /// Ask a camera's encoder for a key frame.
    RequestKeyFrame {
        /// Which camera.
        camera_id: Id,
    },
    /// Put the simulated car back at the start of its road, at rest (an
    /// experimenter's request between the runs of a study; the holder
    /// only, with the car stopped). Since 1.3.
    ResetToStart,
}

/// A station's request to the vehicle's control queryable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControlRequest {
    /// Who asks.
    pub station_id: Id,
    /// Chosen by the station; echoed in the reply.
    pub request_id: u64,
    /// What is asked.
    pub action: ControlAction,
    /// The token of the lease the station holds; `None` before a claim.
    pub lease: Option<LeaseToken>,
}

impl ControlRequest {
    pub(crate) fn from_wire(raw: wire::ControlRequest) -> Result<Self, FieldError> {
        use wire::control_request::Action as W;
        let action = match required("control_request.action", raw.action)? {
            W::Claim(_) => ControlAction::Claim,
            W::Release(_) => ControlAction::Release,
            W::SetMode(m) => ControlAction::SetMode(ControlMode::from_wire(
                "control_request.set_mode.mode",
                m.mode,
            )?),
            W::EngageEStop(_) => ControlAction::EngageEStop,
            W::ReleaseEStop(_) => ControlAction::ReleaseEStop,
            W::RequestKeyFrame(r) => ControlAction::RequestKeyFrame {
                camera_id: id("control_request.request_key_frame.camera_id", r.camera_id)?,
            },
            W::ResetToStart(_) => ControlAction::ResetToStart,
        };
        Ok(Self {
            station_id: id("control_request.station_id", raw.station_id)?,
            request_id: raw.request_id,
            action,
            lease: LeaseToken::new(raw.lease_token),
        })
    }

    pub(crate) fn to_wire(&self) -> wire::ControlRequest {
        use wire::control_request::Action as W;
        let action = match &self.action {
            ControlAction::Claim => W::Claim(wire::ClaimControl {}),
            ControlAction::Release => W::Release(wire::ReleaseControl {}),
            ControlAction::SetMode(mode) => W::SetMode(wire::SetMode {
                mode: mode.to_wire(),
            }),
            ControlAction::EngageEStop => W::EngageEStop(wire::EngageEStop {}),
            ControlAction::ReleaseEStop => W::ReleaseEStop(wire::ReleaseEStop {}),
            ControlAction::RequestKeyFrame { camera_id } => {
                W::RequestKeyFrame(wire::RequestKeyFrame {
                    camera_id: camera_id.to_string(),
                })
            }
            ControlAction::ResetToStart => W::ResetToStart(wire::ResetToStart {}),
        };
        wire::ControlRequest {
            station_id: self.station_id.to_string(),
            request_id: self.request_id,
            action: Some(action),
            lease_token: token_to_wire(self.lease),
        }
    }
}

/// Whether the vehicle granted a [`ControlRequest`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReplyStatus {
    /// Done.
    Accepted,
    /// Refused; the reply's `reason` says why.
    Rejected,
}

/// The vehicle's answer to a [`ControlRequest`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControlReply {
    /// The request's id.
    pub request_id: u64,
    /// Granted or refused.
    pub status: ReplyStatus,
    /// Why it was refused (at most 256 bytes; empty when accepted).
    pub reason: String,
    /// The lease holder after the request.
    pub controller_id: Option<Id>,
    /// The control framework after the request.
    pub mode: ControlMode,
    /// The safety gate's state after the request.
    pub safety: SafetyState,
    /// To the station whose claim was accepted: its lease's token.
    pub lease: Option<LeaseToken>,
}

impl ControlReply {
    pub(crate) fn from_wire(raw: wire::ControlReply) -> Result<Self, FieldError> {
        let status = enum_field("control_reply.status", raw.status, |status| match status {
            wire::ReplyStatus::Accepted => Some(ReplyStatus::Accepted),
            wire::ReplyStatus::Rejected => Some(ReplyStatus::Rejected),
            wire::ReplyStatus::Unspecified => None,
        })?;
        Ok(Self {
            request_id: raw.request_id,
            status,
            reason: raw.reason,
            controller_id: optional_id("control_reply.controller_id", raw.controller_id)?,
            mode: ControlMode::from_wire("control_reply.mode", raw.mode)?,
            safety: SafetyState::from_wire("control_reply.safety", raw.safety)?,
            lease: LeaseToken::new(raw.lease_token),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        at_most("control_reply.reason", self.reason.len(), MAX_REASON_BYTES)
    }

    pub(crate) fn to_wire(&self) -> wire::ControlReply {
        wire::ControlReply {
            request_id: self.request_id,
            status: match self.status {
                ReplyStatus::Accepted => wire::ReplyStatus::Accepted,
                ReplyStatus::Rejected => wire::ReplyStatus::Rejected,
            }
            .into(),
            reason: self.reason.clone(),
            controller_id: self
                .controller_id
                .as_ref()
                .map(Id::to_string)
                .unwrap_or_default(),
            mode: self.mode.to_wire(),
            safety: self.safety.to_wire(),
            lease_token: token_to_wire(self.lease),
        }
    }
}

/// Which side sent a [`Heartbeat`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// An operator station.
    Station,
    /// A vehicle.
    Vehicle,
}

/// A periodic sign of life.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Heartbeat {
    /// Who sends it.
    pub sender_id: Id,
    /// Station or vehicle.
    pub role: Role,
    /// Increases by one per heartbeat.
    pub seq: u64,
    /// On the sender's own clock, ns.
    pub stamp_ns: u64,
}

impl Heartbeat {
    pub(crate) fn from_wire(raw: wire::Heartbeat) -> Result<Self, FieldError> {
        let role = enum_field("heartbeat.role", raw.role, |role| match role {
            wire::Role::Station => Some(Role::Station),
            wire::Role::Vehicle => Some(Role::Vehicle),
            wire::Role::Unspecified => None,
        })?;
        Ok(Self {
            sender_id: id("heartbeat.sender_id", raw.sender_id)?,
            role,
            seq: raw.seq,
            stamp_ns: raw.stamp_ns,
        })
    }

    pub(crate) fn to_wire(&self) -> wire::Heartbeat {
        wire::Heartbeat {
            sender_id: self.sender_id.to_string(),
            role: match self.role {
                Role::Station => wire::Role::Station,
                Role::Vehicle => wire::Role::Vehicle,
            }
            .into(),
            seq: self.seq,
            stamp_ns: self.stamp_ns,
        }
    }
}
