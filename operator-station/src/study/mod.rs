//! `operator-station study --participant ID --out DIR`: the paper's study
//! protocol (§V-C, V-D) around one participant — a person at the window,
//! or a simulated participant of the cohort standing in (`--operator`).
//!
//! The design is `station_core::study`'s, the one `ptgc-lab study` runs a
//! simulated cohort through: the participant's number and the seed pick the
//! order of the 11 tasks × 3 repetitions. A training session that is not
//! scored comes first ([`training_tasks`]). For every run the study sets the
//! relay's delay through netem's HTTP control ([`crate::relay`]) and the
//! vehicle's framework with the control request, has the car put back at
//! the start, tells the participant what comes next (never the delay or
//! the framework) and waits for their start; the lap's validity (§V-D) is
//! decided when it ends and shown, and the run is appended to
//! `DIR/runs.csv` (`station_core::runs`, the columns of `ptgc-lab study`;
//! a scored run's repetition is 1–3, training runs are not in it), which is
//! rewritten whole by rename after every run. `DIR/session.toml` says whose
//! session it is and how far the training got, so a session interrupted
//! (window closed, crash, power) resumes where it stopped: a run cut short
//! is driven again, none is counted twice. Every run, cut short or not, is
//! recorded to its own MCAP file in `DIR/recordings/` (never overwritten),
//! with the participant and the task in its metadata.
//!
//! The experimenter's view ([`view`]) is this program's terminal (and
//! `DIR/experimenter.log`): the progress through the design, the hidden
//! condition of the run, the last runs' metrics and validity, and what the
//! relay and the vehicle measured.

mod state;
pub mod view;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use protocol::ControlMode;
use station_core::metrics::LapMetrics;
use station_core::runs::{Cell, RunRow, RunsError, TaskDelay, read_runs, write_runs};
use station_core::study::{Design, REPETITIONS, StudyError as DesignError, paper_tasks};

use crate::lock;
use crate::relay::{RelayControl, RelayError};
use crate::session::person::StudyPrompt;
use crate::session::{self, RunStart, SessionOptions, SessionSummary, StationError};
pub use state::SessionState;
use view::Experimenter;

/// The training session's runs, in order: DC without delay (the car, the
/// road and the controls on their own), then DC and PTGC at 600 ms, the
/// middle of the paper's levels, so that neither framework's first scored
/// run is the participant's first drive with it under delay.
pub fn training_tasks(predictor: &str) -> Vec<Cell> {
    vec![
        Cell::dc(TaskDelay::Constant(0)),
        Cell::dc(TaskDelay::Constant(600)),
        Cell::ptgc(predictor, TaskDelay::Constant(600)),
    ]
}

/// What the study runs.
#[derive(Debug, Clone)]
pub struct StudyOptions {
    /// The participant's id; it ends in their number (P1 … P9, H07).
    pub participant: String,
    /// Where the session's files go.
    pub out: PathBuf,
    /// Seeds the order (the same seed as `ptgc-lab study` gives the same
    /// orders).
    pub seed: u64,
    /// Add the radio tasks (DC and PTGC on netem's `radio`).
    pub radio: bool,
    /// PTGC's predictor, as the vehicle runs it and `runs.csv` names it.
    pub predictor: String,
    /// Training runs before the scored ones (the first of
    /// [`training_tasks`]).
    pub training_runs: usize,
    /// The relay's HTTP control, `host:port`.
    pub relay: String,
    /// The relay's link between station and vehicle (None: its only one).
    pub relay_link: Option<String>,
    /// A run not finished in this long is recorded as unfinished (invalid).
    pub run_time_limit: Duration,
    /// The session every run starts from: who drives, where, with what;
    /// the framework, laps, recording and start are the study's.
    pub session: SessionOptions,
}

/// Why the study could not go on.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The design or the runs recorded.
    #[error("{}: {error}", path.display())]
    Design {
        /// What is wrong.
        error: DesignError,
        /// The directory or file.
        path: PathBuf,
    },
    /// `runs.csv`.
    #[error(transparent)]
    Runs(#[from] RunsError),
    /// `session.toml`, the directory or the log.
    #[error("{}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The relay.
    #[error(transparent)]
    Relay(#[from] RelayError),
    /// A run's session.
    #[error("{what}: {source}")]
    Session {
        /// Which run.
        what: String,
        /// What failed.
        source: StationError,
    },
}

/// What a study session did.
#[derive(Debug, Clone, PartialEq)]
pub struct StudySummary {
    /// Scored runs recorded, of the design's.
    pub scored: (usize, usize),
    /// Training runs driven, of the training's.
    pub training: (usize, usize),
    /// Runs driven in this sitting (training and scored).
    pub driven_now: usize,
    /// The session was stopped before the design was done.
    pub interrupted: bool,
    /// `runs.csv`.
    pub runs_csv: PathBuf,
}

/// One run to drive: its task, and where it stands.
#[derive(Debug, Clone)]
struct Next {
    task: Cell,
    /// Scored: (place in the schedule from 1, repetition); None in training.
    scored: Option<(usize, u32)>,
    /// Its number among its kind, from 1, and how many there are.
    number: (usize, usize),
}

impl Next {
    fn label(&self) -> String {
        match self.scored {
            Some(_) => format!("run {} of {}", self.number.0, self.number.1),
            None => format!("training run {} of {}", self.number.0, self.number.1),
        }
    }

    /// Its label as a sentence begins.
    fn title(&self) -> String {
        let label = self.label();
        let mut chars = label.chars();
        chars
            .next()
            .map(|c| c.to_uppercase().chain(chars).collect())
            .unwrap_or_default()
    }

    /// The file stem of its recordings.
    fn stem(&self) -> String {
        match self.scored {
            Some((order, repetition)) => format!(
                "run{order:02}-{}-{}-rep{repetition}",
                mode_name(self.task.control),
                self.task.delay.to_string().replace(' ', "")
            ),
            None => format!("training{}", self.number.0),
        }
    }
}

fn mode_name(mode: ControlMode) -> &'static str {
    match mode {
        ControlMode::Dc => "dc",
        ControlMode::Ptgc => "ptgc",
    }
}

/// Runs the participant's session (or what is left of it) until it is
/// done or `stop` is set.
pub fn run(options: &StudyOptions, stop: &AtomicBool) -> Result<StudySummary, StudyError> {
    let runs_csv = options.out.join("runs.csv");
    let (design, mut state, mut rows) = open_study(options, &runs_csv)?;
    let training = training_tasks(&options.predictor);
    let training = &training[..options.training_runs.min(training.len())];
    let training_runs = training.len();
    let queue = queue(training, &design, &rows, &state, &runs_csv)?;
    let relay = RelayControl::connect(&options.relay, options.relay_link.as_deref())?;
    let mut view = Experimenter::open(&options.out, &options.participant)?;
    view.resumed(&state, rows.len(), design.runs.len(), training_runs);
    let window = options.session.driver.window();
    let mut driven_now = 0;
    let mut interrupted = false;
    // How the last run went, said again with what comes next.
    let mut verdict: Option<String> = None;
    for next in &queue {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        relay.set_delay(&next.task.delay)?;
        view.starting(next, &relay);
        let summary = match drive(options, &mut state, next, verdict.as_deref(), stop) {
            Ok(summary) => summary,
            // The window closed or Ctrl-C while the run was prepared.
            Err(_) if stop.load(Ordering::Relaxed) => {
                interrupted = true;
                break;
            }
            Err(e) => return Err(e),
        };
        let Some(metrics) = lap_of(&summary) else {
            // Stopped before the lap began: nothing to count.
            interrupted = true;
            break;
        };
        if stop.load(Ordering::Relaxed) && !metrics.completed {
            // Cut short by the stop, not by the time limit: driven again
            // on resume.
            interrupted = true;
            break;
        }
        driven_now += 1;
        record_run(options, (&mut state, &mut rows, &runs_csv), next, &metrics)?;
        view.finished(next, &metrics, &summary, &rows, &relay);
        let said = after_run(next, &metrics);
        if let Some(window) = window {
            lock(&window.screen).study = Some(StudyPrompt {
                text: format!("{said} The next run is being prepared."),
                waiting: false,
            });
        }
        verdict = Some(said);
    }
    let summary = StudySummary {
        scored: (rows.len(), design.runs.len()),
        training: (state.training_done, training_runs),
        driven_now,
        interrupted,
        runs_csv,
    };
    view.ended(&summary);
    Ok(summary)
}

/// The participant's design, their session's state (made now for a new
/// one) and the rows `runs_csv` already holds; the recordings' folder made.
fn open_study(
    options: &StudyOptions,
    runs_csv: &Path,
) -> Result<(Design, SessionState, Vec<RunRow>), StudyError> {
    let design = Design::new(
        &options.participant,
        options.seed,
        &paper_tasks(&options.predictor, options.radio),
        REPETITIONS,
    )
    .map_err(|error| StudyError::Design {
        error,
        path: options.out.clone(),
    })?;
    std::fs::create_dir_all(options.out.join("recordings")).map_err(|e| StudyError::File {
        path: options.out.clone(),
        message: format!("cannot create it: {e}"),
    })?;
    let state = SessionState::load_or_create(&options.out, options)?;
    let rows = if runs_csv.exists() {
        read_runs(runs_csv)?
    } else {
        Vec::new()
    };
    Ok((design, state, rows))
}

/// Keeps a run that was driven: a scored one as a row of `runs.csv`
/// (written at once), a training run in the session's state.
fn record_run(
    options: &StudyOptions,
    (state, rows, runs_csv): (&mut SessionState, &mut Vec<RunRow>, &Path),
    next: &Next,
    metrics: &LapMetrics,
) -> Result<(), StudyError> {
    match next.scored {
        Some((_, repetition)) => {
            rows.push(row(options, &next.task, repetition, metrics));
            write_runs(runs_csv, rows).map_err(StudyError::from)
        }
        None => {
            state.training_done = next.number.0;
            state.save(&options.out)
        }
    }
}

/// The runs still to drive: the rest of `training`, then the design's.
fn queue(
    training: &[Cell],
    design: &Design,
    rows: &[RunRow],
    state: &SessionState,
    runs_csv: &Path,
) -> Result<Vec<Next>, StudyError> {
    let remaining = design
        .remaining(rows)
        .map_err(|error| StudyError::Design {
            error,
            path: runs_csv.to_owned(),
        })?
        .into_iter()
        .map(|run| Next {
            task: run.task.clone(),
            scored: Some((run.order, run.repetition)),
            number: (run.order, design.runs.len()),
        });
    Ok(training
        .iter()
        .enumerate()
        .skip(state.training_done)
        .map(|(i, task)| Next {
            task: task.clone(),
            scored: None,
            number: (i + 1, training.len()),
        })
        .chain(remaining)
        .collect())
}

/// Drives one run: its session from the study's template.
fn drive(
    options: &StudyOptions,
    state: &mut SessionState,
    next: &Next,
    verdict: Option<&str>,
    stop: &AtomicBool,
) -> Result<SessionSummary, StudyError> {
    state.attempts += 1;
    state.save(&options.out)?;
    let record = recording_path(&options.out, &next.stem());
    let session = SessionOptions {
        mode: next.task.control,
        laps: Some(1),
        time_limit: options.run_time_limit,
        record: Some(record),
        run_start: Some(RunStart {
            prompt: match verdict {
                Some(said) => format!("{said}\n\n{}", before_run(next)),
                None => before_run(next),
            },
            metadata: metadata(options, next),
        }),
        ..options.session.clone()
    };
    session::run(&session, stop).map_err(|source| StudyError::Session {
        what: next.label(),
        source,
    })
}

/// `DIR/recordings/STEM.mcap`, or `STEM-2.mcap`, … where that exists: a
/// run driven again never overwrites the recording of its first try.
fn recording_path(out: &Path, stem: &str) -> PathBuf {
    let dir = out.join("recordings");
    (1..)
        .map(|attempt| match attempt {
            1 => dir.join(format!("{stem}.mcap")),
            n => dir.join(format!("{stem}-{n}.mcap")),
        })
        .find(|path| !path.exists())
        .unwrap_or_else(|| dir.join(format!("{stem}.mcap")))
}

/// What the recording of `next` says it is.
fn metadata(options: &StudyOptions, next: &Next) -> Vec<(String, String)> {
    let mut entries = vec![
        ("participant".to_owned(), options.participant.clone()),
        ("seed".to_owned(), options.seed.to_string()),
        (
            "control".to_owned(),
            mode_name(next.task.control).to_owned(),
        ),
        (
            "predictor".to_owned(),
            next.task.predictor.clone().unwrap_or_default(),
        ),
        (
            "delay_ms".to_owned(),
            match &next.task.delay {
                TaskDelay::Constant(ms) => ms.to_string(),
                TaskDelay::Named(name) => name.clone(),
            },
        ),
        ("vehicle".to_owned(), options.session.vehicle_id.to_string()),
    ];
    match next.scored {
        Some((order, repetition)) => {
            entries.push(("order".to_owned(), order.to_string()));
            entries.push(("repetition".to_owned(), repetition.to_string()));
        }
        None => entries.push(("training".to_owned(), next.number.0.to_string())),
    }
    entries
}

/// The lap a run drove: the one completed, or the one cut by the time limit.
fn lap_of(summary: &SessionSummary) -> Option<LapMetrics> {
    summary.laps.first().copied().or(summary.unfinished)
}

/// The run as a row of `runs.csv`.
fn row(options: &StudyOptions, task: &Cell, repetition: u32, m: &LapMetrics) -> RunRow {
    RunRow {
        participant: options.participant.clone(),
        control: task.control,
        predictor: task.predictor.clone(),
        delay_ms: task.delay.clone(),
        repetition,
        tct_s: m.tct,
        d2c_m2: m.d2c,
        se_deg: m.se,
        valid: m.is_valid(),
        // The station sees no collision and counts no brake.
        collisions: None,
        emergency_brakes: None,
    }
}

/// What the participant reads before a run.
fn before_run(next: &Next) -> String {
    let what = match next.scored {
        Some(_) => "",
        None => " (practice: not scored)",
    };
    format!(
        "{}{what}. Drive one lap, keeping to your lane, as quickly and as accurately as you can. Press Start (Enter) when you are ready.",
        next.title()
    )
}

/// What the participant reads after a run: whether it counts, never the
/// condition.
fn after_run(next: &Next, m: &LapMetrics) -> String {
    let invalid: Vec<String> = m.invalid().iter().map(ToString::to_string).collect();
    let verdict = if invalid.is_empty() {
        "valid".to_owned()
    } else {
        format!("not valid ({})", invalid.join(", "))
    };
    format!("{} done: {verdict}.", next.title())
}

#[cfg(test)]
mod tests;
