//! Delay processes (sans-IO).
//!
//! Every process is seeded and answers `delay(t)` where `t` is the time since the
//! profile was installed. Nothing here reads a clock or sleeps. Per-packet processes
//! (constant, uniform, normal, pareto-normal) draw one value per call; time-indexed
//! processes (radio, trace) depend only on `t`, so the same seed gives the same delay
//! at the same instant whatever other packets were asked about.

pub mod radio;
pub mod trace;

use std::time::Duration;

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

use radio::RadioProcess;
use trace::TraceProcess;

/// Validated description of a delay process (one-way, per direction).
#[derive(Debug, Clone, PartialEq)]
pub enum DelaySpec {
    /// Always the same delay.
    Constant { delay: Duration },
    /// Uniform in `[min, max]`, successive packets correlated by `correlation`.
    Uniform {
        min: Duration,
        max: Duration,
        correlation: f64,
    },
    /// Normal with mean and standard deviation (`jitter`), truncated at 0.
    Normal {
        mean: Duration,
        jitter: Duration,
        correlation: f64,
    },
    /// Mixture 1/4 normal + 3/4 Pareto (shape 3), standardised so that `jitter` is
    /// its standard deviation; heavy right tail, truncated at 0.
    ParetoNormal {
        mean: Duration,
        jitter: Duration,
        correlation: f64,
    },
    /// Time-correlated radio latency, see [`radio`].
    Radio(radio::RadioSpec),
    /// Replay of a delay/loss trace, see [`trace`].
    Trace(std::sync::Arc<trace::Trace>),
}

impl DelaySpec {
    /// A constant delay.
    pub fn constant_ms(ms: f64) -> Self {
        Self::Constant {
            delay: Duration::from_secs_f64(ms / 1000.0),
        }
    }

    /// Short human description, for logs and `GET /stats`.
    pub fn describe(&self) -> String {
        match self {
            Self::Constant { delay } => format!("constant {} ms", ms(*delay)),
            Self::Uniform {
                min,
                max,
                correlation,
            } => {
                format!("uniform {}..{} ms corr {correlation}", ms(*min), ms(*max))
            }
            Self::Normal {
                mean,
                jitter,
                correlation,
            } => {
                format!(
                    "normal {} ± {} ms corr {correlation}",
                    ms(*mean),
                    ms(*jitter)
                )
            }
            Self::ParetoNormal {
                mean,
                jitter,
                correlation,
            } => {
                format!(
                    "pareto-normal {} ± {} ms corr {correlation}",
                    ms(*mean),
                    ms(*jitter)
                )
            }
            Self::Radio(r) => format!("radio {}..{} ms", r.min_ms, r.max_ms),
            Self::Trace(t) => format!("trace {} rows", t.len()),
        }
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1000.0
}

/// A running delay process.
#[derive(Debug)]
pub struct DelayProcess {
    kind: Kind,
}

#[derive(Debug)]
enum Kind {
    Constant(Duration),
    Jitter(Box<Jitter>),
    Radio(Box<RadioProcess>),
    Trace(TraceProcess),
}

/// What the delay process says about one packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelaySample {
    /// One-way delay to apply.
    pub delay: Duration,
    /// Extra loss probability at this instant (only traces carry one; 0 otherwise).
    pub loss: f64,
}

impl DelayProcess {
    /// Start a process from its spec and seed.
    pub fn new(spec: &DelaySpec, seed: u64) -> Self {
        let kind = match spec {
            DelaySpec::Constant { delay } => Kind::Constant(*delay),
            DelaySpec::Uniform {
                min,
                max,
                correlation,
            } => Kind::Jitter(Box::new(Jitter::new(
                Marginal::Uniform {
                    min: secs(*min),
                    max: secs(*max),
                },
                *correlation,
                seed,
            ))),
            DelaySpec::Normal {
                mean,
                jitter,
                correlation,
            } => Kind::Jitter(Box::new(Jitter::new(
                Marginal::Normal {
                    mean: secs(*mean),
                    sd: secs(*jitter),
                },
                *correlation,
                seed,
            ))),
            DelaySpec::ParetoNormal {
                mean,
                jitter,
                correlation,
            } => Kind::Jitter(Box::new(Jitter::new(
                Marginal::ParetoNormal {
                    mean: secs(*mean),
                    sd: secs(*jitter),
                },
                *correlation,
                seed,
            ))),
            DelaySpec::Radio(r) => Kind::Radio(Box::new(RadioProcess::new(r.clone(), seed))),
            DelaySpec::Trace(t) => Kind::Trace(TraceProcess::new(t.clone())),
        };
        Self { kind }
    }

    /// The delay for a packet arriving at `t` (time since the profile was installed).
    /// `t` must not decrease between calls.
    pub fn sample(&mut self, t: Duration) -> DelaySample {
        match &mut self.kind {
            Kind::Constant(d) => DelaySample {
                delay: *d,
                loss: 0.0,
            },
            Kind::Jitter(j) => DelaySample {
                delay: j.next(),
                loss: 0.0,
            },
            Kind::Radio(r) => DelaySample {
                delay: r.delay_at(t),
                loss: 0.0,
            },
            Kind::Trace(tr) => tr.at(t),
        }
    }
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

#[derive(Debug, Clone, Copy)]
enum Marginal {
    Uniform { min: f64, max: f64 },
    Normal { mean: f64, sd: f64 },
    ParetoNormal { mean: f64, sd: f64 },
}

/// Per-packet jitter. Correlation is an AR(1) on standard normal variables mapped to
/// the marginal (a Gaussian copula), so the marginal distribution is exactly the one
/// asked for whatever the correlation (unlike `tc netem`'s blend, which narrows it).
#[derive(Debug)]
struct Jitter {
    marginal: Marginal,
    rho: f64,
    innovation: f64,
    z1: f64,
    z2: f64,
    rng: StdRng,
}

/// Standard deviation of Pareto(scale 1, shape 3): sqrt(3 / ((3-1)^2 (3-2))).
const PARETO_SHAPE: f64 = 3.0;
const PARETO_MEAN: f64 = PARETO_SHAPE / (PARETO_SHAPE - 1.0);

fn pareto_sd() -> f64 {
    (PARETO_SHAPE / ((PARETO_SHAPE - 1.0).powi(2) * (PARETO_SHAPE - 2.0))).sqrt()
}

impl Jitter {
    fn new(marginal: Marginal, rho: f64, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let z1 = rng.sample(StandardNormal);
        let z2 = rng.sample(StandardNormal);
        Self {
            marginal,
            rho,
            innovation: (1.0 - rho * rho).sqrt(),
            z1,
            z2,
            rng,
        }
    }

    fn advance(&mut self) {
        let e1: f64 = self.rng.sample(StandardNormal);
        let e2: f64 = self.rng.sample(StandardNormal);
        self.z1 = self.rho * self.z1 + self.innovation * e1;
        self.z2 = self.rho * self.z2 + self.innovation * e2;
    }

    fn next(&mut self) -> Duration {
        let value = self.value();
        self.advance();
        Duration::from_secs_f64(value.max(0.0))
    }

    fn value(&self) -> f64 {
        match self.marginal {
            Marginal::Uniform { min, max } => min + (max - min) * normal_cdf(self.z1),
            Marginal::Normal { mean, sd } => mean + sd * self.z1,
            Marginal::ParetoNormal { mean, sd } => {
                // u in (0,1) from the second stream; inverse CDF of Pareto(1, 3).
                let u = normal_cdf(self.z2).clamp(1e-12, 1.0 - 1e-12);
                let pareto = (1.0 - u).powf(-1.0 / PARETO_SHAPE);
                let pareto_std = (pareto - PARETO_MEAN) / pareto_sd();
                let mix = 0.25 * self.z1 + 0.75 * pareto_std;
                let mix_sd = (0.25f64 * 0.25 + 0.75 * 0.75).sqrt();
                mean + sd * mix / mix_sd
            }
        }
    }
}

/// Standard normal CDF (W. J. Cody style erfc approximation, |error| < 1.2e-7).
pub(crate) fn normal_cdf(z: f64) -> f64 {
    0.5 * erfc(-z / std::f64::consts::SQRT_2)
}

fn erfc(x: f64) -> f64 {
    // Numerical Recipes erfcc: fractional error < 1.2e-7 everywhere.
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn draw(spec: &DelaySpec, n: usize, seed: u64) -> Vec<f64> {
        let mut p = DelayProcess::new(spec, seed);
        (0..n)
            .map(|i| {
                p.sample(Duration::from_millis(i as u64))
                    .delay
                    .as_secs_f64()
                    * 1e3
            })
            .collect()
    }

    fn mean_sd(v: &[f64]) -> (f64, f64) {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
        (m, var.sqrt())
    }

    fn lag1(v: &[f64]) -> f64 {
        let (m, sd) = mean_sd(v);
        let c = v.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum::<f64>() / (v.len() - 1) as f64;
        c / (sd * sd)
    }

    #[test]
    fn normal_cdf_matches_known_values() {
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-7);
        assert!((normal_cdf(1.959_964) - 0.975).abs() < 1e-6);
        assert!((normal_cdf(-2.326_348) - 0.01).abs() < 1e-6);
    }

    #[test]
    fn same_seed_same_delays_and_different_seed_differs() {
        let spec = DelaySpec::Normal {
            mean: Duration::from_millis(100),
            jitter: Duration::from_millis(10),
            correlation: 0.3,
        };
        assert_eq!(draw(&spec, 1000, 7), draw(&spec, 1000, 7));
        assert_ne!(draw(&spec, 1000, 7), draw(&spec, 1000, 8));
    }

    #[test]
    fn normal_jitter_keeps_marginal_under_correlation() {
        for rho in [0.0, 0.5, 0.9] {
            let spec = DelaySpec::Normal {
                mean: Duration::from_millis(200),
                jitter: Duration::from_millis(20),
                correlation: rho,
            };
            let v = draw(&spec, 200_000, 1);
            let (m, sd) = mean_sd(&v);
            assert!((m - 200.0).abs() < 0.6, "rho {rho}: mean {m}");
            assert!((sd - 20.0).abs() < 0.6, "rho {rho}: sd {sd}");
            assert!(
                (lag1(&v) - rho).abs() < 0.02,
                "rho {rho}: lag1 {}",
                lag1(&v)
            );
        }
    }

    #[test]
    fn uniform_stays_in_range_and_is_flat() {
        let spec = DelaySpec::Uniform {
            min: Duration::from_millis(50),
            max: Duration::from_millis(150),
            correlation: 0.7,
        };
        let v = draw(&spec, 200_000, 3);
        assert!(v.iter().all(|x| (50.0..=150.0).contains(x)));
        let (m, sd) = mean_sd(&v);
        assert!((m - 100.0).abs() < 1.0, "mean {m}");
        assert!((sd - 100.0 / 12f64.sqrt()).abs() < 1.0, "sd {sd}");
        let below_75 = v.iter().filter(|x| **x < 75.0).count() as f64 / v.len() as f64;
        assert!((below_75 - 0.25).abs() < 0.01, "quartile {below_75}");
        assert!(lag1(&v) > 0.6);
    }

    #[test]
    fn pareto_normal_has_mean_sd_and_heavy_right_tail() {
        let spec = DelaySpec::ParetoNormal {
            mean: Duration::from_millis(300),
            jitter: Duration::from_millis(20),
            correlation: 0.0,
        };
        let mut v = draw(&spec, 400_000, 5);
        let (m, sd) = mean_sd(&v);
        assert!((m - 300.0).abs() < 0.5, "mean {m}");
        assert!((sd - 20.0).abs() < 1.5, "sd {sd}");
        v.sort_by(f64::total_cmp);
        let p01 = v[v.len() / 1000];
        let p999 = v[v.len() - v.len() / 1000];
        // Right tail reaches further from the mean than the left one.
        assert!(
            p999 - 300.0 > 1.5 * (300.0 - p01),
            "p0.1 {p01} p99.9 {p999}"
        );
    }

    #[test]
    fn negative_draws_are_truncated_at_zero() {
        let spec = DelaySpec::Normal {
            mean: Duration::from_millis(1),
            jitter: Duration::from_millis(10),
            correlation: 0.0,
        };
        assert!(draw(&spec, 10_000, 9).iter().all(|x| *x >= 0.0));
    }
}
