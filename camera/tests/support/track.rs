//! The paper's test road as the camera sees it, shared by the camera test
//! and the camera bench.

use camera::Scene;
use camera::road_scene;
use nalgebra::Isometry3;
use road::{Centerline, RoadNetwork};
use vehicle_sim::rig::vehicle_from_camera;

/// The test road's scene and driver-view poses along its right lane.
pub struct Track {
    pub scene: Scene,
    line: Centerline,
    lane: f64,
}

impl Track {
    pub fn new() -> Self {
        let network = RoadNetwork::paper_test_road();
        Self {
            scene: road_scene::build(&network),
            line: Centerline::new(&network.roads[0]),
            lane: network.roads[0].cross_section.forward_lane_center(1),
        }
    }

    /// `world_from_camera` with the car in the right lane at arc length `s`.
    pub fn driver_pose(&self, s: f64) -> Isometry3<f64> {
        road_scene::vehicle_on_road(&self.line, s, self.lane) * vehicle_from_camera()
    }
}
