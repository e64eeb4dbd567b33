//! The statistics of the user study (`ptgc_lab::stats`) against
//! independent implementations, on the `runs.csv` of a seeded synthetic
//! study and of a small lock-step study: pandas for the per-participant means of the valid runs and the
//! dropped participants, statsmodels' `AnovaRM` for the two-way and
//! one-way repeated-measures ANOVAs, and `scipy.stats.ttest_rel` for the
//! paired comparisons (`tests/python/anova_check.py`).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test: a panic is the failure report"
)]

use protocol::ControlMode;
use ptgc_lab::stats::{Analysis, RunRow, TaskDelay, read_runs, write_runs};
use ptgc_lab::study::{Arm, StudyConfig, StudyRun, run_study};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use road::RoadNetwork;
use serde_json::Value;
use station_core::cohort::Cohort;

/// Every number agrees to this, relative to the value: a P of 1e-17 must
/// match to 1e-23, not merely be below 1e-6 too. (They agree to ~1e-13.)
const TOLERANCE: f64 = 1e-6;

const PARTICIPANTS: usize = 9;
const DELAYS_MS: [u64; 5] = [200, 400, 600, 800, 1000];
const REPETITIONS: u32 = 3;

/// One metric in the random-effects model: a participant's run is
/// `base + offset_p + gain_p · cost(control) · delay + noise`.
struct Model {
    base: f64,
    /// Standard deviation of the participants' offsets.
    participant_sd: f64,
    /// Cost of a second of delay in DC and in PTGC.
    dc_per_s: f64,
    ptgc_per_s: f64,
    /// Standard deviation of the participants' gains about 1.
    gain_sd: f64,
    /// Standard deviation of a run about the participant's mean.
    noise_sd: f64,
}

/// TCT (s), D2C (m²), SE (°), roughly of the paper's magnitudes.
const MODELS: [Model; 3] = [
    Model {
        base: 95.0,
        participant_sd: 8.0,
        dc_per_s: 40.0,
        ptgc_per_s: 22.0,
        gain_sd: 0.3,
        noise_sd: 6.0,
    },
    Model {
        base: 250.0,
        participant_sd: 40.0,
        dc_per_s: 600.0,
        ptgc_per_s: 380.0,
        gain_sd: 0.4,
        noise_sd: 90.0,
    },
    Model {
        base: 6.0,
        participant_sd: 1.0,
        dc_per_s: 4.0,
        ptgc_per_s: 3.0,
        gain_sd: 0.4,
        noise_sd: 1.2,
    },
];

/// The tasks: the study's eleven (DC at 0 ms; DC and PTGC with CTRA at
/// each delay), then three the analysis must leave out (the radio link,
/// another predictor).
fn tasks() -> Vec<(ControlMode, Option<&'static str>, TaskDelay)> {
    let mut tasks = vec![(ControlMode::Dc, None, TaskDelay::Constant(0))];
    for d in DELAYS_MS {
        tasks.push((ControlMode::Dc, None, TaskDelay::Constant(d)));
        tasks.push((ControlMode::Ptgc, Some("ctra"), TaskDelay::Constant(d)));
    }
    tasks.push((ControlMode::Dc, None, TaskDelay::Named("radio".into())));
    tasks.push((
        ControlMode::Ptgc,
        Some("ctra"),
        TaskDelay::Named("radio".into()),
    ));
    tasks.push((ControlMode::Ptgc, Some("mc"), TaskDelay::Constant(600)));
    tasks
}

/// The runs of the synthetic study. P9 was too slow in every run of DC
/// at 1000 ms, so the analysis drops P9; other runs are invalid at
/// random, only in repetitions 2 and 3 (so nobody else loses a task), half
/// of them unfinished (NaN) and half with wild values, which would show in
/// any mean that took them in.
fn study(seed: u64) -> Vec<RunRow> {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = |rng: &mut StdRng| -> f64 { StandardNormal.sample(rng) };
    let mut rows = Vec::new();
    for p in 0..PARTICIPANTS {
        let offsets: Vec<f64> = MODELS
            .iter()
            .map(|m| m.participant_sd * normal(&mut rng))
            .collect();
        let gains: Vec<f64> = MODELS
            .iter()
            .map(|m| 1.0 + m.gain_sd * normal(&mut rng))
            .collect();
        for (control, predictor, delay) in tasks() {
            let seconds = match delay {
                TaskDelay::Constant(ms) => ms as f64 / 1000.0,
                TaskDelay::Named(_) => 0.365,
            };
            for repetition in 1..=REPETITIONS {
                let mut metrics = [0.0; 3];
                for (k, m) in MODELS.iter().enumerate() {
                    let per_s = match control {
                        ControlMode::Dc => m.dc_per_s,
                        ControlMode::Ptgc => m.ptgc_per_s,
                    };
                    metrics[k] = m.base
                        + offsets[k]
                        + gains[k] * per_s * seconds
                        + m.noise_sd * normal(&mut rng);
                }
                let too_slow =
                    p == PARTICIPANTS - 1 && control == ControlMode::Dc && seconds == 1.0;
                let mut valid = !too_slow;
                if repetition > 1 && rng.random_bool(0.08) {
                    valid = false;
                    let wild = if rng.random_bool(0.5) { f64::NAN } else { 50.0 };
                    metrics = metrics.map(|v| v * wild);
                }
                rows.push(RunRow {
                    participant: format!("P{}", p + 1),
                    control,
                    predictor: predictor.map(str::to_owned),
                    delay_ms: delay.clone(),
                    repetition,
                    tct_s: metrics[0],
                    d2c_m2: metrics[1],
                    se_deg: metrics[2],
                    valid,
                    collisions: None,
                    emergency_brakes: None,
                });
            }
        }
    }
    rows
}

/// The script's result for `runs.csv` at `path`.
fn python_analysis(path: &std::path::Path, predictor: &str, comparisons: usize) -> Value {
    let python = ptgc_tests::python();
    let output = std::process::Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/python/anova_check.py"
        ))
        .arg(path)
        .arg(predictor)
        .arg(comparisons.to_string())
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}; run scripts/setup.sh", python.display()));
    assert!(
        output.status.success(),
        "anova_check.py: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

/// Asserts that every field of `theirs` is in `ours` with the same value
/// (numbers to [`TOLERANCE`]); collects the P values compared in
/// `p_values`.
fn assert_agree(path: &str, ours: &Value, theirs: &Value, p_values: &mut Vec<f64>) {
    match (ours, theirs) {
        (Value::Object(ours), Value::Object(theirs)) => {
            for (key, value) in theirs {
                let mine = ours
                    .get(key)
                    .unwrap_or_else(|| panic!("{path}.{key}: not in ours"));
                assert_agree(&format!("{path}.{key}"), mine, value, p_values);
            }
        }
        (Value::Array(ours), Value::Array(theirs)) => {
            assert_eq!(ours.len(), theirs.len(), "{path}: lengths");
            for (i, (mine, value)) in ours.iter().zip(theirs).enumerate() {
                assert_agree(&format!("{path}[{i}]"), mine, value, p_values);
            }
        }
        (Value::Number(mine), Value::Number(value)) => {
            let (mine, value) = (mine.as_f64().unwrap(), value.as_f64().unwrap());
            assert!(
                (mine - value).abs() <= TOLERANCE * value.abs(),
                "{path}: ours {mine}, theirs {value}"
            );
            if path.ends_with(".p") {
                p_values.push(value);
            }
        }
        _ => assert_eq!(ours, theirs, "{path}"),
    }
}

/// Asserts that the metrics' analyses agree; the P values compared.
fn metrics_agree(ours: &Value, theirs: &Value) -> Vec<f64> {
    let mut p_values = Vec::new();
    assert_agree(
        "metrics",
        &ours["metrics"],
        &theirs["metrics"],
        &mut p_values,
    );
    // Three metrics × (four ANOVA effects + 2 × 5 pairs).
    assert_eq!(p_values.len(), 3 * (4 + 10));
    p_values
}

#[test]
fn analysis_agrees_with_statsmodels_and_scipy() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("runs.csv");
    let rows = study(20_240_611);
    write_runs(&path, &rows).unwrap();
    let rows = read_runs(&path).unwrap();
    assert_eq!(
        rows.len(),
        PARTICIPANTS * tasks().len() * REPETITIONS as usize
    );

    let analysis = Analysis::new(&rows, "ctra").unwrap();
    assert_eq!(analysis.delays_ms, DELAYS_MS);
    assert_eq!(analysis.comparisons, 15);
    assert_eq!(analysis.counts.records, 297);
    assert_eq!(analysis.counts.outside_design, PARTICIPANTS * 3 * 3);
    assert!(
        analysis.counts.valid < 297 - 3,
        "some runs invalid at random"
    );
    assert_eq!(analysis.participants.len(), PARTICIPANTS - 1);
    assert_eq!(analysis.dropped.len(), 1);
    assert_eq!(
        analysis.dropped[0].to_string(),
        "P9: no valid run in DC at 1000 ms (3 runs, all invalid)"
    );

    let theirs = python_analysis(&path, "ctra", analysis.comparisons);
    let ours = serde_json::to_value(&analysis).unwrap();
    assert_eq!(ours["delays_ms"], theirs["delays_ms"]);
    assert_eq!(ours["participants"], theirs["participants"]);
    for count in ["records", "valid", "used"] {
        assert_eq!(ours["counts"][count], theirs[count], "{count}");
    }
    assert_eq!(
        theirs["dropped"],
        serde_json::json!({ "P9": [["dc", 1000]] })
    );
    let p_values = metrics_agree(&ours, &theirs);
    // Not only P values of 0: the comparison means something.
    let between = p_values.iter().filter(|p| (1e-4..0.9).contains(*p)).count();
    assert!(between >= 3, "P values {p_values:?}");
}

#[test]
fn analysis_of_a_lock_step_study_agrees_with_statsmodels_and_scipy() {
    // Four participants, two repetitions (88 laps, each scanning its LiDAR
    // at 20 Hz): a design that keeps participants (one without a valid run
    // in some task is dropped) and still has invalid runs to leave out.
    let default = Cohort::default_cohort();
    let config = StudyConfig {
        cohort: Cohort {
            participants: default.participants[1..5].to_vec(),
        },
        network: RoadNetwork::paper_test_road(),
        arms: vec![Arm::Ctra],
        repetitions: 2,
        seed: 3,
        threads: 2,
        mc: None,
    };
    let rows: Vec<RunRow> = run_study(&config, &|| {})
        .unwrap()
        .iter()
        .map(StudyRun::row)
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("runs.csv");
    write_runs(&path, &rows).unwrap();
    let rows = read_runs(&path).unwrap();
    assert_eq!(rows.len(), 4 * 22);
    let analysis = Analysis::new(&rows, "ctra").unwrap();
    assert!(analysis.participants.len() >= 3, "{:?}", analysis.dropped);
    assert!(analysis.counts.valid < analysis.counts.records);
    let theirs = python_analysis(&path, "ctra", analysis.comparisons);
    let ours = serde_json::to_value(&analysis).unwrap();
    assert_eq!(ours["participants"], theirs["participants"]);
    metrics_agree(&ours, &theirs);
}
