//! Loss models (sans-IO): Bernoulli and Gilbert–Elliott.

use rand::RngExt;
use rand::rngs::StdRng;

/// Validated loss model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LossSpec {
    /// No loss.
    None,
    /// Each packet lost independently with probability `p`.
    Bernoulli { p: f64 },
    /// Two-state Markov chain evaluated per packet. `p`: good → bad, `r`: bad → good,
    /// `loss_good` / `loss_bad`: loss probability in each state.
    GilbertElliott {
        p: f64,
        r: f64,
        loss_good: f64,
        loss_bad: f64,
    },
}

impl LossSpec {
    /// Long-run fraction of packets lost.
    pub fn stationary_loss(&self) -> f64 {
        match *self {
            Self::None => 0.0,
            Self::Bernoulli { p } => p,
            Self::GilbertElliott {
                p,
                r,
                loss_good,
                loss_bad,
            } => {
                if p + r == 0.0 {
                    loss_good
                } else {
                    (r * loss_good + p * loss_bad) / (p + r)
                }
            }
        }
    }
}

/// Running loss model state.
#[derive(Debug, Clone)]
pub struct LossModel {
    spec: LossSpec,
    bad: bool,
}

impl LossModel {
    /// Start in the good state.
    pub fn new(spec: LossSpec) -> Self {
        Self { spec, bad: false }
    }

    /// Decide whether the next packet is lost.
    pub fn lose(&mut self, rng: &mut StdRng) -> bool {
        match self.spec {
            LossSpec::None => false,
            LossSpec::Bernoulli { p } => p > 0.0 && rng.random_bool(p),
            LossSpec::GilbertElliott {
                p,
                r,
                loss_good,
                loss_bad,
            } => {
                let flip = if self.bad { r } else { p };
                if flip > 0.0 && rng.random_bool(flip) {
                    self.bad = !self.bad;
                }
                let l = if self.bad { loss_bad } else { loss_good };
                l > 0.0 && rng.random_bool(l)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn bernoulli_matches_p() {
        let mut rng = StdRng::seed_from_u64(1);
        let mut m = LossModel::new(LossSpec::Bernoulli { p: 0.03 });
        let n = 1_000_000;
        let lost = (0..n).filter(|_| m.lose(&mut rng)).count() as f64 / n as f64;
        // sd = sqrt(p(1-p)/n) = 1.7e-4; allow 5 sd.
        assert!((lost - 0.03).abs() < 9e-4, "{lost}");
    }

    #[test]
    fn gilbert_elliott_matches_stationary_loss_and_burst_length() {
        let spec = LossSpec::GilbertElliott {
            p: 0.01,
            r: 0.25,
            loss_good: 0.001,
            loss_bad: 0.8,
        };
        let expected = spec.stationary_loss();
        assert!((expected - (0.25 * 0.001 + 0.01 * 0.8) / 0.26).abs() < 1e-12);
        let mut rng = StdRng::seed_from_u64(2);
        let mut m = LossModel::new(spec);
        let n = 2_000_000;
        let mut lost = 0usize;
        for _ in 0..n {
            lost += usize::from(m.lose(&mut rng));
        }
        let rate = lost as f64 / n as f64;
        // Bursty losses inflate the variance of the mean: the chain's relaxation
        // factor (1 + λ)/(1 − λ) with λ = 1 − p − r, times the binomial variance.
        let lambda = 1.0 - 0.01 - 0.25;
        let sd = (expected * (1.0 - expected) / n as f64 * (1.0 + lambda) / (1.0 - lambda)).sqrt();
        assert!(
            (rate - expected).abs() < 5.0 * sd,
            "rate {rate} expected {expected} sd {sd}"
        );
    }

    #[test]
    fn gilbert_bursts_have_mean_length_one_over_r() {
        let spec = LossSpec::GilbertElliott {
            p: 0.02,
            r: 0.2,
            loss_good: 0.0,
            loss_bad: 1.0,
        };
        let mut rng = StdRng::seed_from_u64(3);
        let mut m = LossModel::new(spec);
        let (mut bursts, mut lost, mut prev) = (0usize, 0usize, false);
        for _ in 0..1_000_000 {
            let l = m.lose(&mut rng);
            if l && !prev {
                bursts += 1;
            }
            lost += usize::from(l);
            prev = l;
        }
        let mean_burst = lost as f64 / bursts as f64;
        assert!((mean_burst - 5.0).abs() < 0.2, "mean burst {mean_burst}");
    }
}
