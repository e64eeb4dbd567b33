//! The whole loop lock-stepped: delay measurement, and how the simulated
//! operator's driving degrades with delay.

#![allow(clippy::unwrap_used, clippy::expect_used, reason = "tests")]

use std::time::Duration;

use netem_core::delay::DelaySpec;
use netem_core::delay::radio::RadioSpec;
use protocol::ControlMode;
use ptgc_lab::table::{TableConfig, TableRun, run_table};
use ptgc_lab::{PredictorSpec, RunConfig, run};
use road::RoadNetwork;
use station_core::cohort::Cohort;

fn constant(ms: u64) -> DelaySpec {
    DelaySpec::Constant {
        delay: Duration::from_millis(ms),
    }
}

#[test]
fn the_measured_loop_delay_is_the_injected_round_trip_within_one_control_period() {
    let radio = DelaySpec::Radio(RadioSpec::paper_one_way());
    let cases = [
        (
            "constant 200 + 200 ms",
            constant(200),
            constant(200),
            7,
            false,
        ),
        (
            "constant 100 up, 300 ms down",
            constant(100),
            constant(300),
            86_400,
            false,
        ),
        ("radio each way", radio.clone(), radio, 3_600, true),
    ];
    let participant = Cohort::default_cohort().participants[0].clone();
    for (name, uplink, downlink, offset_s, variable) in cases {
        let config = RunConfig {
            uplink,
            downlink,
            station_clock_offset: Duration::from_secs(offset_s),
            time_limit: 30.0,
            ..RunConfig::paper(ControlMode::Ptgc, Duration::ZERO, participant.clone())
        };
        let result = run(&config).unwrap();
        assert!(result.delays.len() > 500, "{name}: {}", result.delays.len());
        assert_eq!(result.rejected, 0, "{name}: every command is accepted");
        // The station holds a state until its next tick and says how long
        // in the echo; the lock-step delivers on physics steps (5 ms) at
        // each end. Under a constant delay states arrive every 50 ms, so
        // the hold is at most one control period; under a variable one the
        // newest state can be older (states arrive in order, in bunches).
        let period = Duration::from_millis(50);
        let steps = Duration::from_millis(10);
        let mut worst = Duration::ZERO;
        let (mut lo, mut hi) = (Duration::MAX, Duration::ZERO);
        for d in &result.delays {
            let accounted = d.injected + d.held;
            assert!(
                d.measured >= accounted && d.measured - accounted <= steps,
                "{name}: measured {:?}, injected {:?}, held {:?}",
                d.measured,
                d.injected,
                d.held
            );
            if !variable {
                assert!(d.measured - d.injected <= period, "{name}: {d:?}");
            }
            worst = worst.max(d.measured - d.injected);
            lo = lo.min(d.injected);
            hi = hi.max(d.injected);
        }
        println!(
            "{name}, station clock {offset_s} s ahead: {} commands, injected {lo:?} ..= {hi:?}, measured − injected at most {worst:?}",
            result.delays.len()
        );
    }
}

fn runs(levels_ms: Vec<u64>, mode: ControlMode) -> Vec<TableRun> {
    let config = TableConfig {
        cohort: Cohort::default_cohort(),
        levels_ms,
        repetitions: 1,
        network: RoadNetwork::paper_test_road(),
        threads: std::thread::available_parallelism().map_or(2, |n| n.get()),
        predictor: PredictorSpec::Ctra,
        modes: vec![mode],
    };
    run_table(&config).unwrap()
}

/// The cohort's median of `f` at `level_ms`.
fn median(runs: &[TableRun], level_ms: u64, f: impl Fn(&TableRun) -> f64) -> f64 {
    let mut values: Vec<f64> = runs
        .iter()
        .filter(|r| r.level_ms == level_ms)
        .map(f)
        .collect();
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

#[test]
fn in_dc_the_calibrated_cohort_degrades_gradually_and_stays_valid_up_to_1000_ms() {
    // The issue the calibration answers: the paper's people all drove
    // valid DC laps up to 1000 ms, each level a little worse than the last.
    let levels = vec![0, 200, 400, 600, 800, 1000];
    let dc = runs(levels.clone(), ControlMode::Dc);
    let tct = |r: &TableRun| r.result.metrics.tct;
    let d2c = |r: &TableRun| r.result.metrics.d2c;
    let tcts: Vec<f64> = levels.iter().map(|&l| median(&dc, l, tct)).collect();
    let d2cs: Vec<f64> = levels.iter().map(|&l| median(&dc, l, d2c)).collect();
    let valid: Vec<usize> = levels
        .iter()
        .map(|&l| {
            dc.iter()
                .filter(|r| r.level_ms == l && r.result.metrics.is_valid())
                .count()
        })
        .collect();
    println!(
        "DC, cohort medians by delay {levels:?}: TCT {tcts:.1?} s, D2C {d2cs:.0?} m², valid {valid:?} of 9"
    );
    for i in 2..levels.len() {
        assert!(tcts[i] > tcts[i - 1], "TCT {tcts:?}");
    }
    assert!(d2cs[5] > d2cs[3] && d2cs[3] > d2cs[0], "D2C {d2cs:?}");
    // At least 85 % valid at every level: 8 of 9.
    assert!(valid.iter().all(|&n| n >= 8), "valid {valid:?}");
}
