//! Costs of the control cores per command: the aligner (accept a command,
//! build the 21-sample predictor input from a 10 s history at 100 Hz), the
//! CTRA prediction (21 points) and one Stanley step.
//!
//! `cargo bench -p vehicle-control --bench control`

#![allow(
    clippy::unwrap_used,
    reason = "bench set-up: a panic is the failure report"
)]

use std::time::Duration;

use divan::{Bencher, black_box};
use protocol::{Command, Echo, Id, StationStamp, VehicleStamp};
use vehicle_control::PlanarState;
use vehicle_control::aligner::{Aligner, AlignerConfig};
use vehicle_control::history::StateSample;
use vehicle_control::predictor::{Ctra, Horizon, Predictor};
use vehicle_control::stanley::{Stanley, StanleyConfig};
use vehicle_control::vehicle::VehicleParams;

fn main() {
    divan::main();
}

const MS: u64 = 1_000_000;

/// 10 s of a 17 m circle at 8 m/s, sampled at 100 Hz.
fn history() -> Aligner {
    let mut aligner = Aligner::new(AlignerConfig::default());
    for i in 0..=1000u64 {
        let t = i as f64 * 0.01;
        let a = 8.0 / 17.0 * t;
        aligner
            .record_state(StateSample {
                stamp: VehicleStamp::from_nanos(i * 10 * MS),
                world: PlanarState {
                    x: 17.0 * a.sin(),
                    y: 17.0 * (1.0 - a.cos()),
                    yaw: a,
                    speed: 8.0,
                },
            })
            .unwrap();
    }
    aligner
}

fn command(seq: u64) -> Command {
    Command {
        station_id: Id::new("station").unwrap(),
        seq,
        station_stamp: StationStamp::from_nanos(seq),
        steering: 0.1,
        throttle: 0.2,
        brake: 0.0,
        echo: Some(Echo {
            vehicle_stamp: VehicleStamp::from_nanos(9_500 * MS),
            held: Duration::from_millis(20),
        }),
        e_stop: false,
        deadman: true,
        lease: None,
    }
}

#[divan::bench]
fn align_command_and_build_predictor_input(bencher: Bencher) {
    let mut aligner = history();
    let mut seq = 0;
    bencher.bench_local(|| {
        seq += 1;
        let aligned = aligner
            .on_command(
                black_box(&command(seq)),
                VehicleStamp::from_nanos(10_000 * MS),
            )
            .unwrap();
        aligner.predictor_input(&aligned)
    });
}

#[divan::bench]
fn ctra_predict_2_s_at_10_hz(bencher: Bencher) {
    let mut aligner = history();
    let aligned = aligner
        .on_command(&command(1), VehicleStamp::from_nanos(10_000 * MS))
        .unwrap();
    let input = aligner.predictor_input(&aligned);
    let horizon = Horizon::default();
    let mut ctra = Ctra::default();
    bencher.bench_local(|| ctra.predict(black_box(&input), None, &horizon).unwrap());
}

#[divan::bench]
fn stanley_step(bencher: Bencher) {
    let mut aligner = history();
    let aligned = aligner
        .on_command(&command(1), VehicleStamp::from_nanos(10_000 * MS))
        .unwrap();
    let input = aligner.predictor_input(&aligned);
    let trajectory = Ctra::default()
        .predict(&input, None, &Horizon::default())
        .unwrap()
        .remove(0);
    let now = aligner
        .newest_state()
        .unwrap()
        .world
        .in_frame_of(&aligned.anchor.world);
    let mut stanley = Stanley::new(StanleyConfig::for_vehicle(&VehicleParams::default())).unwrap();
    bencher.bench_local(|| {
        stanley
            .track(
                black_box(&trajectory),
                aligned.delay,
                black_box(&now),
                0.0,
                &aligned.input,
                0.005,
            )
            .unwrap()
    });
}
