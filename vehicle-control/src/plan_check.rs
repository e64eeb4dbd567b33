//! The plan validator: a new plan that jumps is not followed as it is.
//!
//! After Autoware's planning validator (`autoware_planning_validator`,
//! `trajectory_checker.param.yaml`): a new trajectory whose point at the
//! same instant shifts too far from the previous one's, or whose heading
//! jumps, or whose curvature the car cannot drive at its speed, is refused,
//! and the last valid one is kept. Autoware soft-stops when none is valid
//! for long; an operator who has really changed their mind keeps asking for
//! the new path, so here a refusal lasts at most [`PlanLimits::hold_s`],
//! after which the newest plan is followed (the command envelope still
//! limits how hard the car turns to it). The hold, 0.25 s, was chosen by
//! `ptgc-lab tune-tracker --plan-hold off,0.25,0.5,1` on 4 generated loops
//! at 600 and 1000 ms with operators drawn from the cohort's ranges (never
//! the test road, never the cohort): eq. 20's improvement over DC +0.9 %
//! with 8 of 8 laps valid, against −10.1 % (7 of 8) without the validator,
//! −25.4 % (6 of 8) held 0.5 s and −65.9 % (3 of 8) held 1 s: a plan held
//! too long drives the car along what the operator no longer asks for.
//!
//! The comparison is at the preview point w_td (where the tracker steers
//! for now), between the plan followed and the new one, both in the world.
//! The limits: 0.5 m is Autoware's lateral shift; 0.25 rad is what the
//! diagnosis of the unfinished lap at 1000 ms found between normal plans
//! and the one that ran into a pole (0.61 rad,
//! `lab/results/diagnosis/unfinished-1000ms.md`); the curvature is the
//! envelope's lateral acceleration at the car's speed.

use serde::{Deserialize, Serialize};

use crate::PlanarState;
use protocol::TrajectoryPoint;
use road::wrap_angle;

/// The limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanLimits {
    /// Largest move of the preview point between the plan followed and a
    /// new one, m.
    pub preview_jump_m: f64,
    /// Largest turn of the preview's heading between them, rad.
    pub heading_jump_rad: f64,
    /// How long refusals in a row keep the plan followed, s.
    pub hold_s: f64,
}

impl Default for PlanLimits {
    fn default() -> Self {
        Self {
            preview_jump_m: 0.5,
            heading_jump_rad: 0.25,
            hold_s: 0.25,
        }
    }
}

/// Why a new plan was not followed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlanRejection {
    /// Its preview point is too far from the followed plan's.
    #[error("its preview point is {moved_m:.2} m from the followed plan's")]
    PreviewJump {
        /// How far, m.
        moved_m: f64,
    },
    /// Its preview heading turned too far from the followed plan's.
    #[error("its preview heading turned {turned_rad:.2} rad from the followed plan's")]
    HeadingJump {
        /// How far, rad.
        turned_rad: f64,
    },
    /// It bends more sharply than the car can drive at its speed.
    #[error("it asks for {lateral_accel:.1} m/s² of lateral acceleration at the car's speed")]
    Curvature {
        /// The lateral acceleration it asks for, m/s².
        lateral_accel: f64,
    },
}

impl PlanRejection {
    /// Its place in [`RefusalCounts`].
    fn index(&self) -> usize {
        match self {
            Self::PreviewJump { .. } => 0,
            Self::HeadingJump { .. } => 1,
            Self::Curvature { .. } => 2,
        }
    }
}

/// Plans refused, by reason: preview jump, heading jump, curvature.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RefusalCounts(pub [u64; 3]);

impl RefusalCounts {
    /// Counts `rejection`.
    pub fn add(&mut self, rejection: &PlanRejection) {
        self.0[rejection.index()] += 1;
    }

    /// All refusals.
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }
}

/// Whether a new plan may replace the followed one: `new` and `followed`
/// their preview points at the same instant (world), `rest` the new plan
/// from its preview on (any frame), the car at `speed` with `lateral_accel`
/// (m/s²) the most it may turn at.
pub fn check(
    limits: &PlanLimits,
    new: &PlanarState,
    followed: Option<&PlanarState>,
    rest: &[TrajectoryPoint],
    speed: f64,
    lateral_accel: f64,
) -> Result<(), PlanRejection> {
    if let Some(followed) = followed {
        let moved_m = (new.x - followed.x).hypot(new.y - followed.y);
        if moved_m > limits.preview_jump_m {
            return Err(PlanRejection::PreviewJump { moved_m });
        }
        let turned_rad = wrap_angle(new.yaw - followed.yaw).abs();
        if turned_rad > limits.heading_jump_rad {
            return Err(PlanRejection::HeadingJump { turned_rad });
        }
    }
    let asked = speed * speed * largest_curvature(rest);
    if asked > lateral_accel {
        return Err(PlanRejection::Curvature {
            lateral_accel: asked,
        });
    }
    Ok(())
}

/// The largest curvature of `points`, 1/m, each turn over at least 1 m of
/// path (so that the noise of close points does not count).
fn largest_curvature(points: &[TrajectoryPoint]) -> f64 {
    const SPAN_M: f64 = 1.0;
    let mut largest: f64 = 0.0;
    let mut from = 0;
    let mut length = 0.0;
    for i in 1..points.len() {
        length += (points[i].x - points[i - 1].x).hypot(points[i].y - points[i - 1].y);
        while length >= SPAN_M && from < i {
            let turn = wrap_angle(points[i].yaw - points[from].yaw).abs();
            largest = largest.max(turn / length);
            length -=
                (points[from + 1].x - points[from].x).hypot(points[from + 1].y - points[from].y);
            from += 1;
        }
    }
    largest
}

#[cfg(test)]
mod tests;
