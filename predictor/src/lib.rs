//! The learned intent predictor of PTGC (paper §III): the M, C and MC models
//! in candle (pure Rust, CPU), their inputs ([`features`]), the multimodal
//! loss of eq. 7–10 ([`loss`]), windows of driving and training
//! ([`train`]), and [`Learned`], the [`Predictor`] that drives PTGC with a
//! shipped weights file.
//!
//! A weights file `NAME.safetensors` has a card `NAME.toml` beside it
//! ([`Card`]): which model, how many modes, and what it learned from.
//!
//! This is a core crate: candle computes, nothing here reads a clock or
//! touches a socket; files are read only by [`Learned::load`] and written by
//! the trainer.

mod choice;
pub mod features;
pub mod loss;
pub mod model;
pub mod train;

pub use choice::{Choice, Fallback, FallbackNotices};

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use protocol::{Trajectory, TrajectoryPoint};
use serde::{Deserialize, Serialize};
use vehicle_control::bev::Bev;
use vehicle_control::history::PredictorInput;
use vehicle_control::predictor::{Horizon, PredictError, Predictor};

use features::{FUTURE_STEPS, HISTORY_FEATURES, HISTORY_STEPS, STEP_S};
pub use model::{Kind, Model, ModelConfig};

/// The slowest anchor the models predict for, m/s (slower: CTRA).
pub const MIN_SPEED: f64 = vehicle_control::predictor::LEARNED_MIN_SPEED;

/// The weights shipped in the repository, by model.
pub fn shipped(kind: Kind) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("weights")
        .join(format!("{}.safetensors", kind.name()))
}

/// What a weights file is and where it came from (`NAME.toml` beside
/// `NAME.safetensors`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Card {
    /// The model's shape.
    pub model: ModelConfig,
    /// The operator model the data was driven by (the cohort file and its
    /// calibration), so that a changed operator means retraining.
    pub operator_model: String,
    /// How the data was made: roads, windows, seed, split.
    pub data: String,
    /// The training's seed.
    pub seed: u64,
    /// Epochs trained.
    pub epochs: usize,
    /// α of eq. 10.
    pub alpha: f64,
    /// The validation loss (L_all) after the last epoch.
    pub validation_loss: f64,
    /// The validation minADE over 2 s after the last epoch, m.
    pub validation_min_ade_m: f64,
    /// Wall-clock training time, s.
    pub training_s: f64,
}

impl Card {
    /// The card beside `weights`.
    pub fn path(weights: &Path) -> PathBuf {
        weights.with_extension("toml")
    }
}

/// Why a weights file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The card is not a card.
    #[error("{path}: not a weights card: {source}")]
    Card {
        /// The file.
        path: PathBuf,
        /// Why.
        source: toml::de::Error,
    },
    /// The weights do not fit the card's model (missing or misshapen
    /// tensors, or not a safetensors file).
    #[error("{path}: the weights do not fit a {kind:?} model with {modes} modes: {reason}")]
    Weights {
        /// The file.
        path: PathBuf,
        /// The card's model.
        kind: Kind,
        /// The card's modes.
        modes: usize,
        /// What candle said.
        reason: String,
    },
}

/// One predicted mode: its probability and its positions at 0.1 … 2 s, m.
pub type Mode = (f64, Vec<[f64; 2]>);

/// A model with its weights, ready to predict (a clone shares them).
#[derive(Debug, Clone)]
pub struct Learned {
    model: Model,
    card: Card,
}

impl Learned {
    /// Loads `weights` (safetensors) and its card.
    pub fn load(weights: &Path) -> Result<Self, LoadError> {
        let card_path = Card::path(weights);
        let text = std::fs::read_to_string(&card_path).map_err(|source| LoadError::Read {
            path: card_path.clone(),
            source,
        })?;
        let card: Card = toml::from_str(&text).map_err(|source| LoadError::Card {
            path: card_path,
            source,
        })?;
        let bad = |reason: String| LoadError::Weights {
            path: weights.to_path_buf(),
            kind: card.model.kind,
            modes: card.model.modes,
            reason,
        };
        if !weights.exists() {
            return Err(LoadError::Read {
                path: weights.to_path_buf(),
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            });
        }
        let tensors = candle_core::safetensors::load(weights, &Device::Cpu)
            .map_err(|e| bad(e.to_string()))?;
        let expected = tensors.len();
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
        let model = Model::new(card.model, vb).map_err(|e| bad(e.to_string()))?;
        let used = train::parameter_count(card.model).map_err(|e| bad(e.to_string()))?;
        if used != expected {
            return Err(bad(format!(
                "the file has {expected} tensors, the model {used}"
            )));
        }
        Ok(Self { model, card })
    }

    /// From a model in memory (the trainer's).
    pub fn new(model: Model, card: Card) -> Self {
        Self { model, card }
    }

    /// The weights' card.
    pub fn card(&self) -> &Card {
        &self.card
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The N modes for one input: positions at 0.1 … 2 s and probabilities.
    pub fn modes(
        &self,
        input: &PredictorInput,
        bev: Option<&Bev>,
    ) -> Result<Vec<Mode>, PredictError> {
        check_learned_from(input)?;
        let (history, bev, base) = self.features(input, bev)?;
        let model_error = |e: candle_core::Error| PredictError::Model(e.to_string());
        let out = self
            .model
            .forward(&history, &bev, &base)
            .map_err(model_error)?;
        let probabilities = candle_nn::ops::softmax_last_dim(&out.logits)
            .and_then(|p| p.squeeze(0)?.to_vec1::<f32>())
            .map_err(model_error)?;
        let positions = out
            .positions
            .squeeze(0)
            .and_then(|p| p.to_vec3::<f32>())
            .map_err(model_error)?;
        let modes: Vec<Mode> = probabilities
            .iter()
            .zip(positions)
            .map(|(&p, points)| {
                (
                    f64::from(p),
                    points
                        .iter()
                        .map(|xy| [f64::from(xy[0]), f64::from(xy[1])])
                        .collect(),
                )
            })
            .collect();
        if modes
            .iter()
            .any(|(p, pts)| !p.is_finite() || pts.iter().flatten().any(|v| !v.is_finite()))
        {
            return Err(PredictError::Model(
                "the model's output is not finite".into(),
            ));
        }
        Ok(modes)
    }

    /// The model's three inputs as tensors: the history, the BEV and the
    /// CTRA base (zeros for what its kind does not take: C knows no motion
    /// and corrects no CTRA).
    fn features(
        &self,
        input: &PredictorInput,
        bev: Option<&Bev>,
    ) -> Result<(Tensor, Tensor, Tensor), PredictError> {
        let ModelConfig {
            kind,
            bev_cells: cells,
            ..
        } = self.model.config();
        let input_error = |e: features::FeatureError| PredictError::Input(e.to_string());
        let device = Device::Cpu;
        let history = if kind.motion() {
            features::history(input).map_err(input_error)?
        } else {
            vec![0.0; HISTORY_STEPS * HISTORY_FEATURES]
        };
        let bev = if kind.context() {
            let bev = bev.ok_or_else(|| {
                PredictError::Input(format!(
                    "the {} model needs a BEV and none was given",
                    kind.name()
                ))
            })?;
            features::bev(bev, cells).map_err(input_error)?
        } else {
            vec![0; 2 * cells * cells]
        };
        let base = if kind.motion() {
            features::ctra_base(input).map_err(input_error)?
        } else {
            vec![0.0; FUTURE_STEPS * 2]
        };
        let model_error = |e: candle_core::Error| PredictError::Model(e.to_string());
        let history = Tensor::from_vec(history, (1, HISTORY_STEPS, HISTORY_FEATURES), &device)
            .map_err(model_error)?;
        let bev = Tensor::from_vec(bev, (1, 2, cells, cells), &device)
            .and_then(|t| t.to_dtype(DType::F32))
            .map_err(model_error)?;
        let base = Tensor::from_vec(base, (1, FUTURE_STEPS, 2), &device).map_err(model_error)?;
        Ok((history, bev, base))
    }
}

/// The windows the model learned from start 3 s into a lap, with a command
/// at every sample and the car under way: outside that (a lease's first
/// seconds, a standing car) its output means nothing.
fn check_learned_from(input: &PredictorInput) -> Result<(), PredictError> {
    if input.samples.iter().any(|s| s.command.is_none()) {
        return Err(PredictError::Input(
            "the history goes back before the lease's first command; the model learned only from full histories".into(),
        ));
    }
    let speed = input.samples.last().map_or(0.0, |s| s.state.speed);
    if speed < MIN_SPEED {
        return Err(PredictError::Input(format!(
            "the car is at {speed:.2} m/s; the model learned only from a car under way (at least {MIN_SPEED} m/s)"
        )));
    }
    Ok(())
}

impl Predictor for Learned {
    fn predict(
        &mut self,
        input: &PredictorInput,
        bev: Option<&Bev>,
        horizon: &Horizon,
    ) -> Result<Vec<Trajectory>, PredictError> {
        let longest = STEP_S * FUTURE_STEPS as f64;
        if horizon.duration().as_secs_f64() > longest + 1e-9 {
            return Err(PredictError::Input(format!(
                "a horizon of {:?}: the model predicts {longest} s",
                horizon.duration()
            )));
        }
        let start = input
            .samples
            .last()
            .ok_or(PredictError::EmptyHistory)?
            .state;
        let modes = self.modes(input, bev)?;
        // The probabilities are f32 softmax outputs; they sum to 1 within
        // float error, and the wire wants it within its tolerance.
        let sum: f64 = modes.iter().map(|(p, _)| p).sum();
        Ok(modes
            .into_iter()
            .map(|(p, points)| Trajectory {
                probability: p / sum,
                points: resample(&start, &points, horizon),
            })
            .collect())
    }
}

/// A mode's points (0.1 … 2 s, with the anchor at t = 0 before them) at the
/// horizon's times, linearly interpolated between knots; at each knot yaw
/// along the path and speed from central differences (one-sided at the
/// ends), the anchor's own at t = 0.
fn resample(
    start: &vehicle_control::PlanarState,
    points: &[[f64; 2]],
    horizon: &Horizon,
) -> Vec<TrajectoryPoint> {
    let mut path = Vec::with_capacity(points.len() + 1);
    path.push([start.x, start.y]);
    path.extend_from_slice(points);
    let last = path.len() - 1;
    let mut yaw = start.yaw;
    let knots: Vec<(f64, f64)> = (0..=last)
        .map(|k| {
            if k == 0 {
                return (start.yaw, start.speed.max(0.0));
            }
            let (a, b) = (path[k - 1], path[(k + 1).min(last)]);
            let span = if k == last { 1.0 } else { 2.0 } * STEP_S;
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            // A standing car keeps its heading.
            if dx.hypot(dy) > 1e-3 {
                yaw = start.yaw + road::wrap_angle(dy.atan2(dx) - start.yaw);
            }
            (yaw, dx.hypot(dy) / span)
        })
        .collect();
    horizon
        .times()
        .map(|t| {
            let f = (t / STEP_S).clamp(0.0, last as f64);
            let i = (f.floor() as usize).min(last - 1);
            let w = f - i as f64;
            let (a, b) = (path[i], path[i + 1]);
            let ((ya, va), (yb, vb)) = (knots[i], knots[i + 1]);
            TrajectoryPoint {
                t,
                x: a[0] + w * (b[0] - a[0]),
                y: a[1] + w * (b[1] - a[1]),
                yaw: road::wrap_angle(ya + w * road::wrap_angle(yb - ya)),
                speed: va + w * (vb - va),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn resampled_modes_head_along_the_path() {
        // A circle of 20 m at 10 m/s: yaw ω·t, ω = 0.5 rad/s.
        let (radius, omega) = (20.0, 0.5);
        let points: Vec<[f64; 2]> = (1..=FUTURE_STEPS)
            .map(|k| {
                let a = omega * k as f64 * STEP_S;
                [radius * a.sin(), radius * (1.0 - a.cos())]
            })
            .collect();
        let start = vehicle_control::PlanarState {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            speed: 10.0,
        };
        let horizon = Horizon::new(Duration::from_secs(2), Duration::from_millis(50)).unwrap();
        let out = resample(&start, &points, &horizon);
        assert_eq!(out.len(), 41);
        // Central differences are exact on a circle; the last knot's is one-sided.
        for p in out.iter().filter(|p| p.t <= 1.9 + 1e-9) {
            assert!((p.yaw - omega * p.t).abs() < 2e-3, "{p:?}");
            assert!((p.speed - 10.0).abs() < 0.05, "{p:?}");
        }
        let a = omega * 2.0;
        assert!((out[40].x - radius * a.sin()).abs() < 1e-9);
    }
}
