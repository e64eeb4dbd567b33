//! One lap of the paper's test road lock-stepped (no camera, no LiDAR):
//! the car, both cores, the simulated operator and the delay lines.

use std::time::Duration;

use protocol::ControlMode;
use ptgc_lab::{RunConfig, run};
use station_core::cohort::Cohort;

fn main() {
    divan::main();
}

#[divan::bench(args = [ControlMode::Dc, ControlMode::Ptgc], sample_count = 5, sample_size = 1)]
fn lap_at_400_ms(mode: ControlMode) {
    let participant = Cohort::default_cohort().participants[0].clone();
    let config = RunConfig::paper(mode, Duration::from_millis(400), participant);
    let result = run(&config).unwrap_or_else(|e| panic!("{e}"));
    divan::black_box(result);
}
