//! The vehicle's state, with the control mode and the safety state it reports.

use std::time::Duration;

use crate::validate::{at_most, enum_field, field, finite, id, in_range, optional_id, required};
use crate::{FieldError, Id, VehicleStamp, wire};

use super::fleet::{Assistance, id_to_wire};
use super::{MAX_COORDINATE_M, MAX_REASON_BYTES, MAX_SPEED_MPS, nanos};

/// Largest yaw rate, in rad/s.
const MAX_YAW_RATE_RADPS: f64 = 10.0;
/// Largest acceleration, in m/s².
const MAX_ACCEL_MPS2: f64 = 100.0;
/// Largest steering angle of the road wheels, in rad.
const MAX_STEERING_ANGLE_RAD: f64 = 1.5;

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
    pub(super) fn from_wire(path: &str, raw: i32) -> Result<Self, FieldError> {
        enum_field(path, raw, |mode| match mode {
            wire::ControlMode::Dc => Some(Self::Dc),
            wire::ControlMode::Ptgc => Some(Self::Ptgc),
            wire::ControlMode::Unspecified => None,
        })
    }

    pub(super) fn to_wire(self) -> i32 {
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
    pub(super) fn from_wire(path: &str, raw: i32) -> Result<Self, FieldError> {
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

    pub(super) fn to_wire(self) -> i32 {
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
    /// The station the holder offered control to, while the offer stands.
    /// Since 1.4.
    pub offered_to: Option<Id>,
    /// The vehicle's open request for an operator's help. Since 1.4.
    pub assistance: Option<Assistance>,
    /// What the vehicle's safety envelope did since it started (all 0 from
    /// an older vehicle). Since 1.5.
    pub safeguards: Safeguards,
}

/// What the vehicle's safety envelope did since the vehicle started.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Safeguards {
    /// Commands the steering-rate limit acted on.
    pub steer_rate: u64,
    /// Commands the lateral-jerk limit acted on.
    pub lateral_jerk: u64,
    /// Commands the lateral-acceleration limit acted on.
    pub lateral_accel: u64,
    /// Commands the longitudinal-acceleration limit acted on.
    pub longitudinal_accel: u64,
    /// Commands the longitudinal-jerk limit acted on.
    pub longitudinal_jerk: u64,
    /// Plans refused for a preview point that jumped.
    pub preview_jumps: u64,
    /// Plans refused for a heading that jumped.
    pub heading_jumps: u64,
    /// Plans refused for a curvature the car cannot drive at its speed.
    pub sharp_plans: u64,
    /// Times the emergency brake was pressed.
    pub emergency_brakes: u64,
    /// Why the emergency brake holds (at most 256 bytes; empty: released).
    pub braking: String,
}

impl Safeguards {
    fn from_wire(raw: wire::Safeguards) -> Self {
        Self {
            steer_rate: raw.steer_rate,
            lateral_jerk: raw.lateral_jerk,
            lateral_accel: raw.lateral_accel,
            longitudinal_accel: raw.longitudinal_accel,
            longitudinal_jerk: raw.longitudinal_jerk,
            preview_jumps: raw.preview_jumps,
            heading_jumps: raw.heading_jumps,
            sharp_plans: raw.sharp_plans,
            emergency_brakes: raw.emergency_brakes,
            braking: raw.braking,
        }
    }

    fn to_wire(&self) -> Option<wire::Safeguards> {
        (*self != Self::default()).then(|| wire::Safeguards {
            steer_rate: self.steer_rate,
            lateral_jerk: self.lateral_jerk,
            lateral_accel: self.lateral_accel,
            longitudinal_accel: self.longitudinal_accel,
            longitudinal_jerk: self.longitudinal_jerk,
            preview_jumps: self.preview_jumps,
            heading_jumps: self.heading_jumps,
            sharp_plans: self.sharp_plans,
            emergency_brakes: self.emergency_brakes,
            braking: self.braking.clone(),
        })
    }

    /// The envelope's clamps, all limits together.
    pub fn clamps(&self) -> u64 {
        self.steer_rate
            + self.lateral_jerk
            + self.lateral_accel
            + self.longitudinal_accel
            + self.longitudinal_jerk
    }

    /// The plans refused, all reasons together.
    pub fn plans_refused(&self) -> u64 {
        self.preview_jumps + self.heading_jumps + self.sharp_plans
    }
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
            offered_to: optional_id("vehicle_state.offered_to", raw.offered_to)?,
            assistance: raw.assistance.map(Assistance::from_wire),
            safeguards: raw
                .safeguards
                .map(Safeguards::from_wire)
                .unwrap_or_default(),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.world_from_vehicle
            .validate("vehicle_state.world_from_vehicle")?;
        in_range(
            "vehicle_state.speed_mps",
            self.speed,
            -MAX_SPEED_MPS,
            MAX_SPEED_MPS,
        )?;
        in_range(
            "vehicle_state.yaw_rate_radps",
            self.yaw_rate,
            -MAX_YAW_RATE_RADPS,
            MAX_YAW_RATE_RADPS,
        )?;
        in_range(
            "vehicle_state.accel_mps2",
            self.accel,
            -MAX_ACCEL_MPS2,
            MAX_ACCEL_MPS2,
        )?;
        in_range(
            "vehicle_state.steering_angle_rad",
            self.steering_angle,
            -MAX_STEERING_ANGLE_RAD,
            MAX_STEERING_ANGLE_RAD,
        )?;
        at_most(
            "vehicle_state.holder_refusal",
            self.holder_refusal.len(),
            MAX_REASON_BYTES,
        )?;
        at_most(
            "vehicle_state.safeguards.braking",
            self.safeguards.braking.len(),
            MAX_REASON_BYTES,
        )?;
        self.assistance
            .as_ref()
            .map_or(Ok(()), |a| a.validate("vehicle_state.assistance"))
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
            controller_id: id_to_wire(self.controller_id.as_ref()),
            boot_id: self.boot_id,
            holder_refusals: self.holder_refusals,
            holder_refusal: self.holder_refusal.clone(),
            offered_to: id_to_wire(self.offered_to.as_ref()),
            assistance: self.assistance.as_ref().map(Assistance::to_wire),
            safeguards: self.safeguards.to_wire(),
        }
    }
}
