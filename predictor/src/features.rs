//! The models' inputs and targets as numbers: the history of eq. 1–2, the
//! BEV of eq. 4 pooled to the resolution the models train at, and the future
//! positions they predict.
//!
//! Everything is in the anchor frame (the vehicle frame of s(t − t_d)), as
//! [`PredictorInput`] already is.

use vehicle_control::bev::Bev;
use vehicle_control::history::PredictorInput;
use vehicle_control::predictor::{Ctra, Horizon, Predictor as _};
use vehicle_control::vehicle::VehicleParams;

/// History samples per window: 2 s at 0.1 s, the anchor included (eq. 1).
pub const HISTORY_STEPS: usize = 21;
/// The spacing of history and future samples, s.
pub const STEP_S: f64 = 0.1;
/// Numbers per history sample: x, y, sin ψ, cos ψ, v (states, eq. 1);
/// steering, throttle, brake (commands, eq. 2); 1 where a command is known.
pub const HISTORY_FEATURES: usize = 9;
/// Future points predicted: 0.1 s … 2 s (T = 20).
pub const FUTURE_STEPS: usize = 20;
/// Cells along each side of the BEV the shipped models see (a model's
/// [`crate::ModelConfig::bev_cells`]). The paper's is 256 × 256 at
/// 0.125 m; this is the same 32 m box at 0.5 m (each cell the OR of 4 × 4
/// of the paper's), small enough to train on two CPU cores
/// (`lab/results/predictor/experiments.md` measures what it costs).
pub const BEV_CELLS: usize = 64;
/// Positions and speeds are divided by this before they reach a network, m.
pub const SCALE_M: f64 = 10.0;

/// Why an input cannot be turned into numbers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    /// The history is not 21 samples 0.1 s apart ending at the anchor.
    #[error(
        "the history has {got} samples, the model needs {HISTORY_STEPS} at 0.1 s ending at the anchor"
    )]
    HistoryLength {
        /// Samples given.
        got: usize,
    },
    /// A sample is not where a 0.1 s grid puts it.
    #[error("history sample {index} is at t = {t} s, the model needs {expected} s")]
    HistoryTime {
        /// Which sample.
        index: usize,
        /// Its time.
        t: f64,
        /// The time it should have.
        expected: f64,
    },
    /// A number in the history is NaN or infinite.
    #[error("history sample {index}: {field} is {value}, not a finite number")]
    NotFinite {
        /// Which sample.
        index: usize,
        /// Which number.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The BEV is empty or its size does not pool to the model's.
    #[error(
        "the BEV is {size} × {size} cells with {ground} ground and {non_ground} non-ground values; the model needs a multiple of {cells} on each side, both channels full"
    )]
    Bev {
        /// Its side.
        size: usize,
        /// The model's side.
        cells: usize,
        /// Values in the ground channel.
        ground: usize,
        /// Values in the non-ground channel.
        non_ground: usize,
    },
}

/// The history of `input` as `HISTORY_STEPS × HISTORY_FEATURES` numbers,
/// oldest first.
pub fn history(input: &PredictorInput) -> Result<Vec<f32>, FeatureError> {
    if input.samples.len() != HISTORY_STEPS {
        return Err(FeatureError::HistoryLength {
            got: input.samples.len(),
        });
    }
    let mut out = Vec::with_capacity(HISTORY_STEPS * HISTORY_FEATURES);
    for (index, sample) in input.samples.iter().enumerate() {
        let expected = -STEP_S * (HISTORY_STEPS - 1 - index) as f64;
        let finite = |field: &'static str, value: f64| {
            if value.is_finite() {
                Ok(value)
            } else {
                Err(FeatureError::NotFinite {
                    index,
                    field,
                    value,
                })
            }
        };
        let t = finite("t", sample.t)?;
        if (t - expected).abs() > 1e-3 {
            return Err(FeatureError::HistoryTime { index, t, expected });
        }
        let s = &sample.state;
        let yaw = finite("yaw", s.yaw)?;
        let (steering, throttle, brake, known) = match sample.command {
            Some(c) => (
                finite("steering", c.steering)?,
                finite("throttle", c.throttle)?,
                finite("brake", c.brake)?,
                1.0,
            ),
            None => (0.0, 0.0, 0.0, 0.0),
        };
        let row = [
            finite("x", s.x)? / SCALE_M,
            finite("y", s.y)? / SCALE_M,
            yaw.sin(),
            yaw.cos(),
            finite("speed", s.speed)? / SCALE_M,
            steering,
            throttle,
            brake,
            known,
        ];
        out.extend(row.iter().map(|&v| v as f32));
    }
    Ok(out)
}

/// CTRA's positions at 0.1 … 2 s for `input` (`FUTURE_STEPS × 2`), m: what
/// the motion models correct. CTRA turns at the rate the operator's steering
/// asks of the simulated car ([`VehicleParams::default`]).
pub fn ctra_base(input: &PredictorInput) -> Result<Vec<f32>, FeatureError> {
    let mut ctra = Ctra::for_vehicle(&VehicleParams::default());
    let modes = ctra
        .predict(input, None, &Horizon::default())
        .map_err(|_| FeatureError::HistoryLength {
            got: input.samples.len(),
        })?;
    let points = modes
        .first()
        .map(|m| m.points.as_slice())
        .unwrap_or_default();
    let base: Vec<f32> = points
        .iter()
        .skip(1)
        .flat_map(|p| [p.x as f32, p.y as f32])
        .collect();
    if base.len() != FUTURE_STEPS * 2 || base.iter().any(|v| !v.is_finite()) {
        return Err(FeatureError::NotFinite {
            index: HISTORY_STEPS - 1,
            field: "CTRA's extrapolation",
            value: f64::NAN,
        });
    }
    Ok(base)
}

/// The BEV pooled to `2 × cells × cells` values of 0 or 1, ground channel
/// first: a cell is 1 where any of the cells it covers is.
pub fn bev(bev: &Bev, cells: usize) -> Result<Vec<u8>, FeatureError> {
    let size = bev.size;
    if size == 0
        || cells == 0
        || !size.is_multiple_of(cells)
        || bev.ground.len() != size * size
        || bev.non_ground.len() != size * size
    {
        return Err(FeatureError::Bev {
            size,
            cells,
            ground: bev.ground.len(),
            non_ground: bev.non_ground.len(),
        });
    }
    Ok(pool(&[&bev.ground, &bev.non_ground], size, cells))
}

/// `planes` of `size × size` values pooled by OR to `cells × cells` each,
/// one after the other; `cells` divides `size`.
pub fn pool(planes: &[&[u8]], size: usize, cells: usize) -> Vec<u8> {
    let factor = size / cells;
    let mut out = vec![0u8; planes.len() * cells * cells];
    for (values, plane) in planes.iter().zip(out.chunks_mut(cells * cells)) {
        for (i, &v) in values.iter().enumerate() {
            if v != 0 {
                let (row, col) = (i / size / factor, i % size / factor);
                plane[row * cells + col] = 1;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use vehicle_control::PlanarState;
    use vehicle_control::history::StateSample;
    use vehicle_control::history::{CommandInput, HistorySample};

    pub(crate) fn straight(speed: f64) -> PredictorInput {
        let samples = (0..HISTORY_STEPS)
            .map(|k| {
                let t = -STEP_S * (HISTORY_STEPS - 1 - k) as f64;
                HistorySample {
                    t,
                    state: PlanarState {
                        x: speed * t,
                        y: 0.0,
                        yaw: 0.0,
                        speed,
                    },
                    command: Some(CommandInput {
                        steering: 0.0,
                        throttle: 0.3,
                        brake: 0.0,
                        reverse: false,
                    }),
                }
            })
            .collect();
        PredictorInput {
            anchor: StateSample {
                stamp: protocol::VehicleStamp::from_nanos(5_000_000_000),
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

    #[test]
    fn history_is_scaled_and_ordered() {
        let h = history(&straight(10.0)).unwrap();
        assert_eq!(h.len(), HISTORY_STEPS * HISTORY_FEATURES);
        // Oldest first: 2 s back at 10 m/s is x = -20 m, scaled to -2.
        assert!((h[0] + 2.0).abs() < 1e-6);
        let last = &h[(HISTORY_STEPS - 1) * HISTORY_FEATURES..];
        assert_eq!(last, &[0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.3, 0.0, 1.0]);
    }

    #[test]
    fn nan_and_wrong_lengths_are_named() {
        let mut input = straight(5.0);
        input.samples[3].state.speed = f64::NAN;
        let e = history(&input).unwrap_err();
        assert!(
            matches!(
                e,
                FeatureError::NotFinite {
                    index: 3,
                    field: "speed",
                    ..
                }
            ),
            "{e}"
        );
        input.samples.pop();
        assert_eq!(
            history(&input).unwrap_err(),
            FeatureError::HistoryLength { got: 20 }
        );
        let mut input = straight(5.0);
        input.samples[0].t = -3.0;
        assert!(matches!(
            history(&input).unwrap_err(),
            FeatureError::HistoryTime { index: 0, .. }
        ));
    }

    #[test]
    fn bev_pools_by_or_and_refuses_empty() {
        let size = 256;
        let mut b = Bev {
            size,
            ground: vec![0; size * size],
            non_ground: vec![0; size * size],
        };
        // One point in the paper's cell (5, 9) lands in pooled cell (1, 2).
        b.non_ground[5 * size + 9] = 1;
        let p = bev(&b, BEV_CELLS).unwrap();
        assert_eq!(p.len(), 2 * BEV_CELLS * BEV_CELLS);
        assert_eq!(p.iter().map(|&v| usize::from(v)).sum::<usize>(), 1);
        assert_eq!(p[BEV_CELLS * BEV_CELLS + BEV_CELLS + 2], 1);
        // At the paper's resolution the point stays where it was; pooled
        // from there, it lands where pooling the BEV put it.
        let full = bev(&b, size).unwrap();
        assert_eq!(full[size * size + 5 * size + 9], 1);
        let (ground, non_ground) = full.split_at(size * size);
        assert_eq!(pool(&[ground, non_ground], size, BEV_CELLS), p);
        let e = bev(&Bev::empty(), BEV_CELLS).unwrap_err();
        assert!(e.to_string().contains("0 × 0"), "{e}");
        let e = bev(&b, 48).unwrap_err();
        assert!(e.to_string().contains("a multiple of 48"), "{e}");
        b.ground.pop();
        assert!(bev(&b, BEV_CELLS).is_err());
    }
}
