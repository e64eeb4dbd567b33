//! The road as the station needs it: the reference line the operator and
//! the metrics follow, the lane driven and the carriageway's edges.

use std::path::Path;

use nalgebra::Point2;
use protocol::VehicleState;
use road::{Centerline, RoadError, RoadNetwork};
use station_core::metrics::Sample;

/// The first road's reference line, the lane's offset and the carriageway.
#[derive(Debug, Clone)]
pub(crate) struct RoadGeometry {
    /// The reference line.
    pub(crate) line: Centerline,
    /// The lane's centre, left of the reference line, m.
    pub(crate) lane_offset: f64,
    /// The carriageway's right edge, left of the reference line, m.
    pub(crate) right_edge: f64,
    /// The carriageway's left edge, left of the reference line, m.
    pub(crate) left_edge: f64,
}

impl RoadGeometry {
    /// Of the road file at `road` (the paper's test road if None), for
    /// forward lane `lane`.
    pub(crate) fn load(road: Option<&Path>, lane: u32) -> Result<Self, RoadError> {
        let network = RoadNetwork::load_or_test_road(road)?;
        let road = &network.roads[0];
        let cross = road.cross_section;
        if lane >= cross.lanes_forward {
            return Err(RoadError::Invalid {
                field: "--lane".to_owned(),
                reason: format!(
                    "is {lane}; allowed: 0 ..= {} (the road has {} forward lanes)",
                    cross.lanes_forward.saturating_sub(1),
                    cross.lanes_forward
                ),
            });
        }
        Ok(Self {
            line: Centerline::new(road),
            lane_offset: cross.forward_lane_center(lane),
            right_edge: cross.right_edge(),
            left_edge: cross.left_edge(),
        })
    }

    /// What the lap's metrics take of a state.
    pub(crate) fn sample(&self, state: &VehicleState) -> Sample {
        let position = Point2::new(state.world_from_vehicle.x, state.world_from_vehicle.y);
        let offset = self.line.project(&position).offset;
        Sample {
            time: state.stamp.as_nanos() as f64 * 1e-9,
            position,
            steer: state.steering_angle,
            on_road: (self.right_edge..=self.left_edge).contains(&offset),
            // The state carries no roll: rollovers are not seen here.
            tilt: 0.0,
        }
    }
}
