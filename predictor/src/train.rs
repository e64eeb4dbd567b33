//! Windows of driving (the dataset of §III-C), training with the loss of
//! eq. 10, and the errors of Tables I and II.
//!
//! A window is one anchor: its history ([`features::history`]), its BEV
//! ([`features::bev`]), the anchor's speed, the true positions at 0.1 … 2 s
//! in the anchor frame, and the road it was driven on (the split is by
//! road). [`Windows::save`] writes them as one safetensors file.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use rand::seq::SliceRandom;
use rand::{RngExt as _, SeedableRng};
use vehicle_control::PlanarState;
use vehicle_control::history::StateSample;
use vehicle_control::history::{CommandInput, HistorySample, PredictorInput};

use crate::features::{
    self, BEV_CELLS, FUTURE_STEPS, HISTORY_FEATURES, HISTORY_STEPS, SCALE_M, STEP_S,
};
use crate::loss::{loss, mode_distances};
use crate::model::{Model, ModelConfig, Output};

const HISTORY_LEN: usize = HISTORY_STEPS * HISTORY_FEATURES;
const FUTURE_LEN: usize = FUTURE_STEPS * 2;

/// Windows of driving, column by column.
#[derive(Debug, Clone, PartialEq)]
pub struct Windows {
    /// Cells along each side of their BEVs.
    pub bev_cells: usize,
    /// `HISTORY_STEPS × HISTORY_FEATURES` per window.
    pub history: Vec<f32>,
    /// `2 × bev_cells × bev_cells` zeros and ones per window.
    pub bev: Vec<u8>,
    /// `FUTURE_STEPS × 2` true positions per window, m, anchor frame.
    pub future: Vec<f32>,
    /// The road each window was driven on.
    pub road: Vec<u32>,
}

/// Why windows cannot be read, written or used.
#[derive(Debug, thiserror::Error)]
pub enum WindowsError {
    /// Their BEVs are not of the size wanted, nor pool to it.
    #[error(
        "the windows' BEVs are {have} × {have} cells, which do not pool to {wanted} × {wanted}"
    )]
    BevCells {
        /// Their side.
        have: usize,
        /// The side wanted.
        wanted: usize,
    },
    /// Windows with BEVs of two sizes were to be put together.
    #[error(
        "windows with BEVs of {have} × {have} and of {other} × {other} cells cannot be put together: pool them to one size first"
    )]
    MixedBevCells {
        /// The side of those held.
        have: usize,
        /// The side of those added.
        other: usize,
    },
    /// candle could not read or write the file.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
}

impl Default for Windows {
    /// None, with BEVs of [`BEV_CELLS`].
    fn default() -> Self {
        Self::with_bev_cells(BEV_CELLS)
    }
}

impl Windows {
    /// None, with BEVs of `cells` × `cells`.
    pub fn with_bev_cells(cells: usize) -> Self {
        Self {
            bev_cells: cells,
            history: Vec::new(),
            bev: Vec::new(),
            future: Vec::new(),
            road: Vec::new(),
        }
    }

    /// Values of one window's BEV.
    fn bev_len(&self) -> usize {
        2 * self.bev_cells * self.bev_cells
    }

    /// Windows held.
    pub fn len(&self) -> usize {
        self.road.len()
    }

    /// Whether none are.
    pub fn is_empty(&self) -> bool {
        self.road.is_empty()
    }

    /// Adds one window.
    pub fn push(&mut self, history: &[f32], bev: &[u8], future: &[f32], road: u32) {
        debug_assert_eq!(history.len(), HISTORY_LEN);
        debug_assert_eq!(bev.len(), self.bev_len());
        debug_assert_eq!(future.len(), FUTURE_LEN);
        self.history.extend_from_slice(history);
        self.bev.extend_from_slice(bev);
        self.future.extend_from_slice(future);
        self.road.push(road);
    }

    /// Appends all of `other`, whose BEVs must be of the same size.
    pub fn extend(&mut self, other: &Self) -> Result<(), WindowsError> {
        if other.bev_cells != self.bev_cells {
            return Err(WindowsError::MixedBevCells {
                have: self.bev_cells,
                other: other.bev_cells,
            });
        }
        self.history.extend_from_slice(&other.history);
        self.bev.extend_from_slice(&other.bev);
        self.future.extend_from_slice(&other.future);
        self.road.extend_from_slice(&other.road);
        Ok(())
    }

    /// The same windows with their BEVs pooled to `cells` × `cells`, which
    /// must divide theirs (a model reads its own size: pool the windows to
    /// its [`ModelConfig::bev_cells`] before training or predicting).
    pub fn pooled(self, cells: usize) -> Result<Self, WindowsError> {
        let size = self.bev_cells;
        if cells == 0 || !size.is_multiple_of(cells) {
            return Err(WindowsError::BevCells {
                have: size,
                wanted: cells,
            });
        }
        if cells == size {
            return Ok(self);
        }
        let plane = size * size;
        let bev = self
            .bev
            .chunks(2 * plane)
            .flat_map(|w| {
                let (ground, non_ground) = w.split_at(plane);
                features::pool(&[ground, non_ground], size, cells)
            })
            .collect();
        Ok(Self {
            bev_cells: cells,
            bev,
            ..self
        })
    }

    /// The windows at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> Self {
        let mut out = Self::with_bev_cells(self.bev_cells);
        let bev_len = self.bev_len();
        for &i in indices {
            out.push(
                &self.history[i * HISTORY_LEN..][..HISTORY_LEN],
                &self.bev[i * bev_len..][..bev_len],
                &self.future[i * FUTURE_LEN..][..FUTURE_LEN],
                self.road[i],
            );
        }
        out
    }

    /// The windows whose road satisfies `keep`.
    pub fn on_roads(&self, keep: impl Fn(u32) -> bool) -> Self {
        let indices: Vec<usize> = (0..self.len()).filter(|&i| keep(self.road[i])).collect();
        self.select(&indices)
    }

    /// Writes them to a safetensors file.
    pub fn save(&self, path: &Path) -> Result<(), WindowsError> {
        let n = self.len();
        let err = |e: candle_core::Error| WindowsError::File {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let d = Device::Cpu;
        let tensors = [
            (
                "history",
                Tensor::from_slice(&self.history, (n, HISTORY_LEN), &d),
            ),
            (
                "bev",
                Tensor::from_slice(&self.bev, (n, self.bev_len()), &d),
            ),
            (
                "future",
                Tensor::from_slice(&self.future, (n, FUTURE_LEN), &d),
            ),
            ("road", Tensor::from_slice(&self.road, n, &d)),
        ];
        let mut map = HashMap::new();
        for (name, t) in tensors {
            map.insert(name.to_string(), t.map_err(err)?);
        }
        candle_core::safetensors::save(&map, path).map_err(err)
    }

    /// Reads what [`Self::save`] wrote.
    pub fn load(path: &Path) -> Result<Self, WindowsError> {
        let err = |reason: String| WindowsError::File {
            path: path.display().to_string(),
            reason,
        };
        let map =
            candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| err(e.to_string()))?;
        let get = |name: &str| {
            map.get(name)
                .ok_or_else(|| err(format!("no tensor {name:?}: not a windows file")))
        };
        let flat = |t: &Tensor| t.flatten_all();
        let c = |e: candle_core::Error| err(e.to_string());
        let bev = get("bev")?;
        // (n, 2 · cells²): the side is what the second dimension says.
        let bev_len = bev.dims().get(1).copied().unwrap_or(0);
        let side = (bev_len / 2).isqrt();
        let bev_cells = (side > 0 && 2 * side * side == bev_len)
            .then_some(side)
            .ok_or_else(|| {
                err(format!(
                    "a BEV of {bev_len} values is not two square planes"
                ))
            })?;
        let w = Self {
            bev_cells,
            history: flat(get("history")?).and_then(|t| t.to_vec1()).map_err(c)?,
            bev: flat(bev).and_then(|t| t.to_vec1()).map_err(c)?,
            future: flat(get("future")?).and_then(|t| t.to_vec1()).map_err(c)?,
            road: get("road")?.to_vec1().map_err(c)?,
        };
        let n = w.len();
        if w.history.len() != n * HISTORY_LEN
            || w.bev.len() != n * w.bev_len()
            || w.future.len() != n * FUTURE_LEN
        {
            return Err(err(format!("columns of different lengths for {n} windows")));
        }
        Ok(w)
    }

    /// The history of window `i` as the predictor's input again (for CTRA).
    pub fn input(&self, i: usize) -> PredictorInput {
        let h = &self.history[i * HISTORY_LEN..][..HISTORY_LEN];
        let samples = h
            .chunks(HISTORY_FEATURES)
            .enumerate()
            .map(|(k, f)| {
                let f: Vec<f64> = f.iter().map(|&v| f64::from(v)).collect();
                HistorySample {
                    t: -STEP_S * (HISTORY_STEPS - 1 - k) as f64,
                    state: PlanarState {
                        x: f[0] * SCALE_M,
                        y: f[1] * SCALE_M,
                        yaw: f[2].atan2(f[3]),
                        speed: f[4] * SCALE_M,
                    },
                    command: (f[8] > 0.5).then_some(CommandInput {
                        steering: f[5],
                        throttle: f[6],
                        brake: f[7],
                        reverse: false,
                    }),
                }
            })
            .collect();
        PredictorInput {
            anchor: StateSample {
                stamp: protocol::VehicleStamp::from_nanos(0),
                world: PlanarState {
                    x: 0.0,
                    y: 0.0,
                    yaw: 0.0,
                    speed: 0.0,
                },
            },
            samples,
        }
    }

    /// The true positions of window `i`.
    pub fn truth(&self, i: usize) -> Vec<[f64; 2]> {
        self.future[i * FUTURE_LEN..][..FUTURE_LEN]
            .chunks(2)
            .map(|p| [f64::from(p[0]), f64::from(p[1])])
            .collect()
    }

    /// Tensors of the windows at `indices`: history, BEV, CTRA's positions,
    /// truth.
    fn batch(&self, indices: &[usize]) -> candle_core::Result<[Tensor; 4]> {
        let d = Device::Cpu;
        let b = indices.len();
        let mut h = Vec::with_capacity(b * HISTORY_LEN);
        let bev_len = self.bev_len();
        let mut v = Vec::with_capacity(b * bev_len);
        let mut base = Vec::with_capacity(b * FUTURE_LEN);
        let mut f = Vec::with_capacity(b * FUTURE_LEN);
        for &i in indices {
            h.extend_from_slice(&self.history[i * HISTORY_LEN..][..HISTORY_LEN]);
            v.extend(
                self.bev[i * bev_len..][..bev_len]
                    .iter()
                    .map(|&x| f32::from(x)),
            );
            base.extend(
                features::ctra_base(&self.input(i))
                    .map_err(|e| candle_core::Error::Msg(format!("window {i}: {e}")))?,
            );
            f.extend_from_slice(&self.future[i * FUTURE_LEN..][..FUTURE_LEN]);
        }
        Ok([
            Tensor::from_vec(h, (b, HISTORY_STEPS, HISTORY_FEATURES), &d)?,
            Tensor::from_vec(v, (b, 2, self.bev_cells, self.bev_cells), &d)?,
            Tensor::from_vec(base, (b, FUTURE_STEPS, 2), &d)?,
            Tensor::from_vec(f, (b, FUTURE_STEPS, 2), &d)?,
        ])
    }
}

/// How to train.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainConfig {
    /// The model.
    pub model: ModelConfig,
    /// Epochs in all (a resumed run trains only the rest).
    pub epochs: usize,
    /// Windows per step.
    pub batch: usize,
    /// AdamW's learning rate.
    pub learning_rate: f64,
    /// α of eq. 10.
    pub alpha: f64,
    /// Shuffling and initialisation.
    pub seed: u64,
}

/// One epoch's figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochReport {
    /// 1-based.
    pub epoch: usize,
    /// Mean L_all over the training batches.
    pub train_loss: f64,
    /// L_all on the validation windows.
    pub validation_loss: f64,
    /// minADE over 2 s on the validation windows, m.
    pub validation_min_ade_m: f64,
}

/// Tensors a model of `config` has.
pub fn parameter_count(config: ModelConfig) -> candle_core::Result<usize> {
    let map = VarMap::new();
    Model::new(
        config,
        VarBuilder::from_varmap(&map, DType::F32, &Device::Cpu),
    )?;
    Ok(map.all_vars().len())
}

/// A model being trained, its variables and how far it got.
pub struct Trainer {
    config: TrainConfig,
    map: VarMap,
    model: Model,
    optimizer: AdamW,
    /// Epochs done.
    pub epochs_done: usize,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("config", &self.config)
            .field("epochs_done", &self.epochs_done)
            .finish()
    }
}

impl Trainer {
    /// A fresh model. candle's CPU generator cannot be seeded, so each
    /// tensor is then redrawn from `seed`: uniform, with the spread candle's
    /// initialiser gave it (zeros stay zeros; the decoder's output layer a
    /// hundredth of it).
    pub fn new(config: TrainConfig) -> candle_core::Result<Self> {
        let map = VarMap::new();
        let model = Model::new(
            config.model,
            VarBuilder::from_varmap(&map, DType::F32, &Device::Cpu),
        )?;
        seeded_init(&map, config.seed)?;
        let optimizer = AdamW::new(
            map.all_vars(),
            ParamsAdamW {
                lr: config.learning_rate,
                weight_decay: 1e-4,
                ..Default::default()
            },
        )?;
        Ok(Self {
            config,
            map,
            model,
            optimizer,
            epochs_done: 0,
        })
    }

    /// Continues from a checkpoint written by [`Self::checkpoint`]: the
    /// weights, and the epochs already done (the optimiser's moments start
    /// afresh).
    pub fn resume(&mut self, weights: &Path, epochs_done: usize) -> candle_core::Result<()> {
        self.map.load(weights)?;
        self.epochs_done = epochs_done;
        Ok(())
    }

    /// Writes the weights.
    pub fn checkpoint(&self, weights: &Path) -> candle_core::Result<()> {
        self.map.save(weights)
    }

    /// The model as trained so far.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// One epoch over `train`, then the validation figures; `step` is told
    /// of each batch done.
    pub fn epoch(
        &mut self,
        train: &Windows,
        validation: &Windows,
        mut step: impl FnMut(usize, usize),
    ) -> candle_core::Result<EpochReport> {
        let mut order: Vec<usize> = (0..train.len()).collect();
        let mut rng = rand::rngs::StdRng::seed_from_u64(
            self.config.seed.wrapping_add(self.epochs_done as u64),
        );
        order.shuffle(&mut rng);
        let batches = order.len().div_ceil(self.config.batch);
        let mut total = 0.0;
        for (k, chunk) in order.chunks(self.config.batch).enumerate() {
            let [h, b, s, f] = train.batch(chunk)?;
            let out = self.model.forward(&h, &b, &s)?;
            let l = loss(&out, &f, self.config.alpha)?;
            self.optimizer.backward_step(&l.total)?;
            total += f64::from(l.total.to_scalar::<f32>()?);
            step(k + 1, batches);
        }
        self.epochs_done += 1;
        let (validation_loss, validation_min_ade_m) =
            validate(&self.model, validation, self.config.alpha)?;
        Ok(EpochReport {
            epoch: self.epochs_done,
            train_loss: total / batches.max(1) as f64,
            validation_loss,
            validation_min_ade_m,
        })
    }
}

/// Redraws every variable of `map` from `seed`, in name order.
fn seeded_init(map: &VarMap, seed: u64) -> candle_core::Result<()> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let vars = map
        .data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("the variables are poisoned".into()))?;
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    for name in names {
        let var = &vars[name];
        let values = var.flatten_all()?.to_vec1::<f32>()?;
        let n = values.len().max(1) as f32;
        let mean = values.iter().sum::<f32>() / n;
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n).sqrt();
        if std == 0.0 {
            continue;
        }
        // The decoder's last layer starts small, so that a model with motion
        // starts at CTRA (its modes a little apart, so that each can win).
        let shrink = if name.starts_with("decoder.out") {
            0.01
        } else {
            1.0
        };
        let half = shrink * std * 3f32.sqrt();
        let fresh: Vec<f32> = (0..values.len())
            .map(|_| rng.random_range(-half..half))
            .collect();
        var.set(&Tensor::from_vec(fresh, var.shape(), &Device::Cpu)?)?;
    }
    Ok(())
}

/// Mean L_all and minADE over 2 s of `model` on `windows`.
pub fn validate(model: &Model, windows: &Windows, alpha: f64) -> candle_core::Result<(f64, f64)> {
    let (mut l, mut ade, mut n) = (0.0, 0.0, 0usize);
    for chunk in (0..windows.len()).collect::<Vec<_>>().chunks(512) {
        let [h, b, s, f] = windows.batch(chunk)?;
        let out = model.forward(&h, &b, &s)?;
        let k = chunk.len() as f64;
        l += f64::from(loss(&out, &f, alpha)?.total.to_scalar::<f32>()?) * k;
        let d = mode_distances(&out.positions, &f)?.min(1)?.sum_all()?;
        ade += f64::from(d.to_scalar::<f32>()?) / FUTURE_STEPS as f64;
        n += chunk.len();
    }
    let n = n.max(1) as f64;
    Ok((l / n, ade / n))
}

/// What a predictor said for each window: the chosen (most probable) mode
/// and all modes, positions at 0.1 … 2 s.
#[derive(Debug, Clone, Default)]
pub struct Predictions {
    /// Per window, the chosen mode's positions.
    pub chosen: Vec<Vec<[f64; 2]>>,
    /// Per window, every mode's positions.
    pub modes: Vec<Vec<Vec<[f64; 2]>>>,
}

/// `model`'s predictions for every window, in batches.
pub fn predict_all(model: &Model, windows: &Windows) -> candle_core::Result<Predictions> {
    let mut p = Predictions::default();
    for chunk in (0..windows.len()).collect::<Vec<_>>().chunks(512) {
        let [h, b, s, _] = windows.batch(chunk)?;
        let Output { positions, logits } = model.forward(&h, &b, &s)?;
        let best = logits.argmax(1)?.to_vec1::<u32>()?;
        let all = positions.to_dtype(DType::F64)?;
        let (batch, n) = (all.dim(0)?, all.dim(1)?);
        for i in 0..batch {
            let modes: Vec<Vec<[f64; 2]>> = (0..n)
                .map(|j| {
                    all.get(i)?
                        .get(j)?
                        .to_vec2::<f64>()
                        .map(|pts| pts.iter().map(|xy| [xy[0], xy[1]]).collect())
                })
                .collect::<candle_core::Result<_>>()?;
            p.chosen.push(modes[best[i] as usize].clone());
            p.modes.push(modes);
        }
    }
    Ok(p)
}

/// ADE and FDE at a horizon of `steps` points (0.1 s each), m.
pub fn ade_fde(predicted: &[[f64; 2]], truth: &[[f64; 2]], steps: usize) -> (f64, f64) {
    let d: Vec<f64> = predicted
        .iter()
        .zip(truth)
        .take(steps)
        .map(|(p, t)| (p[0] - t[0]).hypot(p[1] - t[1]))
        .collect();
    let ade = d.iter().sum::<f64>() / d.len().max(1) as f64;
    (ade, d.last().copied().unwrap_or(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two windows with BEVs of `cells` a side, window k with one point in
    /// the non-ground channel at row and column k.
    fn two(cells: usize) -> Windows {
        let mut w = Windows::with_bev_cells(cells);
        for k in 0..2 {
            let mut bev = vec![0u8; 2 * cells * cells];
            bev[cells * cells + k * cells + k] = 1;
            let history = vec![k as f32; HISTORY_LEN];
            w.push(&history, &bev, &[0.5; FUTURE_LEN], 7 + k as u32);
        }
        w
    }

    #[test]
    fn windows_keep_their_bev_size_through_a_file_and_pool_to_a_divisor() {
        let path = std::env::temp_dir().join(format!("windows-{}.safetensors", std::process::id()));
        let full = two(256);
        full.save(&path).unwrap();
        let back = Windows::load(&path);
        std::fs::remove_file(&path).unwrap();
        let back = back.unwrap();
        assert_eq!(back, full);
        let pooled = back.pooled(64).unwrap();
        assert_eq!(pooled.bev_cells, 64);
        assert_eq!((pooled.history, pooled.road), (full.history, full.road));
        // Cells (0, 0) and (1, 1) of 256 both lie in cell (0, 0) of 64.
        for w in pooled.bev.chunks(2 * 64 * 64) {
            let set: Vec<usize> = (0..w.len()).filter(|&i| w[i] != 0).collect();
            assert_eq!(set, [64 * 64]);
        }
        let e = two(256).pooled(48).unwrap_err();
        assert_eq!(
            e.to_string(),
            "the windows' BEVs are 256 × 256 cells, which do not pool to 48 × 48"
        );
        let mut mixed = two(64);
        let e = mixed.extend(&two(256)).unwrap_err();
        assert!(e.to_string().contains("64 × 64 and of 256 × 256"), "{e}");
        assert_eq!(mixed.len(), 2, "nothing was added");
    }
}
