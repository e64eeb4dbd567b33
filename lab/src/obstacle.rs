//! Something in the lane: the simulated operator drives at a parked car or
//! a barrier standing in its lane (`road/roads/obstacles-in-lane.toml`).
//! It steers by the lane and chooses its speed by the road, so it never
//! sees either: only the vehicle's collision check can stop the car short
//! ([`vehicle_control::collision`]).
//!
//! One drive starts at rest 180 m before the object, with the operator's
//! cruising speed set to the scenario's, after the study's training drive
//! in its condition on the same loop with nothing in the lanes. The
//! operator keeps its own speed choice under the lag it perceives
//! (v₀ / (1 + κ·τ_p), [`station_core::operator`]; held at 15 m/s with a
//! 1000 ms loop it leaves the road before it reaches the object), so the
//! table reports the speed the car had when it braked. A drive lasts
//! [`DRIVE_S`] of simulated time, long enough to reach the object and to
//! stand there after the brake's hold, the operator pressing on.

use std::time::Duration;

use protocol::ControlMode;
use road::{Centerline, ObjectKind, RoadNetwork};
use station_core::cohort::Participant;
use vehicle_control::collision::CollisionConfig;

use crate::batch::LapDelay;
use crate::{LabError, LockStep, PredictorSpec, RunConfig, predictor_of};

/// How long one drive lasts, s.
pub const DRIVE_S: f64 = 40.0;

/// One drive at something in the lane.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// What stands in the lane: a parked car (lane 0) or a barrier (lane 1).
    pub kind: ObjectKind,
    /// The operator's cruising speed, m/s.
    pub speed: f64,
    /// DC or PTGC.
    pub mode: ControlMode,
    /// The loop delay.
    pub delay: LapDelay,
    /// What predicts for PTGC.
    pub predictor: PredictorSpec,
    /// Who drives (its cruising speed replaced by [`Self::speed`]).
    pub participant: Participant,
    /// Seeds the operator's noise and the delay processes.
    pub seed: u64,
}

/// What became of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Collisions with anything.
    pub collisions: u32,
    /// Times the emergency brake was pressed.
    pub emergency_brakes: u64,
    /// The speed when it was first pressed, m/s.
    pub braked_at: Option<f64>,
    /// The gap between the front bumper and the object when the car first
    /// came to rest after the brake, m.
    pub stopped_short_by: Option<f64>,
    /// The smallest gap over the whole drive, m.
    pub closest: f64,
    /// The fastest the car went, m/s.
    pub top_speed: f64,
}

impl Scenario {
    /// The lane the object stands in.
    fn lane(&self) -> Result<u32, LabError> {
        match self.kind {
            ObjectKind::ParkedCar => Ok(0),
            ObjectKind::Barrier => Ok(1),
            other => Err(LabError::Config(format!(
                "the obstacle road has a parked car and a barrier in its lanes, not a {other:?}"
            ))),
        }
    }

    /// The drive's configuration.
    fn config(&self) -> Result<RunConfig, LabError> {
        let one_way = self.delay.one_way();
        let participant = Participant {
            cruise_speed: self.speed,
            ..self.participant.clone()
        };
        Ok(RunConfig {
            network: RoadNetwork::obstacles_in_lane(),
            lane: self.lane()?,
            uplink: one_way.clone(),
            downlink: one_way,
            seed: self.seed,
            predictor: self.predictor.clone(),
            time_limit: DRIVE_S,
            ..RunConfig::paper(self.mode, Duration::ZERO, participant)
        })
    }
}

/// The drive, its operator trained for [`crate::TRAINING_S`] in its condition
/// on the same loop with nothing in the lanes (as every lap of the study
/// is trained), so that it has learned the lags it perceives.
fn trained(config: &RunConfig) -> Result<LockStep, LabError> {
    let mut clear = config.network.clone();
    clear.roads[0].objects.clear();
    let (predictor, _) = predictor_of(config);
    LockStep::trained_on(config, &clear, predictor, config.predictor.needs_bev())
}

/// Drives `scenario`.
pub fn run(scenario: &Scenario) -> Result<Outcome, LabError> {
    let config = scenario.config()?;
    let road = &config.network.roads[0];
    let object = road
        .objects
        .iter()
        .find(|o| o.kind == scenario.kind)
        .ok_or_else(|| LabError::Config("the obstacle road lost its object".into()))?;
    let near_face = object.s - object.size().0 / 2.0;
    let line = Centerline::new(road);
    let params = vehicle_sim::SimConfig::default().vehicle;
    let front = CollisionConfig::for_vehicle(&params).footprint.front_m;
    let mut lap = trained(&config)?;
    lap.claim(config.mode)?;
    let mut outcome = Outcome {
        collisions: 0,
        emergency_brakes: 0,
        braked_at: None,
        stopped_short_by: None,
        closest: f64::INFINITY,
        top_speed: 0.0,
    };
    while lap.sim.time() < DRIVE_S {
        lap.step()?;
        let car = lap.sim.snapshot();
        let gap = near_face - (line.project(&car.position).s + front);
        outcome.closest = outcome.closest.min(gap);
        outcome.top_speed = outcome.top_speed.max(car.speed);
        let aeb = lap.core.emergency_brake();
        if outcome.braked_at.is_none() && aeb.events() > 0 {
            outcome.braked_at = Some(car.speed);
        }
        if outcome.braked_at.is_some() && outcome.stopped_short_by.is_none() && car.speed < 0.1 {
            outcome.stopped_short_by = Some(gap);
        }
    }
    outcome.collisions = lap.recorder.metrics().collisions;
    outcome.emergency_brakes = lap.core.emergency_brake().events();
    Ok(outcome)
}

/// `ptgc-lab obstacle`'s flags: every combination is driven.
#[derive(Debug, clap::Args)]
pub struct ObstacleArgs {
    /// The operator's cruising speeds, m/s.
    #[arg(long, value_delimiter = ',', default_value = "10,15")]
    speeds: Vec<f64>,
    /// The loop delays: round trips in ms, or `radio`.
    #[arg(long, value_delimiter = ',', default_value = "0,400,1000,radio")]
    delays: Vec<String>,
    /// PTGC's predictors (DC is always driven).
    #[arg(long, value_delimiter = ',', default_value = "ctra,mc")]
    predictors: Vec<predictor::Choice>,
    /// The participant of the cohort who drives.
    #[arg(long, default_value = "P1")]
    participant: String,
    /// Seed of the noise and the delays.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Runs at once (default: the cores there are).
    #[arg(long)]
    threads: Option<usize>,
}

/// One row of the table: the scenario's labels and what became of it.
struct Row {
    object: &'static str,
    speed: f64,
    framework: String,
    delay: String,
    outcome: Outcome,
}

/// Drives every combination the flags ask for and prints the table.
pub fn obstacle(args: &ObstacleArgs, cohort: &station_core::cohort::Cohort) -> anyhow::Result<()> {
    let participant = cohort.participant(&args.participant)?.clone();
    let delays = args
        .delays
        .iter()
        .map(|d| match d.as_str() {
            "radio" => Ok(LapDelay::Radio),
            ms => ms.parse().map(LapDelay::ms).map_err(|_| {
                anyhow::anyhow!("--delays: {ms:?} is neither a round trip in ms nor radio")
            }),
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut frameworks = vec![(ControlMode::Dc, PredictorSpec::Ctra)];
    for choice in &args.predictors {
        frameworks.push((ControlMode::Ptgc, PredictorSpec::load(*choice, None)?));
    }
    let mut scenarios = Vec::new();
    for kind in [ObjectKind::ParkedCar, ObjectKind::Barrier] {
        for &speed in &args.speeds {
            for (mode, predictor) in &frameworks {
                for delay in &delays {
                    scenarios.push(Scenario {
                        kind,
                        speed,
                        mode: *mode,
                        delay: delay.clone(),
                        predictor: predictor.clone(),
                        participant: participant.clone(),
                        seed: args.seed,
                    });
                }
            }
        }
    }
    let threads = args.threads.unwrap_or_else(crate::batch::available_threads);
    let started = std::time::Instant::now();
    let outcomes = crate::batch::par_map(&scenarios, threads, &run, &|| {})?;
    let rows = scenarios
        .iter()
        .zip(outcomes)
        .map(|(s, outcome)| {
            Ok(Row {
                object: match s.kind {
                    ObjectKind::ParkedCar => "parked car",
                    _ => "barrier",
                },
                speed: s.speed,
                framework: crate::framework_label(s.mode, &s.predictor.name()),
                delay: s.delay.label(),
                outcome: outcome?,
            })
        })
        .collect::<Result<Vec<_>, LabError>>()?;
    println!(
        "{} drives of {DRIVE_S} s in {:.0} s; the operator does not see the object; gap: from the front bumper to the object's near face\n",
        rows.len(),
        started.elapsed().as_secs_f64()
    );
    print!("{}", format_rows(&rows));
    Ok(())
}

fn format_rows(rows: &[Row]) -> String {
    let mut out = String::from(
        "| object | cruise m/s | framework | delay ms | top speed m/s | braked at m/s | stopped short by m | closest m | emergency brakes | collisions |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let opt = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{v:.2}"));
    for r in rows {
        let o = &r.outcome;
        out.push_str(&format!(
            "| {} | {:.0} | {} | {} | {:.2} | {} | {} | {:.2} | {} | {} |\n",
            r.object,
            r.speed,
            r.framework,
            r.delay,
            o.top_speed,
            opt(o.braked_at),
            opt(o.stopped_short_by),
            o.closest,
            o.emergency_brakes,
            o.collisions
        ));
    }
    out
}
