//! Lock-step runs of the whole loop with no networking: the vehicle's
//! control core ([`vehicle_control::agent::AgentCore`]) on the
//! simulated car ([`vehicle_sim`]), the station's core
//! ([`station_core::station::StationCore`]) with the simulated operator,
//! and a delay line each way (netem's delay processes, constant or
//! variable), all stepped in simulated time. These are the cores the
//! networked binaries use.
//!
//! One run is one lap of a participant in DC or PTGC at one delay, measured
//! with the paper's metrics ([`station_core::metrics`]). [`table`] runs
//! a cohort over the paper's delay levels. [`stats`] is the statistics of
//! the paper's user study (Tables III–VII) over a `runs.csv` of results.

pub mod batch;
pub mod calibrate;
pub mod cli;
pub mod compare;
pub mod dataset;
pub mod diagnose;
pub mod fig4;
pub mod obstacle;
pub mod predict_cli;
pub mod replay;
pub mod replay_cli;
pub mod report;
pub mod safeguards;
pub mod stats;
pub mod study;
pub mod table;
pub mod tune;

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use diagnose::{Arrival, SteerPair, SteeringLog};
use nalgebra::Point2;
use netem_core::delay::{DelayProcess, DelaySpec};
use predictor::{Fallback, FallbackNotices, Learned};
use protocol::{
    Command, ControlAction, ControlMode, Id, IdError, ReplyStatus, StationStamp, VehicleStamp,
    VehicleState,
};
use road::{Centerline, RoadNetwork};
use station_core::cohort::Participant;
use station_core::metrics::{LapMetrics, LapRecorder, Sample};
use station_core::operator::{KnownCar, SimulatedOperator};
use station_core::station::{Buttons, StationCore};
use vehicle_control::PlanarState;
use vehicle_control::agent::{Accepted, AgentConfig, AgentCore, Boot, Stitching};
use vehicle_control::aligner::HistoryError;
use vehicle_control::bev::{Bev, BevConfig};
use vehicle_control::envelope::EnvelopeConfig;
use vehicle_control::history::PredictorInput;
use vehicle_control::plan_check::PlanLimits;
use vehicle_control::predictor::{Ctra, Horizon, PredictError, Predictor};
use vehicle_control::stanley::{StanleyConfig, StanleyError};
use vehicle_control::vehicle::{CarState, VehicleParams};
use vehicle_control::vehicle_clock;
use vehicle_sim::bev::BevRasterizer;
use vehicle_sim::lidar::{Lidar, LidarConfig};
use vehicle_sim::{Sim, SimConfig, SimError, SimEvent, VehicleSnapshot};

/// One lock-step run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The road; the operator drives the first road.
    pub network: RoadNetwork,
    /// The forward lane driven (0: next to the reference line).
    pub lane: u32,
    /// DC or PTGC.
    pub mode: ControlMode,
    /// Delay of the commands, station → vehicle (one way).
    pub uplink: DelaySpec,
    /// Delay of the states, vehicle → station (one way).
    pub downlink: DelaySpec,
    /// Who drives.
    pub participant: Participant,
    /// Seeds the operator's motor noise and the delay processes.
    pub seed: u64,
    /// The station's clock runs this far ahead of the vehicle's (the cores
    /// must not depend on synchronised clocks).
    pub station_clock_offset: Duration,
    /// States and commands per second.
    pub control_hz: u32,
    /// Give up after this long in simulated time, s.
    pub time_limit: f64,
    /// What predicts the operator's trajectory for PTGC.
    pub predictor: PredictorSpec,
    /// PTGC's tracker.
    pub tracker: Tracker,
    /// How long the operator drives in the run's condition before the
    /// scored lap, s: it learns the lags it perceives
    /// ([`station_core::operator::SimulatedOperator::keep_training`]); the car
    /// then starts the lap afresh. 0: no training.
    pub training_s: f64,
    /// The command envelope and the emergency brake, on or off (the plan
    /// validator is the tracker's).
    pub safeguards: Safeguards,
}

/// Which of the vehicle's safeguards a run has beside the plan validator:
/// both, as the vehicle ships. Off, a run is driven as before the safety
/// envelope, to measure what each does (`ptgc-lab safeguards`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Safeguards {
    /// The command envelope's limits ([`vehicle_control::envelope`]); off:
    /// only the car's own steering actuator limits the command.
    pub envelope: bool,
    /// The LiDAR collision check and emergency brake
    /// ([`vehicle_control::collision`]); off: the scans go only to the BEV.
    pub emergency_brake: bool,
}

impl Safeguards {
    /// Both, as the vehicle ships.
    pub const SHIPPED: Self = Self {
        envelope: true,
        emergency_brake: true,
    };
}

/// A framework as the tables name it: `DC`, or PTGC with its predictor
/// named (`ctra` → `PTGC(CTRA)`).
pub fn framework_label(mode: ControlMode, predictor: &str) -> String {
    match mode {
        ControlMode::Dc => "DC".to_owned(),
        ControlMode::Ptgc => format!("PTGC({})", predictor.to_uppercase()),
    }
}

/// The default training drive before every lap, s: with the operator's
/// 20 s memory of its internal models, long enough for the lag it
/// perceives to settle (`research/ptgc-steering-effort.md`: 10–30 s).
pub const TRAINING_S: f64 = 30.0;

/// PTGC's tracker: the Stanley law's parameters, whether plans are
/// stitched, and the plan validator before it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracker {
    /// The law.
    pub stanley: StanleyConfig,
    /// Plans stitched to the previous one, or anchored at the car's state.
    pub stitching: Option<Stitching>,
    /// The plan validator's limits (`None`: every valid plan followed).
    pub plan_limits: Option<PlanLimits>,
}

impl Tracker {
    /// The vehicle's defaults, as `vehicle-agent` runs them.
    pub fn shipped() -> Self {
        Self {
            stanley: StanleyConfig::for_vehicle(&SimConfig::default().vehicle),
            stitching: AgentConfig::STITCHING,
            plan_limits: Some(PlanLimits::default()),
        }
    }
}

/// The predictor of a run.
#[derive(Debug, Clone)]
pub enum PredictorSpec {
    /// CTRA, the paper's baseline.
    Ctra,
    /// A learned model, CTRA where it cannot predict; the car's LiDAR gives
    /// it a BEV at every command.
    Learned(Box<Learned>),
}

impl PredictorSpec {
    /// Its name in results: `ctra`, or the learned model's (`mc`, `m`, `c`).
    pub fn name(&self) -> String {
        match self {
            Self::Ctra => "ctra".to_owned(),
            Self::Learned(l) => l.model().config().kind.name().to_owned(),
        }
    }

    /// The predictor `choice` names, a learned one with `weights` (default:
    /// the shipped ones).
    pub fn load(
        choice: predictor::Choice,
        weights: Option<&std::path::Path>,
    ) -> Result<Self, predictor::LoadError> {
        Ok(match choice {
            predictor::Choice::Ctra => Self::Ctra,
            predictor::Choice::Learned(kind) => {
                let path = weights.map_or_else(|| predictor::shipped(kind), ToOwned::to_owned);
                Self::Learned(Box::new(Learned::load(&path)?))
            }
        })
    }

    /// Whether the vehicle must rasterise its LiDAR into a BEV for it.
    fn needs_bev(&self) -> bool {
        matches!(self, Self::Learned(l) if l.model().config().kind.context())
    }
}

impl RunConfig {
    /// One lap of the paper's test road in its inner forward lane (next to
    /// the centre line, the opposing lanes beside it), with a
    /// constant loop delay `round_trip` split evenly between the two ways.
    pub fn paper(mode: ControlMode, round_trip: Duration, participant: Participant) -> Self {
        let one_way = DelaySpec::Constant {
            delay: round_trip / 2,
        };
        Self {
            network: RoadNetwork::paper_test_road(),
            lane: 0,
            mode,
            uplink: one_way.clone(),
            downlink: one_way,
            participant,
            seed: 1,
            station_clock_offset: Duration::from_secs(7),
            control_hz: 20,
            time_limit: 300.0,
            predictor: PredictorSpec::Ctra,
            tracker: Tracker::shipped(),
            training_s: TRAINING_S,
            safeguards: Safeguards::SHIPPED,
        }
    }
}

/// Why a run could not be made.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    /// The simulation refused the road or its configuration.
    #[error("simulation: {0}")]
    Sim(#[from] SimError),
    /// The configuration is inconsistent.
    #[error("run configuration: {0}")]
    Config(String),
    /// An identifier is not valid.
    #[error("run configuration: {0}")]
    Id(#[from] IdError),
    /// The control core refused its configuration.
    #[error("control core: {0}")]
    Core(#[from] StanleyError),
    /// The vehicle's state history refused a state (a broken simulation).
    #[error("state history: {0}")]
    History(#[from] HistoryError),
}

/// One accepted command's delays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayRecord {
    /// t_d as the vehicle measured it.
    pub measured: Duration,
    /// What the two delay lines injected: the echoed state's way down plus
    /// the command's way up.
    pub injected: Duration,
    /// How long the station had shown the echoed state before sending.
    pub held: Duration,
}

/// What a run gave.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// The lap's metrics.
    pub metrics: LapMetrics,
    /// The delays of every accepted command.
    pub delays: Vec<DelayRecord>,
    /// Commands the vehicle did not accept.
    pub rejected: u64,
    /// Simulated time, s.
    pub sim_time: f64,
    /// Plans the learned predictor left to CTRA (0 for CTRA itself).
    pub fallbacks: u64,
    /// Where the rear axle went, every [`PATH_PERIOD_S`].
    pub path: Vec<Point2<f64>>,
    /// The lags the operator perceived over the lap (its steering's, its
    /// pedals'), s: the means of its estimates at every command.
    pub perceived_lag: (f64, f64),
    /// Times the emergency brake was pressed.
    pub emergency_brakes: u64,
    /// Times the operator backed up from a stop it was stuck in.
    pub backups: u64,
    /// Plans the plan validator refused.
    pub plans_refused: u64,
}

/// The period of [`RunResult::path`], s.
pub const PATH_PERIOD_S: f64 = 0.1;

impl RunResult {
    /// Mean measured t_d, s.
    pub fn mean_delay(&self) -> f64 {
        let n = self.delays.len().max(1) as f64;
        self.delays
            .iter()
            .map(|d| d.measured.as_secs_f64())
            .sum::<f64>()
            / n
    }
}

/// A one-way link: items leave in the order they came (as over TCP), each
/// when its sampled delay has passed and not before the one ahead of it.
struct DelayLine<T> {
    process: DelayProcess,
    /// (release, sent, item).
    queue: VecDeque<(u64, u64, T)>,
    last_release: u64,
}

impl<T> DelayLine<T> {
    fn new(spec: &DelaySpec, seed: u64) -> Self {
        Self {
            process: DelayProcess::new(spec, seed),
            queue: VecDeque::new(),
            last_release: 0,
        }
    }

    /// Sends `item` at `now_ns`; returns the delay it will have.
    fn send(&mut self, now_ns: u64, item: T) -> Duration {
        let delay = self.process.sample(Duration::from_nanos(now_ns)).delay;
        let release = (now_ns + delay.as_nanos() as u64).max(self.last_release);
        self.last_release = release;
        self.queue.push_back((release, now_ns, item));
        Duration::from_nanos(release - now_ns)
    }

    /// The next item due at `now_ns`, with the delay it had.
    fn receive(&mut self, now_ns: u64) -> Option<(T, Duration)> {
        if self.queue.front()?.0 <= now_ns {
            self.queue
                .pop_front()
                .map(|(release, sent, item)| (item, Duration::from_nanos(release - sent)))
        } else {
            None
        }
    }
}

/// The vehicle's configuration for `params`' car, without the envelope's
/// limits where `safeguards` say so.
fn agent_config(vehicle_id: Id, params: &VehicleParams, safeguards: Safeguards) -> AgentConfig {
    let mut config = AgentConfig::for_vehicle(vehicle_id, params);
    if !safeguards.envelope {
        // Limits no command reaches (finite, so a limit times dt stays a number).
        let unreachable = 1e9;
        config.gate.envelope = EnvelopeConfig {
            steer_rate: [unreachable; 4],
            lateral_jerk: None,
            lateral_accel: [unreachable; 4],
            longitudinal_accel: unreachable,
            longitudinal_jerk: None,
            ..config.gate.envelope
        };
    }
    config
}

fn tilt(s: &VehicleSnapshot) -> f64 {
    let up = s.world_from_vehicle.rotation * nalgebra::Vector3::z();
    up.z.clamp(-1.0, 1.0).acos()
}

/// Runs one lap.
pub fn run(config: &RunConfig) -> Result<RunResult, LabError> {
    let (predictor, fallbacks) = predictor_of(config);
    let mut lap = LockStep::trained(config, predictor, config.predictor.needs_bev())?;
    lap.drive(config)?;
    Ok(lap.result(fallbacks.as_deref()))
}

/// The predictor `config` asks for (`None`: CTRA) and, for a learned one,
/// its hand-overs to CTRA.
fn predictor_of(
    config: &RunConfig,
) -> (
    Option<Box<dyn Predictor + Send>>,
    Option<Arc<FallbackNotices>>,
) {
    match &config.predictor {
        PredictorSpec::Ctra => (None, None),
        PredictorSpec::Learned(learned) => {
            let params = SimConfig::default().vehicle;
            let f = Fallback::new((**learned).clone(), Ctra::for_vehicle(&params));
            let notices = f.notices();
            (Some(Box::new(f)), Some(notices))
        }
    }
}

/// One input the predictor was given, with the BEV beside it pooled to
/// the dataset's size.
pub type Seen = (PredictorInput, Vec<u8>);

/// What a run with [`run_capturing`] saw: every input the predictor was
/// given with the BEV beside it (pooled for the models), and the car's
/// state at every publication (20 Hz), by vehicle stamp.
#[derive(Debug, Clone, Default)]
pub struct Captured {
    /// Predictor inputs and their pooled BEVs, in order.
    pub inputs: Vec<Seen>,
    /// (stamp ns, world state) at each publication.
    pub states: Vec<(u64, PlanarState)>,
}

/// CTRA, recording what it was asked, with the BEV pooled to `cells`.
struct Capturing {
    ctra: Ctra,
    cells: usize,
    seen: Arc<Mutex<Vec<Seen>>>,
}

impl Predictor for Capturing {
    fn predict(
        &mut self,
        input: &PredictorInput,
        bev: Option<&Bev>,
        horizon: &Horizon,
    ) -> Result<Vec<protocol::Trajectory>, PredictError> {
        let pooled = bev
            .map(|bev| predictor::features::bev(bev, self.cells))
            .transpose()
            .map_err(|e| PredictError::Input(e.to_string()))?
            .ok_or_else(|| PredictError::Input("no BEV to capture".into()))?;
        if let Ok(mut seen) = self.seen.lock() {
            seen.push((input.clone(), pooled));
        }
        self.ctra.predict(input, bev, horizon)
    }
}

/// One lap as [`run`] drives it (with CTRA, after the same training
/// drive), recording the predictor's inputs, the BEVs (pooled to
/// `bev_cells` a side) and the states for a dataset.
pub fn run_capturing(
    config: &RunConfig,
    bev_cells: usize,
) -> Result<(RunResult, Captured), LabError> {
    let seen = Arc::<Mutex<Vec<_>>>::default();
    let capturing = Capturing {
        ctra: Ctra::for_vehicle(&SimConfig::default().vehicle),
        cells: bev_cells,
        seen: seen.clone(),
    };
    let mut lap = LockStep::trained(config, Some(Box::new(capturing)), true)?;
    lap.states = Some(Vec::new());
    lap.drive(config)?;
    let states = lap.states.take().unwrap_or_default();
    // The result takes the lap, and with it the predictor's hold on `seen`.
    let result = lap.result(None);
    let inputs = Arc::try_unwrap(seen)
        .map_err(|_| LabError::Config("the capture is still shared".into()))?
        .into_inner()
        .map_err(|_| LabError::Config("the capture was poisoned".into()))?;
    Ok((result, Captured { inputs, states }))
}

/// The car's LiDAR, scanned at every state published (20 Hz) as the
/// vehicle's is: the collision check reads every scan, and a learned
/// predictor the BEV made from the newest.
struct Sensors {
    lidar: Lidar,
    /// The BEV's raster and the newest BEV, where the predictor reads one.
    bev: Option<(BevRasterizer, Bev)>,
    /// Whether the collision check reads the scans.
    collision_check: bool,
}

/// One lap in progress: the car and the vehicle's core, the station's core
/// and operator, the two delay lines, in simulated time.
struct LockStep {
    sim: Sim,
    core: AgentCore,
    /// Plans for the core at once, at each command (in simulated time,
    /// inference takes none).
    predictor: Box<dyn Predictor + Send>,
    station: StationCore,
    operator: SimulatedOperator,
    recorder: LapRecorder,
    down: DelayLine<VehicleState>,
    up: DelayLine<Command>,
    /// Which downlink delay each state had, by stamp, for the records.
    state_delays: VecDeque<(VehicleStamp, Duration)>,
    delays: Vec<DelayRecord>,
    rejected: u64,
    path: Vec<Point2<f64>>,
    step: u64,
    /// The station's clock is ahead of the vehicle's by this much, ns.
    station_offset_ns: u64,
    /// Physics steps per state published.
    period: u64,
    /// The LiDAR.
    sensors: Sensors,
    /// Every published state, where a capture wants them.
    states: Option<Vec<(u64, PlanarState)>>,
    /// The steering and the tracker's decisions, where a diagnosis wants
    /// them.
    log: Option<SteeringLog>,
    /// Every command as the vehicle received it, where a replay wants them.
    arrivals: Option<Vec<Arrival>>,
    /// Commands to receive instead of the station's (an open-loop replay:
    /// nobody drives).
    replay: Option<VecDeque<Arrival>>,
    /// Sums of the operator's lag estimates (steering, pedals) and their
    /// count.
    lag_sums: (f64, f64, u32),
}

impl LockStep {
    /// A lap whose operator has first driven `config.training_s` in the
    /// same condition (the road from its start, the same framework, delay
    /// and predictor, a predictor of its own), keeping only what it learned
    /// of the lags; `predictor` (CTRA for `None`) plans the scored lap;
    /// `bev`: scan the LiDAR for it.
    fn trained(
        config: &RunConfig,
        predictor: Option<Box<dyn Predictor + Send>>,
        bev: bool,
    ) -> Result<Self, LabError> {
        Self::trained_on(config, &config.network, predictor, bev)
    }

    /// [`Self::trained`], the training drive on `training_road`.
    fn trained_on(
        config: &RunConfig,
        training_road: &RoadNetwork,
        predictor: Option<Box<dyn Predictor + Send>>,
        bev: bool,
    ) -> Result<Self, LabError> {
        let mut lap = Self::new(config, predictor, bev)?;
        if config.training_s > 0.0 {
            let training_config = RunConfig {
                // Other noise and delays than the scored lap's.
                seed: config.seed ^ 0x7ea1_0000,
                network: training_road.clone(),
                ..config.clone()
            };
            let (training_predictor, _) = predictor_of(config);
            let training_bev = config.predictor.needs_bev();
            let mut training = Self::new(&training_config, training_predictor, training_bev)?;
            training.claim(config.mode)?;
            while training.sim.time() < config.training_s {
                training.step()?;
            }
            lap.operator.keep_training(&training.operator);
        }
        Ok(lap)
    }

    /// `predictor` replaces CTRA; `bev`: scan the LiDAR for it.
    fn new(
        config: &RunConfig,
        predictor: Option<Box<dyn Predictor + Send>>,
        bev: bool,
    ) -> Result<Self, LabError> {
        let sim = Sim::new(
            config.network.clone(),
            SimConfig {
                start_lane: config.lane,
                ..SimConfig::default()
            },
        )?;
        let physics_hz = sim.config().physics_hz;
        if config.control_hz == 0 || !physics_hz.is_multiple_of(config.control_hz) {
            return Err(LabError::Config(format!(
                "control_hz {} must divide the physics rate {physics_hz} Hz",
                config.control_hz
            )));
        }
        let params = sim.config().vehicle;
        let line: Centerline = sim.centerlines()[0].clone();
        let lane_offset = sim.network().roads[0]
            .cross_section
            .forward_lane_center(config.lane);
        let vehicle_id = Id::new("sim-car")?;
        let core = AgentCore::new(
            AgentConfig {
                mode: config.mode,
                stanley: StanleyConfig {
                    max_steer: params.max_steer,
                    wheelbase: params.wheelbase,
                    ..config.tracker.stanley
                },
                stitching: config.tracker.stitching,
                plan_limits: config.tracker.plan_limits,
                ..agent_config(vehicle_id.clone(), &params, config.safeguards)
            },
            // Lock-step runs are reproducible: a fixed boot.
            Boot {
                id: 1,
                lease_seed: [0x5e; 32],
            },
        )?;
        Ok(Self {
            core,
            predictor: predictor.unwrap_or_else(|| Box::new(Ctra::for_vehicle(&params))),
            station: StationCore::new(Id::new("lab-station")?, vehicle_id),
            operator: SimulatedOperator::new(
                config.participant.clone(),
                line.clone(),
                lane_offset,
                KnownCar {
                    max_steer: params.max_steer,
                    wheelbase: params.wheelbase,
                },
                config.seed,
            ),
            recorder: LapRecorder::new(line, lane_offset),
            down: DelayLine::new(&config.downlink, config.seed.wrapping_mul(2)),
            up: DelayLine::new(&config.uplink, config.seed.wrapping_mul(2) + 1),
            state_delays: VecDeque::new(),
            delays: Vec::new(),
            rejected: 0,
            path: Vec::new(),
            step: 0,
            station_offset_ns: config.station_clock_offset.as_nanos() as u64,
            period: u64::from(physics_hz / config.control_hz),
            sensors: Sensors {
                lidar: Lidar::new(LidarConfig::hdl32e(), config.seed),
                bev: bev.then(|| (BevRasterizer::new(BevConfig::default()), Bev::empty())),
                collision_check: config.safeguards.emergency_brake,
            },
            states: None,
            log: None,
            arrivals: None,
            replay: None,
            lag_sums: (0.0, 0.0, 0),
            sim,
        })
    }

    /// Claims control and drives until the lap is complete or time is up.
    fn drive(&mut self, config: &RunConfig) -> Result<(), LabError> {
        self.claim(config.mode)?;
        while !self.recorder.is_complete() && self.sim.time() < config.time_limit {
            self.step()?;
        }
        Ok(())
    }

    fn result(self, fallbacks: Option<&FallbackNotices>) -> RunResult {
        RunResult {
            metrics: self.recorder.metrics(),
            delays: self.delays,
            rejected: self.rejected,
            sim_time: self.sim.time(),
            path: self.path,
            fallbacks: fallbacks.map_or(0, FallbackNotices::count),
            emergency_brakes: self.core.emergency_brake().events(),
            backups: self.operator.backups(),
            plans_refused: self.core.plans_refused().total(),
            perceived_lag: {
                let (steering, pedals, n) = self.lag_sums;
                let n = f64::from(n.max(1));
                (steering / n, pedals / n)
            },
        }
    }

    /// A LiDAR scan of the car in `car` at `now`: the collision check on
    /// it, and the BEV from it where the predictor reads one (no scan
    /// where neither does).
    fn scan(&mut self, now: VehicleStamp, car: &CarState) {
        if !self.sensors.collision_check && self.sensors.bev.is_none() {
            return;
        }
        let points = self.sensors.lidar.scan(&self.sim);
        if let Some((rasterizer, bev)) = &mut self.sensors.bev {
            rasterizer.rasterize(&points, bev);
        }
        if self.sensors.collision_check {
            self.core
                .on_scan(now, car, points.iter().map(|p| p.point_in_vehicle));
        }
    }

    /// Simulated time since the start, ns.
    fn t_ns(&self) -> u64 {
        self.step * self.physics_step_ns()
    }

    /// One physics step, ns.
    fn physics_step_ns(&self) -> u64 {
        1_000_000_000 / u64::from(self.sim.config().physics_hz)
    }

    /// The station claims control and sets the framework.
    fn claim(&mut self, mode: ControlMode) -> Result<(), LabError> {
        let now = vehicle_clock(Duration::ZERO);
        for action in [ControlAction::Claim, ControlAction::SetMode(mode)] {
            let reply = self.core.on_request(&self.station.request(action), now);
            self.station.on_reply(&reply);
            if reply.status != ReplyStatus::Accepted {
                return Err(LabError::Config(format!(
                    "the vehicle refused control: {}",
                    reply.reason
                )));
            }
        }
        Ok(())
    }

    /// One physics step of the whole loop.
    fn step(&mut self) -> Result<(), LabError> {
        let t = self.t_ns();
        let now = vehicle_clock(Duration::from_nanos(t));
        // The station's clock is ahead by the offset: no clock is shared.
        let station_now =
            StationStamp::from_nanos(now.as_nanos().saturating_add(self.station_offset_ns));
        let car = self.sim.snapshot().car_state();
        self.core.record_state(now, &car)?;
        if self.step.is_multiple_of(self.period) {
            self.scan(now, &car);
        }
        self.vehicle_takes_commands(t, now);
        if self.step.is_multiple_of(self.period) {
            self.vehicle_publishes(t, now, &car);
        }
        while let Some((state, _)) = self.down.receive(t) {
            self.station.on_state(state, station_now);
        }
        // The station ticks between the vehicle's publications, not with them.
        if self.step % self.period == self.period / 3 {
            self.station_commands(t, station_now);
        }
        let physics_hz = f64::from(self.sim.config().physics_hz);
        let out = self.core.control(now, &car, 1.0 / physics_hz);
        self.sim.step(out.controls);
        if let Some(log) = &mut self.log {
            let steer = self.sim.snapshot().steer;
            log.physics_hz = physics_hz;
            log.road_wheel.push(steer);
            if steer.abs() >= 0.999 * self.sim.config().vehicle.max_steer {
                log.at_limit += 1;
            }
            if let Some(tracking) = out.tracking {
                log.heading_terms.push(tracking.heading_term);
                log.crosstrack_terms.push(tracking.crosstrack_term);
            }
            if self.step.is_multiple_of(self.period)
                && let Some(latest) = self.core.latest_command()
            {
                let max_steer = self.sim.config().vehicle.max_steer;
                let operator = latest.input.steering * max_steer;
                log.steering.push(SteerPair {
                    t: self.sim.time(),
                    speed: car.world.speed,
                    operator,
                    tracker: out.tracking.map_or(operator, |t| t.steer),
                    tracked: out.tracking.is_some(),
                    clamped: out.clamped,
                });
            }
        }
        self.record_lap();
        self.step += 1;
        Ok(())
    }

    /// The next command that reaches the vehicle at `t`, with its uplink
    /// delay (0 in a replay).
    fn next_command(&mut self, t: u64) -> Option<(Command, Duration)> {
        let received = match &mut self.replay {
            Some(replay) => replay
                .front()
                .is_some_and(|a| a.t_ns <= t)
                .then(|| replay.pop_front())
                .flatten()
                .map(|a| (a.command, Duration::ZERO)),
            None => self.up.receive(t),
        };
        if let (Some(arrivals), Some((command, _))) = (&mut self.arrivals, &received) {
            arrivals.push(Arrival {
                t_ns: t,
                command: command.clone(),
            });
        }
        received
    }

    fn vehicle_takes_commands(&mut self, t: u64, now: VehicleStamp) {
        while let Some((command, uplink)) = self.next_command(t) {
            let held = command.echo.map_or(Duration::ZERO, |e| e.held);
            match self.core.on_command(&command, now) {
                Ok(Accepted {
                    command: aligned,
                    plan,
                }) => {
                    let bev = self.sensors.bev.as_ref().map(|(_, bev)| bev);
                    let predicted = plan.predict(&mut *self.predictor, bev);
                    let before = self.core.preview(now);
                    // A failed or refused plan is counted by the core; the
                    // command drives the car all the same.
                    let _ = self.core.take_plan(plan, predicted, now);
                    if let (Some(log), Some(before), Some(after)) =
                        (&mut self.log, before, self.core.preview(now))
                    {
                        let moved = (after.x - before.x).hypot(after.y - before.y);
                        log.plan_jumps
                            .push((moved, road::wrap_angle(after.yaw - before.yaw)));
                    }
                    let downlink = self
                        .state_delays
                        .iter()
                        .find(|(stamp, _)| *stamp == aligned.anchor.stamp)
                        .map_or(Duration::ZERO, |(_, d)| *d);
                    self.delays.push(DelayRecord {
                        measured: aligned.delay,
                        injected: downlink + uplink,
                        held,
                    });
                }
                Err(_) => self.rejected += 1,
            }
        }
    }

    fn vehicle_publishes(&mut self, t: u64, now: VehicleStamp, car: &CarState) {
        let state = self.core.vehicle_state(now, car);
        let stamp = state.stamp;
        if let Some(states) = &mut self.states {
            states.push((stamp.as_nanos(), car.world));
        }
        let delay = self.down.send(t, state);
        self.state_delays.push_back((stamp, delay));
        while self.state_delays.len() > 200 {
            self.state_delays.pop_front();
        }
    }

    fn station_commands(&mut self, t: u64, station_now: StationStamp) {
        if self.replay.is_some() {
            return;
        }
        let view = self.station.view();
        let input = self
            .operator
            .step(station_now.as_nanos() as f64 * 1e-9, view.as_ref());
        let lags = self.operator.lags();
        self.lag_sums.0 += lags.steering();
        self.lag_sums.1 += lags.pedals();
        self.lag_sums.2 += 1;
        // Nothing to answer before the first state is on the screen.
        if view.is_some() {
            let command_hz = 1e9 / (self.period as f64 * self.physics_step_ns() as f64);
            if let Some(log) = &mut self.log {
                log.command_hz = command_hz;
                log.operator_wheel
                    .push(input.steering * self.sim.config().vehicle.max_steer);
            }
            let command = self.station.command(&input, station_now, Buttons::DRIVING);
            self.up.send(t, command);
        }
    }

    fn record_lap(&mut self) {
        let after = self.sim.snapshot();
        let every = (PATH_PERIOD_S * f64::from(self.sim.config().physics_hz)).round() as u64;
        if self.step.is_multiple_of(every.max(1)) {
            self.path.push(after.position);
        }
        self.recorder.add(&Sample {
            time: after.time,
            position: after.position,
            steer: after.steer,
            on_road: self.sim.is_on_carriageway(&after.position),
            tilt: tilt(&after),
        });
        for event in self.sim.take_events() {
            if matches!(event, SimEvent::Collision { .. }) {
                self.recorder.collision();
                if let Some(log) = &mut self.log {
                    log.collisions.push(after.time);
                }
            }
        }
    }
}
