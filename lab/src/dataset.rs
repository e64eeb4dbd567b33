//! The predictor's dataset (§III-C, issue "The learned intent predictor"):
//! simulated operators drive generated roads in DC, and every `stride`-th
//! command's predictor input becomes a window with the BEV and the car's
//! true positions over the next 2 s in the anchor frame.
//!
//! - **Operators** are drawn per road, each parameter uniformly between the
//!   smallest and largest value the cohort file gives it, so they are like
//!   the nine but are not the nine (who stay unseen for evaluation). For
//!   that evaluation, [`Drivers::Cohort`] has the cohort's own participants
//!   drive the test roads, and only those.
//! - **Roads** alternate loops and forks of the `road` generator, road `r`
//!   from seed `seed + r`; one lap each, so the 3:1:1 split is by road
//!   ([`split_of`]).
//! - **Delay**: a share of the laps is driven under a constant round trip
//!   (200–800 ms), in DC or in PTGC with CTRA, the rest without, as the
//!   paper's volunteers drove.
//! - The BEV is the scan when the command reached the car, as PTGC sees it.

use std::time::Duration;

use predictor::features::{self, FUTURE_STEPS};
use predictor::train::Windows;
use protocol::ControlMode;
use rand::rngs::StdRng;
use rand::{RngExt as _, SeedableRng};
use road::generate::{self, Kind};
use station_core::cohort::{Cohort, Participant};

use crate::batch::par_map;
use crate::{Captured, LabError, RunConfig, run_capturing};

/// Which part of the data a road belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// Three roads in five.
    Train,
    /// One in five.
    Validation,
    /// One in five.
    Test,
}

/// The split of road `r`: 3:1:1 by road.
pub fn split_of(road: u32) -> Split {
    match road % 5 {
        3 => Split::Validation,
        4 => Split::Test,
        _ => Split::Train,
    }
}

/// Who drives the dataset's laps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Drivers {
    /// Operators drawn from the cohort's parameter ranges, one per road.
    Sampled,
    /// The cohort's own participants, road `r` by participant `r mod n`,
    /// on the test roads only (the training never saw them, nor the roads).
    Cohort,
}

/// How to make a dataset.
#[derive(Debug, Clone)]
pub struct DatasetConfig {
    /// Roads (one lap each).
    pub roads: u32,
    /// Seeds the roads, operators, delays and noise.
    pub seed: u64,
    /// The share of laps driven under delay.
    pub delayed_share: f64,
    /// How the delayed laps are driven (DC, or PTGC with CTRA).
    pub delayed_in: ControlMode,
    /// One window every this many commands (20 Hz).
    pub stride: usize,
    /// Whose parameter ranges the operators are drawn from.
    pub cohort: Cohort,
    /// Who drives.
    pub drivers: Drivers,
    /// Cells along each side of the windows' BEVs (a divisor of the
    /// LiDAR's 256).
    pub bev_cells: usize,
    /// Threads.
    pub threads: usize,
}

/// One lap of the dataset: road, operator, delay.
#[derive(Debug, Clone)]
pub struct Lap {
    /// The road's number.
    pub road: u32,
    /// Who drives.
    pub operator: Participant,
    /// The round trip.
    pub round_trip: Duration,
    /// Seeds the lap.
    pub seed: u64,
}

/// An operator with each parameter drawn between the cohort's extremes.
pub fn sample_operator(cohort: &Cohort, name: String, rng: &mut StdRng) -> Participant {
    let mut p = cohort.participants[0].clone();
    p.name = name;
    // `field_mut` is the one accessor by name; the cohort's copy lends it.
    let mut cohort = cohort.participants.clone();
    for field in Participant::FIELD_NAMES {
        let values = cohort
            .iter_mut()
            .filter_map(|q| q.field_mut(field).map(|v| *v));
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        if let Some(v) = p.field_mut(field) {
            *v = if hi > lo {
                rng.random_range(lo..=hi)
            } else {
                lo
            };
        }
    }
    p
}

/// The laps of `config`, reproducibly from its seed.
pub fn laps(config: &DatasetConfig) -> Vec<Lap> {
    let mut rng = StdRng::seed_from_u64(config.seed);
    let mut laps = Vec::new();
    for road in 0..config.roads {
        let delayed = rng.random_bool(config.delayed_share.clamp(0.0, 1.0));
        let round_trip = if delayed {
            Duration::from_millis(200 * rng.random_range(1..=4u64))
        } else {
            Duration::ZERO
        };
        let sampled = sample_operator(&config.cohort, format!("D{road}"), &mut rng);
        let operator = match config.drivers {
            Drivers::Sampled => sampled,
            Drivers::Cohort if split_of(road) == Split::Test => {
                let cohort = &config.cohort.participants;
                cohort[road as usize % cohort.len()].clone()
            }
            Drivers::Cohort => continue,
        };
        laps.push(Lap {
            road,
            operator,
            round_trip,
            seed: config.seed.wrapping_add(u64::from(road)),
        });
    }
    laps
}

/// The road network of a lap.
pub fn network(seed: u64, road: u32) -> road::RoadNetwork {
    let kind = if road.is_multiple_of(2) {
        Kind::Loop
    } else {
        Kind::Fork
    };
    generate::network(kind, seed.wrapping_add(u64::from(road)))
}

/// Drives one lap and cuts it into windows.
pub fn lap_windows(config: &DatasetConfig, lap: &Lap) -> Result<Windows, LabError> {
    let framework = if lap.round_trip.is_zero() {
        ControlMode::Dc
    } else {
        config.delayed_in
    };
    let mut run = RunConfig::paper(framework, lap.round_trip, lap.operator.clone());
    run.network = network(config.seed, lap.road);
    run.seed = lap.seed;
    run.time_limit = 200.0;
    let (_, captured) = run_capturing(&run, config.bev_cells)?;
    Ok(windows(&captured, lap.road, config))
}

/// Every `config.stride`-th captured input with 2 s of future after its
/// anchor.
fn windows(captured: &Captured, road: u32, config: &DatasetConfig) -> Windows {
    let mut out = Windows::with_bev_cells(config.bev_cells);
    let step_ns = (features::STEP_S * 1e9).round() as u64;
    let at = |stamp: u64| {
        captured
            .states
            .binary_search_by_key(&stamp, |(s, _)| *s)
            .ok()
            .map(|i| captured.states[i].1)
    };
    for (input, bev) in captured.inputs.iter().step_by(config.stride.max(1)) {
        let anchor = input.anchor.stamp.as_nanos();
        // Skip the first seconds, whose history holds the oldest state.
        if anchor < 3_000_000_000 {
            continue;
        }
        let future: Option<Vec<f32>> = (1..=FUTURE_STEPS as u64)
            .map(|k| {
                at(anchor + k * step_ns).map(|s| {
                    let p = s.in_frame_of(&input.anchor.world);
                    [p.x as f32, p.y as f32]
                })
            })
            .collect::<Option<Vec<_>>>()
            .map(|v| v.concat());
        let (Some(future), Ok(history)) = (future, features::history(input)) else {
            continue;
        };
        out.push(&history, bev, &future, road);
    }
    out
}

/// All the laps' windows, in road order; `done` after each lap.
pub fn generate(config: &DatasetConfig, done: &(dyn Fn() + Sync)) -> Result<Windows, LabError> {
    let laps = laps(config);
    let parts = par_map(&laps, config.threads, &|lap| lap_windows(config, lap), done)?;
    let mut all = Windows::with_bev_cells(config.bev_cells);
    for part in parts {
        all.extend(&part?)
            .map_err(|e| LabError::Config(e.to_string()))?;
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(drivers: Drivers) -> DatasetConfig {
        DatasetConfig {
            roads: 20,
            seed: 7,
            delayed_share: 0.25,
            delayed_in: ControlMode::Dc,
            stride: 2,
            cohort: Cohort::default_cohort(),
            drivers,
            bev_cells: features::BEV_CELLS,
            threads: 1,
        }
    }

    #[test]
    fn the_cohort_drives_only_the_test_roads_and_sampled_operators_all_of_them() {
        let cohort = Cohort::default_cohort();
        let sampled = laps(&config(Drivers::Sampled));
        assert_eq!(sampled.len(), 20);
        assert!(sampled.iter().all(|lap| {
            !cohort
                .participants
                .iter()
                .any(|p| p.name == lap.operator.name)
        }));
        let own = laps(&config(Drivers::Cohort));
        let roads: Vec<u32> = own.iter().map(|lap| lap.road).collect();
        assert_eq!(roads, [4, 9, 14, 19]);
        for lap in &own {
            let expected = &cohort.participants[lap.road as usize % cohort.participants.len()];
            assert_eq!(lap.operator.name, expected.name);
            // The same road draws the same delay whoever drives it.
            let twin = &sampled[lap.road as usize];
            assert_eq!((lap.round_trip, lap.seed), (twin.round_trip, twin.seed));
        }
    }
}
