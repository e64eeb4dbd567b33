//! The tracker's gains, chosen where the study never drives (`ptgc-lab
//! tune-tracker`): operators drawn from the cohort's parameter ranges (as
//! the predictor's dataset draws them, never the cohort itself) on
//! generated loops (never the test road) at 400–1000 ms, each candidate
//! tracker in PTGC(CTRA) against DC on the same lap. A candidate's score is
//! eq. 20's improvement over DC averaged over TCT, D2C and SE and over the
//! laps, a lap PTGC did not drive validly counting −100 %.

use std::fmt::Write as _;
use std::time::Duration;

use protocol::ControlMode;
use rand::SeedableRng as _;
use rand::rngs::StdRng;
use road::RoadNetwork;
use station_core::cohort::{Cohort, Participant};

use vehicle_control::agent::Stitching;
use vehicle_control::plan_check::PlanLimits;
use vehicle_control::stanley::{Stanley, StanleyConfig};

use crate::batch::par_map;
use crate::dataset::sample_operator;
use crate::{LabError, RunConfig, RunResult, Tracker};

/// A candidate's plan validator: off, or refusing a jumping plan for at
/// most this many seconds in a row (`--plan-hold off,0.5`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanHold(pub Option<f64>);

impl std::str::FromStr for PlanHold {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if text == "off" {
            return Ok(Self(None));
        }
        match text.parse::<f64>() {
            Ok(s) if s.is_finite() && s >= 0.0 => Ok(Self(Some(s))),
            _ => Err(format!(
                "{text:?} is neither off nor a hold in seconds (0 or more)"
            )),
        }
    }
}

impl PlanHold {
    /// The validator's limits: the defaults with this hold.
    pub fn limits(self) -> Option<PlanLimits> {
        self.0.map(|hold_s| PlanLimits {
            hold_s,
            ..PlanLimits::default()
        })
    }
}

impl std::fmt::Display for PlanHold {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            None => write!(f, "no validator"),
            Some(s) => write!(f, "validator held {s} s"),
        }
    }
}

/// Every combination of the gains k, the yaw-rate dampings, the steering
/// filters, stitching off or on and the validator's holds, named, the rest
/// `base`'s; an error names a combination the tracker refuses.
pub fn grid(
    base: &Tracker,
    gains: &[f64],
    yaw_damping: &[f64],
    filters: &[f64],
    stitching: &[bool],
    holds: &[PlanHold],
) -> Result<Vec<(String, Tracker)>, LabError> {
    let mut out = Vec::new();
    for (&gain, &k_yaw, &filter) in gains.iter().flat_map(|g| {
        yaw_damping
            .iter()
            .flat_map(move |y| filters.iter().map(move |f| (g, y, f)))
    }) {
        let stanley = StanleyConfig {
            gain,
            yaw_damping: k_yaw,
            steer_filter: filter,
            ..base.stanley
        };
        Stanley::new(stanley).map_err(|e| {
            LabError::Config(format!("k {gain}, k_yaw {k_yaw}, filter {filter}: {e}"))
        })?;
        for (&stitch, &hold) in stitching
            .iter()
            .flat_map(|s| holds.iter().map(move |h| (s, h)))
        {
            let name = format!(
                "k {gain}, k_yaw {k_yaw} s, filter {filter} s, {}, {hold}",
                if stitch { "stitched" } else { "re-anchored" }
            );
            let tracker = Tracker {
                stanley,
                stitching: stitch.then(Stitching::default),
                plan_limits: hold.limits(),
            };
            out.push((name, tracker));
        }
    }
    Ok(out)
}

/// What a sweep drives.
#[derive(Debug, Clone)]
pub struct SweepConfig {
    /// Candidate trackers, with their names.
    pub candidates: Vec<(String, Tracker)>,
    /// Generated loops driven, one operator drawn for each.
    pub roads: u32,
    /// Loop delays (round trip), ms.
    pub levels_ms: Vec<u64>,
    /// Whose parameter ranges the operators are drawn from.
    pub cohort: Cohort,
    /// Seeds the roads (seed + r), the operators and the laps.
    pub seed: u64,
    /// Runs at once.
    pub threads: usize,
}

/// Mean TCT (s), D2C (m²) and SE (°).
pub type Means = (f64, f64, f64);

/// One candidate's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateScore {
    /// Its name.
    pub name: String,
    /// Mean improvement over DC, % (eq. 20 over TCT, D2C, SE, then laps).
    pub score: f64,
    /// Mean TCT (s), D2C (m²), SE (°) of its valid laps.
    pub means: Means,
    /// Laps driven validly, of all.
    pub valid: (usize, usize),
}

/// The laps of a sweep: (road network, operator, delay ms).
fn laps(config: &SweepConfig) -> Vec<(RoadNetwork, Participant, u64)> {
    let mut rng = StdRng::seed_from_u64(config.seed);
    let mut out = Vec::new();
    for r in 0..config.roads {
        let network = road::generate::network(
            road::generate::Kind::Loop,
            config.seed.wrapping_add(u64::from(r)),
        );
        let operator = sample_operator(&config.cohort, format!("T{r}"), &mut rng);
        for &ms in &config.levels_ms {
            out.push((network.clone(), operator.clone(), ms));
        }
    }
    out
}

/// Runs the sweep; candidates in the order given, and DC's means.
pub fn sweep(
    config: &SweepConfig,
    done: &(dyn Fn() + Sync),
) -> Result<(Vec<CandidateScore>, Means), LabError> {
    let laps = laps(config);
    let lap_config =
        |(network, operator, ms): &(RoadNetwork, Participant, u64), mode, tracker| RunConfig {
            network: network.clone(),
            seed: config.seed,
            tracker,
            time_limit: 200.0,
            ..RunConfig::paper(mode, Duration::from_millis(*ms), operator.clone())
        };
    let mut jobs: Vec<(usize, Option<usize>)> = (0..laps.len()).map(|i| (i, None)).collect();
    for c in 0..config.candidates.len() {
        jobs.extend((0..laps.len()).map(|i| (i, Some(c))));
    }
    let results = par_map(
        &jobs,
        config.threads,
        &|&(lap, candidate)| match candidate {
            None => crate::run(&lap_config(&laps[lap], ControlMode::Dc, Tracker::shipped())),
            Some(c) => crate::run(&lap_config(
                &laps[lap],
                ControlMode::Ptgc,
                config.candidates[c].1,
            )),
        },
        done,
    )?
    .into_iter()
    .collect::<Result<Vec<_>, _>>()?;
    let (dc, rest) = results.split_at(laps.len());
    let scores = config
        .candidates
        .iter()
        .zip(rest.chunks(laps.len()))
        .map(|((name, _), ptgc)| score(name, dc, ptgc))
        .collect();
    Ok((scores, means(dc)))
}

/// Mean TCT, D2C, SE of the valid laps.
fn means(runs: &[RunResult]) -> Means {
    let valid: Vec<_> = runs.iter().filter(|r| r.metrics.is_valid()).collect();
    let n = valid.len().max(1) as f64;
    let m = |f: &dyn Fn(&RunResult) -> f64| valid.iter().map(|r| f(r)).sum::<f64>() / n;
    (
        m(&|r| r.metrics.tct),
        m(&|r| r.metrics.d2c),
        m(&|r| r.metrics.se),
    )
}

fn score(name: &str, dc: &[RunResult], ptgc: &[RunResult]) -> CandidateScore {
    let per_lap: Vec<f64> = dc
        .iter()
        .zip(ptgc)
        .map(|(d, p)| {
            if !p.metrics.is_valid() {
                return -100.0;
            }
            let (d, p) = (&d.metrics, &p.metrics);
            let gain = |dc: f64, ptgc: f64| 100.0 * (dc - ptgc) / dc.max(1e-9);
            (gain(d.tct, p.tct) + gain(d.d2c, p.d2c) + gain(d.se, p.se)) / 3.0
        })
        .collect();
    CandidateScore {
        name: name.to_owned(),
        score: per_lap.iter().sum::<f64>() / per_lap.len().max(1) as f64,
        means: means(ptgc),
        valid: (
            ptgc.iter().filter(|r| r.metrics.is_valid()).count(),
            ptgc.len(),
        ),
    }
}

/// The scores as a Markdown table, best first, with DC's means.
pub fn format_scores(scores: &[CandidateScore], dc: Means) -> String {
    let mut sorted = scores.to_vec();
    sorted.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut out = String::from(
        "| tracker | improvement over DC (%) | TCT (s) | D2C (m²) | SE (°) | valid laps |\n|---|---|---|---|---|---|\n",
    );
    let _ = writeln!(
        out,
        "| DC (reference) | – | {:.1} | {:.0} | {:.2} | – |",
        dc.0, dc.1, dc.2
    );
    for s in &sorted {
        let _ = writeln!(
            out,
            "| {} | {:+.1} | {:.1} | {:.0} | {:.2} | {} / {} |",
            s.name, s.score, s.means.0, s.means.1, s.means.2, s.valid.0, s.valid.1
        );
    }
    out
}
