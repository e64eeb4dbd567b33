//! `ptgc-lab calibrate`: fits the simulated operator's delay adaptation to
//! the paper's people driving in DC, and nothing else.
//!
//! The targets are the paper's Table VI — DC's mean difference to the 0 ms
//! baseline in TCT, D2C and SE at 200 … 1000 ms — and its validity (264 of
//! 297 records valid; at least 85 % of runs at every level here). PTGC is
//! never run, so PTGC's results stay a prediction.
//!
//! What is fitted: one factor per delay parameter of the operator
//! ([`FITTED`]: gain regression α, prediction β, the internal model's
//! error ε and its wandering σ_m, the far point's shift γ, speed adaptation
//! κ), multiplying every participant's value, so the cohort keeps its
//! spread between people. Six factors against fifteen differences and six
//! validity shares. The loss
//! is Σ ((ours − paper) / scale)², where scale is a quarter of the paper's
//! difference (the ±25 % band of the target) but at least a floor per
//! metric (so the near-zero 200 ms differences are matched within noise),
//! plus a penalty for every level below 90 % valid. Every candidate drives
//! the same laps with the same seeds (common random numbers), and
//! Nelder–Mead (Nelder & Mead 1965, by `argmin`) searches the factors'
//! logarithms.

use std::sync::atomic::{AtomicUsize, Ordering};

use argmin::core::{CostFunction, Executor, State as _};
use argmin::solver::neldermead::NelderMead;
use protocol::ControlMode;
use rand::rngs::StdRng;
use rand::{RngExt as _, SeedableRng as _};
use road::RoadNetwork;
use serde::Serialize;
use station_core::cohort::{Cohort, Participant};
use station_core::metrics::LapMetrics;

use crate::batch::{Job, LapDelay, run_batch};
use crate::{LabError, PredictorSpec};

/// The operator's parameters the calibration fits (as factors on every
/// participant's value).
pub const FITTED: [&str; 6] = [
    "delay_adaptation",
    "prediction",
    "model_error",
    "model_noise",
    "far_time_per_delay",
    "speed_adaptation",
];

/// The paper's delay levels beside the 0 ms baseline, ms.
pub const LEVELS_MS: [u64; 5] = [200, 400, 600, 800, 1000];

/// The paper's Table VI: DC's mean difference to the 0 ms baseline (level
/// minus baseline; the paper prints baseline minus level) at [`LEVELS_MS`].
pub const PAPER_TCT_S: [f64; 5] = [1.929, 15.785, 22.554, 29.098, 40.285];
/// D2C, m², as [`PAPER_TCT_S`].
pub const PAPER_D2C_M2: [f64; 5] = [133.464, 222.104, 326.271, 528.021, 616.021];
/// SE, degrees, as [`PAPER_TCT_S`].
pub const PAPER_SE_DEG: [f64; 5] = [0.195, 1.078, 3.023, 3.847, 4.168];

/// Below this difference the loss counts the error against the floor, not
/// a quarter of the target: TCT s, D2C m², SE °.
const FLOORS: [f64; 3] = [3.0, 60.0, 0.4];
/// A level with fewer valid runs than this share is penalised.
const VALID_WANTED: f64 = 0.9;
/// The loss of a candidate with a level that has no valid run.
const NO_VALID_RUN_LOSS: f64 = 1e6;

/// What to calibrate.
#[derive(Debug, Clone)]
pub struct CalibrationConfig {
    /// The cohort to start from (its spread is kept).
    pub cohort: Cohort,
    /// The road.
    pub network: RoadNetwork,
    /// Laps per participant and level in each evaluation.
    pub repetitions: u32,
    /// Nelder–Mead iterations at most.
    pub iterations: u64,
    /// Runs at once.
    pub threads: usize,
    /// Seeds the laps (the same for every candidate).
    pub seed: u64,
}

/// DC at one level as a candidate drives it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LevelFit {
    /// The loop delay, ms.
    pub delay_ms: u64,
    /// Mean TCT of the valid runs minus the baseline's, s.
    pub tct: f64,
    /// D2C, m², as `tct`.
    pub d2c: f64,
    /// SE, degrees, as `tct`.
    pub se: f64,
    /// Share of valid runs.
    pub valid: f64,
}

/// One evaluated candidate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// The factors on [`FITTED`].
    pub factors: Vec<f64>,
    /// Its loss.
    pub loss: f64,
    /// The baseline's share of valid runs.
    pub baseline_valid: f64,
    /// Its differences at [`LEVELS_MS`].
    pub levels: Vec<LevelFit>,
}

/// The calibration's outcome.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// The cohort with the best factors applied.
    pub cohort: Cohort,
    /// The best candidate.
    pub best: Evaluation,
    /// Candidates evaluated.
    pub evaluations: usize,
}

/// `cohort` with each of [`FITTED`] multiplied by its factor, kept within
/// the field's range.
pub fn scaled(cohort: &Cohort, factors: &[f64]) -> Cohort {
    let participants = cohort
        .participants
        .iter()
        .map(|p| {
            let mut p = p.clone();
            for (name, factor) in FITTED.iter().zip(factors) {
                let range = Participant::range(name);
                if let (Some(value), Some((lo, hi))) = (p.field_mut(name), range) {
                    *value = (*value * factor).clamp(lo, hi);
                }
            }
            p
        })
        .collect();
    Cohort { participants }
}

/// A cohort the calibration did not see: every numeric field of every
/// participant of `cohort` multiplied by its own factor, uniform in
/// 1 ± `by`, kept within the field's range; names get the suffix `-x`.
pub fn perturbed(cohort: &Cohort, by: f64, seed: u64) -> Cohort {
    let mut rng = StdRng::seed_from_u64(seed);
    let by = by.clamp(0.0, 0.95);
    let participants = cohort
        .participants
        .iter()
        .map(|p| {
            let mut p = p.clone();
            p.name = format!("{}-x", p.name);
            for name in Participant::FIELD_NAMES {
                let factor = 1.0 + rng.random_range(-by..=by);
                if let (Some(value), Some((lo, hi))) = (p.field_mut(name), Participant::range(name))
                {
                    *value = (*value * factor).clamp(lo, hi);
                }
            }
            p
        })
        .collect();
    Cohort { participants }
}

/// The loss of `levels` (see the module's documentation).
pub fn loss(baseline_valid: f64, levels: &[LevelFit]) -> f64 {
    let mut total = 0.0;
    for (i, level) in levels.iter().enumerate() {
        let ours = [level.tct, level.d2c, level.se];
        let paper = [PAPER_TCT_S[i], PAPER_D2C_M2[i], PAPER_SE_DEG[i]];
        for ((ours, paper), floor) in ours.iter().zip(paper).zip(FLOORS) {
            if !ours.is_finite() {
                return NO_VALID_RUN_LOSS;
            }
            let scale = (0.25 * paper.abs()).max(floor);
            total += ((ours - paper) / scale).powi(2);
        }
    }
    for valid in levels.iter().map(|l| l.valid).chain([baseline_valid]) {
        if valid < VALID_WANTED {
            total += ((VALID_WANTED - valid) / 0.05).powi(2);
        }
    }
    total
}

/// Drives DC at 0 ms and [`LEVELS_MS`] with `cohort` and compares.
pub fn evaluate(
    config: &CalibrationConfig,
    cohort: &Cohort,
    factors: &[f64],
    on_lap: &(dyn Fn() + Sync),
) -> Result<Evaluation, LabError> {
    let levels: Vec<u64> = std::iter::once(0).chain(LEVELS_MS).collect();
    let mut jobs = Vec::new();
    for &ms in &levels {
        for (i, participant) in cohort.participants.iter().enumerate() {
            for repetition in 0..config.repetitions {
                jobs.push(Job {
                    participant: participant.clone(),
                    mode: ControlMode::Dc,
                    delay: LapDelay::ms(ms),
                    repetition,
                    // The same seeds for every candidate.
                    seed: config.seed ^ (ms << 20) ^ ((i as u64) << 8) ^ u64::from(repetition),
                    predictor: PredictorSpec::Ctra,
                });
            }
        }
    }
    let results = run_batch(&config.network, &jobs, config.threads, on_lap)?;
    let per_level = jobs.len() / levels.len();
    let summaries: Vec<(f64, [f64; 3])> = results
        .chunks(per_level)
        .map(|runs| {
            let metrics: Vec<&LapMetrics> = runs.iter().map(|r| &r.metrics).collect();
            valid_means(&metrics)
        })
        .collect();
    let (baseline_valid, baseline) = summaries[0];
    let fits: Vec<LevelFit> = LEVELS_MS
        .iter()
        .zip(&summaries[1..])
        .map(|(&delay_ms, (valid, means))| LevelFit {
            delay_ms,
            tct: means[0] - baseline[0],
            d2c: means[1] - baseline[1],
            se: means[2] - baseline[2],
            valid: *valid,
        })
        .collect();
    Ok(Evaluation {
        factors: factors.to_vec(),
        loss: loss(baseline_valid, &fits),
        baseline_valid,
        levels: fits,
    })
}

/// The share of valid laps and the means of TCT, D2C and SE over them (NaN
/// where none is valid).
fn valid_means(metrics: &[&LapMetrics]) -> (f64, [f64; 3]) {
    let valid: Vec<&&LapMetrics> = metrics.iter().filter(|m| m.is_valid()).collect();
    let n = valid.len() as f64;
    let mean = |f: fn(&LapMetrics) -> f64| valid.iter().map(|m| f(m)).sum::<f64>() / n;
    (
        n / metrics.len().max(1) as f64,
        [mean(|m| m.tct), mean(|m| m.d2c), mean(|m| m.se)],
    )
}

/// The cost function Nelder–Mead sees: the factors' logarithms in, the
/// loss out.
struct Problem<'a> {
    config: &'a CalibrationConfig,
    on_lap: &'a (dyn Fn() + Sync),
    on_evaluation: &'a (dyn Fn(&Evaluation) + Sync),
    evaluations: &'a AtomicUsize,
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, log_factors: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        let factors: Vec<f64> = log_factors.iter().map(|l| l.exp()).collect();
        let cohort = scaled(&self.config.cohort, &factors);
        let evaluation = evaluate(self.config, &cohort, &factors, self.on_lap)?;
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        (self.on_evaluation)(&evaluation);
        Ok(evaluation.loss)
    }
}

/// Fits the factors; `on_lap` after every lap, `on_evaluation` after every
/// candidate.
pub fn calibrate(
    config: &CalibrationConfig,
    on_lap: &(dyn Fn() + Sync),
    on_evaluation: &(dyn Fn(&Evaluation) + Sync),
) -> Result<Calibration, LabError> {
    let n = FITTED.len();
    // The start and a step of ×1.5 along each factor.
    let simplex: Vec<Vec<f64>> = std::iter::once(vec![0.0; n])
        .chain((0..n).map(|k| {
            let mut v = vec![0.0; n];
            v[k] = 1.5f64.ln();
            v
        }))
        .collect();
    let evaluations = AtomicUsize::new(0);
    let problem = Problem {
        config,
        on_lap,
        on_evaluation,
        evaluations: &evaluations,
    };
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(0.05)
        .map_err(|e| LabError::Config(format!("Nelder–Mead: {e}")))?;
    let result = Executor::new(problem, solver)
        .configure(|state| state.max_iters(config.iterations))
        .run()
        .map_err(|e| LabError::Config(format!("calibration: {e}")))?;
    let best_log =
        result.state().get_best_param().cloned().ok_or_else(|| {
            LabError::Config("calibration: no candidate was evaluated".to_owned())
        })?;
    let factors: Vec<f64> = best_log.iter().map(|l| l.exp()).collect();
    let cohort = scaled(&config.cohort, &factors);
    let best = evaluate(config, &cohort, &factors, on_lap)?;
    Ok(Calibration {
        cohort,
        best,
        evaluations: evaluations.load(Ordering::Relaxed),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at_paper(valid: f64) -> Vec<LevelFit> {
        LEVELS_MS
            .iter()
            .enumerate()
            .map(|(i, &delay_ms)| LevelFit {
                delay_ms,
                tct: PAPER_TCT_S[i],
                d2c: PAPER_D2C_M2[i],
                se: PAPER_SE_DEG[i],
                valid,
            })
            .collect()
    }

    #[test]
    fn the_paper_itself_has_no_loss_and_errors_count_in_quarters_of_the_target() {
        assert_eq!(loss(1.0, &at_paper(1.0)), 0.0);
        let mut off = at_paper(1.0);
        // 25 % too much D2C at 1000 ms is one unit of loss.
        off[4].d2c = PAPER_D2C_M2[4] * 1.25;
        assert!((loss(1.0, &off) - 1.0).abs() < 1e-9);
        // At 200 ms the floor counts: 3 s of TCT is one unit.
        let mut off = at_paper(1.0);
        off[0].tct += 3.0;
        assert!((loss(1.0, &off) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn invalid_levels_are_penalised_and_a_level_without_valid_runs_is_worst() {
        assert!((loss(0.85, &at_paper(1.0)) - 1.0).abs() < 1e-9);
        assert!(loss(1.0, &at_paper(0.8)) > 5.0 * 3.9);
        let mut none = at_paper(1.0);
        none[3].tct = f64::NAN;
        assert_eq!(loss(1.0, &none), NO_VALID_RUN_LOSS);
    }

    #[test]
    fn a_perturbed_cohort_differs_within_the_bound_and_stays_valid() {
        let cohort = Cohort::default_cohort();
        let other = perturbed(&cohort, 0.3, 5);
        other.validate().unwrap();
        assert_eq!(other.participants[0].name, "P1-x");
        for (a, b) in cohort.participants.iter().zip(&other.participants) {
            for (x, y) in a.fields().iter().zip(b.fields()) {
                assert!((y - x).abs() <= 0.3 * x.abs() + 1e-12, "{x} → {y}");
            }
            assert_ne!(a.fields(), b.fields());
        }
        assert_eq!(perturbed(&cohort, 0.3, 5), other, "seeded");
    }

    #[test]
    fn scaling_keeps_the_spread_and_the_ranges() {
        let cohort = Cohort::default_cohort();
        let factors = [2.0, 1.0, 1.0, 1.0, 1.0, 1000.0];
        let scaled = scaled(&cohort, &factors);
        for (before, after) in cohort.participants.iter().zip(&scaled.participants) {
            assert_eq!(after.delay_adaptation, 2.0 * before.delay_adaptation);
            assert_eq!(after.prediction, before.prediction);
            assert_eq!(after.speed_adaptation, 10.0, "clamped to its range");
            assert_eq!(after.reaction_time, before.reaction_time, "not fitted");
        }
        scaled.validate().unwrap();
    }
}
