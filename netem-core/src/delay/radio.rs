//! The `radio` delay process: one-way latency that wanders between `min_ms` and
//! `max_ms` with time correlation on three scales and occasional spikes.
//!
//! Model (all in a latent space `x`, mapped into the band by a logistic function, so
//! the delay never leaves `(min, max)`):
//! - terrain: Ornstein–Uhlenbeck, time constant `10 × correlation_time_s`, sd 0.8;
//! - interference: Ornstein–Uhlenbeck, time constant `correlation_time_s`, sd 0.6;
//! - fast jitter: Ornstein–Uhlenbeck, time constant 50 ms, sd 0.1;
//! - spikes: Poisson arrivals at `spikes_per_min`, each 0.2–1.2 s long, +2…+4 in `x`
//!   with a 30 ms rise and 150 ms decay (interference bursts, handovers).
//!
//! `delay = min + (max − min) · logistic(c + x)` where `c` puts the median of the
//! spike-free process at `median_ms`. The latent process is generated on a fixed 5 ms
//! grid from the seed and linearly interpolated, so the delay at time `t` depends
//! only on the seed and `t`, never on how many packets were asked about.

use std::time::Duration;

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

/// Validated parameters of the radio process (one-way milliseconds).
#[derive(Debug, Clone, PartialEq)]
pub struct RadioSpec {
    /// Lower bound of the one-way delay.
    pub min_ms: f64,
    /// Upper bound of the one-way delay.
    pub max_ms: f64,
    /// Median of the spike-free process.
    pub median_ms: f64,
    /// Time constant of the interference component (terrain is ten times slower).
    pub correlation_time_s: f64,
    /// Mean number of spikes per minute.
    pub spikes_per_min: f64,
}

impl RadioSpec {
    /// The paper's radio, 180–550 ms round trip: each direction 90–275 ms one-way.
    pub fn paper_one_way() -> Self {
        Self {
            min_ms: 90.0,
            max_ms: 275.0,
            median_ms: 150.0,
            correlation_time_s: 2.0,
            spikes_per_min: 3.0,
        }
    }
}

const GRID: f64 = 0.005;

#[derive(Debug, Clone, Copy)]
struct Ou {
    x: f64,
    a: f64,
    b: f64,
}

impl Ou {
    fn new(tau: f64, sd: f64, rng: &mut StdRng) -> Self {
        let a = (-GRID / tau).exp();
        let x0: f64 = rng.sample(StandardNormal);
        Self {
            x: sd * x0,
            a,
            b: sd * (1.0 - a * a).sqrt(),
        }
    }
    fn step(&mut self, rng: &mut StdRng) {
        let e: f64 = rng.sample(StandardNormal);
        self.x = self.a * self.x + self.b * e;
    }
}

/// A running radio process.
#[derive(Debug)]
pub struct RadioProcess {
    spec: RadioSpec,
    center: f64,
    rng: StdRng,
    components: [Ou; 3],
    /// Grid index of `prev` (the value at `k·GRID`).
    k: u64,
    prev: f64,
    next: f64,
    next_spike_at: f64,
    spike: Option<(f64, f64, f64)>,
}

impl RadioProcess {
    /// Start the process at t = 0.
    pub fn new(spec: RadioSpec, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x5241_4449_4f00_0000);
        let tau = spec.correlation_time_s;
        let components = [
            Ou::new(10.0 * tau, 0.8, &mut rng),
            Ou::new(tau, 0.6, &mut rng),
            Ou::new(0.05, 0.1, &mut rng),
        ];
        let q =
            ((spec.median_ms - spec.min_ms) / (spec.max_ms - spec.min_ms)).clamp(1e-6, 1.0 - 1e-6);
        let center = (q / (1.0 - q)).ln();
        let mut p = Self {
            spec,
            center,
            rng,
            components,
            k: 0,
            prev: 0.0,
            next: 0.0,
            next_spike_at: 0.0,
            spike: None,
        };
        p.next_spike_at = p.exp_gap();
        p.prev = p.latent(0.0);
        p.step_grid();
        p.next = p.latent(GRID);
        p
    }

    fn exp_gap(&mut self) -> f64 {
        if self.spec.spikes_per_min <= 0.0 {
            return f64::INFINITY;
        }
        let u: f64 = self.rng.random::<f64>();
        -(1.0 - u).ln() * 60.0 / self.spec.spikes_per_min
    }

    fn step_grid(&mut self) {
        for c in &mut self.components {
            c.step(&mut self.rng);
        }
    }

    fn spike_at(&mut self, t: f64) -> f64 {
        if self.spike.is_none() && t >= self.next_spike_at {
            let dur = 0.2 + self.rng.random::<f64>();
            let amp = 2.0 + 2.0 * self.rng.random::<f64>();
            self.spike = Some((self.next_spike_at, dur, amp));
        }
        if let Some((start, dur, amp)) = self.spike {
            let s = t - start;
            let env = if s < 0.03 {
                s / 0.03
            } else if s < dur {
                1.0
            } else if s < dur + 0.15 {
                1.0 - (s - dur) / 0.15
            } else {
                self.spike = None;
                self.next_spike_at = start + dur + 0.15 + self.exp_gap();
                0.0
            };
            return amp * env.max(0.0);
        }
        0.0
    }

    fn latent(&mut self, t: f64) -> f64 {
        let base: f64 = self.components.iter().map(|c| c.x).sum();
        base + self.spike_at(t)
    }

    fn map(&self, x: f64) -> f64 {
        let s = 1.0 / (1.0 + (-(self.center + x)).exp());
        self.spec.min_ms + (self.spec.max_ms - self.spec.min_ms) * s
    }

    /// One-way delay at `t` since the start. `t` must not decrease between calls.
    pub fn delay_at(&mut self, t: Duration) -> Duration {
        let ts = t.as_secs_f64();
        while ((self.k + 1) as f64) * GRID < ts {
            self.k += 1;
            self.prev = self.next;
            self.step_grid();
            let tn = (self.k + 1) as f64 * GRID;
            self.next = self.latent(tn);
        }
        let frac = ((ts - self.k as f64 * GRID) / GRID).clamp(0.0, 1.0);
        let x = self.prev + (self.next - self.prev) * frac;
        Duration::from_secs_f64(self.map(x) / 1000.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(seed: u64, secs: u64, every_ms: u64) -> Vec<f64> {
        let mut p = RadioProcess::new(RadioSpec::paper_one_way(), seed);
        (0..secs * 1000 / every_ms)
            .map(|i| {
                p.delay_at(Duration::from_millis(i * every_ms))
                    .as_secs_f64()
                    * 1e3
            })
            .collect()
    }

    fn autocorr(v: &[f64], lag: usize) -> f64 {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
        let c = v
            .iter()
            .zip(&v[lag..])
            .map(|(a, b)| (a - m) * (b - m))
            .sum::<f64>()
            / (v.len() - lag) as f64;
        c / var
    }

    #[test]
    fn radio_stays_in_band_and_wanders_over_it() {
        // Two simulated hours, sampled every 100 ms.
        let mut v = series(11, 7200, 100);
        assert!(
            v.iter().all(|d| (90.0..=275.0).contains(d)),
            "left the 90-275 ms band"
        );
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p) as usize];
        // Uses most of the band, not stuck at one level.
        assert!(q(0.02) < 115.0, "p2 {}", q(0.02));
        assert!(q(0.99) > 230.0, "p99 {}", q(0.99));
        assert!((q(0.5) - 150.0).abs() < 25.0, "median {}", q(0.5));
    }

    #[test]
    fn radio_is_time_correlated_and_decorrelates() {
        let v = series(12, 7200, 100);
        assert!(autocorr(&v, 1) > 0.9, "100 ms lag {}", autocorr(&v, 1));
        assert!(autocorr(&v, 10) > 0.6, "1 s lag {}", autocorr(&v, 10));
        assert!(
            autocorr(&v, 1200) < 0.35,
            "120 s lag {}",
            autocorr(&v, 1200)
        );
    }

    #[test]
    fn radio_has_occasional_spikes() {
        // A spike: delay rises by more than 40 ms within 100 ms.
        let v = series(13, 3600, 50);
        let mut spikes = 0;
        let mut i = 2;
        while i < v.len() {
            if v[i] - v[i - 2] > 40.0 {
                spikes += 1;
                i += 40; // skip the rest of this spike
            } else {
                i += 1;
            }
        }
        // 3 per minute for an hour = 180 expected; some are small or overlap the top.
        assert!((60..=260).contains(&spikes), "spikes {spikes}");
    }

    #[test]
    fn radio_depends_only_on_seed_and_time() {
        let mut dense = RadioProcess::new(RadioSpec::paper_one_way(), 5);
        let mut sparse = RadioProcess::new(RadioSpec::paper_one_way(), 5);
        for i in 0..20_000u64 {
            let t = Duration::from_micros(i * 997);
            let d = dense.delay_at(t);
            if i % 37 == 0 {
                assert_eq!(d, sparse.delay_at(t));
            }
        }
        let mut other = RadioProcess::new(RadioSpec::paper_one_way(), 6);
        assert_ne!(
            other.delay_at(Duration::from_secs(3)),
            sparse.delay_at(Duration::from_secs(3))
        );
    }
}
