//! A scripted driver that keeps to a lane (pure pursuit) at a speed that
//! respects the curvature ahead: for sensor previews and data collection,
//! where no operator is in the loop.

use nalgebra::Point3;

use vehicle_control::vehicle::{Controls, VehicleParams};

use crate::VehicleSnapshot;
use road::Centerline;

/// How the scripted driver drives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneFollower {
    /// Lateral offset of the lane's centre from the reference line, m.
    pub lane_offset: f64,
    /// Cruising speed, m/s.
    pub cruise_speed: f64,
    /// Lateral acceleration it accepts in turns, m/s².
    pub max_lateral_accel: f64,
}

impl LaneFollower {
    /// Controls for the car in state `car`, following `line`.
    pub fn controls(
        &self,
        params: &VehicleParams,
        line: &Centerline,
        car: &VehicleSnapshot,
    ) -> Controls {
        let speed = car.speed.max(0.0);
        let rear = car.position;
        let lookahead = (0.9 * speed).max(6.0);
        let s = line.project(&rear).s;
        let target = line.point_at(s + lookahead, self.lane_offset);
        let target_in_vehicle =
            car.world_from_vehicle.inverse() * Point3::new(target.x, target.y, 0.0);
        let alpha = target_in_vehicle.y.atan2(target_in_vehicle.x);
        let steer = (2.0 * params.wheelbase * alpha.sin() / lookahead).atan();
        // Slow for the tightest curvature within the next few seconds.
        let horizon = (3.0 * speed).max(15.0);
        let curvature = (0..=10)
            .map(|i| line.curvature_at(s + horizon * f64::from(i) / 10.0).abs())
            .fold(0.0, f64::max);
        let safe = if curvature > 0.0 {
            (self.max_lateral_accel / curvature).sqrt()
        } else {
            f64::INFINITY
        };
        let wanted = self.cruise_speed.min(safe);
        let error = wanted - speed;
        Controls {
            steering: (steer / params.max_steer).clamp(-1.0, 1.0),
            throttle: (0.3 * error + 0.15).clamp(0.0, 1.0) * f64::from(error > -0.5),
            brake: (-0.25 * error).clamp(0.0, 1.0) * f64::from(error < -1.0),
            reverse: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Sim, SimConfig, SimEvent};
    use road::RoadNetwork;

    #[test]
    fn drives_the_test_road_in_its_lane() {
        let mut sim = Sim::new(RoadNetwork::paper_test_road(), SimConfig::default()).unwrap();
        let line = sim.centerlines()[0].clone();
        let params = sim.config().vehicle;
        let driver = LaneFollower {
            lane_offset: sim.network().roads[0].cross_section.forward_lane_center(1),
            cruise_speed: 12.0,
            max_lateral_accel: 3.0,
        };
        let mut worst: f64 = 0.0;
        let mut travelled = 0.0;
        let mut last = sim.snapshot().position;
        for step in 0..(60 * 200) {
            let car = sim.snapshot();
            let controls = driver.controls(&params, &line, &car);
            sim.step(controls);
            if step % 20 == 0 {
                let p = sim.snapshot().position;
                travelled += (p - last).norm();
                last = p;
                worst = worst.max((line.project(&p).offset - driver.lane_offset).abs());
            }
        }
        let events = sim.take_events();
        assert!(travelled > 500.0, "travelled {travelled} m in a minute");
        assert!(worst < 1.2, "worst lateral error {worst} m");
        assert!(
            !events
                .iter()
                .any(|e| matches!(e, SimEvent::LeftRoad { .. } | SimEvent::Collision { .. })),
            "{events:?}"
        );
    }
}
