//! Costs of the simulated world on the paper's test road:
//! one LiDAR frame (6400 rays), one BEV rasterisation, the vehicle's
//! collision check on a frame (the ground fitted, the footprint swept along
//! two paths as long as the stopping distance at 15 m/s, on the road with a
//! car parked in the lane),
//! and physics + LiDAR against real time.
//!
//! `cargo bench -p vehicle-sim --bench sim`

#![allow(
    clippy::unwrap_used,
    reason = "bench set-up: a panic is the failure report"
)]

use divan::{Bencher, black_box};
use road::RoadNetwork;
use vehicle_control::bev::{Bev, BevConfig};
use vehicle_control::collision::{CollisionConfig, Direction, EmergencyBrake, arc};
use vehicle_control::vehicle::Controls;
use vehicle_sim::bev::BevRasterizer;
use vehicle_sim::lidar::{Lidar, LidarConfig};
use vehicle_sim::{Sim, SimConfig};

fn main() {
    divan::main();
}

fn sim() -> Sim {
    let mut sim = Sim::new(RoadNetwork::paper_test_road(), SimConfig::default()).unwrap();
    sim.run_for(
        3.0,
        Controls {
            throttle: 0.4,
            ..Controls::default()
        },
    );
    sim
}

#[divan::bench]
fn lidar_frame_6400_rays(bencher: Bencher) {
    let sim = sim();
    let mut lidar = Lidar::new(LidarConfig::hdl32e(), 1);
    bencher.bench_local(|| lidar.scan(black_box(&sim)));
}

#[divan::bench]
fn bev_256x256(bencher: Bencher) {
    let sim = sim();
    let points = Lidar::new(LidarConfig::hdl32e(), 1).scan(&sim);
    let mut rasterizer = BevRasterizer::new(BevConfig::default());
    let mut bev = Bev::empty();
    bencher.bench_local(|| rasterizer.rasterize(black_box(&points), &mut bev));
}

#[divan::bench]
fn collision_check_one_frame(bencher: Bencher) {
    let config = SimConfig::default();
    let mut sim = Sim::new(RoadNetwork::obstacles_in_lane(), config).unwrap();
    // 150 m along the lane: the parked car 26 m ahead, the barrier beside it.
    sim.run_for(
        20.0,
        Controls {
            throttle: 0.3,
            ..Controls::default()
        },
    );
    let points: Vec<_> = Lidar::new(LidarConfig::hdl32e(), 1)
        .scan(&sim)
        .iter()
        .map(|p| p.point_in_vehicle)
        .collect();
    let collision = CollisionConfig::for_vehicle(&config.vehicle);
    // PTGC's two paths: the steering's arc and the plan's.
    let length = collision.stopping_distance(15.0);
    let paths = [
        arc(0.01, length, collision.step_m),
        arc(0.0, length, collision.step_m),
    ];
    let mut aeb = EmergencyBrake::new(collision);
    let now = protocol::VehicleStamp::from_nanos(1);
    bencher.bench_local(|| {
        aeb.check(
            now,
            15.0,
            Direction::Forward,
            black_box(&paths),
            points.iter().copied(),
        )
    });
}

/// Ten simulated seconds at 200 Hz physics with a 20 Hz LiDAR: real time is
/// 10 s, so a run of 200 ms is 50× faster than real time.
#[divan::bench(sample_count = 10)]
fn ten_seconds_physics_and_lidar(bencher: Bencher) {
    bencher
        .with_inputs(|| (sim(), Lidar::new(LidarConfig::hdl32e(), 1)))
        .bench_local_values(|(mut sim, mut lidar)| {
            let controls = Controls {
                steering: 0.05,
                throttle: 0.3,
                brake: 0.0,
                reverse: false,
            };
            for _ in 0..200 {
                sim.run_for(0.05, controls);
                black_box(lidar.scan(&sim));
            }
        });
}
