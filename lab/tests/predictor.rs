//! The shipped MC model against CTRA on windows made here from a seed: roads
//! the generator never gave the training data (another seed) driven by
//! three of the default nine, whom the training data never saw.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: failed setup should panic"
)]

use std::time::Duration;

use predictor::train::{Windows, predict_all};
use predictor::{Kind, Learned};
use protocol::ControlMode;
use ptgc_lab::dataset::{DatasetConfig, Drivers, Lap, lap_windows};
use ptgc_lab::predict_cli::{ctra_predictions, errors};
use station_core::cohort::Cohort;

#[test]
fn shipped_mc_beats_ctra_at_one_second_on_unseen_roads_and_operators() {
    let cohort = Cohort::default_cohort();
    let config = DatasetConfig {
        roads: 3,
        seed: 90_000,
        delayed_share: 0.0,
        delayed_in: ControlMode::Dc,
        stride: 4,
        cohort: cohort.clone(),
        drivers: Drivers::Sampled,
        bev_cells: predictor::features::BEV_CELLS,
        threads: 1,
    };
    let mut windows = Windows::default();
    for (road, name, delay_ms) in [(0, "P2", 0), (1, "P5", 400), (2, "P8", 0)] {
        let lap = Lap {
            road,
            operator: cohort.participant(name).unwrap().clone(),
            round_trip: Duration::from_millis(delay_ms),
            seed: 90_000 + u64::from(road),
        };
        windows
            .extend(&lap_windows(&config, &lap).unwrap())
            .unwrap();
    }
    assert!(windows.len() > 300, "{} windows", windows.len());
    let mc = Learned::load(&predictor::shipped(Kind::Mc)).unwrap();
    let ours = errors("MC", &windows, &predict_all(mc.model(), &windows).unwrap());
    let ctra = errors("CTRA", &windows, &ctra_predictions(&windows));
    let (ade_mc, ade_ctra) = (ours.table1[1].0, ctra.table1[1].0);
    eprintln!(
        "{} windows: 1 s ADE MC {ade_mc:.3} m, CTRA {ade_ctra:.3} m; 2 s ADE MC {:.3}, CTRA {:.3}",
        windows.len(),
        ours.table1[2].0,
        ctra.table1[2].0
    );
    assert!(ade_mc < ade_ctra, "MC {ade_mc:.3} m, CTRA {ade_ctra:.3} m");
}
