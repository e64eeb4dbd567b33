//! Costs of the simulated world on the paper's test road:
//! one LiDAR frame (6400 rays), one BEV rasterisation, and physics + LiDAR
//! against real time.
//!
//! `cargo bench -p vehicle-sim --bench sim`

#![allow(
    clippy::unwrap_used,
    reason = "bench set-up: a panic is the failure report"
)]

use divan::{Bencher, black_box};
use road::RoadNetwork;
use vehicle_control::bev::{Bev, BevConfig};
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
            };
            for _ in 0..200 {
                sim.run_for(0.05, controls);
                black_box(lidar.scan(&sim));
            }
        });
}
