use vehicle_control::bev::{Bev, BevConfig};

use super::*;
use crate::bev::BevRasterizer;
use crate::lidar::{self, Lidar, LidarConfig};
use road::{CrossSection, RoadsideObject, Segment};

fn straight_road(length: f64, objects: Vec<RoadsideObject>) -> RoadNetwork {
    RoadNetwork::single_road(vec![Segment::Straight(length)], objects)
}

fn drive(throttle: f64, steering: f64) -> Controls {
    Controls {
        steering,
        throttle,
        brake: 0.0,
        reverse: false,
    }
}

fn bits(s: &VehicleSnapshot) -> [u64; 6] {
    [
        s.position.x,
        s.position.y,
        s.yaw,
        s.speed,
        s.yaw_rate,
        s.accel,
    ]
    .map(f64::to_bits)
}

#[test]
fn stepping_is_deterministic_bit_for_bit() {
    let run = || {
        let mut sim = Sim::new(RoadNetwork::paper_test_road(), SimConfig::default()).unwrap();
        let mut trace = Vec::new();
        for i in 0..1200 {
            let t = f64::from(i) / 200.0;
            sim.step(drive(0.5, 0.3 * (t * 0.8).sin()));
            if i % 50 == 0 {
                trace.push(bits(&sim.snapshot()));
            }
        }
        trace
    };
    let first = run();
    assert_eq!(first, run());
    assert_ne!(first[0], first[first.len() - 1], "the car moved");
}

#[test]
fn the_car_accelerates_brakes_and_turns_left_for_positive_steering() {
    let mut sim = Sim::new(straight_road(400.0, vec![]), SimConfig::default()).unwrap();
    let start = sim.snapshot();
    assert!(start.speed.abs() < 0.05, "settled at rest: {}", start.speed);
    sim.run_for(5.0, drive(1.0, 0.0));
    let fast = sim.snapshot();
    assert!(
        fast.speed > 10.0 && fast.speed < 25.0,
        "0-5 s at full throttle: {} m/s",
        fast.speed
    );
    let drift = fast.position.y - start.position.y;
    assert!(drift.abs() < 0.5, "straight line: drifted {drift} m");
    sim.run_for(1.0, drive(0.2, 0.3));
    let turning = sim.snapshot();
    assert!(turning.yaw_rate > 0.05, "yaw rate {}", turning.yaw_rate);
    sim.run_for(
        4.0,
        Controls {
            brake: 1.0,
            ..Controls::default()
        },
    );
    assert!(
        sim.snapshot().speed.abs() < 0.2,
        "stopped: {}",
        sim.snapshot().speed
    );
}

#[test]
fn a_car_put_back_at_the_start_is_where_and_as_it_was_at_boot() {
    let mut sim = Sim::new(RoadNetwork::paper_test_road(), SimConfig::default()).unwrap();
    let boot = sim.snapshot();
    sim.run_for(6.0, drive(0.8, 0.2));
    let away = sim.snapshot();
    assert!((away.position - boot.position).norm() > 20.0 && away.speed > 5.0);
    sim.reset_car();
    let back = sim.snapshot();
    assert!(
        (back.position - boot.position).norm() < 0.01,
        "{:?} against {:?}",
        back.position,
        boot.position
    );
    assert!(
        (back.yaw - boot.yaw).abs() < 1e-3,
        "{} against {}",
        back.yaw,
        boot.yaw
    );
    assert!(back.speed.abs() < 0.05 && back.yaw_rate.abs() < 0.01 && back.steer == 0.0);
    assert_eq!(back.time, away.time, "the clock goes on");
    assert!(sim.take_events().is_empty(), "placing the car is no event");
    // It drives off again as from the start.
    sim.run_for(2.0, drive(0.8, 0.0));
    assert!(sim.snapshot().speed > 2.0);
}

#[test]
fn the_turning_circle_matches_the_steering_geometry() {
    // At low speed a car follows its kinematic circle: R = wheelbase / tan(δ).
    let mut sim = Sim::new(straight_road(400.0, vec![]), SimConfig::default()).unwrap();
    let params = sim.config().vehicle;
    for _ in 0..3000 {
        let speed = sim.snapshot().speed;
        sim.step(drive(if speed < 3.0 { 0.15 } else { 0.0 }, 0.5));
    }
    let s = sim.snapshot();
    let radius = s.speed / s.yaw_rate;
    let kinematic = params.wheelbase / s.steer.tan();
    assert!(
        (radius - kinematic).abs() / kinematic < 0.15,
        "{radius} vs {kinematic}"
    );
}

#[test]
fn collisions_and_leaving_the_road_are_reported() {
    let wall = RoadsideObject {
        kind: ObjectKind::Building,
        s: 60.0,
        offset: -5.25,
        length: Some(2.0),
        width: Some(6.0),
        height: Some(5.0),
    };
    let mut sim = Sim::new(straight_road(200.0, vec![wall]), SimConfig::default()).unwrap();
    sim.run_for(8.0, drive(0.6, 0.0));
    let events = sim.take_events();
    assert!(
        events.iter().any(|e| matches!(
            e,
            SimEvent::Collision {
                with: ObjectKind::Building,
                ..
            }
        )),
        "{events:?}"
    );

    let mut sim = Sim::new(straight_road(300.0, vec![]), SimConfig::default()).unwrap();
    sim.run_for(3.0, drive(0.6, 0.0));
    sim.run_for(3.0, drive(0.3, -0.4));
    let events = sim.take_events();
    assert!(
        events
            .iter()
            .any(|e| matches!(e, SimEvent::CurbStrike { .. })),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|e| matches!(e, SimEvent::LeftRoad { .. })),
        "{events:?}"
    );
}

#[test]
fn bad_configurations_are_refused_with_the_allowed_values() {
    let network = RoadNetwork::paper_test_road;
    let error = Sim::new(
        network(),
        SimConfig {
            physics_hz: 50,
            ..SimConfig::default()
        },
    );
    assert_eq!(
        error.unwrap_err().to_string(),
        "physics_hz is 50; allowed: 100 ..= 2000"
    );
    let error = Sim::new(
        network(),
        SimConfig {
            start_lane: 2,
            ..SimConfig::default()
        },
    );
    assert_eq!(
        error.unwrap_err().to_string(),
        "start_lane is 2; allowed: 0 ..= 1 (the first road's forward lanes)"
    );
    let error = Sim::new(
        network(),
        SimConfig {
            start_s: f64::NAN,
            ..SimConfig::default()
        },
    );
    assert!(
        error
            .unwrap_err()
            .to_string()
            .starts_with("start_s is NaN; allowed: 0 ..= 622")
    );
}

#[test]
fn the_lidar_measures_a_known_box_to_two_centimetres() {
    // A barrier's near face 20 m ahead of the sensor, in the car's lane.
    let lidar_x = LidarConfig::hdl32e().vehicle_from_lidar.translation.x;
    let start_x = SimConfig::default().start_s;
    let face = 20.0;
    let depth = 1.0;
    let barrier = RoadsideObject {
        kind: ObjectKind::Barrier,
        s: start_x + lidar_x + face + depth / 2.0,
        offset: CrossSection::default().forward_lane_center(1),
        length: Some(depth),
        width: Some(3.0),
        height: Some(3.0),
    };
    let sim = Sim::new(straight_road(100.0, vec![barrier]), SimConfig::default()).unwrap();
    let start = sim.snapshot();
    let expected_x = (start.world_from_vehicle.inverse()
        * nalgebra::Point3::new(start_x + lidar_x + face, 0.0, 0.0))
    .x;
    assert!((start.world_from_vehicle.translation.x - start_x).abs() < 0.05);
    let mut exact = Lidar::new(
        LidarConfig {
            range_noise_std: 0.0,
            ..LidarConfig::hdl32e()
        },
        1,
    );
    let mut noisy = Lidar::new(LidarConfig::hdl32e(), 1);
    let on_face = |points: &[lidar::LidarPoint]| -> Vec<f64> {
        points
            .iter()
            .filter(|p| p.intensity == 0.8)
            .map(|p| f64::from(p.point_in_vehicle.x))
            .collect()
    };
    let exact_x = on_face(&exact.scan(&sim));
    assert!(exact_x.len() > 10, "{} points on the box", exact_x.len());
    // The face is vertical: every ray that meets it reports its distance.
    for x in &exact_x {
        assert!((x - expected_x).abs() < 0.005, "{x} vs {expected_x}");
    }
    let mut noisy_x = on_face(&noisy.scan(&sim));
    noisy_x.sort_by(f64::total_cmp);
    let median = noisy_x[noisy_x.len() / 2];
    assert!(
        (median - expected_x).abs() < 0.02,
        "median {median} vs {expected_x}"
    );
    assert_eq!(exact.config().rays(), 6400);
}

#[test]
fn lane_paint_is_bright_and_asphalt_dark() {
    let sim = Sim::new(straight_road(200.0, vec![]), SimConfig::default()).unwrap();
    let points = Lidar::new(LidarConfig::hdl32e(), 2).scan(&sim);
    // Returns from the carriageway (world y within ±7 m).
    let y = sim.snapshot().position.y;
    let ground: Vec<_> = points
        .iter()
        .filter(|p| p.point_in_vehicle.z.abs() < 0.05)
        .filter(|p| (f64::from(p.point_in_vehicle.y) + y).abs() < 6.8)
        .collect();
    assert!(
        ground.iter().any(|p| p.intensity > 0.8),
        "some returns from paint"
    );
    let dark = ground.iter().filter(|p| p.intensity < 0.2).count();
    assert!(
        dark * 2 > ground.len(),
        "mostly asphalt: {dark} of {}",
        ground.len()
    );
}

#[test]
fn the_bev_marks_road_ground_and_curbs_and_objects_non_ground() {
    let tree = RoadsideObject {
        kind: ObjectKind::Building,
        s: 12.0,
        offset: 10.0,
        length: Some(3.0),
        width: Some(3.0),
        height: Some(4.0),
    };
    let sim = Sim::new(straight_road(200.0, vec![tree]), SimConfig::default()).unwrap();
    let points = Lidar::new(LidarConfig::hdl32e(), 3).scan(&sim);
    let config = BevConfig::default();
    assert_eq!(config.cells(), 256);
    let mut bev = Bev::empty();
    BevRasterizer::new(config).rasterize(&points, &mut bev);
    let vehicle_y = sim.snapshot().position.y;
    let count = |channel: &[u8], x0: f64, x1: f64, y0: f64, y1: f64| {
        let mut n = 0;
        let mut x = x0;
        while x < x1 {
            let mut y = y0;
            while y < y1 {
                if let Some((row, col)) = config.cell(x, y - vehicle_y) {
                    n += usize::from(channel[row * config.cells() + col]);
                }
                y += config.resolution_m;
            }
            x += config.resolution_m;
        }
        n
    };
    let start_x = sim.snapshot().position.x;
    let ahead = |x: f64| x - start_x;
    // The carriageway (world y from -7 to 7) ahead: ground, hardly any non-ground.
    let road_ground = count(&bev.ground, ahead(4.0), ahead(14.0), -6.5, 6.5);
    let road_other = count(&bev.non_ground, ahead(4.0), ahead(14.0), -6.5, 6.5);
    assert!(
        road_ground > 100 && road_other * 50 < road_ground,
        "{road_ground} / {road_other}"
    );
    // Both curbs (world y = ±7) show non-ground cells along them (the far
    // one, 12 m to the left, is hit by few rings).
    for curb in [-7.0f64, 7.0] {
        let (lo, hi) = (curb - 0.3 * curb.signum(), curb + 1.0 * curb.signum());
        let n = count(
            &bev.non_ground,
            ahead(-12.0),
            ahead(14.0),
            lo.min(hi),
            lo.max(hi),
        );
        assert!(n > 10, "curb at {curb}: {n} non-ground cells");
    }
    // The building (world x 10.5..13.5, y 8.5..11.5) is non-ground.
    let object = count(&bev.non_ground, 10.5, 13.5, 8.5, 11.5);
    assert!(object > 5, "{object}");
    assert!(ahead(0.0).abs() < 0.1);
}

#[test]
fn a_network_built_in_code_is_checked_like_a_file() {
    let empty = RoadNetwork {
        name: "empty".to_owned(),
        roads: vec![],
    };
    let error = Sim::new(empty, SimConfig::default()).unwrap_err();
    assert_eq!(
        error.to_string(),
        "roads: is empty; a network needs at least one road"
    );
}
