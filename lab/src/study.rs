//! `ptgc-lab study`: the paper's user study (§V-C, V-D) with the simulated
//! cohort, in lock-step.
//!
//! The design: every participant drives 11 tasks — DC at 0 ms, then DC and
//! PTGC at 200, 400, 600, 800 and 1000 ms — three times each, in an order
//! shuffled per participant, on the test road; a run is valid by the rules
//! of §V-D. Further arms add tasks: `radio` (DC and PTGC on the paper's
//! variable radio delay, 180–550 ms) and `trace=FILE` (DC and PTGC on a
//! one-way delay trace replayed each way, named by its file stem), both
//! with CTRA and, with the arm `mc`, with the MC too, and `mc` (PTGC with
//! the shipped learned MC at 200 … 1000 ms, beside `ctra`'s tasks or with
//! DC's own).
//!
//! Every run starts with its own 30 s training drive in its condition
//! ([`crate::RunConfig::training_s`]), and the operator's learned lags do
//! not carry from run to run, so the shuffled order changes only which
//! seed each run gets; it is kept so that runs are seeded as the paper's
//! schedule would have them. The shuffle is `station_core::study`'s, the
//! one `operator-station study` drives people through: participant P3 there
//! gets the third participant's order here. Results go to `runs.csv` (one row
//! per run, [`crate::stats::RunRow`]), from which [`crate::report`] makes
//! the statistics and figures.

use std::path::PathBuf;
use std::str::FromStr;

use netem_core::delay::DelaySpec;
use netem_core::delay::trace::Trace;
use protocol::ControlMode;
use road::RoadNetwork;
use station_core::cohort::Cohort;
use station_core::study::shuffled;

use crate::batch::{Job, LapDelay, run_batch};
use crate::calibrate::LEVELS_MS;
use crate::stats::{self, RunRow};
use crate::{LabError, PredictorSpec, RunResult};

/// The predictor of the PTGC tasks.
pub const PREDICTOR: &str = "ctra";

/// A part of the study.
#[derive(Debug, Clone, PartialEq)]
pub enum Arm {
    /// The paper's design with PTGC(CTRA): DC at 0 ms, DC and PTGC at
    /// 200 … 1000 ms.
    Ctra,
    /// DC and PTGC(CTRA) on the paper's radio delay (and PTGC(MC) with the
    /// arm `mc`).
    Radio,
    /// DC and PTGC(CTRA) on a delay trace (and PTGC(MC) with the arm `mc`).
    Trace(PathBuf),
    /// PTGC with the learned MC at 200 … 1000 ms (and DC there, if `ctra`
    /// does not drive it already).
    Mc,
}

impl FromStr for Arm {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text.split_once('=') {
            None if text == "ctra" => Ok(Self::Ctra),
            None if text == "radio" => Ok(Self::Radio),
            None if text == "mc" => Ok(Self::Mc),
            Some(("trace", file)) if !file.is_empty() => Ok(Self::Trace(PathBuf::from(file))),
            _ => Err(format!(
                "unknown arm {text:?}; arms: ctra, mc, radio, trace=FILE (a CSV delay trace)"
            )),
        }
    }
}

impl std::fmt::Display for Arm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Ctra => f.write_str("ctra"),
            Self::Radio => f.write_str("radio"),
            Self::Trace(path) => write!(f, "trace={}", path.display()),
            Self::Mc => f.write_str("mc"),
        }
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct StudyConfig {
    /// Who drives.
    pub cohort: Cohort,
    /// The road.
    pub network: RoadNetwork,
    /// The arms.
    pub arms: Vec<Arm>,
    /// Repetitions of each task.
    pub repetitions: u32,
    /// Seeds the order and the runs.
    pub seed: u64,
    /// Runs at once.
    pub threads: usize,
    /// The learned MC, for the arm `mc`.
    pub mc: Option<PredictorSpec>,
}

/// One task: a framework at a delay, PTGC with CTRA or with the learned MC.
#[derive(Debug, Clone)]
struct Task {
    mode: ControlMode,
    delay: LapDelay,
    mc: bool,
}

/// A finished run: its job and what it gave.
#[derive(Debug, Clone)]
pub struct StudyRun {
    /// What was run.
    pub job: Job,
    /// Its position in its participant's schedule.
    pub order: usize,
    /// What it gave.
    pub result: RunResult,
}

impl StudyRun {
    /// The run as a row of `runs.csv`.
    pub fn row(&self) -> RunRow {
        let m = &self.result.metrics;
        RunRow {
            participant: self.job.participant.name.clone(),
            control: self.job.mode,
            predictor: (self.job.mode == ControlMode::Ptgc).then(|| self.job.predictor.name()),
            delay_ms: match self.job.delay.constant_ms() {
                Some(ms) => stats::TaskDelay::Constant(ms),
                None => stats::TaskDelay::Named(self.job.delay.label()),
            },
            // The job counts repetitions from 0, runs.csv from 1.
            repetition: self.job.repetition + 1,
            tct_s: m.tct,
            d2c_m2: m.d2c,
            se_deg: m.se,
            valid: m.is_valid(),
            collisions: Some(m.collisions),
            emergency_brakes: Some(self.result.emergency_brakes),
        }
    }
}

/// The tasks of `arms`: DC at 0 ms first, each once. With the arm `mc`,
/// the radio and trace arms drive PTGC(MC) beside PTGC(CTRA), so that the
/// shipped default is measured on those delays too.
fn tasks(arms: &[Arm]) -> Result<Vec<Task>, LabError> {
    let both = |delay: LapDelay| {
        [ControlMode::Dc, ControlMode::Ptgc].map(|mode| Task {
            mode,
            delay: delay.clone(),
            mc: false,
        })
    };
    let varying = |delay: LapDelay| {
        let mut tasks = both(delay.clone()).to_vec();
        if arms.contains(&Arm::Mc) {
            tasks.push(Task {
                mode: ControlMode::Ptgc,
                delay,
                mc: true,
            });
        }
        tasks
    };
    let mut tasks = vec![Task {
        mode: ControlMode::Dc,
        delay: LapDelay::ms(0),
        mc: false,
    }];
    for arm in arms {
        match arm {
            Arm::Ctra => tasks.extend(LEVELS_MS.iter().flat_map(|&ms| both(LapDelay::ms(ms)))),
            Arm::Radio => tasks.extend(varying(LapDelay::Radio)),
            Arm::Trace(path) => {
                let trace = Trace::load(path, true, None)
                    .map_err(|e| LabError::Config(format!("arm trace: {e}")))?;
                let name = path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .filter(|s| !s.is_empty() && s.parse::<f64>().is_err())
                    .ok_or_else(|| {
                        LabError::Config(format!(
                            "arm trace: {} needs a file name that is not a number, to name the delay in the results",
                            path.display()
                        ))
                    })?;
                tasks.extend(varying(LapDelay::Trace {
                    name,
                    spec: DelaySpec::Trace(trace),
                }));
            }
            Arm::Mc => {
                for &ms in &LEVELS_MS {
                    if !arms.contains(&Arm::Ctra) {
                        tasks.push(both(LapDelay::ms(ms))[0].clone());
                    }
                    tasks.push(Task {
                        mode: ControlMode::Ptgc,
                        delay: LapDelay::ms(ms),
                        mc: true,
                    });
                }
            }
        }
    }
    Ok(tasks)
}

/// Every participant's schedule: each task `repetitions` times, shuffled,
/// each run seeded by its participant and place.
pub fn schedule(config: &StudyConfig) -> Result<Vec<(usize, Job)>, LabError> {
    if config.arms.is_empty() {
        return Err(LabError::Config(
            "a study needs at least one arm".to_owned(),
        ));
    }
    if config.repetitions == 0 {
        return Err(LabError::Config(
            "a study needs at least one repetition".to_owned(),
        ));
    }
    let tasks = tasks(&config.arms)?;
    let mc = match (&config.mc, config.arms.contains(&Arm::Mc)) {
        (Some(spec), _) => spec.clone(),
        (None, false) => PredictorSpec::Ctra,
        (None, true) => {
            return Err(LabError::Config(
                "the arm mc needs the learned MC's weights".to_owned(),
            ));
        }
    };
    let mut jobs = Vec::new();
    for (i, participant) in config.cohort.participants.iter().enumerate() {
        // The same order as `operator-station study` gives participant i + 1.
        let runs = shuffled(&tasks, config.repetitions, config.seed, i);
        for (order, (task, repetition)) in runs.into_iter().enumerate() {
            jobs.push((
                order,
                Job {
                    participant: participant.clone(),
                    mode: task.mode,
                    delay: task.delay,
                    repetition: repetition - 1,
                    seed: config.seed.wrapping_mul(1_000_003) + (i * 1000 + order) as u64,
                    predictor: if task.mc {
                        mc.clone()
                    } else {
                        PredictorSpec::Ctra
                    },
                },
            ));
        }
    }
    Ok(jobs)
}

/// Runs the study; `on_lap` after every lap.
pub fn run_study(
    config: &StudyConfig,
    on_lap: &(dyn Fn() + Sync),
) -> Result<Vec<StudyRun>, LabError> {
    let scheduled = schedule(config)?;
    let jobs: Vec<Job> = scheduled.iter().map(|(_, job)| job.clone()).collect();
    let results = run_batch(&config.network, &jobs, config.threads, on_lap)?;
    Ok(scheduled
        .into_iter()
        .zip(results)
        .map(|((order, job), result)| StudyRun { job, order, result })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(arms: Vec<Arm>) -> StudyConfig {
        StudyConfig {
            cohort: Cohort::default_cohort(),
            network: RoadNetwork::paper_test_road(),
            arms,
            repetitions: 3,
            seed: 7,
            threads: 1,
            mc: None,
        }
    }

    #[test]
    fn the_papers_design_is_33_runs_per_participant_each_shuffled() {
        let jobs = schedule(&config(vec![Arm::Ctra])).unwrap();
        assert_eq!(jobs.len(), 9 * 33);
        let p1: Vec<&Job> = jobs
            .iter()
            .filter(|(_, j)| j.participant.name == "P1")
            .map(|(_, j)| j)
            .collect();
        let p2: Vec<&Job> = jobs
            .iter()
            .filter(|(_, j)| j.participant.name == "P2")
            .map(|(_, j)| j)
            .collect();
        let label = |j: &&Job| format!("{:?}{}{}", j.mode, j.delay.label(), j.repetition);
        let order1: Vec<String> = p1.iter().map(label).collect();
        let order2: Vec<String> = p2.iter().map(label).collect();
        assert_ne!(order1, order2, "each participant has an order of their own");
        let mut sorted = order1.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), 33, "every task and repetition once");
        let dc0 = p1
            .iter()
            .filter(|j| j.mode == ControlMode::Dc && j.delay.constant_ms() == Some(0))
            .count();
        assert_eq!(dc0, 3);
        let mut seeds: Vec<u64> = jobs.iter().map(|(_, j)| j.seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), jobs.len(), "every run its own seed");
    }

    #[test]
    fn a_participant_at_the_station_drives_the_order_of_the_same_participant_here() {
        let config = config(vec![Arm::Ctra]);
        let jobs: Vec<Job> = schedule(&config)
            .unwrap()
            .into_iter()
            .filter(|(_, j)| j.participant.name == "P3")
            .map(|(_, job)| job)
            .collect();
        let design = station_core::study::Design::new(
            "P3",
            config.seed,
            &station_core::study::paper_tasks(PREDICTOR, false),
            config.repetitions,
        )
        .unwrap();
        assert_eq!(jobs.len(), design.runs.len());
        for (job, run) in jobs.iter().zip(&design.runs) {
            assert_eq!(run.task.control, job.mode);
            assert_eq!(
                run.task.delay,
                stats::TaskDelay::Constant(job.delay.constant_ms().unwrap())
            );
            assert_eq!(run.repetition, job.repetition + 1);
        }
    }

    #[test]
    fn arms_add_their_tasks_and_bad_arms_say_what_there_is() {
        let jobs = schedule(&config(vec![Arm::Radio])).unwrap();
        assert_eq!(jobs.len(), 9 * 3 * 3, "DC at 0 ms and DC, PTGC on radio");
        assert_eq!("mc".parse::<Arm>(), Ok(Arm::Mc));
        let e = schedule(&config(vec![Arm::Mc])).unwrap_err().to_string();
        assert!(e.contains("MC's weights"), "{e}");
        let mut with_mc = config(vec![Arm::Ctra, Arm::Mc]);
        with_mc.mc = Some(PredictorSpec::Ctra);
        let jobs = schedule(&with_mc).unwrap();
        assert_eq!(jobs.len(), 9 * 3 * 16, "the paper's 11 tasks and MC's 5");
        with_mc.arms.push(Arm::Radio);
        let radio_mc = schedule(&with_mc)
            .unwrap()
            .into_iter()
            .filter(|(_, j)| matches!(j.delay, LapDelay::Radio))
            .filter(|(_, j)| j.mode == ControlMode::Ptgc)
            .count();
        assert_eq!(radio_mc, 9 * 3 * 2, "PTGC(CTRA) and PTGC(MC) on the radio");
        let e = "tarce=x.csv".parse::<Arm>().unwrap_err();
        assert!(
            e.contains("unknown arm") && e.contains("ctra, mc, radio"),
            "{e}"
        );
        let e = schedule(&config(vec![Arm::Trace("/nonexistent/t.csv".into())]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/t.csv"), "{e}");
        let e = schedule(&config(vec![])).unwrap_err().to_string();
        assert!(e.contains("at least one arm"), "{e}");
    }
}
