//! Inference at batch 1 with the shipped weights, as PTGC plans at every
//! command (target: 5 ms on one core). Run on one core with
//! `RAYON_NUM_THREADS=1 cargo bench -p predictor --bench infer` (candle's
//! matrix products otherwise use every core).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench code: failed setup should panic"
)]

use predictor::features::{HISTORY_STEPS, STEP_S};
use predictor::{Kind, Learned};
use vehicle_control::PlanarState;
use vehicle_control::bev::Bev;
use vehicle_control::history::StateSample;
use vehicle_control::history::{CommandInput, HistorySample, PredictorInput};
use vehicle_control::predictor::{Horizon, Predictor};

fn main() {
    divan::main();
}

fn input() -> PredictorInput {
    let samples = (0..HISTORY_STEPS)
        .map(|k| {
            let t = -STEP_S * (HISTORY_STEPS - 1 - k) as f64;
            HistorySample {
                t,
                state: PlanarState {
                    x: 8.0 * t,
                    y: 0.0,
                    yaw: 0.0,
                    speed: 8.0,
                },
                command: Some(CommandInput {
                    steering: 0.1,
                    throttle: 0.2,
                    brake: 0.0,
                    reverse: false,
                }),
            }
        })
        .collect();
    PredictorInput {
        anchor: StateSample {
            stamp: protocol::VehicleStamp::from_nanos(9_000_000_000),
            world: PlanarState {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
                speed: 8.0,
            },
        },
        samples,
    }
}

fn bev() -> Bev {
    let size = 256;
    let ground: Vec<u8> = (0..size * size)
        .map(|i| u8::from(i % size > 90 && i % size < 160))
        .collect();
    let non_ground: Vec<u8> = (0..size * size).map(|i| u8::from(i % 977 == 0)).collect();
    Bev {
        size,
        ground,
        non_ground,
    }
}

#[divan::bench(args = [Kind::M, Kind::C, Kind::Mc])]
fn predict(bencher: divan::Bencher, kind: Kind) {
    let mut model = Learned::load(&predictor::shipped(kind)).unwrap();
    let (input, bev, horizon) = (input(), bev(), Horizon::default());
    bencher.bench_local(|| model.predict(&input, Some(&bev), &horizon).unwrap());
}
