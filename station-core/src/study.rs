//! The design of the paper's user study (§V-C), shared by `ptgc-lab study`
//! (a simulated cohort in lock-step) and `operator-station study` (a
//! person, or a simulated participant standing in, over the network), so
//! that a simulated and a human cohort drive the same schedule.
//!
//! Every participant drives 11 tasks — DC at 0 ms, then DC and PTGC at
//! 200, 400, 600, 800 and 1000 ms ([`LEVELS_MS`]) — three times each, in an
//! order shuffled per participant ([`shuffled`]): the participant's place
//! in the cohort and the study's seed pick the order. The paper numbered
//! its participants P1 … P9; a participant's id ends in that number
//! ([`participant_slot`]), so `P3` at the window gets the order of the
//! third participant of `ptgc-lab study` with the same seed.

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;

use crate::runs::{Cell, RunRow, TaskDelay};

/// The paper's constant loop delays besides 0 ms, ms.
pub const LEVELS_MS: [u64; 5] = [200, 400, 600, 800, 1000];
/// Repetitions of each task in the paper.
pub const REPETITIONS: u32 = 3;
/// The name of the paper's variable radio delay (180–550 ms), as a task's
/// delay and as netem's preset.
pub const RADIO: &str = "radio";

/// Why a design cannot be had or does not fit the runs given.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StudyError {
    /// A participant id that does not end in the participant's number.
    #[error(
        "participant id {0:?} does not end in the participant's number (P1, H07, …): the number picks the participant's order of the tasks"
    )]
    NoNumber(String),
    /// No repetitions asked for.
    #[error("a study needs at least one repetition")]
    NoRepetitions,
    /// A run already recorded that the design does not have.
    #[error("{0}")]
    NotInDesign(String),
}

/// The paper's tasks in the order `ptgc-lab study` lists them: DC at 0 ms,
/// then DC and PTGC (with `predictor`) at each of [`LEVELS_MS`], then, with
/// `radio`, DC and PTGC on the radio delay.
pub fn paper_tasks(predictor: &str, radio: bool) -> Vec<Cell> {
    let both = |delay: TaskDelay| [Cell::dc(delay.clone()), Cell::ptgc(predictor, delay)];
    let mut tasks = vec![Cell::dc(TaskDelay::Constant(0))];
    tasks.extend(
        LEVELS_MS
            .iter()
            .flat_map(|&ms| both(TaskDelay::Constant(ms))),
    );
    if radio {
        tasks.extend(both(TaskDelay::Named(RADIO.to_owned())));
    }
    tasks
}

/// Each task `repetitions` times, shuffled for the participant in `slot`
/// (from 0) of a study seeded with `seed`; the repetitions count from 1.
pub fn shuffled<T: Clone>(tasks: &[T], repetitions: u32, seed: u64, slot: usize) -> Vec<(T, u32)> {
    let mut runs: Vec<(T, u32)> = tasks
        .iter()
        .flat_map(|t| (1..=repetitions).map(move |r| (t.clone(), r)))
        .collect();
    let mut rng = StdRng::seed_from_u64(seed ^ (slot as u64).wrapping_mul(0x9e37_79b9));
    runs.shuffle(&mut rng);
    runs
}

/// The place in the cohort (from 0) of the participant `id`: its number at
/// the end, less one (`P1` → 0, `H07` → 6).
pub fn participant_slot(id: &str) -> Result<usize, StudyError> {
    let digits = id.len() - id.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    id[id.len() - digits..]
        .parse::<usize>()
        .ok()
        .filter(|n| *n >= 1)
        .map(|n| n - 1)
        .ok_or_else(|| StudyError::NoNumber(id.to_owned()))
}

/// One run of a participant's schedule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScheduledRun {
    /// Its place in the schedule, from 1.
    pub order: usize,
    /// The task.
    pub task: Cell,
    /// Which repetition of the task, from 1.
    pub repetition: u32,
}

impl ScheduledRun {
    /// Whether `row` is the result of this run.
    pub fn is(&self, row: &RunRow) -> bool {
        self.task.contains(row) && row.repetition == self.repetition
    }
}

/// One participant's scored runs, in the order they drive them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Design {
    /// Who drives.
    pub participant: String,
    /// The runs, in order.
    pub runs: Vec<ScheduledRun>,
}

impl Design {
    /// `tasks` (from [`paper_tasks`]) `repetitions` times in the order of
    /// `participant` in a study seeded with `seed`.
    pub fn new(
        participant: &str,
        seed: u64,
        tasks: &[Cell],
        repetitions: u32,
    ) -> Result<Self, StudyError> {
        if repetitions == 0 {
            return Err(StudyError::NoRepetitions);
        }
        let slot = participant_slot(participant)?;
        Ok(Self {
            participant: participant.to_owned(),
            runs: shuffled(tasks, repetitions, seed, slot)
                .into_iter()
                .enumerate()
                .map(|(i, (task, repetition))| ScheduledRun {
                    order: i + 1,
                    task,
                    repetition,
                })
                .collect(),
        })
    }

    /// The runs still to drive, in order, given the rows already recorded:
    /// a session resumed drives each run once. A row of another participant
    /// or of a run the design does not have is an error: the directory
    /// holds another session.
    pub fn remaining(&self, done: &[RunRow]) -> Result<Vec<&ScheduledRun>, StudyError> {
        for row in done {
            if row.participant != self.participant {
                return Err(StudyError::NotInDesign(format!(
                    "a run of {} is recorded, but this session is {}'s",
                    row.participant, self.participant
                )));
            }
            if !self.runs.iter().any(|run| run.is(row)) {
                return Err(StudyError::NotInDesign(format!(
                    "{} repetition {} is recorded, but the design has no such run",
                    Cell::of(row),
                    row.repetition
                )));
            }
        }
        Ok(self
            .runs
            .iter()
            .filter(|run| !done.iter().any(|row| run.is(row)))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use protocol::ControlMode;

    use super::*;

    #[test]
    fn the_papers_design_is_33_runs_in_an_order_of_each_participants_own() {
        let tasks = paper_tasks("mc", false);
        assert_eq!(tasks.len(), 11);
        let p1 = Design::new("P1", 7, &tasks, REPETITIONS).unwrap();
        let p2 = Design::new("P2", 7, &tasks, REPETITIONS).unwrap();
        assert_eq!(p1.runs.len(), 33);
        assert_ne!(
            p1.runs, p2.runs,
            "each participant has an order of their own"
        );
        assert_eq!(
            Design::new("H01", 7, &tasks, REPETITIONS).unwrap().runs,
            p1.runs,
            "the number, not the letters, picks the order"
        );
        let mut seen: Vec<(String, u32)> = p1
            .runs
            .iter()
            .map(|r| (r.task.to_string(), r.repetition))
            .collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), 33, "every task and repetition once");
        assert!(p1.runs.iter().all(|r| (1..=3).contains(&r.repetition)));
        assert_eq!(
            p1.runs.iter().map(|r| r.order).collect::<Vec<_>>(),
            (1..=33).collect::<Vec<_>>()
        );
        let radio = paper_tasks("ctra", true);
        assert_eq!(radio.len(), 13);
        assert_eq!(
            radio[12],
            Cell::ptgc("ctra", TaskDelay::Named("radio".into()))
        );
    }

    #[test]
    fn ids_without_a_number_are_refused_by_name() {
        assert_eq!(participant_slot("P9"), Ok(8));
        assert_eq!(participant_slot("subject-012"), Ok(11));
        for bad in ["alice", "P0", ""] {
            let e = participant_slot(bad).unwrap_err().to_string();
            assert!(
                e.contains(&format!("{bad:?}")) && e.contains("number"),
                "{e}"
            );
        }
        let e = Design::new("P1", 1, &paper_tasks("mc", false), 0).unwrap_err();
        assert_eq!(e, StudyError::NoRepetitions);
    }

    fn row(run: &ScheduledRun, participant: &str) -> RunRow {
        RunRow {
            participant: participant.to_owned(),
            control: run.task.control,
            predictor: run.task.predictor.clone(),
            delay_ms: run.task.delay.clone(),
            repetition: run.repetition,
            tct_s: 60.0,
            d2c_m2: 100.0,
            se_deg: 3.0,
            valid: true,
            collisions: None,
            emergency_brakes: None,
        }
    }

    #[test]
    fn a_resumed_session_drives_what_is_left_in_order_and_refuses_another_sessions_runs() {
        let design = Design::new("P4", 3, &paper_tasks("mc", false), REPETITIONS).unwrap();
        let done: Vec<RunRow> = [0, 1, 5]
            .iter()
            .map(|&i| row(&design.runs[i], "P4"))
            .collect();
        let left = design.remaining(&done).unwrap();
        assert_eq!(left.len(), 30);
        assert_eq!(left[0].order, 3);
        assert_eq!(left[3].order, 7);
        let other = [row(&design.runs[0], "P5")];
        let e = design.remaining(&other).unwrap_err().to_string();
        assert!(e.contains("P5") && e.contains("P4's"), "{e}");
        let mut stray = row(&design.runs[0], "P4");
        stray.control = ControlMode::Ptgc;
        stray.predictor = Some("ctra".into());
        let e = design.remaining(&[stray]).unwrap_err().to_string();
        assert!(
            e.contains("PTGC (ctra)") && e.contains("no such run"),
            "{e}"
        );
    }
}
