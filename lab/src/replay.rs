//! `ptgc-lab replay`: a recorded networked session driven again through the
//! vehicle's core, lock-stepped.
//!
//! From a vehicle-side recording (`vehicle-agent run --record`): the road
//! it carries, the car, the boot (so the recorded claims are granted the
//! tokens the recorded commands carry), and every command and control
//! request at the vehicle-clock time it reached the core — a command at its
//! arrival ([`recording::meta::vehicle::COMMAND_TIME`]), a request at the
//! step that answered it. They go into [`AgentCore`] on the simulated car in
//! the order the vehicle's step took them: the inputs due by the step,
//! then the reset a granted request asked for, the state history, the
//! control and the physics step; the state at 20 Hz.
//!
//! Each step runs at the time the vehicle's ran (its recorded `/steps`),
//! and each plan, predicted at its command, is given to the core at the
//! step the vehicle's core took it (`/plans`), so a replay of the recorded
//! settings drives the recorded lap again; what is left to differ is the
//! BEV's LiDAR noise and the predictor's arithmetic on another machine.
//! [`Comparison`] measures it.
//!
//! What-if: the framework, the predictor and the tracker may differ from
//! the recorded ones ([`Settings`]); the commands stay what the operator
//! sent, so nobody answers what the other car does (an open-loop replay).

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::Point2;
use predictor::{Choice, Fallback, Learned};
use protocol::{
    Command, ControlAction, ControlMode, ControlRequest, Id, Message, VehicleStamp, VehicleState,
};
use recording::meta::{self, vehicle as key};
use recording::read::{End, Readout};
use road::RoadNetwork;
use station_core::metrics::{LapMetrics, LapRecorder, Sample};
use vehicle_control::agent::{AgentConfig, AgentCore, Boot, PlanRequest, Stitching};
use vehicle_control::bev::{Bev, BevConfig};
use vehicle_control::predictor::{Ctra, Predictor};
use vehicle_control::stanley::StanleyConfig;
use vehicle_control::vehicle::VehicleParams;
use vehicle_control::vehicle_clock;
use vehicle_sim::bev::BevRasterizer;
use vehicle_sim::lidar::{Lidar, LidarConfig};
use vehicle_sim::{Sim, SimConfig};

/// States the vehicle publishes per second (`vehicle-agent`'s rate).
const STATE_HZ: u32 = 20;

/// Why a recording cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read as a recording.
    #[error(transparent)]
    Read(#[from] recording::read::ReadError),
    /// The file lacks what replay needs.
    #[error("{path}: {what}")]
    Lacks {
        /// The file.
        path: PathBuf,
        /// What is missing or wrong.
        what: String,
    },
    /// The simulation refused the recorded road or car.
    #[error("{0}")]
    Sim(#[from] vehicle_sim::SimError),
    /// The control core refused its configuration.
    #[error("control core: {0}")]
    Core(#[from] vehicle_control::stanley::StanleyError),
    /// The learned predictor's weights.
    #[error("--predictor: {0}")]
    Predictor(#[from] predictor::LoadError),
}

/// What reached the vehicle's core.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// A command, at its arrival.
    Command(Command),
    /// A control request, at the step that answered it.
    Request(ControlRequest),
}

/// A vehicle-side recording, as replay reads it.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// The file.
    pub path: PathBuf,
    /// The road it carries.
    pub network: RoadNetwork,
    /// The vehicle's identifier.
    pub vehicle_id: Id,
    /// The lane the car started in.
    pub start_lane: u32,
    /// Physics steps per second.
    pub physics_hz: u32,
    /// The car.
    pub params: VehicleParams,
    /// The framework at the start.
    pub mode: ControlMode,
    /// The predictor (`ctra`, `mc`, …) and its weights file.
    pub predictor: Choice,
    /// The weights file the vehicle loaded and its hash (None: CTRA).
    pub weights: Option<(PathBuf, String)>,
    /// The tracker as the vehicle printed it.
    pub tracker: String,
    /// The boot.
    pub boot: Boot,
    /// What reached the core, by vehicle-clock time (ns), in order.
    pub inputs: Vec<(u64, Input)>,
    /// The states the vehicle published.
    pub states: Vec<VehicleState>,
    /// When the core took each plan (taken, anchor), ns on the vehicle
    /// clock; None where the file does not say.
    pub plans: Option<Vec<(u64, u64)>>,
    /// When each physics step ran, ns on the vehicle clock, by step.
    pub steps: BTreeMap<u64, u64>,
    /// Whether the file was whole.
    pub end: End,
}

fn lacks(path: &Path, what: impl Into<String>) -> ReplayError {
    ReplayError::Lacks {
        path: path.to_owned(),
        what: what.into(),
    }
}

impl Recorded {
    /// Reads `path`; a file cut short (a crash) gives what was whole.
    pub fn read(path: &Path) -> Result<Self, ReplayError> {
        let readout = Readout::of(path)?;
        let meta = Meta::of(&readout, path)?;
        let network = road(&readout, &meta)?;
        let vehicle_id =
            Id::new(meta.get(key::VEHICLE_ID)?).map_err(|e| meta.bad(key::VEHICLE_ID, &e))?;
        let physics_hz = meta.number(key::PHYSICS_HZ)?;
        if physics_hz < u64::from(STATE_HZ) || !physics_hz.is_multiple_of(u64::from(STATE_HZ)) {
            return Err(meta.bad(
                key::PHYSICS_HZ,
                &format!("{physics_hz} is no multiple of {STATE_HZ} Hz"),
            ));
        }
        let mode = match meta.get(key::MODE)? {
            "Dc" => ControlMode::Dc,
            "Ptgc" => ControlMode::Ptgc,
            other => return Err(meta.bad(key::MODE, &format!("`{other}` is no framework"))),
        };
        let predictor: Choice = meta
            .get(key::PREDICTOR)?
            .parse()
            .map_err(|e: String| meta.bad(key::PREDICTOR, &e))?;
        let weights = match meta.get(key::WEIGHTS)? {
            "" => None,
            w => Some((PathBuf::from(w), meta.get(key::WEIGHTS_SHA256)?.to_owned())),
        };
        let params: VehicleParams = toml::from_str(meta.get(key::VEHICLE_PARAMS)?)
            .map_err(|e| meta.bad(key::VEHICLE_PARAMS, &e))?;
        let boot = Boot {
            id: meta.number(key::BOOT_ID)?,
            lease_seed: hex::decode(meta.get(key::LEASE_SEED)?)
                .ok()
                .and_then(|b| <[u8; 32]>::try_from(b).ok())
                .ok_or_else(|| meta.bad(key::LEASE_SEED, &"not 32 bytes of hex"))?,
        };
        let keys = protocol::keys::VehicleKeys::new(&vehicle_id);
        Ok(Self {
            path: path.to_owned(),
            network,
            start_lane: u32::try_from(meta.number(key::START_LANE)?)
                .map_err(|e| meta.bad(key::START_LANE, &e))?,
            physics_hz: physics_hz as u32,
            params,
            mode,
            predictor,
            weights,
            tracker: meta.get(key::TRACKER)?.to_owned(),
            boot,
            inputs: inputs(&readout, &keys, &meta)?,
            states: readout
                .on_topic(&keys.state())
                .filter_map(|m| VehicleState::decode(&m.data).ok())
                .collect(),
            plans: plans(&readout),
            steps: steps(&readout),
            vehicle_id,
            end: readout.end,
        })
    }

    /// The tracker the vehicle ran, where it is the shipped one (the
    /// recording prints it; a changed one is not read back).
    pub fn shipped_tracker(&self) -> Option<(StanleyConfig, Option<Stitching>)> {
        let agent = AgentConfig::for_vehicle(self.vehicle_id.clone(), &self.params);
        (format!("{:?} {:?}", agent.stanley, agent.stitching) == self.tracker)
            .then_some((agent.stanley, agent.stitching))
    }
}

/// The vehicle's metadata record, read with errors that name the key.
struct Meta<'a> {
    entries: &'a BTreeMap<String, String>,
    path: &'a Path,
}

impl<'a> Meta<'a> {
    fn of(readout: &'a Readout, path: &'a Path) -> Result<Self, ReplayError> {
        let entries = readout.metadata.get(meta::VEHICLE).ok_or_else(|| {
            lacks(
                path,
                format!(
                    "no `{}` metadata: not a vehicle's recording (a station's holds what it sent \
                     and received, not what the vehicle did), or one made before recordings \
                     described themselves",
                    meta::VEHICLE
                ),
            )
        })?;
        let meta = Self { entries, path };
        for (k, want) in [(key::COMMAND_TIME, "arrival"), (key::REQUEST_TIME, "step")] {
            if meta.get(k)? != want {
                return Err(meta.bad(k, &format!("not `{want}`")));
            }
        }
        Ok(meta)
    }

    fn get(&self, k: &str) -> Result<&'a str, ReplayError> {
        self.entries.get(k).map(String::as_str).ok_or_else(|| {
            lacks(
                self.path,
                format!("`{}` metadata without `{k}`", meta::VEHICLE),
            )
        })
    }

    fn number(&self, k: &str) -> Result<u64, ReplayError> {
        self.get(k)?.parse().map_err(|e| self.bad(k, &e))
    }

    fn bad(&self, k: &str, e: &dyn std::fmt::Display) -> ReplayError {
        lacks(self.path, format!("`{}.{k}`: {e}", meta::VEHICLE))
    }
}

/// The road the recording carries, checked against its recorded hash.
fn road(readout: &Readout, meta: &Meta<'_>) -> Result<RoadNetwork, ReplayError> {
    let road = readout
        .attachments
        .iter()
        .find(|a| a.name == meta::ROAD_ATTACHMENT)
        .ok_or_else(|| {
            lacks(
                meta.path,
                format!("no `{}` attachment", meta::ROAD_ATTACHMENT),
            )
        })?;
    if meta::sha256_hex(&road.data) != meta.get(key::ROAD_SHA256)? {
        return Err(lacks(
            meta.path,
            "the attached road does not match the hash the vehicle recorded",
        ));
    }
    let text = std::str::from_utf8(&road.data).map_err(|e| meta.bad(meta::ROAD_ATTACHMENT, &e))?;
    RoadNetwork::parse(text).map_err(|e| meta.bad(meta::ROAD_ATTACHMENT, &e))
}

/// What reached the core, on the vehicle clock, in the order it took them.
fn inputs(
    readout: &Readout,
    keys: &protocol::keys::VehicleKeys,
    meta: &Meta<'_>,
) -> Result<Vec<(u64, Input)>, ReplayError> {
    let clock_start = meta.number(key::CLOCK_START_UNIX_NS)?;
    let on_clock = |log_time: u64| {
        vehicle_clock(Duration::from_nanos(log_time.saturating_sub(clock_start))).as_nanos()
    };
    let mut inputs = Vec::new();
    for m in readout.on_topic(&keys.command()) {
        let command = Command::decode(&m.data).map_err(|e| {
            lacks(
                meta.path,
                format!("a recorded command does not decode: {e}"),
            )
        })?;
        inputs.push((on_clock(m.log_time), Input::Command(command)));
    }
    // Requests and the replies to them share the key; the replies are what
    // the core said, not what reached it.
    for m in readout.on_topic(&keys.control()) {
        if let Ok(request) = ControlRequest::decode(&m.data) {
            inputs.push((on_clock(m.log_time), Input::Request(request)));
        }
    }
    // In time; a command before a request of the same instant, as the inbox
    // took them.
    inputs.sort_by_key(|(t, input)| (*t, matches!(input, Input::Request(_))));
    Ok(inputs)
}

/// When the core took each plan (taken, anchor), where the file says.
fn plans(readout: &Readout) -> Option<Vec<(u64, u64)>> {
    let recorded = readout
        .channels
        .values()
        .any(|c| c.topic == recording::topics::PLANS);
    recorded.then(|| {
        readout
            .on_topic(recording::topics::PLANS)
            .filter_map(|m| {
                let v: serde_json::Value = serde_json::from_slice(&m.data).ok()?;
                Some((v["taken_ns"].as_u64()?, v["anchor_ns"].as_u64()?))
            })
            .collect()
    })
}

/// When each physics step ran, by step, where the file says.
fn steps(readout: &Readout) -> BTreeMap<u64, u64> {
    let mut steps = BTreeMap::new();
    for m in readout.on_topic(recording::topics::STEPS) {
        let Ok(v) = serde_json::from_slice::<serde_json::Value>(&m.data) else {
            continue;
        };
        let (Some(first), Some(times)) = (v["first"].as_u64(), v["now_ns"].as_array()) else {
            continue;
        };
        for (i, t) in times.iter().enumerate() {
            if let (Some(step), Some(t)) = (first.checked_add(i as u64), t.as_u64()) {
                steps.insert(step, t);
            }
        }
    }
    steps
}

/// How a replay drives: the recorded settings, or others (what-if).
#[derive(Debug, Clone)]
pub struct Settings {
    /// The framework (the recorded requests to set one are given this one).
    pub mode: ControlMode,
    /// The predictor, and where a learned one's weights are.
    pub predictor: Choice,
    /// A learned predictor's weights (None: the shipped ones).
    pub weights: Option<PathBuf>,
    /// The tracker's law.
    pub stanley: StanleyConfig,
    /// Plans stitched, or not.
    pub stitching: Option<Stitching>,
}

impl Settings {
    /// The recorded settings; an error where the recording's tracker is not
    /// the shipped one (it cannot be read back).
    pub fn recorded(recorded: &Recorded) -> Result<Self, ReplayError> {
        let (stanley, stitching) = recorded.shipped_tracker().ok_or_else(|| {
            lacks(
                &recorded.path,
                format!(
                    "recorded with a tracker other than this build's ({}); give the tracker's \
                     settings",
                    recorded.tracker
                ),
            )
        })?;
        Ok(Self {
            mode: recorded.mode,
            predictor: recorded.predictor,
            weights: recorded.weights.as_ref().map(|(p, _)| p.clone()),
            stanley,
            stitching,
        })
    }

    /// `PTGC(MC)`, `DC`, …
    pub fn label(&self) -> String {
        crate::framework_label(self.mode, &self.predictor.to_string())
    }
}

/// One lap of a drive, recorded or replayed.
#[derive(Debug, Clone, PartialEq)]
pub struct Lap {
    /// The paper's metrics.
    pub metrics: LapMetrics,
    /// The first state's and the last state's vehicle time, s.
    pub span: (f64, f64),
}

/// A drive as states: the laps it drove and where it went.
#[derive(Debug, Clone, PartialEq)]
pub struct Drive {
    /// What drove: `recorded`, `PTGC(MC)`, …
    pub label: String,
    /// Its laps, from the first state with a control holder.
    pub laps: Vec<Lap>,
    /// The lap in progress when the states ended, if any.
    pub unfinished: Option<Lap>,
    /// (seq, position) at every state.
    pub path: Vec<(u64, Point2<f64>)>,
}

/// Measures laps from states as the station does: a lap begins at the
/// first state after control was claimed, each next one where the last
/// ended.
struct Laps {
    line: road::Centerline,
    lane_offset: f64,
    recorder: Option<LapRecorder>,
    started: f64,
    last: f64,
    done: Vec<Lap>,
}

impl Laps {
    fn new(network: &RoadNetwork, lane: u32) -> Self {
        let road = &network.roads[0];
        Self {
            line: road::Centerline::new(road),
            lane_offset: road.cross_section.forward_lane_center(lane),
            recorder: None,
            started: 0.0,
            last: 0.0,
            done: Vec::new(),
        }
    }

    fn add(&mut self, state: &VehicleState, on_road: bool) {
        let time = state.stamp.as_nanos() as f64 * 1e-9;
        self.last = time;
        if state.controller_id.is_none() && self.recorder.is_none() {
            return;
        }
        let recorder = self.recorder.get_or_insert_with(|| {
            self.started = time;
            LapRecorder::new(self.line.clone(), self.lane_offset)
        });
        let pose = &state.world_from_vehicle;
        recorder.add(&Sample {
            time,
            position: Point2::new(pose.x, pose.y),
            steer: state.steering_angle,
            on_road,
            tilt: 0.0,
        });
        if recorder.is_complete() {
            self.done.push(Lap {
                metrics: recorder.metrics(),
                span: (self.started, time),
            });
            self.started = time;
            self.recorder = Some(LapRecorder::new(self.line.clone(), self.lane_offset));
        }
    }

    fn drive(self, label: String, path: Vec<(u64, Point2<f64>)>) -> Drive {
        let unfinished = self.recorder.filter(|r| r.progress() > 0.0).map(|r| Lap {
            metrics: r.metrics(),
            span: (self.started, self.last),
        });
        Drive {
            label,
            laps: self.done,
            unfinished,
            path,
        }
    }
}

/// The recorded drive, measured from its states.
pub fn recorded_drive(recorded: &Recorded) -> Result<Drive, ReplayError> {
    let sim = Sim::new(recorded.network.clone(), sim_config(recorded))?;
    let mut laps = Laps::new(&recorded.network, recorded.start_lane);
    let mut path = Vec::new();
    for state in &recorded.states {
        let p = Point2::new(state.world_from_vehicle.x, state.world_from_vehicle.y);
        laps.add(state, sim.is_on_carriageway(&p));
        path.push((state.seq, p));
    }
    Ok(laps.drive("recorded".to_owned(), path))
}

fn sim_config(recorded: &Recorded) -> SimConfig {
    SimConfig {
        physics_hz: recorded.physics_hz,
        vehicle: recorded.params,
        start_lane: recorded.start_lane,
        ..SimConfig::default()
    }
}

/// The predictor `settings` ask for, and whether it reads the BEV.
fn predictor(
    settings: &Settings,
    params: &VehicleParams,
) -> Result<(Box<dyn Predictor + Send>, bool), ReplayError> {
    let ctra = Ctra::for_vehicle(params);
    let kind = match settings.predictor {
        Choice::Ctra => return Ok((Box::new(ctra), false)),
        Choice::Learned(kind) => kind,
    };
    let path = settings
        .weights
        .clone()
        .unwrap_or_else(|| predictor::shipped(kind));
    let learned = Learned::load(&path)?;
    let context = learned.model().config().kind.context();
    Ok((Box::new(Fallback::new(learned, ctra)), context))
}

/// The BEV the vehicle's LiDAR makes, where the predictor reads one.
struct Sensing {
    rasterizer: BevRasterizer,
    bev: Bev,
}

/// A replay in progress: the car, the core, the predictor, what is still
/// to reach the core.
struct Replayer<'a> {
    recorded: &'a Recorded,
    sim: Sim,
    core: AgentCore,
    predictor: Box<dyn Predictor + Send>,
    /// The vehicle's LiDAR, with its seed: the collision check reads every
    /// scan.
    lidar: Lidar,
    sensing: Option<Sensing>,
    inputs: VecDeque<&'a (u64, Input)>,
    /// When the vehicle took each plan (taken, anchor), where the replay
    /// gives them back at those times; None: each at its command.
    takes: Option<VecDeque<(u64, u64)>>,
    /// Plans made, waiting for their recorded take: (anchor, request, plan).
    pending: VecDeque<(u64, PlanRequest, Planned)>,
    dt_ns: u64,
    laps: Laps,
    path: Vec<(u64, Point2<f64>)>,
    mode: ControlMode,
}

/// A prediction as the core takes it.
type Planned = Result<Vec<protocol::Trajectory>, vehicle_control::predictor::PredictError>;

/// Drives `recorded`'s inputs again with `settings`, until the last input
/// plus a second (or the recorded states' end, if later). With the
/// recorded predictor, each plan is given to the core when the vehicle's
/// core took it, and a plan the vehicle's planning thread skipped is not
/// given at all; with another, each at its command.
pub fn replay(recorded: &Recorded, settings: &Settings) -> Result<Drive, ReplayError> {
    let (predictor, reads_bev) = predictor(settings, &recorded.params)?;
    let same_predictor = settings.predictor == recorded.predictor
        && settings.weights == recorded.weights.as_ref().map(|(p, _)| p.clone());
    let mut replayer = Replayer {
        recorded,
        sim: Sim::new(recorded.network.clone(), sim_config(recorded))?,
        core: AgentCore::new(
            AgentConfig {
                mode: settings.mode,
                stanley: settings.stanley,
                stitching: settings.stitching,
                ..AgentConfig::for_vehicle(recorded.vehicle_id.clone(), &recorded.params)
            },
            recorded.boot.clone(),
        )?,
        predictor,
        lidar: Lidar::new(LidarConfig::hdl32e(), 1),
        sensing: reads_bev.then(|| Sensing {
            rasterizer: BevRasterizer::new(BevConfig::default()),
            bev: Bev::empty(),
        }),
        inputs: recorded.inputs.iter().collect(),
        takes: recorded
            .plans
            .as_ref()
            .filter(|_| same_predictor)
            .map(|p| p.iter().copied().collect()),
        pending: VecDeque::new(),
        dt_ns: 1_000_000_000 / u64::from(recorded.physics_hz),
        laps: Laps::new(&recorded.network, recorded.start_lane),
        path: Vec::new(),
        mode: settings.mode,
    };
    let end = recorded
        .inputs
        .last()
        .map(|(t, _)| *t)
        .max(recorded.states.last().map(|s| s.stamp.as_nanos()))
        .unwrap_or(0)
        + 1_000_000_000;
    let mut step = 0;
    let mut last = 0;
    loop {
        // When the vehicle's step ran; on time where the file does not say.
        let nominal = vehicle_clock(Duration::from_nanos(step * replayer.dt_ns)).as_nanos();
        let now = recorded
            .steps
            .get(&step)
            .copied()
            .unwrap_or(nominal)
            .max(last + 1);
        if now > end {
            break;
        }
        replayer.step(step, VehicleStamp::from_nanos(now));
        last = now;
        step += 1;
    }
    Ok(replayer.laps.drive(settings.label(), replayer.path))
}

impl Replayer<'_> {
    /// One physics step as the vehicle's: the scan (at the states' rate),
    /// the inputs due, a reset asked for, the plans due, the state history,
    /// the control and the physics, the state.
    fn step(&mut self, step: u64, now: VehicleStamp) {
        let per_state = u64::from(self.recorded.physics_hz / STATE_HZ);
        let car = self.sim.snapshot().car_state();
        if step.is_multiple_of(per_state) {
            let points = self.lidar.scan(&self.sim);
            if let Some(s) = self.sensing.as_mut() {
                s.rasterizer.rasterize(&points, &mut s.bev);
            }
            self.core
                .on_scan(now, &car, points.iter().map(|p| p.point_in_vehicle));
        }
        self.take_inputs(now);
        if self.core.take_reset() {
            self.sim.reset_car();
            return;
        }
        self.take_plans(now);
        // Only a clock that went backwards: the step's time only grows.
        let _ = self.core.record_state(now, &car);
        let out = self.core.control(now, &car, self.dt_ns as f64 * 1e-9);
        self.sim.step(out.controls);
        drop(self.sim.take_events());
        if step.is_multiple_of(per_state) {
            let state = self.core.vehicle_state(now, &car);
            let p = Point2::new(state.world_from_vehicle.x, state.world_from_vehicle.y);
            self.laps.add(&state, self.sim.is_on_carriageway(&p));
            self.path.push((state.seq, p));
        }
    }

    /// The commands that arrived by `now` and the requests answered then.
    fn take_inputs(&mut self, now: VehicleStamp) {
        while let Some((at, input)) = self.inputs.front().copied() {
            if *at > now.as_nanos() {
                break;
            }
            self.inputs.pop_front();
            match input {
                Input::Command(command) => self.command(command, VehicleStamp::from_nanos(*at)),
                Input::Request(request) => {
                    let _ = self.core.on_request(&with_mode(request, self.mode), now);
                }
            }
        }
    }

    /// A command, and its plan predicted at once.
    fn command(&mut self, command: &Command, at: VehicleStamp) {
        let Ok(accepted) = self.core.on_command(command, at) else {
            return;
        };
        let bev = self.sensing.as_ref().map(|s| &s.bev);
        let predicted = accepted.plan.predict(&mut *self.predictor, bev);
        if self.takes.is_some() {
            self.pending
                .push_back((accepted.plan.anchor().as_nanos(), accepted.plan, predicted));
        } else {
            // A failed plan is counted by the core, as on the vehicle.
            let _ = self.core.take_plan(accepted.plan, predicted, at);
        }
    }

    /// The plans the vehicle took in this step: each the oldest waiting with
    /// its anchor; those asked for before it were skipped, as the vehicle's
    /// planning thread skipped them.
    fn take_plans(&mut self, now: VehicleStamp) {
        let Some(takes) = self.takes.as_mut() else {
            return;
        };
        while let Some(&(taken, anchor)) = takes.front() {
            if taken > now.as_nanos() {
                break;
            }
            takes.pop_front();
            if let Some(i) = self.pending.iter().position(|(a, _, _)| *a == anchor) {
                self.pending.drain(..i);
                if let Some((_, request, predicted)) = self.pending.pop_front() {
                    let _ = self.core.take_plan(request, predicted, now);
                }
            }
        }
    }
}

/// `request`, asking for `mode` where it sets one.
fn with_mode(request: &ControlRequest, mode: ControlMode) -> ControlRequest {
    let mut request = request.clone();
    if let ControlAction::SetMode(m) = &mut request.action {
        *m = mode;
    }
    request
}

/// How close one drive came to another.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comparison {
    /// RMS distance between the positions of the states both have (by
    /// seq), m.
    pub path_rms: f64,
    /// The largest of those distances, m.
    pub path_max: f64,
    /// States compared.
    pub states: usize,
}

/// `b`'s path against `a`'s.
pub fn compare(a: &Drive, b: &Drive) -> Comparison {
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    let mut n = 0;
    let mut j = 0;
    for (seq, p) in &a.path {
        while j < b.path.len() && b.path[j].0 < *seq {
            j += 1;
        }
        if let Some((s, q)) = b.path.get(j)
            && s == seq
        {
            let d = (p - q).norm();
            sum += d * d;
            max = max.max(d);
            n += 1;
        }
    }
    Comparison {
        path_rms: if n > 0 {
            (sum / n as f64).sqrt()
        } else {
            f64::NAN
        },
        path_max: max,
        states: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use recording::Recorder;

    /// A vehicle record with the road's hash `hash`, and no more.
    fn vehicle_meta(hash: &str) -> Vec<(String, String)> {
        vec![
            (key::ROAD_SHA256.into(), hash.into()),
            (key::COMMAND_TIME.into(), "arrival".into()),
            (key::REQUEST_TIME.into(), "step".into()),
        ]
    }

    fn refused(write: impl FnOnce(&mut Recorder)) -> String {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("file.mcap");
        let mut recorder = Recorder::create(&path).unwrap();
        write(&mut recorder);
        recorder.finish().unwrap();
        Recorded::read(&path).unwrap_err().to_string()
    }

    #[test]
    fn a_station_recording_is_refused_as_not_the_vehicles() {
        let e = refused(|r| {
            r.metadata(meta::STATION, &[("station_id".into(), "station1".into())])
                .unwrap();
        });
        assert!(
            e.contains("no `ptgc.vehicle` metadata: not a vehicle's recording"),
            "{e}"
        );
    }

    #[test]
    fn a_recording_without_its_road_or_with_another_road_is_refused() {
        let e = refused(|r| {
            r.metadata(meta::VEHICLE, &vehicle_meta("00")).unwrap();
        });
        assert!(e.contains("no `road.toml` attachment"), "{e}");
        let e = refused(|r| {
            r.metadata(meta::VEHICLE, &vehicle_meta("00")).unwrap();
            r.attach(
                meta::ROAD_ATTACHMENT,
                "application/toml",
                0,
                road::PAPER_TEST_ROAD.as_bytes(),
            )
            .unwrap();
        });
        assert!(e.contains("does not match the hash"), "{e}");
        let e = refused(|r| {
            let hash = meta::sha256_hex(road::PAPER_TEST_ROAD.as_bytes());
            r.metadata(meta::VEHICLE, &vehicle_meta(&hash)).unwrap();
            r.attach(
                meta::ROAD_ATTACHMENT,
                "application/toml",
                0,
                road::PAPER_TEST_ROAD.as_bytes(),
            )
            .unwrap();
        });
        assert!(
            e.contains("`ptgc.vehicle` metadata without `vehicle_id`"),
            "{e}"
        );
    }
}
