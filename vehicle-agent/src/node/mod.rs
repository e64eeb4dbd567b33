//! `vehicle-agent run`: the networked vehicle. The simulated car runs in
//! real time at the physics rate; the control core ([`AgentCore`]) takes the
//! commands and control requests that arrive over Zenoh; the state (20 Hz)
//! and the guidance go out; a liveliness token says the vehicle is up.
//!
//! Nothing from the network can panic the agent: every sample is decoded
//! and validated by `protocol`, and whatever is refused is counted and
//! logged (at most once a second per kind, so a flood cannot flood the log).
//!
//! One physics step is a list of named steps (`Node::step`): take the
//! commands that arrived (`inbound`), asking the planning thread
//! (`planner`) for their plans, take the plans it made, record the state
//! history, answer control requests, run the core and the car, and at
//! 20 Hz publish and record (`outbound`).

mod announce;
mod inbound;
mod links;
mod metadata;
mod outbound;
mod planner;
mod refusals;
mod video;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use camera::stream::{CameraStream, StreamError, StreamSettings};
use nalgebra::Point2;
use predictor::{Choice, Fallback, FallbackNotices, Learned};
use protocol::refusals::Refusals;
use protocol::session::{Endpoints, SessionError, ZenohError};
use protocol::{ControlMode, Id, SafetyState, VehicleStamp};
use recording::live::{LiveError, LiveServer};
use recording::{RecordError, Recording, RecordingSummary};
use road::{RoadError, RoadNetwork};
use vehicle_control::agent::{AgentConfig, AgentCore, Boot, Step};
use vehicle_control::bev::{Bev, BevConfig};
use vehicle_control::gate::GateConfig;
use vehicle_control::predictor::{Ctra, Predictor};
use vehicle_control::stanley::StanleyError;
use vehicle_control::vehicle::VehicleParams;
use vehicle_control::vehicle_clock;
use vehicle_sim::bev::BevRasterizer;
use vehicle_sim::lidar::{Lidar, LidarConfig};
use vehicle_sim::rig::vehicle_from_camera;
use vehicle_sim::{Sim, SimConfig, SimError, SimEvent};

use announce::Announcer;
use links::Links;
use planner::Planner;
use video::VideoOut;
pub use video::VideoSummary;

/// States published per second.
pub const STATE_HZ: u32 = 20;
/// The camera's name.
const CAMERA_ID: &str = "front";
/// The camera's target bitrate, bit/s.
const CAMERA_BITRATE_BPS: u32 = 2_000_000;

/// How the agent runs.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// The road file (None: the paper's test road).
    pub road: Option<PathBuf>,
    /// The forward lane the car starts in.
    pub start_lane: u32,
    /// The vehicle's identifier (key expressions, states).
    pub vehicle_id: Id,
    /// Zenoh endpoints.
    pub endpoints: Endpoints,
    /// DC or PTGC at start (a station may switch).
    pub mode: ControlMode,
    /// Stop after this long (None: until stopped).
    pub duration: Option<Duration>,
    /// Record the session to this MCAP file (with the LiDAR at 20 Hz).
    pub record: Option<PathBuf>,
    /// Stream the driver's view (800 × 600, H.264, 20 Hz).
    pub camera: bool,
    /// Scheduling of the control loop and Zenoh's threads (the camera's
    /// rendering stays time-shared, so it yields to them).
    pub priority: realtime::Priority,
    /// In the secure mode, the station principals (certificate common
    /// names) that may drive; nobody else reaches the agent.
    pub stations: Vec<String>,
    /// What predicts for PTGC.
    pub predictor: Choice,
    /// A learned predictor's weights (None: the shipped ones).
    pub weights: Option<PathBuf>,
    /// Serve the session live to Foxglove here.
    pub foxglove: Option<SocketAddr>,
    /// What kind of vehicle the fleet's list shows (at most 64 bytes).
    pub model: String,
}

/// The BEV the learned predictor reads, rasterised from the car's LiDAR;
/// shared with the planning thread, which reads the one of its request.
struct Sensing {
    rasterizer: BevRasterizer,
    bev: Arc<Bev>,
}

/// The learned predictor's hand-overs to CTRA, logged at most once a second.
struct FallbackLog {
    notices: Arc<FallbackNotices>,
    logged: u64,
    last: Option<Instant>,
}

/// The predictor for the core; for a learned one, its fallback count and,
/// where it reads the BEV, the LiDAR for it.
type Chosen = (
    Box<dyn Predictor + Send>,
    Option<FallbackLog>,
    Option<Sensing>,
);

/// The learned predictor's weights file `options` ask for (None: CTRA).
fn weights_path(options: &NodeOptions) -> Option<PathBuf> {
    match options.predictor {
        Choice::Ctra => None,
        Choice::Learned(kind) => Some(
            options
                .weights
                .clone()
                .unwrap_or_else(|| predictor::shipped(kind)),
        ),
    }
}

/// The predictor `options` ask for.
fn choose_predictor(options: &NodeOptions, params: &VehicleParams) -> Result<Chosen, NodeError> {
    let ctra = Ctra::for_vehicle(params);
    let Some(path) = weights_path(options) else {
        return Ok((Box::new(ctra), None, None));
    };
    let learned = Learned::load(&path)?;
    tracing::info!(
        "predictor {} (N = {}) from {}, trained {} epochs on {}",
        learned.card().model.kind.name(),
        learned.card().model.modes,
        path.display(),
        learned.card().epochs,
        learned.card().operator_model
    );
    let context = learned.model().config().kind.context();
    let fallback = Fallback::new(learned, ctra);
    let log = FallbackLog {
        notices: fallback.notices(),
        logged: 0,
        last: None,
    };
    let sensing = context.then(|| Sensing {
        rasterizer: BevRasterizer::new(BevConfig::default()),
        bev: Arc::new(Bev::empty()),
    });
    Ok((Box::new(fallback), Some(log), sensing))
}

/// Why the agent stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The road file.
    #[error(transparent)]
    Road(#[from] RoadError),
    /// The simulation refused the road.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The Zenoh configuration is not usable.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// Zenoh could not be opened or refused a declaration.
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    /// The recording could not be created.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The live view could not start.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// The control core refused its configuration.
    #[error("control core: {0}")]
    Core(#[from] StanleyError),
    /// The camera could not start.
    #[error("{0} (run without the camera: --no-camera)")]
    Camera(#[from] StreamError),
    /// Real-time scheduling was required and is not permitted.
    #[error(transparent)]
    Priority(#[from] realtime::Refused),
    /// The learned predictor's weights are missing or do not fit.
    #[error("--predictor: {0} (--predictor ctra runs without weights)")]
    Predictor(#[from] predictor::LoadError),
    /// The planning thread could not be started.
    #[error("cannot start the planning thread: {0}")]
    Planner(std::io::Error),
}

/// What the agent did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeSummary {
    /// Simulated (= wall) seconds run.
    pub seconds: f64,
    /// States published.
    pub states: u64,
    /// Commands accepted.
    pub commands: u64,
    /// Samples and requests refused, by reason.
    pub refused: HashMap<String, u64>,
    /// Distance driven, m.
    pub distance: f64,
    /// How many physics steps started late by more than one step.
    pub late_steps: u64,
    /// Plans the learned predictor left to CTRA.
    pub fallbacks: u64,
    /// Plans not made because a newer command's came before the planner
    /// was free.
    pub plans_skipped: u64,
    /// Every time commands stopped and the car came to rest.
    pub stops: Vec<StopRecord>,
    /// Video frames published.
    pub frames: u64,
    /// Frames not made because the previous one was still being made.
    pub frames_dropped: u64,
    /// The video's congestion control: parts, reports, the last estimate.
    pub video: VideoSummary,
    /// The recording, when one was made and finished.
    pub recording: Option<RecordingSummary>,
}

/// The car brought to rest after commands stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopRecord {
    /// Speed when the last command arrived, m/s.
    pub speed: f64,
    /// Distance from there to rest, m.
    pub distance: f64,
    /// The gate's bound for that speed, m.
    pub bound: f64,
}

/// Runs the agent until `stop` is set or the duration has passed.
pub fn run(options: &NodeOptions, stop: &AtomicBool) -> Result<NodeSummary, NodeError> {
    let mut node = Node::start(options)?;
    while !stop.load(Ordering::Relaxed) && !node.is_over(options.duration) {
        node.step();
    }
    Ok(node.finish())
}

/// The camera's stream, where `options` ask for it.
fn start_camera(
    options: &NodeOptions,
    network: &RoadNetwork,
    camera_id: &Id,
) -> Result<Option<CameraStream>, NodeError> {
    if !options.camera {
        return Ok(None);
    }
    let settings = StreamSettings {
        camera_id: camera_id.clone(),
        vehicle_from_camera: vehicle_from_camera(),
        bitrate_bps: CAMERA_BITRATE_BPS,
    };
    Ok(Some(CameraStream::start(network, settings)?))
}

/// This start's boot id and lease seed, from the operating system's
/// randomness.
/// The camera's id, [`CAMERA_ID`].
#[allow(
    clippy::expect_used,
    reason = "a constant, and a valid id: the vehicle's tests start it"
)]
fn camera_id() -> Id {
    Id::new(CAMERA_ID).expect("CAMERA_ID is a valid id")
}

fn fresh_boot() -> Boot {
    Boot {
        id: rand::random::<u64>().max(1),
        lease_seed: rand::random(),
    }
}

/// The vehicle's clock (from 1 s at the start, [`vehicle_clock`]) and the
/// physics steps' schedule on it.
#[derive(Debug, Clone, Copy)]
struct Clock {
    start: Instant,
    /// The wall clock at `start`, ns since the UNIX epoch (as recorded).
    start_wall: u64,
    dt: Duration,
}

impl Clock {
    /// A clock that starts now, stepping at `physics_hz`.
    fn starting_now(physics_hz: u32) -> Self {
        Self {
            start: Instant::now(),
            start_wall: recording::wall_nanos(),
            dt: Duration::from_secs(1) / physics_hz,
        }
    }

    /// `at` on the wall clock as the recording counts it: from the start's
    /// wall time on the monotonic clock.
    fn wall(&self, at: Instant) -> u64 {
        self.start_wall
            .saturating_add(at.duration_since(self.start).as_nanos() as u64)
    }

    /// A vehicle stamp on the wall clock, as [`Self::wall`] counts it.
    fn wall_of(&self, stamp: VehicleStamp) -> u64 {
        let since_start = stamp
            .as_nanos()
            .saturating_sub(vehicle_clock(Duration::ZERO).as_nanos());
        self.start_wall.saturating_add(since_start)
    }

    fn stamp(&self, at: Instant) -> VehicleStamp {
        vehicle_clock(at.duration_since(self.start))
    }

    /// The time since the start, as the congestion control counts it.
    fn since_start(&self, at: Instant) -> Duration {
        at.duration_since(self.start)
    }

    /// When physics step `step` is due.
    fn due(&self, step: u64) -> Instant {
        self.start + Duration::from_nanos(step.saturating_mul(self.dt.as_nanos() as u64))
    }
}

/// Where and how fast the car was at the last accepted command, until the
/// car comes to rest after commands stopped.
#[derive(Debug)]
struct StopWatch {
    gate: GateConfig,
    last_command: Option<(Point2<f64>, f64)>,
}

/// The running agent: the car, the core, the links and what it counts.
struct Node {
    sim: Sim,
    core: AgentCore,
    /// The predictor, on its own thread.
    planner: Planner,
    links: Links,
    camera: Option<CameraStream>,
    /// The camera's frames under congestion control.
    video: VideoOut,
    recording: Recording,
    /// The live view, where one was asked for (it shows what `recording`
    /// logs).
    live: Option<LiveServer>,
    /// The LiDAR, where the recording or the learned predictor reads it:
    /// one scan at each state publication (20 Hz) serves both.
    lidar: Lidar,
    /// The BEV the learned predictor reads.
    sensing: Option<Sensing>,
    /// Where the learned predictor counts its hand-overs to CTRA.
    fallbacks: Option<FallbackLog>,
    refusals: Refusals,
    summary: NodeSummary,
    clock: Clock,
    step: u64,
    /// When the steps since the last recorded ran.
    step_times: Vec<VehicleStamp>,
    per_state: u64,
    last_position: Point2<f64>,
    last_safety: SafetyState,
    stops: StopWatch,
    /// What the fleet's list is told of the vehicle.
    announcer: Announcer,
}

impl Node {
    /// Loads the road, starts the camera, takes the scheduling policy
    /// (before Zenoh's threads start: they inherit it), builds the car and
    /// the core, opens Zenoh, then creates the recording (so a failed start
    /// leaves no empty file).
    fn start(options: &NodeOptions) -> Result<Self, NodeError> {
        let (network, road_text) =
            RoadNetwork::load_or_test_road_with_text(options.road.as_deref())?;
        let camera_id = camera_id();
        let camera = start_camera(options, &network, &camera_id)?;
        // Before the real-time policy is taken: its threads must not inherit it.
        let live = options
            .foxglove
            .map(|addr| LiveServer::serve(addr, &format!("vehicle {}", options.vehicle_id)))
            .transpose()?;
        let scheduling = options.priority.take()?;
        let sim = Sim::new(
            network,
            SimConfig {
                start_lane: options.start_lane,
                ..SimConfig::default()
            },
        )?;
        let params = sim.config().vehicle;
        let physics_hz = sim.config().physics_hz;
        let (predictor, fallbacks, sensing) = choose_predictor(options, &params)?;
        let agent = AgentConfig {
            mode: options.mode,
            ..AgentConfig::for_vehicle(options.vehicle_id.clone(), &params)
        };
        let boot = fresh_boot();
        let core = AgentCore::new(agent.clone(), boot.clone())?;
        let planner = Planner::start(predictor).map_err(NodeError::Planner)?;
        let links = Links::open(options, &camera_id)?;
        tracing::info!(
            "vehicle {}: up, {:?}, keys {}, {:?} scheduling",
            options.vehicle_id,
            options.mode,
            links.keys().state(),
            scheduling
        );
        let clock = Clock::starting_now(physics_hz);
        let weights = weights_path(options);
        let recording = metadata::Described {
            options,
            road_text: &road_text,
            physics_hz,
            params: &params,
            agent: &agent,
            boot,
            weights: weights.as_deref(),
            clock_start_unix_ns: clock.start_wall,
        }
        .recording(live.as_ref())?;
        // The collision check reads every scan.
        let lidar = Lidar::new(LidarConfig::hdl32e(), 1);
        Ok(Self {
            last_position: sim.snapshot().position,
            stops: StopWatch {
                gate: GateConfig::for_vehicle(&params),
                last_command: None,
            },
            sim,
            core,
            planner,
            links,
            camera,
            video: VideoOut::new(),
            recording,
            live,
            lidar,
            sensing,
            fallbacks,
            refusals: Refusals::default(),
            summary: NodeSummary::default(),
            clock,
            step: 0,
            step_times: Vec::new(),
            per_state: u64::from(physics_hz / STATE_HZ),
            last_safety: SafetyState::Idle,
            announcer: Announcer::new(options.model.clone()),
        })
    }

    /// Whether the next step is due after the run's duration.
    fn is_over(&self, duration: Option<Duration>) -> bool {
        let due = self.clock.due(self.step);
        duration.is_some_and(|d| due.duration_since(self.clock.start) >= d)
    }

    /// One physics step, as named steps.
    fn step(&mut self) {
        let due = self.clock.due(self.step);
        let arrived = self.links.inbound_until(due);
        if Instant::now().duration_since(due) > self.clock.dt {
            self.summary.late_steps += 1;
        }
        let now = self.clock.stamp(Instant::now());
        self.record_step(now);
        let snapshot = self.sim.snapshot();
        let car = snapshot.car_state();
        // The scan of the car as published and recorded at this step.
        let scan = self
            .step
            .is_multiple_of(self.per_state)
            .then(|| self.lidar.scan(&self.sim));
        if let Some(points) = &scan {
            self.sense(points);
            self.check_collision(now, &car, points);
        }
        self.take_inbound(arrived, &snapshot, now);
        if self.core.take_reset() {
            self.reset_car();
            return;
        }
        self.take_plans(now);
        let elapsed = self.clock.since_start(Instant::now());
        self.video.update(elapsed);
        self.report_fallbacks();
        if let Err(e) = self.core.record_state(now, &car) {
            // Only a clock that went backwards or a broken simulation.
            self.refuse("state history", &e);
        }
        let out = self.core.control(now, &car, self.clock.dt.as_secs_f64());
        self.drive(&out);
        if self.step.is_multiple_of(self.per_state) {
            self.publish_state(now, &car);
            self.announce(now, car.world.speed);
            self.publish_guidance();
            self.capture(now, elapsed, &snapshot);
        }
        if let Some(points) = &scan {
            self.record_lidar(points);
        }
        self.take_frames();
        self.publish_parts(elapsed);
        self.step += 1;
    }

    /// Applies the core's controls to the car for one step; logs safety
    /// changes, collisions and leaving the road; counts the distance and
    /// every stop after commands ended.
    fn drive(&mut self, out: &Step) {
        if out.safety != self.last_safety {
            tracing::info!("safety {:?} -> {:?}", self.last_safety, out.safety);
            self.last_safety = out.safety;
        }
        self.sim.step(out.controls);
        for event in self.sim.take_events() {
            if matches!(
                event,
                SimEvent::Collision { .. } | SimEvent::LeftRoad { .. }
            ) {
                tracing::warn!("{event:?}");
            }
        }
        let after = self.sim.snapshot();
        self.summary.distance += (after.position - self.last_position).norm();
        self.last_position = after.position;
        let stopping = matches!(out.safety, SafetyState::MinimalRiskStop | SafetyState::Idle);
        if stopping
            && after.speed.abs() < 0.1
            && let Some((from, speed)) = self.stops.last_command.take()
        {
            let stop = StopRecord {
                speed,
                distance: (after.position - from).norm(),
                bound: self.stops.gate.stop_distance(speed),
            };
            tracing::info!(
                "at rest {:.1} m after the last command at {:.1} m/s (bound {:.1} m)",
                stop.distance,
                stop.speed,
                stop.bound
            );
            self.summary.stops.push(stop);
        }
    }

    /// Keeps this step's time for the recording, which takes the last
    /// states' worth at each state.
    fn record_step(&mut self, now: VehicleStamp) {
        if !self.recording.is_on() {
            return;
        }
        self.step_times.push(now);
        if self.step_times.len() as u64 >= self.per_state {
            let first = self.step + 1 - self.step_times.len() as u64;
            self.recording.steps(first, &self.step_times);
            self.step_times.clear();
        }
    }

    /// Puts the car back at the start, as the holder asked; the step's
    /// state is measured again at the next, from the start.
    fn reset_car(&mut self) {
        self.sim.reset_car();
        self.last_position = self.sim.snapshot().position;
        self.stops.last_command = None;
        tracing::info!("the car is back at the start, as the station asked");
        self.step += 1;
    }

    /// Counts and (rate-limited) logs a refusal.
    fn refuse(&mut self, reason: &str, detail: &dyn std::fmt::Display) {
        self.refusals.refuse(reason, detail, Instant::now());
    }

    /// Ends the run: the counts, the finished recording, the session closed.
    fn finish(mut self) -> NodeSummary {
        self.summary.seconds = self.clock.start.elapsed().as_secs_f64();
        self.summary.refused = self.refusals.into_counts();
        self.summary.video = self.video.summary;
        self.summary.plans_skipped = self.planner.skipped();
        self.summary.recording = self.recording.finish();
        if let Some(live) = self.live {
            live.stop();
        }
        // The camera thread ends before the session closes.
        drop(self.camera);
        self.links.close();
        self.summary
    }
}
