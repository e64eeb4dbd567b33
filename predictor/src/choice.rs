//! Which predictor drives PTGC (`--predictor ctra|mc|m|c`), and the learned
//! ones' fallback to CTRA.

use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use protocol::Trajectory;
use vehicle_control::bev::Bev;
use vehicle_control::history::PredictorInput;
use vehicle_control::predictor::{Ctra, Horizon, PredictError, Predictor};

use crate::{Kind, Learned};

/// A predictor by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    /// The paper's baseline, in closed form.
    Ctra,
    /// A learned model (its shipped weights unless a file is named).
    Learned(Kind),
}

impl std::str::FromStr for Choice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "ctra" => Ok(Self::Ctra),
            other => other
                .parse()
                .map(Self::Learned)
                .map_err(|_| format!("no predictor {other:?}: ctra, mc, m or c")),
        }
    }
}

impl std::fmt::Display for Choice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Ctra => f.write_str("ctra"),
            Self::Learned(kind) => f.write_str(kind.name()),
        }
    }
}

/// What the fallback did, for whoever runs it to report (the core logs
/// nothing itself).
#[derive(Debug, Default)]
pub struct FallbackNotices {
    count: AtomicU64,
    last: Mutex<Option<String>>,
}

impl FallbackNotices {
    /// Predictions CTRA made because the learned model could not.
    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    /// Why the latest one fell back.
    pub fn last_reason(&self) -> Option<String> {
        self.last.lock().ok().and_then(|l| l.clone())
    }
}

/// A learned model that hands over to CTRA for any input it cannot take
/// (a NaN in the history, no or a broken BEV, a failed model) and counts it.
#[derive(Debug)]
pub struct Fallback {
    learned: Learned,
    ctra: Ctra,
    notices: Arc<FallbackNotices>,
}

impl Fallback {
    /// `learned`, with `ctra` behind it.
    pub fn new(learned: Learned, ctra: Ctra) -> Self {
        Self {
            learned,
            ctra,
            notices: Arc::default(),
        }
    }

    /// Where the fallbacks are counted.
    pub fn notices(&self) -> Arc<FallbackNotices> {
        self.notices.clone()
    }
}

impl Predictor for Fallback {
    fn predict(
        &mut self,
        input: &PredictorInput,
        bev: Option<&Bev>,
        horizon: &Horizon,
    ) -> Result<Vec<Trajectory>, PredictError> {
        match self.learned.predict(input, bev, horizon) {
            Ok(t) => Ok(t),
            Err(e) => {
                self.notices.count.fetch_add(1, Ordering::Relaxed);
                if let Ok(mut last) = self.notices.last.lock() {
                    *last = Some(e.to_string());
                }
                self.ctra.predict(input, bev, horizon)
            }
        }
    }
}
