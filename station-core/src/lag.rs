//! How late the car on the screen answers the operator's own actions, as
//! the operator learns it: a bank of internal models over candidate lags
//! (Miller & Elkind 1967, "The adaptive response of the human controller to
//! sudden changes in controlled process dynamics", IEEE THFE 8(3): a
//! trained controller notices a change from the response it sees to its
//! own control movements and picks the mental model that explains it
//! best).
//!
//! Each model τ predicts how much a displayed quantity (the heading, the
//! speed) changed over the last [`LagConfig::window_s`] from what the
//! operator did τ earlier, through a linear response it learns itself
//! (exponentially weighted least squares, so it also learns how strongly
//! the car answers). Each keeps its own prediction error, weighted the
//! same way over [`LagConfig::memory_s`] — a training session's length —;
//! the estimate is the lag of the model with the smallest, refined between
//! its neighbours by a parabola. Nothing here knows the loop delay the
//! station shows, nor the framework: only actions and what was seen.

use std::collections::VecDeque;

/// Regressors per model at most (the pedals use three).
pub const MAX_INPUTS: usize = 3;

/// How a bank is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagConfig {
    /// The largest lag considered, s (candidates from 0 in steps of
    /// `step_s`).
    pub max_lag_s: f64,
    /// The candidates' spacing, s.
    pub step_s: f64,
    /// Over how long a change is predicted, s.
    pub window_s: f64,
    /// Time constant of the models' memory (their fit and their error), s.
    pub memory_s: f64,
}

impl Default for LagConfig {
    /// Lags 0 … 1.5 s every 50 ms, changes over 1 s, a memory of 20 s
    /// (`research/ptgc-steering-effort.md`: 10–30 s, one training session).
    ///
    /// The window is that of a steering movement and what follows it. It
    /// must be longer than about two thirds of the longest delay: a car
    /// that answers late but then catches up (as PTGC's does, which puts
    /// the car t_d ahead of the state the operator saw) is told from one
    /// that is merely late only by the change over a window that spans the
    /// catching up — for a step of the turn rate ω, the late model's error
    /// is ω·t_d for a whole window h, the prompt model's ω·s for s up to
    /// t_d at either end of it: ω²t_d²h against 2ω²t_d³/3.
    fn default() -> Self {
        Self {
            max_lag_s: 1.5,
            step_s: 0.05,
            window_s: 1.0,
            memory_s: 20.0,
        }
    }
}

/// One candidate lag's model: its normal equations and its error.
#[derive(Debug, Clone, PartialEq)]
struct Model {
    lag: f64,
    xx: [[f64; MAX_INPUTS]; MAX_INPUTS],
    xy: [f64; MAX_INPUTS],
    error: f64,
}

/// A bank of internal models over candidate lags for one loop (steering,
/// or the pedals).
#[derive(Debug, Clone, PartialEq)]
pub struct LagBank {
    config: LagConfig,
    inputs: usize,
    /// The operator's actions, newest last: (time, regressors' integrands).
    actions: VecDeque<(f64, [f64; MAX_INPUTS])>,
    /// What was seen, newest last: (time, value).
    seen: VecDeque<(f64, f64)>,
    models: Vec<Model>,
    /// Seconds of evidence the models have: the estimate waits for one
    /// window's worth.
    evidence: f64,
    last: Option<f64>,
}

impl LagBank {
    /// A bank of `inputs` (1 ..= [`MAX_INPUTS`]) regressors.
    pub fn new(config: LagConfig, inputs: usize) -> Self {
        let steps = (config.max_lag_s / config.step_s).round().max(0.0) as usize;
        Self {
            config,
            inputs: inputs.clamp(1, MAX_INPUTS),
            actions: VecDeque::new(),
            seen: VecDeque::new(),
            models: (0..=steps)
                .map(|i| Model {
                    lag: i as f64 * config.step_s,
                    xx: [[0.0; MAX_INPUTS]; MAX_INPUTS],
                    xy: [0.0; MAX_INPUTS],
                    error: 0.0,
                })
                .collect(),
            evidence: 0.0,
            last: None,
        }
    }

    /// What this bank has learned, to go on learning on another clock (a
    /// scored run after its training drive): the models and their errors,
    /// without the actions and sightings of the old clock.
    pub fn carried(&self) -> Self {
        Self {
            actions: VecDeque::new(),
            seen: VecDeque::new(),
            last: None,
            ..self.clone()
        }
    }

    /// At `now` (s, increasing) the operator acts with `action` (each
    /// regressor's integrand, held until the next call) and sees `seen`
    /// (the displayed quantity; `None` before anything is shown). `scale`
    /// multiplies every regressor now (the speed on the screen turns the
    /// steering's integral into a heading change). A value seen that
    /// differs from the last by more than `wrap` is taken the short way
    /// round (headings: 2π; `f64::INFINITY` for none).
    pub fn observe(
        &mut self,
        now: f64,
        action: [f64; MAX_INPUTS],
        seen: Option<f64>,
        scale: f64,
        wrap: f64,
    ) {
        let dt = self.last.map_or(0.0, |t| (now - t).max(0.0));
        self.last = Some(now);
        self.actions.push_back((now, action));
        if let Some(value) = seen.filter(|v| v.is_finite()) {
            let unwrapped = match self.seen.back() {
                Some(&(_, previous)) if wrap.is_finite() => {
                    previous + (value - previous + wrap / 2.0).rem_euclid(wrap) - wrap / 2.0
                }
                _ => value,
            };
            self.seen.push_back((now, unwrapped));
        }
        let c = self.config;
        let keep = now - c.max_lag_s - c.window_s - 1.0;
        while self.actions.len() > 2 && self.actions[1].0 < keep {
            self.actions.pop_front();
        }
        while self.seen.len() > 2 && self.seen[1].0 < keep {
            self.seen.pop_front();
        }
        if dt > 0.0 {
            self.learn(now, dt, scale);
        }
    }

    /// Every model predicts the change seen over the window to `now`, is
    /// charged its error, and learns from it.
    fn learn(&mut self, now: f64, dt: f64, scale: f64) {
        let c = self.config;
        let oldest_action = self.actions.front().map_or(now, |a| a.0);
        let (Some(then), Some(seen_now)) = (self.value_at(now - c.window_s), self.value_at(now))
        else {
            return;
        };
        if oldest_action > now - c.window_s - c.max_lag_s {
            return;
        }
        let change = seen_now - then;
        let forget = (-dt / c.memory_s).exp();
        let n = self.inputs;
        for i in 0..self.models.len() {
            let lag = self.models[i].lag;
            let mut x = self.integral(now - lag - c.window_s, now - lag);
            for v in &mut x[..n] {
                *v *= scale;
            }
            let model = &mut self.models[i];
            let predicted = solve(&model.xx, &model.xy, n)
                .map_or(0.0, |b| (0..n).map(|k| b[k] * x[k]).sum::<f64>());
            let e = change - predicted;
            model.error = forget * model.error + (1.0 - forget) * e * e;
            for r in 0..n {
                for k in 0..n {
                    model.xx[r][k] = forget * model.xx[r][k] + x[r] * x[k] * dt;
                }
                model.xy[r] = forget * model.xy[r] + x[r] * change * dt;
            }
        }
        self.evidence += dt;
    }

    /// The lag whose model has predicted best, s; `None` until the models
    /// have had a window of evidence.
    pub fn estimate(&self) -> Option<f64> {
        if self.evidence < self.config.window_s {
            return None;
        }
        let (best, _) = self
            .models
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.error.total_cmp(&b.1.error))?;
        let lag = self.models[best].lag;
        if best == 0 || best + 1 == self.models.len() {
            return Some(lag);
        }
        // The parabola through the best and its neighbours.
        let (l, m, r) = (
            self.models[best - 1].error,
            self.models[best].error,
            self.models[best + 1].error,
        );
        let curvature = l - 2.0 * m + r;
        let shift = if curvature > 0.0 {
            (0.5 * (l - r) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        Some(lag + shift * self.config.step_s)
    }

    /// The displayed value at `time`, interpolated between sightings.
    fn value_at(&self, time: f64) -> Option<f64> {
        let after = self.seen.partition_point(|(t, _)| *t <= time);
        let (t0, v0) = *self.seen.get(after.checked_sub(1)?)?;
        Some(match self.seen.get(after) {
            Some(&(t1, v1)) if t1 > t0 => v0 + (v1 - v0) * (time - t0) / (t1 - t0),
            _ => v0,
        })
    }

    /// ∫ of the actions (each held until the next) from `from` to `to`.
    fn integral(&self, from: f64, to: f64) -> [f64; MAX_INPUTS] {
        let mut sum = [0.0; MAX_INPUTS];
        let start = self
            .actions
            .partition_point(|(t, _)| *t <= from)
            .saturating_sub(1);
        for (i, (t, action)) in self.actions.iter().enumerate().skip(start) {
            let end = self.actions.get(i + 1).map_or(to, |next| next.0.min(to));
            let span = end - t.max(from);
            if span > 0.0 {
                for (s, a) in sum.iter_mut().zip(action) {
                    *s += a * span;
                }
            }
            if end >= to {
                break;
            }
        }
        sum
    }
}

/// b solving `xx · b = xy` for the first `n` rows (a little ridge so a
/// quiet spell does not divide by zero); `None` with no evidence.
fn solve(
    xx: &[[f64; MAX_INPUTS]; MAX_INPUTS],
    xy: &[f64; MAX_INPUTS],
    n: usize,
) -> Option<[f64; MAX_INPUTS]> {
    let scale = (0..n).map(|i| xx[i][i]).fold(0.0, f64::max);
    if scale <= 0.0 {
        return None;
    }
    let mut a = *xx;
    let mut b = *xy;
    for (i, row) in a.iter_mut().enumerate().take(n) {
        row[i] += 1e-6 * scale;
    }
    // Gaussian elimination with partial pivoting on n ≤ 3 rows.
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        a.swap(col, pivot);
        b.swap(col, pivot);
        if a[col][col].abs() < 1e-300 {
            return None;
        }
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            let pivot_row = a[col];
            for (v, p) in a[row].iter_mut().zip(pivot_row).take(n).skip(col) {
                *v -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; MAX_INPUTS];
    for row in (0..n).rev() {
        let rest: f64 = (row + 1..n).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - rest) / a[row][row];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A car seen `lag` late whose heading turns at `gain`·u, u a sum of
    /// sines the operator steers; the bank's estimate after `seconds`.
    fn estimated(lag: f64, gain: f64, seconds: f64) -> f64 {
        let mut bank = LagBank::new(LagConfig::default(), 1);
        let dt = 0.05;
        let u =
            |t: f64| 0.1 * (0.7 * t).sin() + 0.05 * (2.3 * t + 1.0).sin() + 0.03 * (5.1 * t).sin();
        let mut heading = 0.0;
        let mut history: VecDeque<(f64, f64)> = VecDeque::new();
        let steps = (seconds / dt) as usize;
        for k in 0..steps {
            let t = k as f64 * dt;
            history.push_back((t, heading));
            // What the screen shows: the heading `lag` ago.
            let shown = history
                .iter()
                .rev()
                .find(|(at, _)| *at <= t - lag + 1e-9)
                .map(|(_, h)| *h);
            bank.observe(t, [u(t), 0.0, 0.0], shown, 1.0, std::f64::consts::TAU);
            heading += gain * u(t) * dt;
        }
        bank.estimate().unwrap()
    }

    #[test]
    fn the_estimate_finds_the_lag_it_was_shown() {
        for lag in [0.0, 0.2, 0.6, 1.0] {
            for gain in [0.8, 3.0] {
                let tau = estimated(lag, gain, 60.0);
                assert!((tau - lag).abs() < 0.06, "lag {lag}, gain {gain}: {tau}");
            }
        }
    }

    #[test]
    fn nothing_is_estimated_before_the_models_have_seen_a_window() {
        let mut bank = LagBank::new(LagConfig::default(), 1);
        bank.observe(0.0, [0.1, 0.0, 0.0], Some(0.0), 1.0, f64::INFINITY);
        bank.observe(0.05, [0.1, 0.0, 0.0], Some(0.0), 1.0, f64::INFINITY);
        assert_eq!(bank.estimate(), None);
    }

    #[test]
    fn a_heading_that_wraps_is_taken_the_short_way() {
        let mut bank = LagBank::new(LagConfig::default(), 1);
        bank.observe(0.0, [0.0; 3], Some(3.1), 1.0, std::f64::consts::TAU);
        bank.observe(0.05, [0.0; 3], Some(-3.1), 1.0, std::f64::consts::TAU);
        let (_, v) = bank.seen[1];
        assert!((v - (std::f64::consts::TAU - 3.1)).abs() < 1e-12, "{v}");
    }

    #[test]
    fn the_solver_solves_and_refuses_no_evidence() {
        let mut xx = [[0.0; MAX_INPUTS]; MAX_INPUTS];
        xx[0] = [2.0, 1.0, 0.0];
        xx[1] = [1.0, 3.0, 0.0];
        let xy = [3.0, 5.0, 0.0];
        let b = solve(&xx, &xy, 2).unwrap();
        assert!(
            (b[0] - 0.8).abs() < 1e-4 && (b[1] - 1.4).abs() < 1e-4,
            "{b:?}"
        );
        assert_eq!(solve(&[[0.0; MAX_INPUTS]; MAX_INPUTS], &xy, 2), None);
    }
}
