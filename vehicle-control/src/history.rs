//! What the aligner records and the predictors read: the vehicle's recorded
//! states, the operator's commands paired with them, and the predictor's input
//! built from both (paper eq. 1–2). Its own module so that the aligner, which
//! builds these, and the predictors, which read them, import neither the other.

use protocol::VehicleStamp;

use crate::PlanarState;

/// One recorded state of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample {
    /// When it was measured, on the vehicle's clock.
    pub stamp: VehicleStamp,
    /// The state, in the world frame.
    pub world: PlanarState,
}

/// The operator's command: steering −1 ..= 1 (positive left), throttle and
/// brake 0 ..= 1, and the gear.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandInput {
    /// Normalised steering.
    pub steering: f64,
    /// Throttle.
    pub throttle: f64,
    /// Brake.
    pub brake: f64,
    /// Reverse gear.
    pub reverse: bool,
}

/// One step of the predictor's history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistorySample {
    /// Time relative to the anchor, s (≤ 0).
    pub t: f64,
    /// The vehicle's state then, in the anchor frame.
    pub state: PlanarState,
    /// The command that responded to this state; `None` before the first.
    pub command: Option<CommandInput>,
}

/// The predictor's input (eq. 1–2), built by
/// [`crate::aligner::Aligner::predictor_input`].
#[derive(Debug, Clone, PartialEq)]
pub struct PredictorInput {
    /// The anchor s(t − t_d), in the world frame.
    pub anchor: StateSample,
    /// Oldest first; the last is the anchor itself (t = 0).
    pub samples: Vec<HistorySample>,
}
