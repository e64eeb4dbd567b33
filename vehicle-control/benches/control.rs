//! Costs of the control cores per command: the aligner (accept a command,
//! build the 21-sample predictor input from a 10 s history at 100 Hz), the
//! CTRA prediction (21 points), one Stanley step, one command through the
//! envelope and one plan through the validator. (The collision check on a
//! LiDAR scan is benched in `vehicle-sim`, where the scans are.)
//!
//! `cargo bench -p vehicle-control --bench control`

#![allow(
    clippy::unwrap_used,
    reason = "bench set-up: a panic is the failure report"
)]

use std::time::Duration;

use divan::{Bencher, black_box};
use protocol::{Command, Echo, Id, StationStamp, Trajectory, VehicleStamp};
use vehicle_control::PlanarState;
use vehicle_control::aligner::{AlignedCommand, Aligner, AlignerConfig};
use vehicle_control::envelope::{Envelope, EnvelopeConfig};
use vehicle_control::history::StateSample;
use vehicle_control::plan_check::{self, PlanLimits};
use vehicle_control::predictor::{Ctra, Horizon, Predictor};
use vehicle_control::stanley::{Stanley, StanleyConfig};
use vehicle_control::vehicle::{Controls, VehicleParams};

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
        reverse: false,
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

/// The history, the first command aligned on it, and CTRA's plan for it.
fn planned() -> (Aligner, AlignedCommand, Trajectory) {
    let mut aligner = history();
    let aligned = aligner
        .on_command(&command(1), VehicleStamp::from_nanos(10_000 * MS))
        .unwrap();
    let input = aligner.predictor_input(&aligned);
    let trajectory = Ctra::default()
        .predict(&input, None, &Horizon::default())
        .unwrap()
        .remove(0);
    (aligner, aligned, trajectory)
}

#[divan::bench]
fn stanley_step(bencher: Bencher) {
    let (aligner, aligned, trajectory) = planned();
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

#[divan::bench]
fn envelope_one_command(bencher: Bencher) {
    let params = VehicleParams::default();
    let mut envelope = Envelope::new(EnvelopeConfig::for_vehicle(&params), Controls::default());
    let mut k = 0u32;
    bencher.bench_local(|| {
        // A weaving command at 13 m/s: every limit has work.
        k += 1;
        let wanted = Controls {
            steering: (f64::from(k) * 0.1).sin(),
            throttle: 0.5,
            brake: 0.0,
            reverse: false,
        };
        envelope.apply(black_box(wanted), 13.0, 0.005)
    });
}

#[divan::bench]
fn plan_validator_one_plan(bencher: Bencher) {
    let (_, aligned, trajectory) = planned();
    let limits = PlanLimits::default();
    let preview = aligned.anchor.world;
    bencher.bench_local(|| {
        plan_check::check(
            &limits,
            black_box(&preview),
            Some(&preview),
            black_box(&trajectory.points),
            8.0,
            5.0,
        )
    });
}
