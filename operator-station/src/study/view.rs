//! The experimenter's view of a study session: this program's terminal,
//! read-only, and the same lines appended to `DIR/experimenter.log`. It
//! says what the participant is not told: each run's condition (framework,
//! predictor, delay, repetition), the progress through the design, the
//! last runs' metrics and validity, the relay's profile and the mean delay
//! it gave the run's packets, and the loop delay the vehicle measured in the
//! run.

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::Path;

use station_core::metrics::{LapMetrics, percentile};
use station_core::runs::{Cell, RunRow};

use super::{Next, SessionState, StudyError, StudySummary};
use crate::relay::{Applied, RelayControl};
use crate::session::SessionSummary;

/// The log's name in the study's directory.
pub const LOG: &str = "experimenter.log";
/// Runs listed after each run.
const LAST_RUNS: usize = 5;

/// The experimenter's view.
#[derive(Debug)]
pub struct Experimenter {
    participant: String,
    log: File,
    /// What the relay had applied when the run began.
    before: Option<Applied>,
}

impl Experimenter {
    /// Appends to `dir/experimenter.log`.
    pub fn open(dir: &Path, participant: &str) -> Result<Self, StudyError> {
        let path = dir.join(LOG);
        let log = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| StudyError::File {
                path,
                message: e.to_string(),
            })?;
        Ok(Self {
            participant: participant.to_owned(),
            log,
            before: None,
        })
    }

    /// Says a line on the terminal and in the log (a log that cannot be
    /// written loses the line, never the study).
    fn say(&mut self, line: &str) {
        let stamp = recording::wall_nanos() / 1_000_000_000;
        println!("[{}] {line}", self.participant);
        if let Err(e) = writeln!(self.log, "{stamp} [{}] {line}", self.participant) {
            tracing::warn!("{LOG}: {e}");
        }
    }

    /// Where the session stands as it starts.
    pub(super) fn resumed(
        &mut self,
        state: &SessionState,
        scored: usize,
        of: usize,
        training: usize,
    ) {
        let verb = if state.attempts == 0 {
            "new session"
        } else {
            "resuming"
        };
        self.say(&format!(
            "{verb}: training {}/{training}, {scored}/{of} scored runs recorded, {} runs begun before; seed {}, PTGC with {}, road {}",
            state.training_done.min(training),
            state.attempts,
            state.seed,
            state.predictor,
            state.road
        ));
    }

    /// A run is about to be prepared.
    pub(super) fn starting(&mut self, next: &Next, relay: &RelayControl) {
        let applied = relay.applied();
        let profile = match &applied {
            Ok(a) => a.forward.clone(),
            Err(e) => format!("relay not read: {e}"),
        };
        self.before = applied.ok();
        self.say(&format!(
            "{}: {} — relay link {}: {profile}",
            next.label(),
            condition(next),
            relay.link()
        ));
    }

    /// A run ended.
    pub(super) fn finished(
        &mut self,
        next: &Next,
        m: &LapMetrics,
        summary: &SessionSummary,
        rows: &[RunRow],
        relay: &RelayControl,
    ) {
        let at =
            |q| percentile(&summary.delays_ms, q).map_or("–".to_owned(), |d| format!("{d:.0}"));
        let ms = |mean: Option<f64>| mean.map_or("–".to_owned(), |m| format!("{m:.0}"));
        let applied = match (relay.applied(), self.before.take()) {
            (Ok(after), Some(before)) => {
                let (forward, reverse) = after.mean_since(&before);
                format!(
                    "the relay delayed the run's packets by {} ms to the vehicle, {} ms back (means)",
                    ms(forward),
                    ms(reverse)
                )
            }
            (Err(e), _) => format!("relay not read: {e}"),
            (Ok(_), None) => "relay not read before the run".to_owned(),
        };
        self.say(&format!(
            "{} done: {} · {} · loop delay measured by the vehicle p50 {} ms, p95 {} ms · {applied}",
            next.label(),
            metrics(m),
            verdict(m),
            at(0.5),
            at(0.95),
        ));
        if next.scored.is_some() {
            let valid = rows.iter().filter(|r| r.valid).count();
            self.say(&format!(
                "  {} scored runs recorded, {valid} valid; the last:",
                rows.len()
            ));
            for row in rows.iter().rev().take(LAST_RUNS).rev() {
                self.say(&format!(
                    "    {} repetition {}: TCT {:.1} s, D2C {:.1} m², SE {:.2}°, {}",
                    Cell::of(row),
                    row.repetition,
                    row.tct_s,
                    row.d2c_m2,
                    row.se_deg,
                    if row.valid { "valid" } else { "invalid" }
                ));
            }
        }
    }

    /// The session ended.
    pub(super) fn ended(&mut self, summary: &StudySummary) {
        let how = if summary.interrupted {
            "stopped; run the same command again to resume"
        } else if summary.scored.0 == summary.scored.1 {
            "the design is complete"
        } else {
            "ended"
        };
        self.say(&format!(
            "{how}: training {}/{}, {}/{} scored runs in {} ({} runs driven in this sitting)",
            summary.training.0,
            summary.training.1,
            summary.scored.0,
            summary.scored.1,
            summary.runs_csv.display(),
            summary.driven_now
        ));
    }
}

/// The hidden condition of a run.
fn condition(next: &Next) -> String {
    match next.scored {
        Some((_, repetition)) => format!("{} repetition {repetition}", next.task),
        None => format!("{} (training)", next.task),
    }
}

fn metrics(m: &LapMetrics) -> String {
    if m.completed {
        format!("TCT {:.1} s, D2C {:.1} m², SE {:.2}°", m.tct, m.d2c, m.se)
    } else {
        format!(
            "unfinished ({:.0} % in {:.1} s), D2C {:.1} m², SE {:.2}°",
            100.0 * m.lap_fraction,
            m.tct,
            m.d2c,
            m.se
        )
    }
}

fn verdict(m: &LapMetrics) -> String {
    let invalid: Vec<String> = m.invalid().iter().map(ToString::to_string).collect();
    if invalid.is_empty() {
        "valid".to_owned()
    } else {
        format!("invalid: {}", invalid.join(", "))
    }
}
