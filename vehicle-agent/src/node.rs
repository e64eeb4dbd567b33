//! `vehicle-agent run`: the networked vehicle. The simulated car runs in
//! real time at the physics rate; the control core ([`AgentCore`]) takes the
//! commands and control requests that arrive over Zenoh; the state (20 Hz)
//! and the guidance go out; a liveliness token says the vehicle is up.
//!
//! Nothing from the network can panic the agent: every sample is decoded
//! and validated by `protocol`, and whatever is refused is counted and
//! logged (at most once a second per kind, so a flood cannot flood the log).

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use protocol::keys::{Channel, VehicleKeys};
use protocol::session::Endpoints;
use protocol::{
    Command, ControlAction, ControlMode, ControlReply, ControlRequest, DecodeError, Id, Message,
    ReplyStatus, SafetyState, VehicleStamp,
};
use recording::{RecordError, Recording, RecordingSummary, views, wall_nanos};
use road::{RoadError, RoadNetwork};
use zenoh::Wait as _;

use crate::control::agent::{AgentConfig, AgentCore, CarState, CommandError};
use crate::control::predictor::{Ctra, TurnRate};
use crate::sim::lidar::{Lidar, LidarConfig};
use crate::sim::{Sim, SimConfig, SimError, SimEvent};
use crate::stream::CameraStream;

/// States published per second.
pub const STATE_HZ: u32 = 20;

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
    /// Zenoh could not be configured or opened.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The recording could not be created.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The control core refused its configuration.
    #[error("control core: {0}")]
    Core(String),
    /// The camera could not start.
    #[error("{0} (run without the camera: --no-camera)")]
    Camera(String),
    /// Real-time scheduling was required and is not permitted.
    #[error(transparent)]
    Priority(#[from] realtime::Refused),
}

fn zenoh_error(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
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
    /// Every time commands stopped and the car came to rest.
    pub stops: Vec<StopRecord>,
    /// Video frames published.
    pub frames: u64,
    /// Frames not made because the previous one was still being made.
    pub frames_dropped: u64,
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

/// Logs a refusal at most once a second per reason, and counts it.
struct Refusals {
    counts: HashMap<String, u64>,
    last_logged: HashMap<String, Instant>,
}

impl Refusals {
    fn new() -> Self {
        Self {
            counts: HashMap::new(),
            last_logged: HashMap::new(),
        }
    }

    fn refuse(&mut self, reason: &str, detail: &str) {
        let count = self.counts.entry(reason.to_owned()).or_insert(0);
        *count += 1;
        let now = Instant::now();
        let due = self
            .last_logged
            .get(reason)
            .is_none_or(|t| now.duration_since(*t) >= Duration::from_secs(1));
        if due {
            eprintln!("vehicle-agent: refused ({reason}, {count} so far): {detail}");
            self.last_logged.insert(reason.to_owned(), now);
        }
    }
}

/// Why a sample of `what` (command, request) did not decode, as counted.
fn decode_reason(what: &str, e: &DecodeError) -> String {
    match e {
        DecodeError::TooLarge { .. } => format!("oversized {what}"),
        // Decoded, but a value is NaN, out of range or missing.
        DecodeError::Invalid(_) => format!("invalid {what}"),
        _ => format!("malformed {what}"),
    }
}

fn command_reason(e: &CommandError) -> &'static str {
    match e {
        CommandError::NotInControl { .. } => "not in control",
        CommandError::Predictor(_) => "no plan",
        CommandError::Rejected(r) => match r.kind() {
            crate::control::aligner::RejectionKind::Stale => "stale",
            crate::control::aligner::RejectionKind::Duplicate => "duplicate",
            crate::control::aligner::RejectionKind::OutOfOrder => "out of order",
            crate::control::aligner::RejectionKind::NoEcho => "no echo",
            crate::control::aligner::RejectionKind::FutureEcho => "future echo",
            crate::control::aligner::RejectionKind::UnknownEcho => "unknown echo",
        },
    }
}

/// Runs the agent until `stop` is set or the duration has passed.
pub fn run(options: &NodeOptions, stop: &Arc<AtomicBool>) -> Result<NodeSummary, NodeError> {
    let network = match &options.road {
        Some(path) => RoadNetwork::load(path)?,
        None => RoadNetwork::paper_test_road(),
    };
    let camera_id = Id::new("front").map_err(|e| NodeError::Camera(e.to_string()))?;
    let camera = if options.camera {
        Some(
            CameraStream::start(&network, camera_id.clone(), 2_000_000)
                .map_err(NodeError::Camera)?,
        )
    } else {
        None
    };
    // Before Zenoh's threads start: they inherit the loop's policy.
    let resolved = options.priority.resolve()?;
    if let Some(warning) = &resolved.fallback {
        eprintln!("vehicle-agent: {warning}");
    }
    let scheduling = resolved.scheduling;
    scheduling.apply();
    let mut sim = Sim::new(
        network,
        SimConfig {
            start_lane: options.start_lane,
            ..SimConfig::default()
        },
    )?;
    let params = sim.config().vehicle;
    let physics_hz = sim.config().physics_hz;
    let mut core = AgentCore::new(
        AgentConfig {
            mode: options.mode,
            ..AgentConfig::for_vehicle(options.vehicle_id.clone(), &params)
        },
        Box::new(Ctra {
            turn_rate: TurnRate::Command {
                max_steer: params.max_steer,
                wheelbase: params.wheelbase,
            },
            ..Ctra::default()
        }),
    )
    .map_err(|e| NodeError::Core(e.to_string()))?;

    let config = options.endpoints.config().map_err(zenoh_error)?;
    let session = zenoh::open(config).wait().map_err(zenoh_error)?;
    let keys = VehicleKeys::new(&options.vehicle_id);
    let commands = session
        .declare_subscriber(keys.command())
        .wait()
        .map_err(zenoh_error)?;
    let control = session
        .declare_queryable(keys.control())
        .wait()
        .map_err(zenoh_error)?;
    let publisher = |key: String, channel: Channel| {
        protocol::session::publisher(&session, key, channel).map_err(zenoh_error)
    };
    let state_pub = publisher(keys.state(), Channel::State)?;
    let guidance_pub = publisher(keys.guidance(), Channel::Guidance)?;
    let video_pub = publisher(keys.video(&camera_id), Channel::Video)?;
    let _alive = session
        .liveliness()
        .declare_token(keys.alive())
        .wait()
        .map_err(zenoh_error)?;
    eprintln!(
        "vehicle-agent {}: up, {:?}, keys {}, {scheduling:?} scheduling",
        options.vehicle_id,
        options.mode,
        keys.state()
    );

    // Created once Zenoh is up, so a failed start leaves no empty file.
    let mut recording = Recording::new("vehicle-agent", options.record.as_deref())?;
    let mut lidar = recording
        .is_on()
        .then(|| Lidar::new(LidarConfig::hdl32e(), 1));
    let mut refusals = Refusals::new();
    let mut summary = NodeSummary::default();
    let dt = Duration::from_nanos(1_000_000_000 / u64::from(physics_hz));
    let per_state = u64::from(physics_hz / STATE_HZ);
    // The vehicle's clock: nanoseconds since start, from 1 s.
    let start = Instant::now();
    let stamp = |at: Instant| {
        VehicleStamp::from_nanos(1_000_000_000 + at.duration_since(start).as_nanos() as u64)
    };
    let mut last_position = sim.snapshot().position;
    let mut last_safety = SafetyState::Idle;
    let gate_config = crate::control::gate::GateConfig::for_vehicle(&params);
    // Where and how fast the car was at the last accepted command, while a
    // stop is not yet accounted for.
    let mut last_command: Option<(nalgebra::Point2<f64>, f64)> = None;
    let mut step: u64 = 0;
    loop {
        let due = start + Duration::from_nanos(step * dt.as_nanos() as u64);
        if stop.load(Ordering::Relaxed)
            || options
                .duration
                .is_some_and(|d| due.duration_since(start) >= d)
        {
            break;
        }
        // Until the step is due, take commands as they arrive, each stamped
        // on arrival (the measured delay then holds no wait for the step).
        let mut arrived = Vec::new();
        loop {
            let wait = due.saturating_duration_since(Instant::now());
            let sample = if wait.is_zero() {
                commands.try_recv()
            } else {
                commands.recv_timeout(wait)
            };
            match sample {
                Ok(Some(sample)) => arrived.push((stamp(Instant::now()), sample)),
                _ if wait.is_zero() => break,
                _ => {}
            }
        }
        if Instant::now().duration_since(due) > dt {
            summary.late_steps += 1;
        }
        let now = stamp(Instant::now());
        let snapshot = sim.snapshot();
        let car = CarState::of(&snapshot);
        for (at, sample) in arrived {
            let bytes = sample.payload().to_bytes();
            match Command::decode(&bytes) {
                Ok(command) => {
                    recording.with(|r| r.protocol(&keys.command(), wall_nanos(), &bytes));
                    match core.on_command(&command, at, None) {
                        Ok(_) => {
                            summary.commands += 1;
                            last_command = Some((snapshot.position, snapshot.speed));
                        }
                        Err(CommandError::Predictor(e)) => {
                            summary.commands += 1;
                            last_command = Some((snapshot.position, snapshot.speed));
                            refusals.refuse("no plan", &e);
                        }
                        Err(e) => refusals.refuse(command_reason(&e), &e.to_string()),
                    }
                }
                Err(e) => refusals.refuse(&decode_reason("command", &e), &e.to_string()),
            }
        }
        if let Err(e) = core.record_state(now, &car) {
            // Only a clock that went backwards or a broken simulation.
            refusals.refuse("state history", &e.to_string());
        }
        while let Ok(Some(query)) = control.try_recv() {
            let payload = query.payload().map(|p| p.to_bytes());
            let reply = match payload.as_deref().map(ControlRequest::decode) {
                Some(Ok(request)) => {
                    if let Some(bytes) = payload.as_deref() {
                        recording.with(|r| r.protocol(&keys.control(), wall_nanos(), bytes));
                    }
                    if let (ControlAction::RequestKeyFrame { camera_id: wanted }, Some(camera)) =
                        (&request.action, &camera)
                        && *wanted == camera_id
                    {
                        camera.request_key_frame();
                    }
                    core.on_request(&request, now)
                }
                Some(Err(e)) => {
                    refusals.refuse(&decode_reason("request", &e), &e.to_string());
                    ControlReply {
                        request_id: 0,
                        status: ReplyStatus::Rejected,
                        reason: format!("malformed request: {e}"),
                        controller_id: None,
                        mode: core.mode(),
                        safety: core.safety(now),
                    }
                }
                None => {
                    refusals.refuse("malformed request", "no payload");
                    continue;
                }
            };
            match reply.encode() {
                Ok(bytes) => {
                    recording.with(|r| r.protocol(&keys.control(), wall_nanos(), &bytes));
                    if let Err(e) = query.reply(keys.control(), bytes).wait() {
                        eprintln!("vehicle-agent: could not answer a control request: {e}");
                    }
                }
                Err(e) => eprintln!("vehicle-agent: control reply does not encode: {e}"),
            }
        }

        let out = core.control(now, &car, dt.as_secs_f64());
        if out.safety != last_safety {
            eprintln!("vehicle-agent: safety {last_safety:?} -> {:?}", out.safety);
            last_safety = out.safety;
        }
        sim.step(out.controls);
        for event in sim.take_events() {
            if matches!(
                event,
                SimEvent::Collision { .. } | SimEvent::LeftRoad { .. }
            ) {
                eprintln!("vehicle-agent: {event:?}");
            }
        }
        let after = sim.snapshot();
        summary.distance += (after.position - last_position).norm();
        last_position = after.position;
        let stopping = matches!(out.safety, SafetyState::MinimalRiskStop | SafetyState::Idle);
        if stopping
            && after.speed.abs() < 0.1
            && let Some((from, speed)) = last_command.take()
        {
            let stop = StopRecord {
                speed,
                distance: (after.position - from).norm(),
                bound: gate_config.stop_distance(speed),
            };
            eprintln!(
                "vehicle-agent: at rest {:.1} m after the last command at {:.1} m/s (bound {:.1} m)",
                stop.distance, stop.speed, stop.bound
            );
            summary.stops.push(stop);
        }

        if step.is_multiple_of(per_state) {
            let state = core.vehicle_state(now, &car);
            let wall = wall_nanos();
            match state.encode() {
                Ok(bytes) => {
                    recording.with(|r| {
                        r.protocol(&keys.state(), wall, &bytes)?;
                        r.foxglove(
                            "/tf",
                            wall,
                            &views::transform(wall, &state.world_from_vehicle),
                        )
                    });
                    if state_pub.put(bytes).wait().is_ok() {
                        summary.states += 1;
                    }
                }
                Err(e) => eprintln!("vehicle-agent: state does not encode: {e}"),
            }
            if let Some(guidance) = core.guidance() {
                match guidance.encode() {
                    Ok(bytes) => {
                        let anchor = core.state_at(guidance.anchor);
                        recording.with(|r| {
                            r.protocol(&keys.guidance(), wall, &bytes)?;
                            match anchor {
                                Some(a) => r.foxglove(
                                    "/guidance",
                                    wall,
                                    &views::guidance(
                                        wall,
                                        &protocol::Pose2 {
                                            x: a.x,
                                            y: a.y,
                                            yaw: a.yaw,
                                        },
                                        &guidance,
                                    ),
                                ),
                                None => Ok(()),
                            }
                        });
                        let _ = guidance_pub.put(bytes).wait();
                    }
                    Err(e) => eprintln!("vehicle-agent: guidance does not encode: {e}"),
                }
            }
            if let Some(camera) = &camera
                && !camera.capture(now, snapshot.world_from_vehicle)
            {
                summary.frames_dropped += 1;
            }
            if let Some(lidar) = lidar.as_mut() {
                let points: Vec<[f32; 4]> = lidar
                    .scan(&sim)
                    .iter()
                    .map(|p| {
                        let v = p.point_in_vehicle;
                        [v.x, v.y, v.z, p.intensity]
                    })
                    .collect();
                recording.with(|r| r.foxglove("/lidar", wall, &views::point_cloud(wall, &points)));
            }
        }
        while let Some(frame) = camera.as_ref().and_then(CameraStream::try_frame) {
            match frame.map(|f| (f.encode(), f)) {
                Ok((Ok(bytes), frame)) => {
                    let wall = wall_nanos();
                    recording.with(|r| {
                        r.protocol(&keys.video(&camera_id), wall, &bytes)?;
                        r.foxglove("/camera", wall, &views::video(wall, &frame))
                    });
                    if video_pub.put(bytes).wait().is_ok() {
                        summary.frames += 1;
                    }
                }
                Ok((Err(e), _)) => eprintln!("vehicle-agent: video frame does not encode: {e}"),
                Err(e) => refusals.refuse("camera", &e),
            }
        }
        step += 1;
    }
    summary.seconds = start.elapsed().as_secs_f64();
    summary.refused = refusals.counts;
    summary.recording = recording.finish();
    let _ = session.close().wait();
    Ok(summary)
}
