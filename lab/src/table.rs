//! DC vs PTGC over a cohort and the paper's delay levels (§V-C): every
//! participant drives one lap per level, framework and repetition; the
//! table gives the means of the valid runs and the improvement of eq. 20–21.

use std::fmt::Write as _;

use protocol::ControlMode;
use road::RoadNetwork;
use station_core::cohort::Cohort;
use station_core::metrics::{Invalid, LapMetrics};

use crate::batch::{Job, LapDelay, run_batch};
use crate::{LabError, PredictorSpec, RunResult};

/// What to run.
#[derive(Debug, Clone)]
pub struct TableConfig {
    /// Who drives.
    pub cohort: Cohort,
    /// Loop delays (round trip, split evenly), ms.
    pub levels_ms: Vec<u64>,
    /// Laps per participant, level and framework.
    pub repetitions: u32,
    /// The road.
    pub network: RoadNetwork,
    /// Runs at once.
    pub threads: usize,
    /// What predicts for PTGC.
    pub predictor: PredictorSpec,
    /// The frameworks driven (both for the table; a lap keeps its seed
    /// whichever are left out).
    pub modes: Vec<ControlMode>,
}

/// One run of the table.
#[derive(Debug, Clone)]
pub struct TableRun {
    /// The participant's name.
    pub participant: String,
    /// DC or PTGC.
    pub mode: ControlMode,
    /// The loop delay, ms.
    pub level_ms: u64,
    /// Which repetition.
    pub repetition: u32,
    /// What it gave.
    pub result: RunResult,
}

/// Runs every participant at every level in the frameworks asked for.
pub fn run_table(config: &TableConfig) -> Result<Vec<TableRun>, LabError> {
    let mut jobs = Vec::new();
    let mut slot = 0;
    for &level_ms in &config.levels_ms {
        for mode in [ControlMode::Dc, ControlMode::Ptgc] {
            for participant in &config.cohort.participants {
                for repetition in 0..config.repetitions {
                    let seed = 1 + u64::from(repetition) * 7919 + slot;
                    slot += 1;
                    if !config.modes.contains(&mode) {
                        continue;
                    }
                    jobs.push(Job {
                        participant: participant.clone(),
                        mode,
                        delay: LapDelay::ms(level_ms),
                        repetition,
                        seed,
                        predictor: config.predictor.clone(),
                    });
                }
            }
        }
    }
    let results = run_batch(&config.network, &jobs, config.threads, &|| {})?;
    Ok(jobs
        .into_iter()
        .zip(results)
        .map(|(job, result)| TableRun {
            participant: job.participant.name,
            mode: job.mode,
            level_ms: job.delay.constant_ms().unwrap_or_default(),
            repetition: job.repetition,
            result,
        })
        .collect())
}

/// Means of the valid runs of one framework at one level.
#[derive(Debug, Clone, PartialEq)]
pub struct CellMeans {
    /// TCT, s.
    pub tct: f64,
    /// D2C, m².
    pub d2c: f64,
    /// SE, degrees.
    pub se: f64,
    /// Mean measured t_d, ms.
    pub delay_ms: f64,
    /// Valid runs.
    pub valid: usize,
    /// Runs that completed the lap.
    pub completed: usize,
    /// Why the invalid runs were invalid, e.g. "slow 3, off road 1".
    pub invalid_reasons: String,
    /// All runs.
    pub runs: usize,
}

/// The means of the valid runs of `mode` at `level_ms`.
pub fn cell(runs: &[TableRun], mode: ControlMode, level_ms: u64) -> CellMeans {
    let all: Vec<&TableRun> = runs
        .iter()
        .filter(|r| r.mode == mode && r.level_ms == level_ms)
        .collect();
    let valid: Vec<&LapMetrics> = all
        .iter()
        .map(|r| &r.result.metrics)
        .filter(|m| m.is_valid())
        .collect();
    let mean = |f: &dyn Fn(&LapMetrics) -> f64| {
        if valid.is_empty() {
            f64::NAN
        } else {
            valid.iter().map(|m| f(m)).sum::<f64>() / valid.len() as f64
        }
    };
    CellMeans {
        tct: mean(&|m| m.tct),
        d2c: mean(&|m| m.d2c),
        se: mean(&|m| m.se),
        delay_ms: all.iter().map(|r| r.result.mean_delay()).sum::<f64>() * 1e3
            / all.len().max(1) as f64,
        valid: valid.len(),
        completed: all.iter().filter(|r| r.result.metrics.completed).count(),
        invalid_reasons: reasons(&all),
        runs: all.len(),
    }
}

fn reasons(runs: &[&TableRun]) -> String {
    [
        (Invalid::Unfinished, "unfinished"),
        (Invalid::OffRoad, "off road"),
        (Invalid::Rollover, "rolled"),
        (Invalid::TooSlow, "slow"),
    ]
    .iter()
    .filter_map(|(kind, name)| {
        let n = runs
            .iter()
            .filter(|r| r.result.metrics.invalid().contains(kind))
            .count();
        (n > 0).then(|| format!("{name} {n}"))
    })
    .collect::<Vec<_>>()
    .join(", ")
}

/// Improvement of PTGC over DC (eq. 20, signed: positive when PTGC is
/// better) against the zero-delay DC mean; NaN where a mean is missing (no
/// valid run) or DC equals the baseline.
pub fn improvement(ptgc: f64, dc: f64, baseline: f64) -> f64 {
    let span = (dc - baseline).abs();
    if span > 0.0 {
        (dc - ptgc) / span
    } else {
        f64::NAN
    }
}

/// `value` with `digits` decimals; None where it is NaN (no valid run).
fn shown(value: f64, digits: usize) -> Option<String> {
    (!value.is_nan()).then(|| format!("{value:.digits$}"))
}

/// `value` with `digits` decimals, "–" where no valid run gave one.
fn cell_text(value: f64, digits: usize) -> String {
    shown(value, digits).unwrap_or_else(|| "–".to_owned())
}

/// The table as Markdown; "–" where a level has no valid run.
pub fn format_table(runs: &[TableRun], levels_ms: &[u64]) -> String {
    let baseline = cell(runs, ControlMode::Dc, 0);
    let mut out = String::from(
        "| t_d (ms) | measured DC/PTGC (ms) | TCT DC (s) | TCT PTGC (s) | D2C DC (m²) | D2C PTGC (m²) | SE DC (°) | SE PTGC (°) | valid DC | valid PTGC | P_TCT | P_D2C | P_SE | P_ove |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for &level in levels_ms {
        let dc = cell(runs, ControlMode::Dc, level);
        let ptgc = cell(runs, ControlMode::Ptgc, level);
        let (p_tct, p_d2c, p_se) = if level == 0 {
            (f64::NAN, f64::NAN, f64::NAN)
        } else {
            (
                improvement(ptgc.tct, dc.tct, baseline.tct),
                improvement(ptgc.d2c, dc.d2c, baseline.d2c),
                improvement(ptgc.se, dc.se, baseline.se),
            )
        };
        let pct = |p: f64| shown(100.0 * p, 0).map_or_else(|| "–".to_owned(), |p| p + " %");
        let _ = writeln!(
            out,
            "| {level} | {}/{} | {} | {} | {} | {} | {} | {} | {}/{} | {}/{} | {} | {} | {} | {} |",
            cell_text(dc.delay_ms, 0),
            cell_text(ptgc.delay_ms, 0),
            cell_text(dc.tct, 1),
            cell_text(ptgc.tct, 1),
            cell_text(dc.d2c, 1),
            cell_text(ptgc.d2c, 1),
            cell_text(dc.se, 2),
            cell_text(ptgc.se, 2),
            dc.valid,
            dc.runs,
            ptgc.valid,
            ptgc.runs,
            pct(p_tct),
            pct(p_d2c),
            pct(p_se),
            pct((p_tct + p_d2c + p_se) / 3.0),
        );
    }
    out.push_str("\nInvalid runs (§V-D; a run can break several rules):\n");
    for &level in levels_ms {
        for mode in [ControlMode::Dc, ControlMode::Ptgc] {
            let c = cell(runs, mode, level);
            if !c.invalid_reasons.is_empty() {
                let _ = writeln!(
                    out,
                    "- {level} ms {mode:?}: {} (laps completed {}/{})",
                    c.invalid_reasons, c.completed, c.runs
                );
            }
        }
    }
    out
}
