//! `ptgc-lab safeguards`: what each of the vehicle's safeguards does in the
//! study's laps (issue 36, item 4). Every lap of the study's schedule at
//! one delay level (the same participants, tasks and seeds as `ptgc-lab
//! study`) is driven again with none of them, with all three as the
//! vehicle ships them and, where either of those two laps is invalid or
//! hits something, with each alone: the command envelope
//! ([`vehicle_control::envelope`]), the plan validator
//! ([`vehicle_control::plan_check`]) and the LiDAR collision check with its
//! emergency brake ([`vehicle_control::collision`]). A lap invalid or with
//! a collision with none that one part alone makes valid without one was
//! saved by that part.
//!
//! In every PTGC lap it measures how the operator's newest steering and
//! the tracker's command disagree ([`Disagreement`]): at every state
//! published (20 Hz) above walking pace, how often they steer to opposite
//! sides, and how far apart they are, over the lap and in the
//! [`BEFORE_COLLISION_S`] before each collision.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use road::RoadNetwork;
use station_core::cohort::Cohort;
use station_core::metrics::percentile;
use vehicle_control::envelope::{Clamped, Limit};

use crate::batch::{Job, par_map};
use crate::diagnose::{SteerPair, run_logged};
use crate::study::{self, Arm, StudyConfig};
use crate::{LabError, RunConfig, RunResult, Safeguards};

/// How long before a collision its disagreement is looked at, s.
pub const BEFORE_COLLISION_S: f64 = 3.0;

/// Below this speed a state's steering is not compared, m/s.
const MOVING_MPS: f64 = 2.0;

/// Two angles steer to opposite sides only where both are at least this
/// far from straight ahead, degrees.
const STEERING_DEG: f64 = 2.0;

/// Which of the three safeguards a lap runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Guards {
    /// The command envelope.
    pub envelope: bool,
    /// The plan validator.
    pub validator: bool,
    /// The collision check and emergency brake.
    pub emergency_brake: bool,
}

impl Guards {
    /// None of them.
    pub const NONE: Self = Self {
        envelope: false,
        validator: false,
        emergency_brake: false,
    };
    /// All three, as the vehicle ships them.
    pub const ALL: Self = Self {
        envelope: true,
        validator: true,
        emergency_brake: true,
    };
    /// Each alone.
    pub const ALONE: [Self; 3] = [
        Self {
            envelope: true,
            ..Self::NONE
        },
        Self {
            validator: true,
            ..Self::NONE
        },
        Self {
            emergency_brake: true,
            ..Self::NONE
        },
    ];

    /// Its name in the tables.
    pub fn name(self) -> &'static str {
        match (self.envelope, self.validator, self.emergency_brake) {
            (false, false, false) => "none",
            (true, false, false) => "envelope",
            (false, true, false) => "validator",
            (false, false, true) => "emergency brake",
            (true, true, true) => "all",
            _ => "some",
        }
    }

    /// `config` with these safeguards (the validator with the shipped
    /// limits where `config` has none).
    pub fn apply(self, config: &RunConfig) -> RunConfig {
        let mut config = config.clone();
        config.safeguards = Safeguards {
            envelope: self.envelope,
            emergency_brake: self.emergency_brake,
        };
        config.tracker.plan_limits = self
            .validator
            .then(|| config.tracker.plan_limits.unwrap_or_default());
        config
    }
}

/// How the operator's newest steering and the tracker's command differ
/// over a set of states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disagreement {
    /// States compared.
    pub states: usize,
    /// Share of them where the two steer to opposite sides.
    pub opposite: f64,
    /// Mean |tracker − operator|, degrees at the road wheels.
    pub mean_deg: f64,
    /// Its 95th percentile, degrees.
    pub p95_deg: f64,
    /// Its largest, degrees.
    pub max_deg: f64,
}

impl Disagreement {
    /// Over `pairs` (moving states only); None where there are none.
    pub fn of<'a>(pairs: impl IntoIterator<Item = &'a SteerPair>) -> Option<Self> {
        let straight = STEERING_DEG.to_radians();
        let mut opposite = 0;
        let mut gaps = Vec::new();
        for pair in pairs.into_iter().filter(|p| p.speed >= MOVING_MPS) {
            let (o, t) = (pair.operator, pair.tracker);
            if o.abs() >= straight && t.abs() >= straight && o.signum() != t.signum() {
                opposite += 1;
            }
            gaps.push((t - o).abs().to_degrees());
        }
        if gaps.is_empty() {
            return None;
        }
        let n = gaps.len();
        Some(Self {
            states: n,
            opposite: f64::from(opposite) / n as f64,
            mean_deg: gaps.iter().sum::<f64>() / n as f64,
            p95_deg: percentile(&gaps, 0.95).unwrap_or(0.0),
            max_deg: gaps.iter().copied().fold(0.0, f64::max),
        })
    }
}

/// One lap of the schedule with one set of safeguards.
#[derive(Debug, Clone)]
pub struct Lap {
    /// The study's job.
    pub job: Job,
    /// The safeguards it ran with.
    pub guards: Guards,
    /// What it gave.
    pub result: RunResult,
    /// Share of the moving states at which each of the envelope's limits
    /// acted ([`Limit::ALL`]'s order), and any of them.
    pub clamped: ([f64; 5], f64),
    /// In PTGC: the disagreement over the lap.
    pub lap: Option<Disagreement>,
    /// In PTGC: the disagreement in the [`BEFORE_COLLISION_S`] before each
    /// collision, together.
    pub before_collisions: Option<Disagreement>,
}

/// Drives `job` on `network` with `guards`.
pub fn drive(network: &RoadNetwork, job: &Job, guards: Guards) -> Result<Lap, LabError> {
    let (result, log, _) = run_logged(&guards.apply(&job.config(network)))?;
    let moving: Vec<&SteerPair> = log
        .steering
        .iter()
        .filter(|p| p.speed >= MOVING_MPS)
        .collect();
    let share = |acted: &dyn Fn(Clamped) -> bool| {
        moving.iter().filter(|p| acted(p.clamped)).count() as f64 / moving.len().max(1) as f64
    };
    let clamped = (
        Limit::ALL.map(|limit| share(&|c| c.by(limit))),
        share(&|c| c.any()),
    );
    let tracked = || log.steering.iter().filter(|p| p.tracked);
    let before = tracked().filter(|p| {
        log.collisions
            .iter()
            .any(|&c| (c - BEFORE_COLLISION_S..=c).contains(&p.t))
    });
    Ok(Lap {
        job: job.clone(),
        guards,
        clamped,
        lap: Disagreement::of(tracked()),
        before_collisions: Disagreement::of(before),
        result,
    })
}

/// `ptgc-lab safeguards`' flags.
#[derive(Debug, Args)]
pub struct SafeguardsArgs {
    /// The delay level of the study's laps driven again, ms round trip.
    #[arg(long, default_value_t = 1000)]
    pub delay_ms: u64,
    /// The study's arms whose laps are driven (`ctra`, `mc`).
    #[arg(long, value_delimiter = ',', default_value = "ctra,mc")]
    pub arms: Vec<Arm>,
    /// Repetitions of each task, as in the study.
    #[arg(long, default_value_t = 3)]
    pub repetitions: u32,
    /// The study's seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Only these participants (default: the whole cohort).
    #[arg(long, value_delimiter = ',')]
    pub participants: Vec<String>,
    /// Runs at once (default: the cores there are).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Where safeguards.csv and safeguards.md go.
    #[arg(long, default_value = "out/safeguards")]
    pub out: PathBuf,
}

/// Drives what the flags ask for, writes the lap table and the report.
pub fn safeguards(
    args: &SafeguardsArgs,
    network: RoadNetwork,
    cohort: Cohort,
) -> anyhow::Result<()> {
    let mut cohort = cohort;
    if !args.participants.is_empty() {
        for name in &args.participants {
            cohort.participant(name)?;
        }
        cohort
            .participants
            .retain(|p| args.participants.contains(&p.name));
    }
    let config = StudyConfig {
        cohort,
        network,
        arms: args.arms.clone(),
        repetitions: args.repetitions,
        seed: args.seed,
        threads: args.threads.unwrap_or_else(crate::batch::available_threads),
        mc: args
            .arms
            .contains(&Arm::Mc)
            .then(|| {
                crate::PredictorSpec::load(predictor::Choice::Learned(predictor::Kind::Mc), None)
            })
            .transpose()?,
    };
    let jobs: Vec<Job> = study::schedule(&config)?
        .into_iter()
        .map(|(_, job)| job)
        .filter(|job| job.delay.constant_ms() == Some(args.delay_ms))
        .collect();
    anyhow::ensure!(
        !jobs.is_empty(),
        "--delay-ms {}: the study has no laps at that level",
        args.delay_ms
    );
    let started = std::time::Instant::now();
    let laps = drive_all(&config, &jobs)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let csv = args.out.join("safeguards.csv");
    std::fs::write(&csv, lap_rows(&laps)).with_context(|| format!("writing {}", csv.display()))?;
    let md = args.out.join("safeguards.md");
    let seconds = started.elapsed().as_secs_f64();
    std::fs::write(&md, report(&laps, args, seconds))
        .with_context(|| format!("writing {}", md.display()))?;
    println!(
        "{} laps in {seconds:.0} s: {} and {}",
        laps.len(),
        csv.display(),
        md.display()
    );
    Ok(())
}

/// Every job with none and all, and each part alone where either of
/// those is invalid or hits something; in the jobs' order, each job's laps
/// together.
fn drive_all(config: &StudyConfig, jobs: &[Job]) -> anyhow::Result<Vec<Lap>> {
    let bar = crate::cli::progress_bar(jobs.len() as u64 * 2, "safeguards")?;
    let first: Vec<(Job, Guards)> = jobs
        .iter()
        .flat_map(|job| [Guards::NONE, Guards::ALL].map(|g| (job.clone(), g)))
        .collect();
    let drive_one = |(job, guards): &(Job, Guards)| drive(&config.network, job, *guards);
    let mut laps = par_map(&first, config.threads, &drive_one, &|| bar.inc(1))?
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
    let again: Vec<(Job, Guards)> = laps
        .chunks(2)
        .filter(|pair| pair.iter().any(|l| !safe(l)))
        .flat_map(|pair| Guards::ALONE.map(|g| (pair[0].job.clone(), g)))
        .collect();
    bar.inc_length(again.len() as u64);
    laps.extend(
        par_map(&again, config.threads, &drive_one, &|| bar.inc(1))?
            .into_iter()
            .collect::<Result<Vec<_>, _>>()?,
    );
    bar.finish_and_clear();
    laps.sort_by_key(|l| {
        (
            jobs.iter().position(|j| j.seed == l.job.seed),
            order(l.guards),
        )
    });
    Ok(laps)
}

/// Whether `lap` is valid and hit nothing (the paper's validity lets a lap
/// touch a pole).
fn safe(lap: &Lap) -> bool {
    lap.result.metrics.is_valid() && lap.result.metrics.collisions == 0
}

/// The tables' order of the safeguards: none, each alone, all.
fn order(guards: Guards) -> usize {
    match guards.name() {
        "none" => 0,
        "envelope" => 1,
        "validator" => 2,
        "emergency brake" => 3,
        _ => 4,
    }
}

/// The lap's framework as the tables name it.
fn framework(job: &Job) -> String {
    crate::framework_label(job.mode, &job.predictor.name())
}

/// One CSV row per lap.
fn lap_rows(laps: &[Lap]) -> String {
    let mut out = String::from(
        "participant,framework,repetition,seed,safeguards,valid,collisions,tct_s,longest_off_road_s,emergency_brakes,plans_refused,clamped_share,steer_rate_share,lateral_accel_share,longitudinal_accel_share,opposite_share,gap_mean_deg,gap_p95_deg,gap_max_deg,before_collision_opposite_share,before_collision_gap_max_deg\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.4}"));
    for l in laps {
        let m = &l.result.metrics;
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{:.2},{:.2},{},{},{:.4},{:.4},{:.4},{:.4},{},{},{},{},{},{}",
            l.job.participant.name,
            framework(&l.job),
            l.job.repetition + 1,
            l.job.seed,
            l.guards.name(),
            m.is_valid(),
            m.collisions,
            m.tct,
            m.longest_off_road,
            l.result.emergency_brakes,
            l.result.plans_refused,
            l.clamped.1,
            l.clamped.0[0],
            l.clamped.0[2],
            l.clamped.0[3],
            opt(l.lap.map(|d| d.opposite)),
            opt(l.lap.map(|d| d.mean_deg)),
            opt(l.lap.map(|d| d.p95_deg)),
            opt(l.lap.map(|d| d.max_deg)),
            opt(l.before_collisions.map(|d| d.opposite)),
            opt(l.before_collisions.map(|d| d.max_deg)),
        );
    }
    out
}

/// The report: per framework and safeguards, the valid laps, collisions
/// and what each part did; the saved laps; the disagreements.
fn report(laps: &[Lap], args: &SafeguardsArgs, seconds: f64) -> String {
    let mut out = format!(
        "# The safeguards in the study's laps at {} ms\n\n`ptgc-lab safeguards --delay-ms {} --arms {}` ({} laps, {seconds:.0} s). Each lap of the study's schedule at {} ms (its participant, task and seed) driven with none of the safeguards and with all three; where either is invalid or hits something, with each alone too.\n\n",
        args.delay_ms,
        args.delay_ms,
        args.arms
            .iter()
            .map(Arm::to_string)
            .collect::<Vec<_>>()
            .join(","),
        laps.len(),
        args.delay_ms,
    );
    out.push_str(&outcomes(laps));
    out.push_str(&saved(laps));
    out.push_str(&disagreements(laps));
    out
}

/// Valid laps, collisions, brakes, refusals and clamps per framework and
/// safeguards.
fn outcomes(laps: &[Lap]) -> String {
    let mut out = String::from(
        "## Outcomes\n\n| framework | safeguards | laps | valid | valid, no collision | collisions | emergency brakes | plans refused | states clamped (steer rate, lateral accel., longitudinal accel.) |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut keys: Vec<(String, usize, Guards)> = laps
        .iter()
        .map(|l| (framework(&l.job), order(l.guards), l.guards))
        .collect();
    keys.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
    keys.dedup();
    for (fw, _, guards) in keys {
        let these: Vec<&Lap> = laps
            .iter()
            .filter(|l| framework(&l.job) == fw && l.guards == guards)
            .collect();
        let n = these.len();
        let sum = |f: &dyn Fn(&Lap) -> u64| these.iter().map(|l| f(l)).sum::<u64>();
        let share = |f: &dyn Fn(&Lap) -> f64| {
            100.0 * these.iter().map(|l| f(l)).sum::<f64>() / n.max(1) as f64
        };
        let _ = writeln!(
            out,
            "| {fw} | {} | {n} | {} | {} | {} | {} | {} | {:.1} % ({:.1}, {:.1}, {:.1} %) |",
            guards.name(),
            these.iter().filter(|l| l.result.metrics.is_valid()).count(),
            these.iter().filter(|l| safe(l)).count(),
            sum(&|l| u64::from(l.result.metrics.collisions)),
            sum(&|l| l.result.emergency_brakes),
            sum(&|l| l.result.plans_refused),
            share(&|l| l.clamped.1),
            share(&|l| l.clamped.0[0]),
            share(&|l| l.clamped.0[2]),
            share(&|l| l.clamped.0[3]),
        );
    }
    out.push_str(
        "\n`none` and `all` drive every lap; each part alone only the laps invalid or with a collision with none or with all, so its row counts those laps.\n\n",
    );
    out
}

/// Per lap invalid with none or with all: what became of it with each.
fn saved(laps: &[Lap]) -> String {
    let mut out = String::from(
        "## The laps invalid or with a collision with none or with all\n\n| participant | framework | rep | none | envelope | validator | emergency brake | all | saved by |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for group in laps.chunk_by(|a, b| a.job.seed == b.job.seed) {
        if group.len() < 5 {
            continue;
        }
        let cell = |l: &Lap| {
            let m = &l.result.metrics;
            let validity = if m.is_valid() {
                format!("valid {:.1} s", m.tct)
            } else {
                "invalid".to_owned()
            };
            match m.collisions {
                0 => validity,
                n => format!("{validity}, {n} coll."),
            }
        };
        let savers: Vec<&str> = group[1..]
            .iter()
            .filter(|l| !safe(&group[0]) && safe(l))
            .map(|l| l.guards.name())
            .collect();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} |",
            group[0].job.participant.name,
            framework(&group[0].job),
            group[0].job.repetition + 1,
            group.iter().map(cell).collect::<Vec<_>>().join(" | "),
            if savers.is_empty() {
                "–".to_owned()
            } else {
                savers.join(", ")
            },
        );
    }
    out.push('\n');
    out
}

/// The operator against the tracker in PTGC, with none of the
/// safeguards: valid and invalid laps apart, and before collisions.
fn disagreements(laps: &[Lap]) -> String {
    let mut out = format!(
        "## The operator's newest steering against the tracker's (PTGC, no safeguards)\n\nAt every state published above {MOVING_MPS} m/s; opposite: both at least {STEERING_DEG}° from straight ahead and to opposite sides; gap: |tracker − operator| at the road wheels. Means over the laps.\n\n| framework | laps | opposite | gap mean ° | gap p95 ° | gap max ° |\n|---|---|---|---|---|---|\n",
    );
    let none: Vec<&Lap> = laps
        .iter()
        .filter(|l| l.guards == Guards::NONE && l.lap.is_some())
        .collect();
    let mut frameworks: Vec<String> = none.iter().map(|l| framework(&l.job)).collect();
    frameworks.sort();
    frameworks.dedup();
    for fw in &frameworks {
        for (label, valid) in [("valid", true), ("invalid", false)] {
            let these: Vec<Disagreement> = none
                .iter()
                .filter(|l| framework(&l.job) == *fw && l.result.metrics.is_valid() == valid)
                .filter_map(|l| l.lap)
                .collect();
            row(&mut out, &format!("{fw}, {label} laps"), &these);
        }
        let before: Vec<Disagreement> = none
            .iter()
            .filter(|l| framework(&l.job) == *fw)
            .filter_map(|l| l.before_collisions)
            .collect();
        row(
            &mut out,
            &format!("{fw}, {BEFORE_COLLISION_S} s before collisions"),
            &before,
        );
    }
    out
}

fn row(out: &mut String, label: &str, these: &[Disagreement]) {
    if these.is_empty() {
        let _ = writeln!(out, "| {label} | 0 | – | – | – | – |");
        return;
    }
    let n = these.len() as f64;
    let mean = |f: &dyn Fn(&Disagreement) -> f64| these.iter().map(f).sum::<f64>() / n;
    let _ = writeln!(
        out,
        "| {label} | {} | {:.1} % | {:.1} | {:.1} | {:.1} |",
        these.len(),
        100.0 * mean(&|d| d.opposite),
        mean(&|d| d.mean_deg),
        mean(&|d| d.p95_deg),
        mean(&|d| d.max_deg),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::ControlMode;

    fn pair(speed: f64, operator_deg: f64, tracker_deg: f64) -> SteerPair {
        SteerPair {
            t: 0.0,
            speed,
            operator: operator_deg.to_radians(),
            tracker: tracker_deg.to_radians(),
            tracked: true,
            clamped: Clamped::default(),
        }
    }

    #[test]
    fn a_disagreement_counts_opposite_sides_beyond_straight_ahead_at_speed() {
        let pairs = [
            pair(10.0, 5.0, -5.0),  // opposite
            pair(10.0, 1.0, -5.0),  // the operator nearly straight
            pair(10.0, 5.0, 8.0),   // the same side
            pair(1.0, 20.0, -20.0), // too slow to count
        ];
        let d = Disagreement::of(&pairs).unwrap();
        assert_eq!(d.states, 3);
        assert!((d.opposite - 1.0 / 3.0).abs() < 1e-12, "{d:?}");
        assert!((d.max_deg - 10.0).abs() < 1e-9, "{d:?}");
        assert!((d.mean_deg - 19.0 / 3.0).abs() < 1e-9, "{d:?}");
        assert_eq!(Disagreement::of(&pairs[3..]), None);
    }

    #[test]
    fn each_part_alone_switches_on_only_itself() {
        let config = RunConfig::paper(
            ControlMode::Ptgc,
            std::time::Duration::from_millis(1000),
            Cohort::default_cohort().participants[0].clone(),
        );
        let none = Guards::NONE.apply(&config);
        assert_eq!(none.tracker.plan_limits, None);
        assert!(!none.safeguards.envelope && !none.safeguards.emergency_brake);
        let names: Vec<&str> = Guards::ALONE.iter().map(|g| g.name()).collect();
        assert_eq!(names, ["envelope", "validator", "emergency brake"]);
        let validator = Guards::ALONE[1].apply(&none);
        assert_eq!(validator.tracker.plan_limits, config.tracker.plan_limits);
        assert_eq!(Guards::ALL.apply(&none).safeguards, config.safeguards);
    }
}
