//! The multimodal loss of §III-B (eq. 7–10) and the errors of Table I.

use candle_core::{D, DType, Result, Tensor};

use crate::model::Output;

/// Σ over time of the point distances, per mode: (B, N, T, 2) against the
/// truth (B, T, 2) → (B, N), m (the trajectory distance of eq. 8).
pub fn mode_distances(positions: &Tensor, truth: &Tensor) -> Result<Tensor> {
    let diff = positions.broadcast_sub(&truth.unsqueeze(1)?)?;
    // A small ε keeps the gradient of √ finite where a point is exact.
    diff.sqr()?
        .sum(D::Minus1)?
        .affine(1.0, 1e-6)?
        .sqrt()?
        .sum(D::Minus1)
}

/// The loss of a batch and its parts.
#[derive(Debug)]
pub struct Loss {
    /// L_all = L_re + α·L_class (eq. 10), the batch's mean.
    pub total: Tensor,
    /// L_re (eq. 7) per point: the closest mode's mean point distance, m.
    pub regression: f32,
    /// L_class (eq. 9): cross-entropy of the closest mode.
    pub classification: f32,
}

/// Eq. 7–10 for a batch. L_re is divided by T (a mean point distance in
/// metres rather than eq. 7's sum), which only rescales α.
pub fn loss(output: &Output, truth: &Tensor, alpha: f64) -> Result<Loss> {
    let steps = truth.dim(1)? as f64;
    let distances = mode_distances(&output.positions, truth)?;
    // j* of eq. 8: the selection carries no gradient.
    let closest = distances.detach().argmin_keepdim(D::Minus1)?;
    let regression = distances
        .gather(&closest, D::Minus1)?
        .mean_all()?
        .affine(1.0 / steps, 0.0)?;
    let classification = candle_nn::loss::cross_entropy(&output.logits, &closest.squeeze(1)?)?;
    let total = (&regression + classification.affine(alpha, 0.0)?)?;
    Ok(Loss {
        regression: regression.to_dtype(DType::F32)?.to_scalar()?,
        classification: classification.to_dtype(DType::F32)?.to_scalar()?,
        total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn the_closest_mode_carries_the_regression() {
        let d = Device::Cpu;
        // Two modes of two points: mode 1 is exact, mode 0 is 3 m off at each.
        let truth = Tensor::new(&[[[1f32, 0.0], [2.0, 0.0]]], &d).unwrap();
        let positions =
            Tensor::new(&[[[[1f32, 3.0], [2.0, 3.0]], [[1.0, 0.0], [2.0, 0.0]]]], &d).unwrap();
        let dist = mode_distances(&positions, &truth)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        assert!(
            (dist[0][0] - 6.0).abs() < 1e-3 && dist[0][1] < 1e-2,
            "{dist:?}"
        );
        // Equal logits: L_class = ln 2; L_re ≈ 0 (mode 1 is exact).
        let logits = Tensor::new(&[[0f32, 0.0]], &d).unwrap();
        let out = Output { positions, logits };
        let l = loss(&out, &truth, 0.5).unwrap();
        assert!(l.regression < 1e-2, "{l:?}");
        assert!((l.classification - std::f32::consts::LN_2).abs() < 1e-5);
        let total: f32 = l.total.to_scalar().unwrap();
        assert!((total - (l.regression + 0.5 * l.classification)).abs() < 1e-5);
    }
}
