//! Trajectory predictors (paper §III): the operator's recent commands, the
//! vehicle's recent states and (optionally) the BEV in, N trajectories with
//! probabilities out, all in the anchor frame (the vehicle frame of
//! s(t − t_d)).
//!
//! The first predictor is the paper's baseline, CTRA (constant turn rate
//! and acceleration, §III-C), in closed form.

use std::time::Duration;

use nalgebra::Complex;
use protocol::{MAX_HORIZON, MAX_TRAJECTORY_POINTS, Trajectory, TrajectoryPoint};

use crate::PlanarState;
use crate::bev::Bev;
use crate::history::{HistorySample, PredictorInput};
use crate::vehicle::VehicleParams;
use road::wrap_angle;

/// |ω·t| up to which CTRA is evaluated by its power series rather than the
/// closed form (whose terms cancel as ω → 0).
const SERIES_LIMIT: f64 = 1.0;

/// The slowest car a learned predictor plans for, m/s: slower, CTRA plans
/// (`predictor::MIN_SPEED`), and the agent hands PTGC's steering back to
/// the operator where nothing of the plan lies ahead.
pub const LEARNED_MIN_SPEED: f64 = 2.0;

/// How far ahead and how finely to predict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Horizon {
    duration: Duration,
    step: Duration,
}

/// Why a horizon or a prediction is not possible.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictError {
    /// The horizon is not a positive whole number of positive steps within
    /// the wire's limits.
    #[error(
        "horizon {duration:?} at steps of {step:?}: needs 0 < step <= duration <= 30 s, at most 511 steps"
    )]
    Horizon {
        /// The horizon asked for.
        duration: Duration,
        /// The step asked for.
        step: Duration,
    },
    /// The history is empty.
    #[error("the predictor's history is empty")]
    EmptyHistory,
    /// The input does not fit the predictor (a NaN in the history, a BEV of
    /// the wrong size, …); the text says what.
    #[error("the predictor's input: {0}")]
    Input(String),
    /// The predictor itself failed (its model could not run).
    #[error("the predictor failed: {0}")]
    Model(String),
}

impl Horizon {
    /// `duration` ahead at `step` spacing.
    pub fn new(duration: Duration, step: Duration) -> Result<Self, PredictError> {
        let bad = PredictError::Horizon { duration, step };
        if step.is_zero() || step > duration || duration > MAX_HORIZON {
            return Err(bad);
        }
        let steps = duration.as_nanos().div_ceil(step.as_nanos());
        if steps >= MAX_TRAJECTORY_POINTS as u128 {
            return Err(bad);
        }
        Ok(Self { duration, step })
    }

    /// The times of the points, s: 0, step, 2·step, …, duration.
    pub fn times(&self) -> impl Iterator<Item = f64> + use<> {
        let step = self.step.as_secs_f64();
        let duration = self.duration.as_secs_f64();
        let steps = self.duration.as_nanos().div_ceil(self.step.as_nanos()) as u32;
        (0..=steps).map(move |k| (f64::from(k) * step).min(duration))
    }

    /// How far ahead.
    pub fn duration(&self) -> Duration {
        self.duration
    }
}

impl Default for Horizon {
    /// The paper's longest: 2 s at 0.1 s steps.
    fn default() -> Self {
        Self {
            duration: Duration::from_secs(2),
            step: Duration::from_millis(100),
        }
    }
}

/// Predicts the operator's intended trajectories.
pub trait Predictor {
    /// N ≥ 1 trajectories whose probabilities sum to 1, each with a point at
    /// every time of `horizon` (the first at t = 0), in the anchor frame.
    fn predict(
        &mut self,
        input: &PredictorInput,
        bev: Option<&Bev>,
        horizon: &Horizon,
    ) -> Result<Vec<Trajectory>, PredictError>;
}

/// Where CTRA's turn rate comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TurnRate {
    /// The history's yaw over the last `window` steps (the car's own
    /// motion; the operator's steering is not used).
    History,
    /// The operator's steering at the anchor through the kinematic bicycle:
    /// ω = v·tan(steering·max_steer)/wheelbase (the history's turn rate
    /// where the anchor has no command).
    Command {
        /// Road-wheel angle of steering 1, rad.
        max_steer: f64,
        /// Distance between the axles, m.
        wheelbase: f64,
    },
}

/// The CTRA baseline: the last history sample (the anchor) moved on at a
/// constant turn rate ([`TurnRate`]) and the acceleration of the last
/// `window` steps of the history. It ignores the BEV. N = 1, probability 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ctra {
    /// Steps back over which turn rate and acceleration are estimated
    /// (at least 1; default 2, i.e. 0.2 s at 10 Hz).
    pub window: usize,
    /// Where the turn rate comes from (default: the history).
    pub turn_rate: TurnRate,
}

impl Default for Ctra {
    fn default() -> Self {
        Self {
            window: 2,
            turn_rate: TurnRate::History,
        }
    }
}

impl Ctra {
    /// CTRA as the vehicle runs it: the turn rate from the operator's
    /// steering through `params`' steering range and wheelbase.
    pub fn for_vehicle(params: &VehicleParams) -> Self {
        Self {
            turn_rate: TurnRate::Command {
                max_steer: params.max_steer,
                wheelbase: params.wheelbase,
            },
            ..Self::default()
        }
    }

    /// Turn rate (rad/s) and acceleration (m/s²) estimated from `samples`:
    /// differences between the last sample and the one `window` steps
    /// before it (zero if there is only one sample); the turn rate from the
    /// last sample's command instead where [`TurnRate::Command`] says so.
    pub fn estimate(&self, samples: &[HistorySample]) -> (f64, f64) {
        let Some(last) = samples.last() else {
            return (0.0, 0.0);
        };
        let back = samples.len() - 1 - self.window.max(1).min(samples.len() - 1);
        let first = &samples[back];
        let dt = last.t - first.t;
        let (history_rate, accel) = if dt > 0.0 {
            (
                wrap_angle(last.state.yaw - first.state.yaw) / dt,
                (last.state.speed - first.state.speed) / dt,
            )
        } else {
            (0.0, 0.0)
        };
        let rate = match (self.turn_rate, last.command) {
            (
                TurnRate::Command {
                    max_steer,
                    wheelbase,
                },
                Some(command),
            ) => last.state.speed.max(0.0) * (command.steering * max_steer).tan() / wheelbase,
            _ => history_rate,
        };
        (rate, accel)
    }
}

impl Predictor for Ctra {
    fn predict(
        &mut self,
        input: &PredictorInput,
        _bev: Option<&Bev>,
        horizon: &Horizon,
    ) -> Result<Vec<Trajectory>, PredictError> {
        let start = input
            .samples
            .last()
            .ok_or(PredictError::EmptyHistory)?
            .state;
        let (turn_rate, accel) = self.estimate(&input.samples);
        let points = horizon
            .times()
            .map(|t| {
                let s = ctra(&start, turn_rate, accel, t);
                TrajectoryPoint {
                    t,
                    x: s.x,
                    y: s.y,
                    yaw: s.yaw,
                    speed: s.speed,
                }
            })
            .collect();
        Ok(vec![Trajectory {
            probability: 1.0,
            points,
        }])
    }
}

/// CTRA in closed form: `start` after `t` seconds at constant turn rate
/// `turn_rate` (rad/s) and acceleration `accel` (m/s²), in `start`'s frame.
///
/// The car stops rather than reverses: a negative start speed counts as
/// zero, and once braking has brought the speed to zero the pose and speed
/// stay where they are (a standing car does not turn). Near ω = 0 the
/// position comes from the power series of the same integral, so ω = 0 is
/// exact and the result is continuous in ω.
pub fn ctra(start: &PlanarState, turn_rate: f64, accel: f64, t: f64) -> PlanarState {
    let v0 = start.speed.max(0.0);
    let t = if accel < 0.0 { t.min(v0 / -accel) } else { t };
    let t = t.max(0.0);
    let v = (v0 + accel * t).max(0.0);
    // The displacement is ∫₀ᵗ (v0 + a s)·e^{i(θ0 + ω s)} ds in the plane.
    let phi = turn_rate * t;
    let z = if phi.abs() <= SERIES_LIMIT {
        // t Σ (iφ)ⁿ/n! · (v0/(n+1) + a t/(n+2)); |term| < 1/n!, so 24 terms
        // reach f64 precision for |φ| <= 1.
        let mut sum = Complex::new(0.0, 0.0);
        let mut power = Complex::new(1.0, 0.0);
        for n in 0..24u32 {
            let n = f64::from(n);
            sum += power * (v0 / (n + 1.0) + accel * t / (n + 2.0));
            power *= Complex::new(0.0, phi / (n + 1.0));
        }
        sum * t
    } else {
        let w = turn_rate;
        let turn = Complex::new(phi.cos(), phi.sin());
        (turn * v - v0) / Complex::new(0.0, w) + (turn - 1.0) * (accel / (w * w))
    };
    let heading = Complex::new(start.yaw.cos(), start.yaw.sin());
    let d = heading * z;
    PlanarState {
        x: start.x + d.re,
        y: start.y + d.im,
        yaw: wrap_angle(start.yaw + phi),
        speed: v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::history::{CommandInput, StateSample};
    use protocol::VehicleStamp;

    fn state(x: f64, y: f64, yaw: f64, speed: f64) -> PlanarState {
        PlanarState { x, y, yaw, speed }
    }

    #[test]
    fn straight_line_is_constant_acceleration_kinematics() {
        let start = state(1.0, -2.0, 0.0, 3.0);
        for i in 0..=40 {
            let t = f64::from(i) * 0.05;
            let s = ctra(&start, 0.0, 1.5, t);
            assert!(
                (s.x - (1.0 + 3.0 * t + 0.75 * t * t)).abs() < 1e-12,
                "{t}: {s:?}"
            );
            assert!((s.y + 2.0).abs() < 1e-12);
            assert!((s.speed - (3.0 + 1.5 * t)).abs() < 1e-12);
            assert_eq!(s.yaw, 0.0);
        }
    }

    #[test]
    fn a_circle_at_constant_speed_and_turn_rate_is_exact() {
        // 5 m/s at 0.5 rad/s: R = 10 m, centre 10 m to the left of the start.
        let (v, w, r) = (5.0, 0.5, 10.0);
        for yaw0 in [0.0, 1.0, -2.5] {
            let start = state(3.0, 4.0, yaw0, v);
            for i in 0..=100 {
                let t = f64::from(i) * 0.2; // past a full turn (12.6 s)
                let s = ctra(&start, w, 0.0, t);
                let local = s.in_frame_of(&start);
                let want = (r * (w * t).sin(), r * (1.0 - (w * t).cos()));
                assert!(
                    (local.x - want.0).abs() < 1e-9 && (local.y - want.1).abs() < 1e-9,
                    "t {t}: {local:?} vs {want:?}"
                );
                assert!((wrap_angle(s.yaw - yaw0 - w * t)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn turn_rate_near_zero_agrees_with_zero_and_is_continuous() {
        let start = state(0.0, 0.0, 0.3, 7.0);
        for t in [0.1, 1.0, 2.0, 10.0] {
            let zero = ctra(&start, 0.0, 0.8, t);
            let tiny = ctra(&start, 1e-12, 0.8, t);
            assert!((zero.x - tiny.x).abs() < 1e-9 && (zero.y - tiny.y).abs() < 1e-9);
            assert!(zero.x.is_finite() && tiny.y.is_finite());
            // Across the switch from series to closed form at |ω t| = 1.
            let w = SERIES_LIMIT / t;
            let below = ctra(&start, w * (1.0 - 1e-12), 0.8, t);
            let above = ctra(&start, w * (1.0 + 1e-12), 0.8, t);
            assert!(
                (below.x - above.x).abs() < 1e-9 && (below.y - above.y).abs() < 1e-9,
                "{below:?} vs {above:?}"
            );
        }
    }

    #[test]
    fn a_braking_car_stops_rather_than_reverses() {
        let start = state(0.0, 0.0, 0.0, 5.0);
        let stop_time = 5.0 / 3.0;
        let mut last_x = 0.0;
        for i in 0..=60 {
            let t = f64::from(i) * 0.05;
            let s = ctra(&start, 0.2, -3.0, t);
            assert!(s.speed >= 0.0, "{t}: {s:?}");
            assert!(s.x >= last_x - 1e-12, "moves backwards at {t}");
            last_x = s.x;
            if t >= stop_time {
                assert_eq!(s.speed, 0.0);
                assert_eq!(s, ctra(&start, 0.2, -3.0, stop_time));
            }
        }
        // Standing and braking: stays put.
        assert_eq!(
            ctra(&state(1.0, 2.0, 0.5, -0.1), 0.3, -1.0, 2.0),
            state(1.0, 2.0, 0.5, 0.0)
        );
    }

    #[test]
    fn the_predictor_continues_a_ctra_history() {
        let (w, a) = (0.3, 0.5);
        let origin = state(0.0, 0.0, 0.0, 4.0);
        let samples: Vec<HistorySample> = (0..=20)
            .map(|k| {
                let t = -0.1 * f64::from(20 - k);
                HistorySample {
                    t,
                    state: ctra_backwards(&origin, w, a, -t),
                    command: None,
                }
            })
            .collect();
        let input = PredictorInput {
            anchor: StateSample {
                stamp: VehicleStamp::from_nanos(5_000_000_000),
                world: state(10.0, 20.0, 1.0, 4.0),
            },
            samples,
        };
        let (we, ae) = Ctra::default().estimate(&input.samples);
        assert!((we - w).abs() < 1e-9 && (ae - a).abs() < 1e-9, "{we} {ae}");
        let out = Ctra::default()
            .predict(&input, None, &Horizon::default())
            .unwrap();
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].probability, 1.0);
        assert_eq!(out[0].points.len(), 21);
        assert_eq!(out[0].points[0].t, 0.0);
        assert!((out[0].points[20].t - 2.0).abs() < 1e-12);
        for p in &out[0].points {
            let want = ctra(&origin, w, a, p.t);
            assert!((p.x - want.x).abs() < 1e-9 && (p.y - want.y).abs() < 1e-9);
        }
    }

    /// Where a CTRA car that reaches `end` at t = 0 was `back` seconds
    /// earlier: q(τ) = p(−τ) is CTRA from `end` turned round, with turn rate
    /// −ω and acceleration −a.
    fn ctra_backwards(end: &PlanarState, w: f64, a: f64, back: f64) -> PlanarState {
        let reversed = state(end.x, end.y, end.yaw + std::f64::consts::PI, end.speed);
        let p = ctra(&reversed, -w, -a, back);
        state(
            p.x,
            p.y,
            wrap_angle(end.yaw - w * back),
            end.speed - a * back,
        )
    }

    #[test]
    fn the_turn_rate_can_come_from_the_operators_steering() {
        let sample = |t: f64, yaw: f64, steering: Option<f64>| HistorySample {
            t,
            state: state(0.0, 0.0, yaw, 6.0),
            command: steering.map(|steering| CommandInput {
                steering,
                throttle: 0.0,
                brake: 0.0,
                reverse: false,
            }),
        };
        let samples = [
            sample(-0.2, -0.02, Some(0.0)),
            sample(-0.1, -0.01, None),
            sample(0.0, 0.0, Some(0.25)),
        ];
        let geometry = TurnRate::Command {
            max_steer: 0.6,
            wheelbase: 3.0,
        };
        let from_command = Ctra {
            turn_rate: geometry,
            ..Ctra::default()
        };
        let (w, _) = from_command.estimate(&samples);
        assert!((w - 6.0 * 0.15f64.tan() / 3.0).abs() < 1e-12, "{w}");
        let (w, _) = Ctra::default().estimate(&samples);
        assert!((w - 0.1).abs() < 1e-12, "{w}");
        // No command at the anchor: the history's rate.
        let samples = [samples[0], samples[1], sample(0.0, 0.0, None)];
        assert!((from_command.estimate(&samples).0 - 0.1).abs() < 1e-12);
    }

    #[test]
    fn horizons_are_checked() {
        assert_eq!(Horizon::default().times().count(), 21);
        assert!(Horizon::new(Duration::from_secs(1), Duration::ZERO).is_err());
        assert!(Horizon::new(Duration::from_secs(1), Duration::from_secs(2)).is_err());
        assert!(Horizon::new(Duration::from_secs(31), Duration::from_secs(1)).is_err());
        assert!(Horizon::new(Duration::from_secs(10), Duration::from_millis(10)).is_err());
        let odd = Horizon::new(Duration::from_millis(250), Duration::from_millis(100)).unwrap();
        assert_eq!(odd.times().collect::<Vec<_>>(), vec![0.0, 0.1, 0.2, 0.25]);
    }
}
