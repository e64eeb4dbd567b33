//! The validated messages and their conversion to and from the wire types,
//! a file per family.
//!
//! Each message has `from_wire` (structure: required fields, enums,
//! identifiers) and `validate` (ranges and consistency). Decode runs both;
//! encode runs `validate`, so the same rules hold on both sides. The bounds
//! each family checks are named at the top of its file; those several share
//! are here.

mod command;
mod control;
mod fleet;
mod guidance;
mod heartbeat;
mod state;
mod video;

use std::time::Duration;

pub use command::{Command, Echo, LeaseToken};
pub use control::{
    ControlAction, ControlReply, ControlRequest, MAX_OFFER_TIMEOUT, MIN_OFFER_TIMEOUT, ReplyStatus,
};
pub use fleet::{Announce, Assistance, MAX_MODEL_BYTES};
pub use guidance::{
    Guidance, MAX_HORIZON, MAX_TRAJECTORY_POINTS, Point2, Trajectory, TrajectoryPoint,
};
pub use heartbeat::{Heartbeat, Role};
pub use state::{ControlMode, Pose2, Safeguards, SafetyState, VehicleState};
pub use video::{
    CameraIntrinsics, MAX_REPORT_ARRIVALS, MAX_VIDEO_PARTS, PartArrival, Pose3, VideoCodec,
    VideoFrame, VideoRate, VideoReport,
};

/// Longest rejection reason in a [`ControlReply`] (and a vehicle's refusal
/// in [`VehicleState`]), in bytes.
const MAX_REASON_BYTES: usize = 256;
/// Largest planar coordinate, in metres (keeps geometry well conditioned).
const MAX_COORDINATE_M: f64 = 1.0e7;
/// Largest speed, in m/s, of the vehicle or a trajectory's point.
const MAX_SPEED_MPS: f64 = 100.0;

fn nanos(duration: Duration) -> u64 {
    u64::try_from(duration.as_nanos()).unwrap_or(u64::MAX)
}

fn token_to_wire(token: Option<LeaseToken>) -> u64 {
    token.map_or(0, LeaseToken::get)
}
