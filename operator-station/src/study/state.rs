//! `DIR/session.toml`: whose session a study directory holds, with which
//! design, and how far its training got (the scored runs are in
//! `runs.csv`). Written whole by rename (`station_core::runs::write_whole`),
//! like `runs.csv`, so a crash leaves the old file or the new one.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use station_core::runs::write_whole;

use super::{StudyError, StudyOptions};

/// The file's name in the study's directory.
pub const FILE: &str = "session.toml";

/// A study session's state.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionState {
    /// The participant.
    pub participant: String,
    /// The design's seed.
    pub seed: u64,
    /// Whether the design has the radio tasks.
    pub radio: bool,
    /// PTGC's predictor.
    pub predictor: String,
    /// The road's name.
    pub road: String,
    /// Training runs completed.
    pub training_done: usize,
    /// Runs begun, completed or not (each has its recording).
    pub attempts: u64,
}

impl SessionState {
    /// The state in `dir`, checked against `options` (another design's
    /// directory is refused, naming what differs), or a new one.
    pub fn load_or_create(dir: &Path, options: &StudyOptions) -> Result<Self, StudyError> {
        let road = road_name(options)?;
        let fresh = Self {
            participant: options.participant.clone(),
            seed: options.seed,
            radio: options.radio,
            predictor: options.predictor.clone(),
            road,
            training_done: 0,
            attempts: 0,
        };
        let path = dir.join(FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                fresh.save(dir)?;
                return Ok(fresh);
            }
            Err(e) => return Err(file_error(&path, e)),
        };
        let found: Self = toml::from_str(&text).map_err(|e| StudyError::File {
            path: path.clone(),
            message: format!("not a study session's state: {e}"),
        })?;
        let differs: Vec<String> = [
            (
                "participant",
                found.participant != fresh.participant,
                &found.participant,
                &fresh.participant,
            ),
            (
                "predictor",
                found.predictor != fresh.predictor,
                &found.predictor,
                &fresh.predictor,
            ),
            ("road", found.road != fresh.road, &found.road, &fresh.road),
        ]
        .into_iter()
        .filter(|(_, differs, _, _)| *differs)
        .map(|(field, _, was, now)| format!("{field} {was:?} (now {now:?})"))
        .chain(
            (found.seed != fresh.seed).then(|| format!("seed {} (now {})", found.seed, fresh.seed)),
        )
        .chain(
            (found.radio != fresh.radio)
                .then(|| format!("radio {} (now {})", found.radio, fresh.radio)),
        )
        .collect();
        if !differs.is_empty() {
            return Err(StudyError::File {
                path,
                message: format!(
                    "this directory holds another session: {}; resume it with the same flags, or give another --out",
                    differs.join(", ")
                ),
            });
        }
        Ok(found)
    }

    /// Writes the state to `dir/session.toml`, whole.
    pub fn save(&self, dir: &Path) -> Result<(), StudyError> {
        let path = dir.join(FILE);
        let text = toml::to_string(self).map_err(|e| StudyError::File {
            path: path.clone(),
            message: e.to_string(),
        })?;
        write_whole(&path, text.as_bytes()).map_err(|e| file_error(&path, e))
    }
}

fn file_error(path: &Path, e: std::io::Error) -> StudyError {
    StudyError::File {
        path: PathBuf::from(path),
        message: e.to_string(),
    }
}

/// The road's name, from its file (or the paper's test road).
fn road_name(options: &StudyOptions) -> Result<String, StudyError> {
    let road =
        road::RoadNetwork::load_or_test_road(options.session.road.as_deref()).map_err(|e| {
            StudyError::File {
                path: options.session.road.clone().unwrap_or_default(),
                message: e.to_string(),
            }
        })?;
    Ok(road.name)
}
