//! Guidance: the predicted trajectories, the one chosen and the preview point.

use std::time::Duration;

use crate::validate::{field, finite, in_range, int_in_range, length, required};
use crate::{FieldError, VehicleStamp, wire};

use super::{MAX_COORDINATE_M, MAX_SPEED_MPS, nanos};

/// Most trajectories in one [`Guidance`].
const MAX_TRAJECTORIES: usize = 32;
/// Most points in one [`Trajectory`].
pub const MAX_TRAJECTORY_POINTS: usize = 512;
/// Longest prediction horizon: no point of a [`Trajectory`] is later, and
/// no [`Guidance`] is for a longer delay.
pub const MAX_HORIZON: Duration = Duration::from_secs(30);
/// How far probabilities may sum from 1.
const PROBABILITY_SUM_TOLERANCE: f64 = 1e-3;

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
                in_range(&t_path, point.t, 0.0, MAX_HORIZON.as_secs_f64())?;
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
                let v = MAX_SPEED_MPS;
                in_range(&field(&point_path, "speed_mps"), point.speed, -v, v)?;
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
            nanos(MAX_HORIZON),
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
