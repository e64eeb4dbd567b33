//! The vehicle-side control core of PTGC (paper §II–§IV), sans-IO: time
//! comes in as arguments ([`protocol::VehicleStamp`] for instants on the
//! vehicle's clock, [`std::time::Duration`] for spans); nothing here reads a
//! clock, sleeps or touches a socket.
//!
//! - [`aligner`]: the vehicle's state history, the measured loop delay
//!   t_d = now − echo (vehicle clock only), rejection of stale, duplicated,
//!   out-of-order and badly echoed commands, the pairing of a command with
//!   s(t − t_d) and the predictor's input (2 s at 10 Hz).
//! - [`history`]: the types the aligner builds and the predictors read
//!   (recorded states, commands, the predictor's input).
//! - [`predictor`]: the [`predictor::Predictor`] trait and the CTRA baseline.
//! - [`stanley`]: the Stanley tracker at the preview point w_td (eq. 11–15).
//! - [`agent`]: the core that puts them together: DC or PTGC behind the
//!   gate, and what the vehicle publishes.
//! - [`gate`]: the safety gate: control lease, command watchdog (degraded,
//!   minimal-risk stop), latched e-stop, and the command envelope
//!   ([`envelope`]: lateral acceleration and jerk at the measured speed,
//!   steering rate, longitudinal acceleration and jerk) on every command.
//! - [`plan_check`]: the plan validator (a plan that jumps is not followed
//!   as it is).
//! - [`collision`]: the footprint swept along the path about to be driven
//!   against the LiDAR's points, and the emergency brake.
//! - [`vehicle`] and [`bev`]: the vehicle as the core sees it (parameters,
//!   controls, state) and the BEV grid the predictor takes. Whatever drives
//!   the core — the simulator, a real vehicle — converts its own types into
//!   these at its boundary; this crate depends on no simulator, sensor or
//!   network crate.
//!
//! Frames: the world frame is the simulation's (x east, y north, z up); an
//! *anchor frame* is the vehicle frame (origin below the middle of the rear
//! axle, x forward, y left) of the anchor state s(t − t_d). Predicted
//! trajectories, the predictor's history and the state the tracker is given
//! are all in the anchor frame.

pub mod agent;
pub mod aligner;
pub mod bev;
pub mod collision;
pub mod envelope;
pub mod gate;
pub mod history;
pub mod plan_check;
pub mod predictor;
pub mod stanley;
pub mod vehicle;

use std::time::Duration;

use protocol::VehicleStamp;
use road::wrap_angle;

/// The vehicle clock's reading when the vehicle starts. It starts at 1 s
/// rather than 0, so that no stamp on the wire is zero and a little time
/// before the first state still has a stamp.
pub const CLOCK_START: Duration = Duration::from_secs(1);

/// The vehicle clock's reading `since_start` after the vehicle started.
pub fn vehicle_clock(since_start: Duration) -> VehicleStamp {
    VehicleStamp::from_duration(CLOCK_START + since_start)
}

/// A planar vehicle state: the pose of the vehicle frame's origin (the
/// middle of the rear axle) and the forward speed. Which frame the pose is
/// in is said wherever one is held.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarState {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Heading, rad, counter-clockwise from the frame's x axis.
    pub yaw: f64,
    /// Speed along the vehicle's x axis, m/s.
    pub speed: f64,
}

impl PlanarState {
    /// This state (given in some frame F) expressed in the vehicle frame of
    /// `anchor` (given in the same frame F): `anchor_from_f * self`.
    pub fn in_frame_of(&self, anchor: &PlanarState) -> PlanarState {
        let (sin, cos) = anchor.yaw.sin_cos();
        let dx = self.x - anchor.x;
        let dy = self.y - anchor.y;
        PlanarState {
            x: cos * dx + sin * dy,
            y: -sin * dx + cos * dy,
            yaw: wrap_angle(self.yaw - anchor.yaw),
            speed: self.speed,
        }
    }

    /// The inverse of [`Self::in_frame_of`]: this state (given in the vehicle
    /// frame of `anchor`) expressed in the frame `anchor` is given in.
    pub fn from_frame_of(&self, anchor: &PlanarState) -> PlanarState {
        let (sin, cos) = anchor.yaw.sin_cos();
        PlanarState {
            x: anchor.x + cos * self.x - sin * self.y,
            y: anchor.y + sin * self.x + cos * self.y,
            yaw: wrap_angle(self.yaw + anchor.yaw),
            speed: self.speed,
        }
    }

    fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite() && self.speed.is_finite()
    }
}

/// `a + (b − a)·f` with the heading taken the short way round.
fn lerp_state(a: &PlanarState, b: &PlanarState, f: f64) -> PlanarState {
    PlanarState {
        x: a.x + (b.x - a.x) * f,
        y: a.y + (b.y - a.y) * f,
        yaw: wrap_angle(a.yaw + wrap_angle(b.yaw - a.yaw) * f),
        speed: a.speed + (b.speed - a.speed) * f,
    }
}
