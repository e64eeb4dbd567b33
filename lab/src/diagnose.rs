//! Where PTGC's steering effort comes from (issue "PTGC must do what the
//! paper says it does", item 1): a lap's steering logged at the road wheels
//! and at the operator's wheel, each split into what lies below and above
//! 0.5 Hz (path following against jitter), the tracker's decisions — how
//! far each new plan moves the preview point w_td and its heading against
//! the plan it replaces at the same instant, how much of the road-wheel
//! angle answers the heading error and how much the lateral error, the
//! time at the steering limit —, and the open-loop replay of a lap's
//! commands, as the vehicle received them, through another framework with
//! nobody answering (so the tracker's share of the effort shows apart from
//! the operator's).

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context as _, bail};
use biquad::{Biquad as _, Coefficients, DirectForm2Transposed, Q_BUTTERWORTH_F64, ToHertz as _};
use protocol::{Command, Message as _};
use vehicle_control::envelope::Clamped;

use crate::{LabError, LockStep, RunConfig, RunResult};

/// The frequency that splits path following from jitter, Hz.
pub const BAND_SPLIT_HZ: f64 = 0.5;

/// One lap's steering and tracking, as logged.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SteeringLog {
    /// The road-wheel angle at every physics step, rad.
    pub road_wheel: Vec<f64>,
    /// The physics rate, Hz.
    pub physics_hz: f64,
    /// The operator's wheel at every command sent, in road-wheel rad.
    pub operator_wheel: Vec<f64>,
    /// The commands' rate, Hz.
    pub command_hz: f64,
    /// Per new plan: how far its preview point lies from the replaced
    /// plan's at the same instant, m, and their headings' difference, rad.
    pub plan_jumps: Vec<(f64, f64)>,
    /// Per PTGC step: the tracker's heading term, rad.
    pub heading_terms: Vec<f64>,
    /// Per PTGC step: the tracker's cross-track term, rad.
    pub crosstrack_terms: Vec<f64>,
    /// Physics steps with the road wheels at the steering limit.
    pub at_limit: u64,
    /// At every state published (20 Hz): the operator's newest steering
    /// against what the car was asked.
    pub steering: Vec<SteerPair>,
    /// When the car collided, simulated s.
    pub collisions: Vec<f64>,
}

/// One state's steering: the operator's newest against the tracker's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteerPair {
    /// Simulated time, s.
    pub t: f64,
    /// The car's speed, m/s.
    pub speed: f64,
    /// The operator's newest steering the vehicle holds, road-wheel rad.
    pub operator: f64,
    /// The tracker's road-wheel angle in PTGC with a plan (`tracked`),
    /// otherwise the command's, rad (before the envelope).
    pub tracker: f64,
    /// Whether the tracker steered.
    pub tracked: bool,
    /// Which of the envelope's limits acted on the command.
    pub clamped: Clamped,
}

/// A band-split steering effort: the mean absolute angle, its part below
/// [`BAND_SPLIT_HZ`] and above, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Effort {
    /// Mean |δ|, degrees (the paper's SE where δ is the road wheel).
    pub total: f64,
    /// Mean |δ_low|, δ low-passed at 0.5 Hz (forward and backward).
    pub low: f64,
    /// Mean |δ − δ_low|.
    pub high: f64,
}

impl Effort {
    /// The effort of `angles` (rad) sampled at `hz`.
    pub fn of(angles: &[f64], hz: f64) -> Self {
        if angles.is_empty() {
            return Self {
                total: 0.0,
                low: 0.0,
                high: 0.0,
            };
        }
        let low = zero_phase_low_pass(angles, hz, BAND_SPLIT_HZ);
        let mean_deg = |values: &mut dyn Iterator<Item = f64>| {
            values.map(f64::abs).sum::<f64>() / angles.len() as f64 * 180.0 / std::f64::consts::PI
        };
        Self {
            total: mean_deg(&mut angles.iter().copied()),
            low: mean_deg(&mut low.iter().copied()),
            high: mean_deg(&mut angles.iter().zip(&low).map(|(a, l)| a - l)),
        }
    }
}

/// `x` through a second-order Butterworth low-pass at `cutoff` Hz, run
/// forward and then backward (no phase shift), starting from rest at the
/// end values.
fn zero_phase_low_pass(x: &[f64], hz: f64, cutoff: f64) -> Vec<f64> {
    let Ok(coefficients) = Coefficients::<f64>::from_params(
        biquad::Type::LowPass,
        hz.hz(),
        cutoff.hz(),
        Q_BUTTERWORTH_F64,
    ) else {
        // Only a cutoff at or above Nyquist is refused: nothing to split.
        return x.to_vec();
    };
    let pass = |input: &mut dyn Iterator<Item = f64>, first: f64| {
        let mut filter = DirectForm2Transposed::<f64>::new(coefficients);
        // Settle on the first value, so the start is not a step from 0.
        for _ in 0..(4.0 * hz / cutoff) as usize {
            filter.run(first);
        }
        input.map(|v| filter.run(v)).collect::<Vec<_>>()
    };
    let forward = pass(&mut x.iter().copied(), x[0]);
    let last = forward[forward.len() - 1];
    let mut backward = pass(&mut forward.iter().rev().copied(), last);
    backward.reverse();
    backward
}

/// What a lap's log says, in the units of the report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diagnosis {
    /// At the road wheels.
    pub road_wheel: Effort,
    /// At the operator's wheel (road-wheel degrees).
    pub operator_wheel: Effort,
    /// Plans that replaced one.
    pub plans: usize,
    /// Median and 95th percentile of the preview point's jump, m.
    pub jump_m: (f64, f64),
    /// Median and 95th percentile of its heading's jump, degrees.
    pub jump_deg: (f64, f64),
    /// The heading term's share of |heading term| + |cross-track term|.
    pub heading_share: f64,
    /// Share of the lap's physics steps at the steering limit.
    pub at_limit: f64,
}

impl SteeringLog {
    /// The figures of this log.
    pub fn diagnosis(&self) -> Diagnosis {
        let quantiles = |values: Vec<f64>| {
            let at = |q| station_core::metrics::percentile(&values, q).unwrap_or(0.0);
            (at(0.5), at(0.95))
        };
        let mean_abs = |v: &[f64]| v.iter().map(|x| x.abs()).sum::<f64>() / (v.len().max(1) as f64);
        let (heading, crosstrack) = (
            mean_abs(&self.heading_terms),
            mean_abs(&self.crosstrack_terms),
        );
        Diagnosis {
            road_wheel: Effort::of(&self.road_wheel, self.physics_hz),
            operator_wheel: Effort::of(&self.operator_wheel, self.command_hz),
            plans: self.plan_jumps.len(),
            jump_m: quantiles(self.plan_jumps.iter().map(|j| j.0).collect()),
            jump_deg: quantiles(
                self.plan_jumps
                    .iter()
                    .map(|j| j.1.abs().to_degrees())
                    .collect(),
            ),
            heading_share: if heading + crosstrack > 0.0 {
                heading / (heading + crosstrack)
            } else {
                0.0
            },
            at_limit: self.at_limit as f64 / (self.road_wheel.len().max(1) as f64),
        }
    }
}

/// A command as the vehicle received it: when (ns of simulated time from
/// the run's start) and what.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrival {
    /// Simulated time of arrival, ns.
    pub t_ns: u64,
    /// The command.
    pub command: Command,
}

/// One lap as [`crate::run`] drives it, logged, with every command as the
/// vehicle received it.
pub fn run_logged(config: &RunConfig) -> Result<(RunResult, SteeringLog, Vec<Arrival>), LabError> {
    let (predictor, _) = crate::predictor_of(config);
    let mut lap = LockStep::trained(config, predictor, config.predictor.needs_bev())?;
    lap.log = Some(SteeringLog::default());
    lap.arrivals = Some(Vec::new());
    lap.drive(config)?;
    let log = lap.log.take().unwrap_or_default();
    let arrivals = lap.arrivals.take().unwrap_or_default();
    Ok((lap.result(None), log, arrivals))
}

/// `arrivals` replayed open-loop in `config`'s framework on its road: the
/// commands reach the vehicle when they did, nobody answers what the car
/// does. The car drives until the last command plus a second.
pub fn replay(
    config: &RunConfig,
    arrivals: &[Arrival],
) -> Result<(RunResult, SteeringLog), LabError> {
    let Some(last) = arrivals.last() else {
        return Err(LabError::Config("no commands to replay".into()));
    };
    let (predictor, _) = crate::predictor_of(config);
    let mut lap = LockStep::new(config, predictor, config.predictor.needs_bev())?;
    lap.log = Some(SteeringLog::default());
    lap.replay = Some(arrivals.iter().cloned().collect::<VecDeque<_>>());
    lap.claim(config.mode)?;
    let end = last.t_ns + 1_000_000_000;
    while lap.t_ns() < end && !lap.recorder.is_complete() {
        lap.step()?;
    }
    let log = lap.log.take().unwrap_or_default();
    Ok((lap.result(None), log))
}

/// Writes `arrivals` as a commands file: a comment line, then one line
/// per command, `t_ns,envelope` with the command's wire bytes in hex.
pub fn write_arrivals(path: &Path, header: &str, arrivals: &[Arrival]) -> anyhow::Result<()> {
    let mut text = String::new();
    for line in header.lines() {
        let _ = writeln!(text, "# {line}");
    }
    for a in arrivals {
        let bytes = a.command.encode().context("a command to write")?;
        let _ = writeln!(text, "{},{}", a.t_ns, hex::encode(bytes));
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Reads a commands file of [`write_arrivals`]; a bad line is an error
/// that names it.
pub fn read_arrivals(path: &Path) -> anyhow::Result<Vec<Arrival>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut arrivals: Vec<Arrival> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = || format!("{} line {}", path.display(), i + 1);
        let Some((t, bytes)) = line.split_once(',') else {
            bail!("{}: not `t_ns,hex`", at());
        };
        let t_ns: u64 = t.parse().with_context(|| format!("{}: time", at()))?;
        let bytes = hex::decode(bytes).with_context(|| format!("{}: hex", at()))?;
        let command = Command::decode(&bytes).with_context(|| format!("{}: command", at()))?;
        if arrivals.last().is_some_and(|a| a.t_ns > t_ns) {
            bail!("{}: arrives before the line above", at());
        }
        arrivals.push(Arrival { t_ns, command });
    }
    Ok(arrivals)
}

/// What `ptgc-lab diagnose` runs: every participant at every level in DC
/// and in PTGC with each predictor, and each DC lap's commands replayed
/// open-loop in DC and in PTGC with each predictor.
#[derive(Debug, Clone)]
pub struct DiagnoseConfig {
    /// The road.
    pub network: road::RoadNetwork,
    /// Who drives.
    pub participants: Vec<station_core::cohort::Participant>,
    /// Loop delays (round trip), ms.
    pub levels_ms: Vec<u64>,
    /// PTGC's predictors, with their names.
    pub predictors: Vec<(String, crate::PredictorSpec)>,
    /// Seed of the laps.
    pub seed: u64,
    /// Runs at once.
    pub threads: usize,
}

/// One arm's figures at one level, averaged over the participants.
#[derive(Debug, Clone, PartialEq)]
pub struct DiagnosisRow {
    /// Round trip, ms.
    pub delay_ms: u64,
    /// `DC`, `PTGC(CTRA)`, `replay DC → PTGC(CTRA)`, …
    pub arm: String,
    /// Mean TCT (s), D2C (m²) and share of the lap driven.
    pub tct: f64,
    /// Mean D2C, m².
    pub d2c: f64,
    /// Mean share of the lap driven.
    pub lap_fraction: f64,
    /// The operator's perceived lags (steering, pedals), s; (0, 0) in a
    /// replay, where nobody drives.
    pub perceived_lag: (f64, f64),
    /// The participants' diagnoses, averaged field by field.
    pub diagnosis: Diagnosis,
}

/// Runs what `config` asks; rows by level, then arm.
pub fn diagnose(
    config: &DiagnoseConfig,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<DiagnosisRow>, LabError> {
    let cells: Vec<(u64, &station_core::cohort::Participant)> = config
        .levels_ms
        .iter()
        .flat_map(|&ms| config.participants.iter().map(move |p| (ms, p)))
        .collect();
    let lap = |ms: u64, p: &station_core::cohort::Participant, mode, predictor| RunConfig {
        network: config.network.clone(),
        seed: config.seed,
        predictor,
        ..RunConfig::paper(mode, std::time::Duration::from_millis(ms), p.clone())
    };
    let per_cell = |&(ms, p): &(u64, &station_core::cohort::Participant)| {
        use protocol::ControlMode::{Dc, Ptgc};
        let dc = lap(ms, p, Dc, crate::PredictorSpec::Ctra);
        let (result, log, arrivals) = run_logged(&dc)?;
        let mut arms = vec![("DC".to_owned(), result, log)];
        let (result, log) = replay(&dc, &arrivals)?;
        arms.push(("replay DC → DC".to_owned(), result, log));
        for (name, spec) in &config.predictors {
            let ptgc = lap(ms, p, Ptgc, spec.clone());
            let (result, log, _) = run_logged(&ptgc)?;
            arms.push((format!("PTGC({name})"), result, log));
            let (result, log) = replay(&ptgc, &arrivals)?;
            arms.push((format!("replay DC → PTGC({name})"), result, log));
        }
        Ok::<_, LabError>(arms)
    };
    let laps = crate::batch::par_map(&cells, config.threads, &per_cell, done)?
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
    let mut rows = Vec::new();
    for &ms in &config.levels_ms {
        let at_level: Vec<_> = cells
            .iter()
            .zip(&laps)
            .filter(|((level, _), _)| *level == ms)
            .map(|(_, arms)| arms)
            .collect();
        let Some(first) = at_level.first() else {
            continue;
        };
        for (i, (arm, ..)) in first.iter().enumerate() {
            let runs: Vec<_> = at_level.iter().map(|arms| &arms[i]).collect();
            let n = runs.len() as f64;
            let mean = |f: &dyn Fn(&(String, RunResult, SteeringLog)) -> f64| {
                runs.iter().map(|r| f(r)).sum::<f64>() / n
            };
            let diagnoses: Vec<Diagnosis> = runs.iter().map(|r| r.2.diagnosis()).collect();
            rows.push(DiagnosisRow {
                delay_ms: ms,
                arm: arm.clone(),
                tct: mean(&|r| r.1.metrics.tct),
                d2c: mean(&|r| r.1.metrics.d2c),
                lap_fraction: mean(&|r| r.1.metrics.lap_fraction),
                perceived_lag: (
                    mean(&|r| r.1.perceived_lag.0),
                    mean(&|r| r.1.perceived_lag.1),
                ),
                diagnosis: Diagnosis::mean(&diagnoses),
            });
        }
    }
    Ok(rows)
}

impl Diagnosis {
    /// Field by field, the mean of `all` (not empty).
    fn mean(all: &[Diagnosis]) -> Diagnosis {
        let n = all.len().max(1) as f64;
        let m = |f: &dyn Fn(&Diagnosis) -> f64| all.iter().map(f).sum::<f64>() / n;
        let effort = |f: &dyn Fn(&Diagnosis) -> Effort| Effort {
            total: m(&|d| f(d).total),
            low: m(&|d| f(d).low),
            high: m(&|d| f(d).high),
        };
        Diagnosis {
            road_wheel: effort(&|d| d.road_wheel),
            operator_wheel: effort(&|d| d.operator_wheel),
            plans: (m(&|d| d.plans as f64)).round() as usize,
            jump_m: (m(&|d| d.jump_m.0), m(&|d| d.jump_m.1)),
            jump_deg: (m(&|d| d.jump_deg.0), m(&|d| d.jump_deg.1)),
            heading_share: m(&|d| d.heading_share),
            at_limit: m(&|d| d.at_limit),
        }
    }
}

/// The rows as a Markdown table.
pub fn format_rows(rows: &[DiagnosisRow]) -> String {
    let mut out = String::from(
        "| t_d (ms) | arm | TCT (s) | D2C (m²) | lap | road-wheel SE: all / < 0.5 Hz / > 0.5 Hz (°) | operator's wheel SE: all / < 0.5 / > 0.5 (°) | w_td jump p50 / p95 (m) | heading jump p50 / p95 (°) | heading term's share | at the limit | perceived lag: steering / pedals (ms) |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let d = &r.diagnosis;
        let effort = |e: &Effort| format!("{:.2} / {:.2} / {:.2}", e.total, e.low, e.high);
        let tracked = d.plans > 0;
        let _ = writeln!(
            out,
            "| {} | {} | {:.1} | {:.0} | {:.0} % | {} | {} | {} | {} | {} | {:.1} % | {} |",
            r.delay_ms,
            r.arm,
            r.tct,
            r.d2c,
            100.0 * r.lap_fraction,
            effort(&d.road_wheel),
            if d.operator_wheel.total > 0.0 {
                effort(&d.operator_wheel)
            } else {
                "–".to_owned()
            },
            if tracked {
                format!("{:.3} / {:.3}", d.jump_m.0, d.jump_m.1)
            } else {
                "–".to_owned()
            },
            if tracked {
                format!("{:.2} / {:.2}", d.jump_deg.0, d.jump_deg.1)
            } else {
                "–".to_owned()
            },
            if tracked {
                format!("{:.2}", d.heading_share)
            } else {
                "–".to_owned()
            },
            100.0 * d.at_limit,
            if d.operator_wheel.total > 0.0 {
                format!(
                    "{:.0} / {:.0}",
                    1e3 * r.perceived_lag.0,
                    1e3 * r.perceived_lag.1
                )
            } else {
                "–".to_owned()
            },
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_split_puts_a_slow_swing_low_and_a_fast_one_high() {
        let hz = 200.0;
        let wave = |f: f64| -> Vec<f64> {
            (0..4000)
                .map(|k| 0.1 * (2.0 * std::f64::consts::PI * f * f64::from(k) / hz).sin())
                .collect()
        };
        // Mean |0.1 sin| = 0.2/π rad = 3.65°.
        let slow = Effort::of(&wave(0.1), hz);
        assert!((slow.total - 3.648).abs() < 0.01, "{slow:?}");
        assert!(slow.low > 0.95 * slow.total && slow.high < 0.1, "{slow:?}");
        let fast = Effort::of(&wave(3.0), hz);
        assert!(fast.high > 0.95 * fast.total && fast.low < 0.1, "{fast:?}");
        let none = Effort::of(&[], hz);
        assert_eq!(none.total, 0.0);
    }
}
