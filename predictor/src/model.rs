//! The networks of §III-A (Fig. 3): the motion encoder (eq. 3: a linear
//! layer, then an LSTM of 128), the context encoder (eq. 4: a small ResNet
//! over the two-channel BEV to a feature of 512), and the decoder (eq. 5–6:
//! N trajectories of T points and N probabilities). M uses motion only, C
//! context only, MC both.

use candle_core::{D, Module, Result, Tensor};
use candle_nn::rnn::{LSTM, LSTMConfig, RNN, lstm};
use candle_nn::{Conv2d, Conv2dConfig, Linear, VarBuilder, conv2d, linear};
use serde::{Deserialize, Serialize};

use crate::features::{BEV_CELLS, FUTURE_STEPS, HISTORY_FEATURES, SCALE_M};

/// Which features a model uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// Motion only (history of states and commands).
    M,
    /// Context only (the BEV).
    C,
    /// Both.
    Mc,
}

impl Kind {
    /// All three, in the paper's order.
    pub const ALL: [Self; 3] = [Self::M, Self::C, Self::Mc];

    /// Whether the model reads the history.
    pub fn motion(self) -> bool {
        matches!(self, Self::M | Self::Mc)
    }

    /// Whether the model reads the BEV.
    pub fn context(self) -> bool {
        matches!(self, Self::C | Self::Mc)
    }

    /// The name used in files and flags: `m`, `c`, `mc`.
    pub fn name(self) -> &'static str {
        match self {
            Self::M => "m",
            Self::C => "c",
            Self::Mc => "mc",
        }
    }
}

impl std::str::FromStr for Kind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "m" => Ok(Self::M),
            "c" => Ok(Self::C),
            "mc" => Ok(Self::Mc),
            other => Err(format!("no model {other:?}: m, c or mc")),
        }
    }
}

/// The shape of a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Which features.
    pub kind: Kind,
    /// Trajectories predicted, N.
    pub modes: usize,
    /// Cells along each side of the BEV it reads, a multiple of 16 (cards
    /// without it: [`BEV_CELLS`]).
    #[serde(default = "shipped_bev_cells")]
    pub bev_cells: usize,
}

fn shipped_bev_cells() -> usize {
    BEV_CELLS
}

/// The motion feature's size (eq. 3).
pub const MOTION: usize = 128;
/// The context feature's size (eq. 4).
pub const CONTEXT: usize = 512;
const EMBED: usize = 64;
const DECODER: usize = 256;

#[derive(Clone)]
struct Motion {
    embed: Linear,
    lstm: LSTM,
}

impl Motion {
    fn new(vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            embed: linear(HISTORY_FEATURES, EMBED, vb.pp("embed"))?,
            lstm: lstm(EMBED, MOTION, LSTMConfig::default(), vb.pp("lstm"))?,
        })
    }

    /// (B, 21, 9) → (B, 128): the LSTM's last hidden state.
    fn forward(&self, history: &Tensor) -> Result<Tensor> {
        let x = self.embed.forward(history)?.relu()?;
        let states = self.lstm.seq(&x)?;
        match states.last() {
            Some(s) => Ok(s.h().clone()),
            None => candle_core::bail!("empty history"),
        }
    }
}

/// Two 3 × 3 convolutions with a skip connection (He et al.'s basic block).
#[derive(Clone)]
struct Block {
    a: Conv2d,
    b: Conv2d,
}

impl Block {
    fn new(channels: usize, vb: VarBuilder) -> Result<Self> {
        let same = Conv2dConfig {
            padding: 1,
            ..Default::default()
        };
        Ok(Self {
            a: conv2d(channels, channels, 3, same, vb.pp("a"))?,
            b: conv2d(channels, channels, 3, same, vb.pp("b"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.b.forward(&self.a.forward(x)?.relu()?)?;
        (y + x)?.relu()
    }
}

/// The ResNet-style context encoder, sized to train on two CPU cores: a
/// 4 × 4 stride-4 stem (64 → 16 cells at the shipped resolution), a
/// basic block, a 2 × 2 stride-2 step (→ 8), a basic block, another step
/// (→ 4), then a linear layer to 512. (A deeper net of 3 × 3 stride-2 stages with a block at each of 32,
/// 16 and 8 cells cost 23 ms a window to train here, 6× this one.)
#[derive(Clone)]
struct Context {
    stem: Conv2d,
    block16: Block,
    down8: Conv2d,
    block8: Block,
    down4: Conv2d,
    out: Linear,
}

impl Context {
    /// For a BEV of `cells` × `cells` (a multiple of 16).
    fn new(cells: usize, vb: VarBuilder) -> Result<Self> {
        let stride = |k: usize| Conv2dConfig {
            stride: k,
            ..Default::default()
        };
        Ok(Self {
            stem: conv2d(2, 16, 4, stride(4), vb.pp("stem"))?,
            block16: Block::new(16, vb.pp("block16"))?,
            down8: conv2d(16, 32, 2, stride(2), vb.pp("down8"))?,
            block8: Block::new(32, vb.pp("block8"))?,
            down4: conv2d(32, 64, 2, stride(2), vb.pp("down4"))?,
            out: linear(64 * (cells / 16) * (cells / 16), CONTEXT, vb.pp("out"))?,
        })
    }

    /// (B, 2, cells, cells) → (B, 512).
    fn forward(&self, bev: &Tensor) -> Result<Tensor> {
        let x = self.stem.forward(bev)?.relu()?;
        let x = self.block16.forward(&x)?;
        let x = self.down8.forward(&x)?.relu()?;
        let x = self.block8.forward(&x)?;
        let x = self.down4.forward(&x)?.relu()?;
        self.out.forward(&x.flatten_from(1)?)?.relu()
    }
}

/// The decoder's trajectories are smooth: each is the least-squares fit of
/// the raw output by polynomials in t (a car's path over 2 s is), so that
/// the tracker's heading and curvature along it are not the noise of 20
/// free points. A correction to CTRA starts at t³: the path leaves the
/// anchor as CTRA does, at its point, heading and curvature (the operator's
/// steering; from t² on, the model's curvature replaced it and at 0 ms
/// that loop left the road). C's positions start at t (they leave the
/// anchor's origin). Returns the (T, T) projection onto t^`lowest` …
/// t^`HIGHEST_POWER`.
fn smoothing(lowest: i32) -> Result<Tensor> {
    let t = |k: usize| (k + 1) as f64 * crate::features::STEP_S;
    let powers = (HIGHEST_POWER - lowest + 1) as usize;
    let basis = nalgebra::DMatrix::from_fn(FUTURE_STEPS, powers, |k, j| {
        (t(k) / 2.0).powi(lowest + j as i32)
    });
    let gram = (basis.transpose() * &basis)
        .try_inverse()
        .ok_or_else(|| candle_core::Error::Msg("the smoothing basis is singular".into()))?;
    let projection = &basis * gram * basis.transpose();
    let values: Vec<f32> = projection.transpose().iter().map(|v| *v as f32).collect();
    Tensor::from_vec(
        values,
        (FUTURE_STEPS, FUTURE_STEPS),
        &candle_core::Device::Cpu,
    )
}

/// The highest power of t in a trajectory ([`smoothing`]).
const HIGHEST_POWER: i32 = 5;

/// A model of [`ModelConfig`]'s shape (a clone shares the weights).
#[derive(Clone)]
pub struct Model {
    config: ModelConfig,
    motion: Option<Motion>,
    context: Option<Context>,
    hidden: Linear,
    out: Linear,
    /// (T, T): raw points to smooth ones ([`smoothing`]).
    smooth: Tensor,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("config", &self.config)
            .finish()
    }
}

/// What a model predicts for a batch.
#[derive(Debug)]
pub struct Output {
    /// (B, N, T, 2) positions in the anchor frame, m.
    pub positions: Tensor,
    /// (B, N) unnormalised log-probabilities of the modes.
    pub logits: Tensor,
}

impl Model {
    /// A model whose weights come from `vb` (fresh ones from a `VarMap`'s
    /// builder, or a weights file's).
    pub fn new(config: ModelConfig, vb: VarBuilder) -> Result<Self> {
        if config.modes == 0 {
            candle_core::bail!("a model needs at least one mode");
        }
        if config.bev_cells == 0 || !config.bev_cells.is_multiple_of(16) {
            candle_core::bail!(
                "a BEV of {0} × {0} cells: the context encoder needs a multiple of 16",
                config.bev_cells
            );
        }
        let motion = config
            .kind
            .motion()
            .then(|| Motion::new(vb.pp("motion")))
            .transpose()?;
        let context = config
            .kind
            .context()
            .then(|| Context::new(config.bev_cells, vb.pp("context")))
            .transpose()?;
        let features =
            if motion.is_some() { MOTION } else { 0 } + if context.is_some() { CONTEXT } else { 0 };
        let smooth = smoothing(if motion.is_some() { 3 } else { 1 })?;
        Ok(Self {
            config,
            motion,
            context,
            smooth,
            hidden: linear(features, DECODER, vb.pp("decoder.hidden"))?,
            out: linear(
                DECODER,
                config.modes * (2 * FUTURE_STEPS + 1),
                vb.pp("decoder.out"),
            )?,
        })
    }

    /// Its shape.
    pub fn config(&self) -> ModelConfig {
        self.config
    }

    /// Predicts for a batch: `history` (B, 21, 9) where the model uses
    /// motion, `bev` (B, 2, cells, cells) where it uses context, `base` (B, T, 2)
    /// CTRA's positions ([`crate::features::ctra_base`]). Models with motion
    /// predict corrections to CTRA in metres; C, which knows no motion,
    /// predicts positions outright (in units of 10 m).
    pub fn forward(&self, history: &Tensor, bev: &Tensor, base: &Tensor) -> Result<Output> {
        let mut features = Vec::new();
        if let Some(m) = &self.motion {
            features.push(m.forward(history)?);
        }
        if let Some(c) = &self.context {
            features.push(c.forward(bev)?);
        }
        let x = Tensor::cat(&features, D::Minus1)?;
        let y = self.out.forward(&self.hidden.forward(&x)?.relu()?)?;
        let (batch, n) = (y.dim(0)?, self.config.modes);
        // Each of the B·N·2 coordinate series times the (symmetric) smoothing.
        let raw = y
            .narrow(1, 0, n * 2 * FUTURE_STEPS)?
            .reshape((batch * n, FUTURE_STEPS, 2))?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((batch * n * 2, FUTURE_STEPS))?
            .matmul(&self.smooth)?
            .reshape((batch * n, 2, FUTURE_STEPS))?
            .transpose(1, 2)?
            .reshape((batch, n, FUTURE_STEPS, 2))?;
        let logits = y.narrow(1, n * 2 * FUTURE_STEPS, n)?;
        let positions = if self.motion.is_some() {
            raw.broadcast_add(&base.unsqueeze(1)?)?
        } else {
            raw.affine(SCALE_M, 0.0)?
        };
        Ok(Output { positions, logits })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::STEP_S;

    fn series(f: impl Fn(f64) -> f64) -> Vec<f32> {
        (1..=FUTURE_STEPS)
            .map(|k| f(k as f64 * STEP_S) as f32)
            .collect()
    }

    fn smoothed(lowest: i32, v: &[f32]) -> Vec<f32> {
        let x = Tensor::from_vec(v.to_vec(), (1, FUTURE_STEPS), &candle_core::Device::Cpu).unwrap();
        x.matmul(&smoothing(lowest).unwrap())
            .unwrap()
            .squeeze(0)
            .unwrap()
            .to_vec1()
            .unwrap()
    }

    #[test]
    fn smoothing_keeps_its_polynomials_and_drops_what_they_cannot_be() {
        // A correction of t³ … t⁵ passes unchanged.
        let kept = series(|t| 0.3 * t.powi(3) - 0.1 * t.powi(5));
        for (a, b) in smoothed(3, &kept).iter().zip(&kept) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
        // A correction that moves the first point (an offset, a heading or
        // a curvature at the anchor) is not one: its fit keeps the path
        // leaving the anchor as CTRA does.
        let offset = series(|_| 0.05);
        let fit = smoothed(3, &offset);
        assert!(fit[0].abs() < 0.005, "{fit:?}");
        // Noise on single points is mostly taken out.
        let mut noisy = kept.clone();
        noisy[7] += 0.1;
        let error: f32 = smoothed(3, &noisy)
            .iter()
            .zip(&kept)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(error < 0.05, "{error}");
    }
}
