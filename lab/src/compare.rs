//! `ptgc-lab compare FILE`: runs over the network (a `runs.csv` of the
//! real binaries, from `scripts/network-study.sh`) beside the same tasks
//! run lock-step: per delay and framework, the mean and standard deviation
//! of the valid runs of each, and whether the two means agree within their
//! spread (they differ by less than the larger of the two deviations, or
//! both sides have a single valid run within 10 % of each other).

use std::fmt::Write as _;

use protocol::ControlMode;
use road::RoadNetwork;
use station_core::cohort::Cohort;

use crate::batch::{Job, LapDelay, run_batch};
use crate::stats::{self, Metric, RunRow, valid_spread};
use crate::study::{PREDICTOR, StudyRun};
use crate::{LabError, PredictorSpec};

/// DC before PTGC.
fn order(mode: ControlMode) -> u8 {
    match mode {
        ControlMode::Dc => 0,
        ControlMode::Ptgc => 1,
    }
}

/// The tasks of `network` (participant, framework, delay) run `repetitions`
/// times each in lock-step, as rows.
pub fn lock_step_twin(
    network_rows: &[RunRow],
    cohort: &Cohort,
    road: &RoadNetwork,
    repetitions: u32,
    threads: usize,
    on_lap: &(dyn Fn() + Sync),
) -> Result<Vec<RunRow>, LabError> {
    let mut tasks: Vec<(String, ControlMode, stats::TaskDelay)> = network_rows
        .iter()
        .map(|r| (r.participant.clone(), r.control, r.delay_ms.clone()))
        .collect();
    tasks.sort_by(|a, b| (&a.0, order(a.1), &a.2).cmp(&(&b.0, order(b.1), &b.2)));
    tasks.dedup();
    let mut jobs = Vec::new();
    for (i, (name, mode, delay)) in tasks.iter().enumerate() {
        let participant = cohort
            .participant(name)
            .map_err(|e| LabError::Config(e.to_string()))?
            .clone();
        let delay = match delay {
            stats::TaskDelay::Constant(ms) => LapDelay::ms(*ms),
            stats::TaskDelay::Named(name) if name == "radio" => LapDelay::Radio,
            stats::TaskDelay::Named(name) => {
                return Err(LabError::Config(format!(
                    "the delay {name:?} of the network runs has no lock-step twin (constant ms or radio)"
                )));
            }
        };
        for repetition in 0..repetitions {
            jobs.push(Job {
                participant: participant.clone(),
                mode: *mode,
                delay: delay.clone(),
                repetition,
                seed: 101 + (i as u64) * 31 + u64::from(repetition),
                predictor: PredictorSpec::Ctra,
            });
        }
    }
    let results = run_batch(road, &jobs, threads, on_lap)?;
    Ok(jobs
        .into_iter()
        .zip(results)
        .map(|(job, result)| {
            StudyRun {
                job,
                order: 0,
                result,
            }
            .row()
        })
        .collect())
}

/// Whether two (mean, sd, n) agree within their spread.
fn agree(a: (f64, f64, usize), b: (f64, f64, usize)) -> bool {
    let gap = (a.0 - b.0).abs();
    if a.2 > 1 || b.2 > 1 {
        gap <= a.1.max(b.1)
    } else {
        gap <= 0.1 * a.0.abs().max(b.0.abs())
    }
}

/// The comparison as Markdown: one row per delay and framework.
pub fn format_comparison(network: &[RunRow], lock_step: &[RunRow]) -> String {
    let mut cells: Vec<(stats::TaskDelay, ControlMode)> = network
        .iter()
        .map(|r| (r.delay_ms.clone(), r.control))
        .collect();
    cells.sort_by(|a, b| (&a.0, order(a.1)).cmp(&(&b.0, order(b.1))));
    cells.dedup();
    let mut out = String::from(
        "| delay | framework | TCT network (s) | TCT lock-step (s) | D2C network (m²) | D2C lock-step (m²) | SE network (°) | SE lock-step (°) | valid network | valid lock-step | agree |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (delay, mode) in cells {
        let of = |rows: &[RunRow]| -> Vec<RunRow> {
            rows.iter()
                .filter(|r| r.delay_ms == delay && r.control == mode)
                .cloned()
                .collect()
        };
        let (net, twin) = (of(network), of(lock_step));
        let (net, twin): (Vec<&RunRow>, Vec<&RunRow>) =
            (net.iter().collect(), twin.iter().collect());
        let mut agreed = Vec::new();
        let _ = write!(
            out,
            "| {delay} | {} |",
            match mode {
                ControlMode::Dc => "DC".to_owned(),
                ControlMode::Ptgc => format!("PTGC({PREDICTOR})"),
            }
        );
        for metric in Metric::ALL {
            let (a, b) = (valid_spread(&net, metric), valid_spread(&twin, metric));
            let text = |s: (f64, f64, usize)| {
                if s.2 == 0 {
                    "–".to_owned()
                } else {
                    format!("{:.1} ± {:.1}", s.0, s.1)
                }
            };
            let _ = write!(out, " {} | {} |", text(a), text(b));
            agreed.push(a.2 > 0 && b.2 > 0 && agree(a, b));
        }
        let valid = |rows: &[&RunRow]| rows.iter().filter(|r| r.valid).count();
        let metric_names = ["TCT", "D2C", "SE"];
        let disagree: Vec<&str> = agreed
            .iter()
            .zip(metric_names)
            .filter(|(ok, _)| !**ok)
            .map(|(_, n)| n)
            .collect();
        let _ = writeln!(
            out,
            " {}/{} | {}/{} | {} |",
            valid(&net),
            net.len(),
            valid(&twin),
            twin.len(),
            if disagree.is_empty() {
                "yes".to_owned()
            } else {
                format!("no: {}", disagree.join(", "))
            }
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(tct: f64, valid: bool) -> RunRow {
        RunRow {
            participant: "P1".to_owned(),
            control: ControlMode::Dc,
            predictor: None,
            delay_ms: stats::TaskDelay::Constant(400),
            repetition: 1,
            tct_s: tct,
            d2c_m2: 300.0,
            se_deg: 2.5,
            valid,
            collisions: None,
            emergency_brakes: None,
        }
    }

    #[test]
    fn means_agree_within_the_larger_spread_and_invalid_runs_do_not_count() {
        let network = [row(80.0, true), row(84.0, true), row(500.0, false)];
        let close = [row(81.0, true), row(83.0, true)];
        let table = format_comparison(&network, &close);
        assert!(table.contains("82.0 ± 2.8"), "{table}");
        assert!(table.contains("| 2/3 | 2/2 | yes |"), "{table}");
        let far = [row(95.0, true), row(96.0, true)];
        let table = format_comparison(&network, &far);
        assert!(table.contains("no: TCT"), "{table}");
    }
}
