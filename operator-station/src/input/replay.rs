//! Input events with their times, as JSON lines: `--record-input FILE`
//! writes what the devices did, `--input-replay FILE` plays such a file back
//! as if a device did it again (tests, demonstrations, bug reports).
//!
//! ```text
//! {"t":0.0,"kind":"connected","device":"Logitech G27 Racing Wheel"}
//! {"t":0.5,"kind":"axis","axis":"RightZ","code":196613,"value":-0.2}
//! {"t":0.52,"kind":"button","button":"South","code":304,"value":1.0}
//! {"t":9.0,"kind":"disconnected"}
//! ```
//!
//! `t` is seconds from when the station first held control (what came
//! before is recorded at 0), so a replay drives once the car can be driven.

use std::fs::File;
use std::io::{BufRead as _, BufReader, BufWriter, Write as _};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::InputEvent;

/// An event and when it happened.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimedEvent {
    /// Seconds.
    pub t: f64,
    /// What happened.
    #[serde(flatten)]
    pub event: InputEvent,
}

/// Why an event file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading or writing it failed.
    #[error("input events {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A line is not an event.
    #[error("input events {path}, line {line}: {reason}")]
    Line {
        /// The file.
        path: PathBuf,
        /// Its number, from 1.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

/// A recorded sequence being played back.
#[derive(Debug, Clone)]
pub struct Replay {
    events: Vec<TimedEvent>,
    next: usize,
}

impl Replay {
    /// Reads an event file: one event per line, times not decreasing.
    pub fn load(path: &Path) -> Result<Self, ReplayError> {
        let io = |source| ReplayError::Io {
            path: path.to_owned(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let mut events: Vec<TimedEvent> = Vec::new();
        for (index, line) in BufReader::new(file).lines().enumerate() {
            let line = line.map_err(io)?;
            if line.trim().is_empty() {
                continue;
            }
            let bad = |reason: String| ReplayError::Line {
                path: path.to_owned(),
                line: index + 1,
                reason,
            };
            let event: TimedEvent = serde_json::from_str(&line).map_err(|e| bad(e.to_string()))?;
            if !(event.t.is_finite() && event.t >= 0.0) {
                return Err(bad(format!("t is {}; allowed: 0 s or more", event.t)));
            }
            if events.last().is_some_and(|last| event.t < last.t) {
                return Err(bad(format!("t is {} s, before the line above", event.t)));
            }
            events.push(event);
        }
        Ok(Self { events, next: 0 })
    }

    /// The events due by `elapsed` seconds of the replay.
    pub fn due(&mut self, elapsed: f64) -> &[TimedEvent] {
        let start = self.next;
        while self.next < self.events.len() && self.events[self.next].t <= elapsed {
            self.next += 1;
        }
        &self.events[start..self.next]
    }

    /// Whether every event has been played.
    pub fn finished(&self) -> bool {
        self.next == self.events.len()
    }
}

/// Writes events as they happen.
#[derive(Debug)]
pub struct Recorder {
    path: PathBuf,
    out: BufWriter<File>,
}

impl Recorder {
    /// Creates (or truncates) the file.
    pub fn create(path: &Path) -> Result<Self, ReplayError> {
        let file = File::create(path).map_err(|source| ReplayError::Io {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self {
            path: path.to_owned(),
            out: BufWriter::new(file),
        })
    }

    /// Writes one event, at once (a crash loses nothing written).
    pub fn write(&mut self, event: TimedEvent) -> Result<(), ReplayError> {
        let io = |source| ReplayError::Io {
            path: self.path.clone(),
            source,
        };
        let line = serde_json::to_string(&event).map_err(|e| io(e.into()))?;
        writeln!(self.out, "{line}").map_err(io)?;
        self.out.flush().map_err(io)
    }
}

#[cfg(test)]
mod tests {
    use gilrs::Button;

    use super::*;
    use crate::input::DeviceName;

    #[test]
    fn a_recording_replays_in_time() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.jsonl");
        let mut recorder = Recorder::create(&path).unwrap();
        let press = InputEvent::Button {
            button: Button::South,
            code: 304,
            value: 1.0,
        };
        let connected = InputEvent::Connected {
            device: DeviceName::new("Pad"),
        };
        for (t, event) in [
            (0.0, connected),
            (0.5, press),
            (1.0, InputEvent::Disconnected),
        ] {
            recorder.write(TimedEvent { t, event }).unwrap();
        }
        drop(recorder);
        let mut replay = Replay::load(&path).unwrap();
        assert_eq!(replay.due(0.1).len(), 1);
        assert!(replay.due(0.3).is_empty());
        assert_eq!(replay.due(0.7)[0].event, press);
        assert!(!replay.finished());
        assert_eq!(replay.due(5.0).len(), 1);
        assert!(replay.finished());
    }

    #[test]
    fn bad_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.jsonl");
        let check = |text: &str, wanted: &str| {
            std::fs::write(&path, text).unwrap();
            let error = Replay::load(&path).unwrap_err().to_string();
            assert!(error.contains(wanted), "{error}");
        };
        check(
            "{\"t\":0,\"kind\":\"disconnected\"}\n{\"t\":1,\"kind\":\"jump\"}\n",
            "line 2",
        );
        check("{\"t\":-1,\"kind\":\"disconnected\"}\n", "t is -1");
        check(
            "{\"t\":2,\"kind\":\"disconnected\"}\n{\"t\":1,\"kind\":\"disconnected\"}\n",
            "before the line above",
        );
        check("not json", "line 1");
    }
}
