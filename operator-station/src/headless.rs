//! `operator-station --headless`: a session with the simulated operator and
//! no window. The station claims control of the vehicle, sets the framework,
//! then answers each new state at once (at least every 50 ms) with the
//! operator's command, echoing the state's stamp (or, with
//! [`EchoSource::Video`], each new frame shown, echoing its capture stamp).
//! The video is decoded on its own thread ([`crate::video`]). A status line each second; the laps' metrics
//! at the end, from the states the vehicle published.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use protocol::keys::{Channel, VehicleKeys};
use protocol::session::Endpoints;
use protocol::{
    ControlAction, ControlMode, ControlReply, Guidance, Id, Message, ReplyStatus, SafetyState,
    StationStamp, VehicleState,
};
use recording::{RecordError, Recording, RecordingSummary, views, wall_nanos};
use road::{Centerline, RoadError, RoadNetwork};
use zenoh::Wait as _;

use crate::metrics::{LapMetrics, LapRecorder, Sample};
use crate::operator::{Participant, SimulatedOperator};
use crate::station::{EchoSource, StationCore};
use crate::video::{Received, VideoCounts, VideoEvent, VideoThread};

/// Commands per second.
pub const COMMAND_HZ: u32 = 20;
/// How long the station waits for the vehicle to answer a control request.
const REPLY_TIMEOUT: Duration = Duration::from_secs(2);
/// States whose poses are kept for drawing guidance (2.5 s at 20 Hz, more
/// than the largest loop delay accepted).
const ANCHORS_KEPT: usize = 50;
/// How long the station tries to reach the vehicle before giving up.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);

/// How the session runs.
#[derive(Debug, Clone)]
pub struct HeadlessOptions {
    /// The road the vehicle drives (None: the paper's test road).
    pub road: Option<PathBuf>,
    /// The forward lane the operator keeps to.
    pub lane: u32,
    /// The vehicle to drive.
    pub vehicle_id: Id,
    /// This station.
    pub station_id: Id,
    /// Zenoh endpoints.
    pub endpoints: Endpoints,
    /// Who drives.
    pub participant: Participant,
    /// DC or PTGC.
    pub mode: ControlMode,
    /// Laps to drive.
    pub laps: u32,
    /// Give up after this long.
    pub time_limit: Duration,
    /// Seeds the operator's motor noise.
    pub seed: u64,
    /// Print a status line each second.
    pub status: bool,
    /// Record the session to this MCAP file.
    pub record: Option<PathBuf>,
    /// Scheduling of the command path and Zenoh's threads (the video
    /// decoding stays time-shared, so it yields to them).
    pub priority: realtime::Priority,
    /// What the commands echo: the state the simulated operator drives by,
    /// or the frame on the screen (the vehicle then measures the video
    /// path's loop delay).
    pub echo: EchoSource,
}

/// Why a session failed.
#[derive(Debug, thiserror::Error)]
pub enum StationError {
    /// The road file.
    #[error(transparent)]
    Road(#[from] RoadError),
    /// Zenoh could not be configured or opened.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The recording could not be created.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The video decoder could not start.
    #[error("H.264 decoder: {0}")]
    Decoder(String),
    /// Real-time scheduling was required and is not permitted.
    #[error(transparent)]
    Priority(#[from] realtime::Refused),
    /// The vehicle did not answer or refused control.
    #[error("control of {vehicle}: {reason}")]
    Control {
        /// The vehicle.
        vehicle: Id,
        /// What happened.
        reason: String,
    },
}

fn zenoh_error(e: impl std::fmt::Display) -> StationError {
    StationError::Zenoh(e.to_string())
}

/// What a session gave.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSummary {
    /// The laps completed, in order.
    pub laps: Vec<LapMetrics>,
    /// The lap in progress when the session ended, if any was started.
    pub unfinished: Option<LapMetrics>,
    /// The loop delays the vehicle reported, ms, one per state shown.
    pub delays_ms: Vec<f64>,
    /// States shown, and older ones dropped.
    pub states_shown: u64,
    /// States dropped because a newer one had been shown.
    pub states_stale: u64,
    /// Samples that did not decode.
    pub malformed: u64,
    /// Guidance messages received.
    pub guidance: u64,
    /// Video frames decoded and shown.
    pub frames_shown: u64,
    /// Video frames decoded but not shown, as a newer one had arrived with
    /// them (never shown late).
    pub frames_superseded: u64,
    /// Video frames not newer than the one shown (dropped).
    pub frames_stale: u64,
    /// Video frames that did not decode.
    pub frames_bad: u64,
    /// Commands sent.
    pub commands: u64,
    /// Times control was lost and claimed back.
    pub reclaims: u64,
    /// Every safety state the vehicle reported, in order of appearance.
    pub safety: Vec<SafetyState>,
    /// Seconds the session ran.
    pub seconds: f64,
    /// The recording, when one was made and finished.
    pub recording: Option<RecordingSummary>,
}

/// The road's first reference line, the lane offset and the carriageway's
/// edges, for the operator and the metrics.
fn geometry(options: &HeadlessOptions) -> Result<(Centerline, f64, f64, f64), StationError> {
    let network = match &options.road {
        Some(path) => RoadNetwork::load(path)?,
        None => RoadNetwork::paper_test_road(),
    };
    let road = &network.roads[0];
    let cross = road.cross_section;
    if options.lane >= cross.lanes_forward {
        return Err(StationError::Road(RoadError::Invalid {
            field: "--lane".to_owned(),
            reason: format!(
                "is {}; allowed: 0 ..= {} (the road has {} forward lanes)",
                options.lane,
                cross.lanes_forward.saturating_sub(1),
                cross.lanes_forward
            ),
        }));
    }
    Ok((
        Centerline::new(road),
        cross.forward_lane_center(options.lane),
        cross.right_edge(),
        cross.left_edge(),
    ))
}

/// Sends `action` to the vehicle's control queryable and waits for the
/// reply.
fn request(
    session: &zenoh::Session,
    keys: &VehicleKeys,
    station: &mut StationCore,
    recording: &mut Recording,
    action: ControlAction,
) -> Result<ControlReply, String> {
    let request = station.request(action);
    let bytes = request.encode().map_err(|e| e.to_string())?;
    recording.with(|r| r.protocol(&keys.control(), wall_nanos(), &bytes));
    let replies = session
        .get(keys.control())
        .payload(bytes)
        .timeout(REPLY_TIMEOUT)
        .wait()
        .map_err(|e| e.to_string())?;
    while let Ok(reply) = replies.recv() {
        match reply.result() {
            Ok(sample) => match ControlReply::decode(&sample.payload().to_bytes()) {
                Ok(reply) if reply.request_id == request.request_id => {
                    let bytes = sample.payload().to_bytes();
                    recording.with(|r| r.protocol(&keys.control(), wall_nanos(), &bytes));
                    return Ok(reply);
                }
                Ok(_) => {}
                Err(e) => return Err(format!("malformed reply: {e}")),
            },
            Err(e) => return Err(format!("error reply: {e:?}")),
        }
    }
    Err("no reply".to_owned())
}

/// What the command loop is woken by.
enum Inbound {
    /// A state sample.
    State(Vec<u8>),
    /// Something from the video thread.
    Video(VideoEvent),
}

/// Asks the vehicle for the key frames the video thread wants, without
/// waiting for the replies: driving must not pause for them.
fn ask_for_key_frames(
    session: &zenoh::Session,
    keys: &VehicleKeys,
    station: &mut StationCore,
    recording: &mut Recording,
    wanted: &std::sync::mpsc::Receiver<Id>,
) {
    for camera_id in wanted.try_iter() {
        let action = ControlAction::RequestKeyFrame { camera_id };
        let sent = station.request(action).encode().map(|bytes| {
            recording.with(|r| r.protocol(&keys.control(), wall_nanos(), &bytes));
            session
                .get(keys.control())
                .payload(bytes)
                .timeout(REPLY_TIMEOUT)
                .callback(|_reply| {})
                .wait()
        });
        if !matches!(sent, Ok(Ok(()))) {
            eprintln!("operator-station: key frame request not sent");
        }
    }
}

/// Records a video sample as received and as Foxglove's `/camera`.
fn record_video(recording: &mut Recording, r: &Received) {
    recording.with(|rec| {
        rec.protocol(&r.key, r.wall, &r.bytes)?;
        rec.foxglove("/camera", r.wall, &views::video(r.wall, &r.frame))
    });
}

/// Runs a headless session until its laps are done, the time limit passes
/// or `stop` is set.
pub fn run(
    options: &HeadlessOptions,
    stop: &Arc<AtomicBool>,
) -> Result<SessionSummary, StationError> {
    let (line, lane_offset, right_edge, left_edge) = geometry(options)?;
    // States and what the video thread tells, in one inbox: whichever comes
    // first is answered first.
    let (inbox_tx, inbox) = std::sync::mpsc::channel::<Inbound>();
    let (sample_tx, samples) = std::sync::mpsc::channel();
    // Key-frame requests on their own, so they go out while control is
    // still being claimed (a station joins a running stream).
    let (key_tx, key_frames) = std::sync::mpsc::channel();
    let to_inbox = inbox_tx.clone();
    let video_thread = VideoThread::spawn(
        samples,
        move |event| {
            let _ = to_inbox.send(Inbound::Video(event));
        },
        move |camera| {
            let _ = key_tx.send(camera);
        },
        options.record.is_some(),
    )
    .map_err(StationError::Decoder)?;
    // Before Zenoh's threads start: they inherit the policy.
    let resolved = options.priority.resolve()?;
    if let Some(warning) = &resolved.fallback {
        eprintln!("operator-station: {warning}");
    }
    resolved.scheduling.apply();
    let config = options.endpoints.config().map_err(zenoh_error)?;
    let session = zenoh::open(config).wait().map_err(zenoh_error)?;
    let keys = VehicleKeys::new(&options.vehicle_id);
    let states = session
        .declare_subscriber(keys.state())
        .callback(move |sample| {
            let _ = inbox_tx.send(Inbound::State(sample.payload().to_bytes().into_owned()));
        })
        .wait()
        .map_err(zenoh_error)?;
    let guidance = session
        .declare_subscriber(keys.guidance())
        .wait()
        .map_err(zenoh_error)?;
    let video = session
        .declare_subscriber(keys.all_video())
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes().into_owned();
            let _ = sample_tx.send((sample.key_expr().to_string(), bytes));
        })
        .wait()
        .map_err(zenoh_error)?;
    let commands = protocol::session::publisher(&session, keys.command(), Channel::Command)
        .map_err(zenoh_error)?;
    let mut station = StationCore::new(options.station_id.clone(), options.vehicle_id.clone())
        .echoing(options.echo);
    let control_error = |reason: String| StationError::Control {
        vehicle: options.vehicle_id.clone(),
        reason,
    };

    let mut recording = Recording::new("operator-station", options.record.as_deref())?;
    // Claim control (the vehicle may not be up yet), then set the mode.
    let start = Instant::now();
    loop {
        if stop.load(Ordering::Relaxed) {
            return Err(control_error("stopped before the vehicle answered".into()));
        }
        ask_for_key_frames(&session, &keys, &mut station, &mut recording, &key_frames);
        match request(
            &session,
            &keys,
            &mut station,
            &mut recording,
            ControlAction::Claim,
        ) {
            Ok(reply) if reply.status == ReplyStatus::Accepted => break,
            Ok(reply) => return Err(control_error(format!("claim refused: {}", reply.reason))),
            Err(e) if start.elapsed() > CONNECT_TIMEOUT => {
                return Err(control_error(format!(
                    "no answer within {CONNECT_TIMEOUT:?} ({e}); is vehicle-agent running and reachable at {:?}?",
                    options.endpoints.connect
                )));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(200)),
        }
    }
    ask_for_key_frames(&session, &keys, &mut station, &mut recording, &key_frames);
    let reply = request(
        &session,
        &keys,
        &mut station,
        &mut recording,
        ControlAction::SetMode(options.mode),
    )
    .map_err(control_error)?;
    if reply.status != ReplyStatus::Accepted {
        return Err(control_error(format!("mode refused: {}", reply.reason)));
    }

    let mut operator = SimulatedOperator::new(
        options.participant.clone(),
        line.clone(),
        lane_offset,
        // The simulated car's full lock; the station learns the car's real
        // steering only as an angle.
        35f64.to_radians(),
        options.seed,
    );
    let mut recorder = LapRecorder::new(line.clone(), lane_offset);
    let mut summary = SessionSummary {
        laps: Vec::new(),
        unfinished: None,
        delays_ms: Vec::new(),
        states_shown: 0,
        states_stale: 0,
        malformed: 0,
        guidance: 0,
        frames_shown: 0,
        frames_superseded: 0,
        frames_stale: 0,
        frames_bad: 0,
        commands: 0,
        reclaims: 0,
        safety: Vec::new(),
        seconds: 0.0,
        recording: None,
    };
    // Recent states' poses, to draw guidance from its anchor.
    let mut anchors: std::collections::VecDeque<(protocol::VehicleStamp, protocol::Pose2)> =
        std::collections::VecDeque::new();
    let epoch = Instant::now();
    let period = Duration::from_secs(1) / COMMAND_HZ;
    let mut next_command = Instant::now();
    let mut last_status = Instant::now();
    let mut shown_since_status = 0u64;
    let mut frames_at_status = 0u64;
    let mut last_claim = Instant::now();
    while !stop.load(Ordering::Relaxed)
        && summary.laps.len() < options.laps as usize
        && epoch.elapsed() < options.time_limit
    {
        // What the commands echo (a state, or a frame) is answered at once
        // when new (no hold adds to the loop delay); without one, a command
        // still goes out every 50 ms.
        let wait = next_command.saturating_duration_since(Instant::now());
        let first = if wait.is_zero() {
            inbox.try_recv().ok()
        } else {
            inbox.recv_timeout(wait).ok()
        };
        let received: Vec<Inbound> = first.into_iter().chain(inbox.try_iter()).collect();
        let now = StationStamp::from_nanos(epoch.elapsed().as_nanos() as u64);
        let mut fresh = false;
        let mut video_events = Vec::new();
        for item in received {
            let bytes = match item {
                Inbound::State(bytes) => bytes,
                Inbound::Video(event) => {
                    video_events.push(event);
                    continue;
                }
            };
            match VehicleState::decode(&bytes) {
                Ok(state) => {
                    let wall = wall_nanos();
                    recording.with(|r| {
                        r.protocol(&keys.state(), wall, &bytes)?;
                        r.foxglove(
                            "/tf",
                            wall,
                            &views::transform(wall, &state.world_from_vehicle),
                        )
                    });
                    anchors.push_back((state.stamp, state.world_from_vehicle));
                    if anchors.len() > ANCHORS_KEPT {
                        anchors.pop_front();
                    }
                    let sample = Sample {
                        time: state.stamp.as_nanos() as f64 * 1e-9,
                        position: nalgebra::Point2::new(
                            state.world_from_vehicle.x,
                            state.world_from_vehicle.y,
                        ),
                        steer: state.steering_angle,
                        on_road: {
                            let offset = line
                                .project(&nalgebra::Point2::new(
                                    state.world_from_vehicle.x,
                                    state.world_from_vehicle.y,
                                ))
                                .offset;
                            (right_edge..=left_edge).contains(&offset)
                        },
                        // The state carries no roll: rollovers are not seen here.
                        tilt: 0.0,
                    };
                    let delay = state.measured_delay;
                    let safety = state.safety;
                    if station.on_state(state, now) {
                        fresh |= station.echo_source() == EchoSource::State;
                        shown_since_status += 1;
                        if let Some(d) = delay {
                            summary.delays_ms.push(d.as_secs_f64() * 1e3);
                        }
                        if summary.safety.last() != Some(&safety) {
                            summary.safety.push(safety);
                        }
                        recorder.add(&sample);
                        if recorder.is_complete() {
                            summary.laps.push(recorder.metrics());
                            recorder = LapRecorder::new(line.clone(), lane_offset);
                        }
                    }
                }
                Err(e) => {
                    summary.malformed += 1;
                    eprintln!("operator-station: refused a state: {e}");
                }
            }
        }
        for event in video_events {
            match event {
                VideoEvent::Received(r) => record_video(&mut recording, &r),
                VideoEvent::Shown(capture) => {
                    fresh |= station.on_frame(capture, now)
                        && station.echo_source() == EchoSource::Video;
                }
            }
        }
        ask_for_key_frames(&session, &keys, &mut station, &mut recording, &key_frames);
        if !fresh && Instant::now() < next_command {
            continue;
        }
        next_command = Instant::now() + period;
        while let Ok(Some(sample)) = guidance.try_recv() {
            let bytes = sample.payload().to_bytes();
            match Guidance::decode(&bytes) {
                Ok(g) => {
                    summary.guidance += 1;
                    let wall = wall_nanos();
                    let anchor = anchors
                        .iter()
                        .find(|(stamp, _)| *stamp == g.anchor)
                        .map(|(_, p)| *p);
                    recording.with(|r| {
                        r.protocol(&keys.guidance(), wall, &bytes)?;
                        match &anchor {
                            Some(pose) => {
                                r.foxglove("/guidance", wall, &views::guidance(wall, pose, &g))
                            }
                            None => Ok(()),
                        }
                    });
                }
                Err(e) => {
                    summary.malformed += 1;
                    eprintln!("operator-station: refused guidance: {e}");
                }
            }
        }
        // Control lost (the lease lapsed while the link was down): claim it
        // back, at most once a second.
        let lost = station
            .shown()
            .is_some_and(|s| s.controller_id.as_ref() != Some(&options.station_id));
        if lost && last_claim.elapsed() >= Duration::from_secs(1) {
            last_claim = Instant::now();
            match request(
                &session,
                &keys,
                &mut station,
                &mut recording,
                ControlAction::Claim,
            ) {
                Ok(reply) if reply.status == ReplyStatus::Accepted => {
                    summary.reclaims += 1;
                    eprintln!("operator-station: control claimed back");
                    let _ = request(
                        &session,
                        &keys,
                        &mut station,
                        &mut recording,
                        ControlAction::SetMode(options.mode),
                    );
                }
                Ok(reply) => eprintln!("operator-station: claim refused: {}", reply.reason),
                Err(e) => eprintln!("operator-station: claim not answered: {e}"),
            }
        }
        let view = station.view();
        let input = operator.step(now.as_nanos() as f64 * 1e-9, view.as_ref());
        if view.is_some() {
            let command = station.command(&input, now, false, true);
            match command.encode() {
                Ok(bytes) => {
                    recording.with(|r| r.protocol(&keys.command(), wall_nanos(), &bytes));
                    if commands.put(bytes).wait().is_ok() {
                        summary.commands += 1;
                    }
                }
                Err(e) => eprintln!("operator-station: command does not encode: {e}"),
            }
        }
        if options.status && last_status.elapsed() >= Duration::from_secs(1) {
            let rate = shown_since_status as f64 / last_status.elapsed().as_secs_f64();
            let frames = VideoCounts::get(&video_thread.counts.shown);
            let fps = (frames - frames_at_status) as f64 / last_status.elapsed().as_secs_f64();
            if let Some(s) = station.shown() {
                eprintln!(
                    "t {:5.0} s | delay {} | {rate:4.1} states/s | video {fps:4.1} fps | {:5.1} km/h | {:?} | {:?} | lap {} {:3.0} %",
                    epoch.elapsed().as_secs_f64(),
                    s.measured_delay.map_or("–".to_owned(), |d| format!(
                        "{:.0} ms",
                        d.as_secs_f64() * 1e3
                    )),
                    s.speed * 3.6,
                    s.mode,
                    s.safety,
                    summary.laps.len() + 1,
                    100.0 * recorder.metrics().lap_fraction,
                );
            } else {
                eprintln!("t {:5.0} s | no state yet", epoch.elapsed().as_secs_f64());
            }
            last_status = Instant::now();
            shown_since_status = 0;
            frames_at_status = frames;
        }
    }
    // Hand control back; the vehicle stops on its own if this is lost.
    if let Err(e) = request(
        &session,
        &keys,
        &mut station,
        &mut recording,
        ControlAction::Release,
    ) {
        eprintln!("operator-station: release not confirmed: {e}");
    }
    // The video thread ends once the subscriber (its samples' sender) is gone.
    if let Err(e) = video.undeclare().wait() {
        eprintln!("operator-station: video subscriber: {e}");
    }
    let counts = video_thread.join();
    if let Err(e) = states.undeclare().wait() {
        eprintln!("operator-station: state subscriber: {e}");
    }
    for item in inbox.try_iter() {
        if let Inbound::Video(VideoEvent::Received(r)) = item {
            record_video(&mut recording, &r);
        }
    }
    summary.frames_shown = VideoCounts::get(&counts.shown);
    summary.frames_superseded = VideoCounts::get(&counts.superseded);
    summary.frames_stale = VideoCounts::get(&counts.stale);
    summary.frames_bad = VideoCounts::get(&counts.bad);
    summary.malformed += VideoCounts::get(&counts.malformed);
    let received = station.received();
    summary.states_shown = received.shown;
    summary.states_stale = received.stale;
    let progress = recorder.metrics();
    if progress.lap_fraction > 0.0 && summary.laps.len() < options.laps as usize {
        summary.unfinished = Some(progress);
    }
    summary.seconds = epoch.elapsed().as_secs_f64();
    summary.recording = recording.finish();
    let _ = session.close().wait();
    Ok(summary)
}
