//! A station's session over Zenoh, driven by the simulated operator
//! (`operator-station --headless`) or by a person at the window
//! ([`person`]). The station answers each new state at once (at least every
//! 50 ms) with the driver's command, echoing the state's stamp (or, with
//! [`EchoSource::Video`], each new frame shown, echoing its capture stamp).
//! The video is decoded on its own thread ([`crate::video`]). Headless, the
//! station claims control and sets the framework before driving, prints a
//! status line each second, and the laps' metrics at the end, from the
//! states the vehicle published; with a person, control is claimed and
//! released from the window, whose requests never hold up a command. A run
//! of a study (`run_start`) claims control itself, puts the car back at
//! the start and waits for the participant before its lap counts.
//!
//! A session is a list of named steps (`Session::turn`): wait for the
//! inbox, take the states, the video's events and control replies, then —
//! for something new on the screen, or every 50 ms — take the guidance,
//! claim control back if it lapsed (the control client, or the person's
//! requests), send the driver's command and print the status or fill the
//! window's screen.

mod control;
pub(crate) mod geometry;
mod links;
pub mod person;
mod recorded;
mod run_start;

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use protocol::refusals::{Refusals, decode_reason};
use protocol::session::{Endpoints, SessionError};
use protocol::{
    ControlMode, ControlReply, Guidance, Id, Message, Pose2, SafetyState, StationStamp,
    VehicleStamp, VehicleState, VideoRate,
};
use recording::live::{LiveError, LiveServer};
use recording::{RecordError, Recording, RecordingSummary};
use station_core::cohort::Participant;
use station_core::metrics::{LapMetrics, LapRecorder};
use station_core::operator::{KnownCar, SimulatedOperator};
use station_core::station::{Buttons, EchoSource, StateOutcome, StationCore};

use crate::input::replay::ReplayError;
use crate::lock;
use crate::video::{Arrivals, Received, VideoCounts, VideoError, VideoEvent, VideoThread};
use control::ControlClient;
pub use control::RequestError;
use geometry::RoadGeometry;
use links::{Inbound, Links};
use person::{HISTORY_SECONDS, HistoryPoint, Person, PersonOptions, WindowLink};
pub use run_start::RunStart;

/// Commands per second.
pub const COMMAND_HZ: u32 = 20;
/// States whose poses are kept for drawing guidance (2.5 s at 20 Hz, more
/// than the largest loop delay accepted).
const ANCHORS_KEPT: usize = 50;
/// Without a state for this long the link counts as lost, and the status
/// says so (checked at least every command period, so within 250 ms).
pub const LINK_LOST_AFTER: Duration = Duration::from_millis(200);
/// The simulated car's full lock, rad: the station learns the car's real
/// steering only as an angle.
const MAX_STEER: f64 = 35.0 * std::f64::consts::PI / 180.0;
/// The simulated car's wheelbase, m, as the operator learned it.
const WHEELBASE: f64 = 2.9;

/// Who drives.
#[derive(Debug, Clone)]
#[allow(
    clippy::large_enum_variant,
    reason = "one per session's options, never many of them"
)]
pub enum Driver {
    /// The simulated operator, headless or shown at a window (standing
    /// in for a person in a study).
    Simulated {
        /// Who (a participant of a cohort).
        participant: Participant,
        /// Seeds the operator's motor noise.
        seed: u64,
        /// The window it is shown at, if any.
        window: Option<WindowLink>,
    },
    /// A person at the window.
    Person(Box<PersonOptions>),
}

impl Driver {
    /// The window the driver is at, if any.
    pub fn window(&self) -> Option<&WindowLink> {
        match self {
            Self::Person(person) => Some(&person.window),
            Self::Simulated { window, .. } => window.as_ref(),
        }
    }
}

/// How the session runs.
#[derive(Debug, Clone)]
pub struct SessionOptions {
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
    pub driver: Driver,
    /// DC or PTGC.
    pub mode: ControlMode,
    /// Laps to drive (None: until stopped).
    pub laps: Option<u32>,
    /// Give up after this long.
    pub time_limit: Duration,
    /// Print a status line each second.
    pub status: bool,
    /// Record the session to this MCAP file.
    pub record: Option<PathBuf>,
    /// Serve the session live to Foxglove here.
    pub foxglove: Option<SocketAddr>,
    /// Scheduling of the command path and Zenoh's threads (the video
    /// decoding stays time-shared, so it yields to them).
    pub priority: realtime::Priority,
    /// What the commands echo: the state the simulated operator drives by,
    /// or the frame on the screen (the vehicle then measures the video
    /// path's loop delay).
    pub echo: EchoSource,
    /// A run of a study: control claimed by the session, the car put back
    /// at the start and the run started before the lap counts; the time
    /// limit then counts from the start of the lap.
    pub run_start: Option<RunStart>,
}

/// Why a session failed.
#[derive(Debug, thiserror::Error)]
pub enum StationError {
    /// The road file.
    #[error(transparent)]
    Road(#[from] road::RoadError),
    /// The Zenoh configuration is not usable.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// Zenoh could not be opened or refused a declaration.
    #[error("zenoh: {0}")]
    Zenoh(zenoh::Error),
    /// The recording could not be created.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The video decoder could not start.
    #[error(transparent)]
    Video(#[from] VideoError),
    /// Real-time scheduling was required and is not permitted.
    #[error(transparent)]
    Priority(#[from] realtime::Refused),
    /// The input events to replay or record.
    #[error(transparent)]
    Input(#[from] ReplayError),
    /// The vehicle did not answer or refused control.
    #[error("control of {vehicle}: {reason}")]
    Control {
        /// The vehicle.
        vehicle: Id,
        /// What happened.
        reason: String,
    },
    /// The live view could not start.
    #[error(transparent)]
    Live(#[from] LiveError),
}

impl From<zenoh::Error> for StationError {
    fn from(e: zenoh::Error) -> Self {
        Self::Zenoh(e)
    }
}

/// What a session gave.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SessionSummary {
    /// The laps completed, in order.
    pub laps: Vec<LapMetrics>,
    /// The lap in progress when the session ended, if any was started.
    pub unfinished: Option<LapMetrics>,
    /// The loop delays the vehicle reported, ms, one per state shown (in a
    /// study's run, from the start of its lap).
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
    /// Video frames never received whole (gaps in the sequence numbers).
    pub frames_lost: u64,
    /// Video payload bytes received in whole frames.
    pub video_bytes: u64,
    /// Reports of the video's part arrivals sent to the vehicle.
    pub video_reports: u64,
    /// What the vehicle's congestion control last said of the video.
    pub video_rate: Option<VideoRate>,
    /// Commands sent.
    pub commands: u64,
    /// Times control was lost and claimed back.
    pub reclaims: u64,
    /// Times no state came for [`LINK_LOST_AFTER`] (the link was lost).
    pub link_losses: u64,
    /// Times the vehicle's software started anew (a new boot id).
    pub restarts: u64,
    /// Laps in progress when the vehicle restarted: dropped, never stitched
    /// to what came after.
    pub laps_cut: u64,
    /// After each restart, how long from the new vehicle's first state until
    /// this station drove it again (in control, nominal), ms.
    pub resumed_after_restart_ms: Vec<f64>,
    /// This station's commands and requests that the vehicle refused while
    /// it held the lease, as the vehicle reported them.
    pub refused_by_vehicle: u64,
    /// Every safety state the vehicle reported, in order of appearance.
    pub safety: Vec<SafetyState>,
    /// A person drove: from each input change to the first command on the
    /// wire after it, ms (the most recent).
    pub input_to_command_ms: Vec<f64>,
    /// Seconds the session ran.
    pub seconds: f64,
    /// The recording, when one was made and finished.
    pub recording: Option<RecordingSummary>,
}

/// Runs a session until its laps are done, the time limit passes or `stop`
/// is set. The simulated operator's session, and a study's run whoever
/// drives, claim control first (an error if the vehicle refuses or does not
/// answer); a person outside a study claims it from the window. A study's
/// run is prepared ([`RunStart`]) before its lap counts.
pub fn run(options: &SessionOptions, stop: &AtomicBool) -> Result<SessionSummary, StationError> {
    let mut session = Session::start(options)?;
    if matches!(session.driver, Driving::Simulated(_)) || options.run_start.is_some() {
        session.control.claim(
            &mut session.station,
            &mut session.recording,
            stop,
            &options.endpoints.connect,
        )?;
    }
    session.begin_driving();
    if let Some(start) = &options.run_start
        && let Err(e) = session.prepare(start, stop)
    {
        // What was recorded so far is kept.
        session.finish();
        return Err(e);
    }
    while !stop.load(Ordering::Relaxed)
        && options
            .laps
            .is_none_or(|laps| session.summary.laps.len() < laps as usize)
        && session.lap_started.elapsed() < options.time_limit
    {
        session.turn();
    }
    Ok(session.finish())
}

/// Who drives, as the session runs.
#[derive(Debug)]
enum Driving {
    Simulated(Box<SimulatedOperator>),
    Person(Box<Person>),
}

/// A session in progress.
struct Session<'a> {
    options: &'a SessionOptions,
    road: RoadGeometry,
    links: Links,
    control: ControlClient,
    station: StationCore,
    driver: Driving,
    lap: LapRecorder,
    recording: Recording,
    /// The live view, where one was asked for (it shows what `recording`
    /// logs).
    live: Option<LiveServer>,
    /// States and what the video thread tells, in one inbox: whichever
    /// comes first is answered first.
    inbox: Receiver<Inbound>,
    video: VideoThread,
    refusals: Refusals,
    summary: SessionSummary,
    /// Recent states' poses, to draw guidance from its anchor.
    anchors: VecDeque<(VehicleStamp, Pose2)>,
    /// The newest guidance and its anchor's pose, for the window.
    guidance: Option<(Guidance, Option<Pose2>)>,
    /// The newest state's sequence number, to count states lost.
    last_state_seq: Option<u64>,
    states_lost: u64,
    /// Delay and speed, for the window's plot.
    history: VecDeque<HistoryPoint>,
    /// The window the session fills, if any.
    window: Option<WindowLink>,
    /// A study's run is being prepared: the commands brake and the states
    /// do not count for the lap.
    holding: bool,
    /// States in a row that showed the car back at the start, at rest.
    settled: u32,
    /// The station's clock starts here.
    epoch: Instant,
    /// The lap (the run) began here.
    lap_started: Instant,
    next_command: Instant,
    status: StatusLine,
    link: LinkWatch,
}

/// When the last state came, whether the link is counted as lost, and what
/// of the vehicle's own reports the station has seen.
#[derive(Debug, Default)]
struct LinkWatch {
    last_state: Option<Instant>,
    lost: bool,
    /// When the vehicle was seen to restart, until this station drives again.
    restarted_at: Option<Instant>,
    /// The holder refusals the vehicle last reported for this station.
    refusals_seen: u64,
}

impl<'a> Session<'a> {
    /// Starts the video thread, takes the scheduling policy (before Zenoh's
    /// threads start: they inherit it), opens Zenoh, creates the recording.
    fn start(options: &'a SessionOptions) -> Result<Self, StationError> {
        let road = RoadGeometry::load(options.road.as_deref(), options.lane)?;
        let window = options.driver.window().cloned();
        let (inbox_tx, inbox) = mpsc::channel::<Inbound>();
        let (sample_tx, samples) = mpsc::channel();
        // Key-frame requests on their own, so they go out while control is
        // still being claimed (a station joins a running stream).
        let (key_tx, key_frames) = mpsc::channel();
        let to_inbox = inbox_tx.clone();
        let video = VideoThread::spawn(
            samples,
            move |event| {
                let _ = to_inbox.send(Inbound::Video(event));
            },
            move |camera| {
                let _ = key_tx.send(camera);
            },
            // The parts for the recording or the live view.
            options.record.is_some() || options.foxglove.is_some(),
            window.as_ref().map(|w| w.pictures.clone()),
        )?;
        // Before the real-time policy is taken: its threads must not inherit it.
        let live = options
            .foxglove
            .map(|addr| LiveServer::serve(addr, &format!("station {}", options.station_id)))
            .transpose()?;
        let resolved = options.priority.resolve()?;
        if let Some(warning) = &resolved.fallback {
            tracing::warn!("{warning}");
        }
        resolved.scheduling.apply();
        let replies = inbox_tx.clone();
        let links = Links::open(&options.endpoints, &options.vehicle_id, inbox_tx, sample_tx)?;
        let station = StationCore::new(options.station_id.clone(), options.vehicle_id.clone())
            .echoing(options.echo);
        let control = ControlClient::new(
            links.session(),
            links.keys.control(),
            &station,
            options.mode,
            key_frames,
            replies,
        )
        .waiting_for_lapse(if options.run_start.is_some() {
            run_start::LAPSE_WAIT
        } else {
            Duration::ZERO
        });
        let driver = match &options.driver {
            Driver::Simulated {
                participant, seed, ..
            } => Driving::Simulated(Box::new(simulated_operator(&road, participant, *seed))),
            Driver::Person(person) => Driving::Person(Box::new(Person::new(person, options.mode)?)),
        };
        if let Some(window) = &window {
            lock(&window.screen).video = Some(video.counts.clone());
        }
        Ok(Self {
            driver,
            lap: LapRecorder::new(road.line.clone(), road.lane_offset),
            recording: recorded::open(options, live.as_ref())?,
            live,
            options,
            road,
            links,
            control,
            station,
            inbox,
            video,
            refusals: Refusals::default(),
            summary: SessionSummary::default(),
            anchors: VecDeque::new(),
            guidance: None,
            last_state_seq: None,
            states_lost: 0,
            history: VecDeque::new(),
            window,
            holding: false,
            settled: 0,
            epoch: Instant::now(),
            lap_started: Instant::now(),
            next_command: Instant::now(),
            status: StatusLine::new(),
            link: LinkWatch::default(),
        })
    }

    /// Starts the station's clock, the command schedule and the status
    /// line, once control is claimed.
    fn begin_driving(&mut self) {
        self.epoch = Instant::now();
        self.lap_started = self.epoch;
        self.next_command = Instant::now();
        self.status = StatusLine::new();
    }

    /// The station's clock now.
    fn now(&self) -> StationStamp {
        StationStamp::from_duration(self.epoch.elapsed())
    }

    /// One turn of the command loop. What the commands echo (a state, or a
    /// frame) is answered at once when new (no hold adds to the loop
    /// delay); without one, a command still goes out every 50 ms.
    fn turn(&mut self) {
        let wait = self.next_command.saturating_duration_since(Instant::now());
        let first = if wait.is_zero() {
            self.inbox.try_recv().ok()
        } else {
            self.inbox.recv_timeout(wait).ok()
        };
        let received: Vec<Inbound> = first.into_iter().chain(self.inbox.try_iter()).collect();
        let now = self.now();
        let (states, events): (Vec<_>, Vec<_>) = received
            .into_iter()
            .partition(|item| matches!(item, Inbound::State(_)));
        let mut fresh = false;
        for item in states.into_iter().chain(events) {
            fresh |= match item {
                Inbound::State(bytes) => self.on_state(&bytes, now),
                Inbound::Video(event) => self.on_video(event, now),
                Inbound::Reply(reply) => {
                    self.on_reply(reply);
                    false
                }
            };
        }
        self.control
            .ask_for_key_frames(&mut self.station, &mut self.recording);
        self.watch_link();
        if !fresh && Instant::now() < self.next_command {
            return;
        }
        self.next_command = Instant::now() + Duration::from_secs(1) / COMMAND_HZ;
        self.take_guidance();
        match self.driver {
            Driving::Simulated(_) => self
                .control
                .reclaim_if_lost(&mut self.station, &mut self.recording),
            Driving::Person(_) => self.person_requests(),
        }
        self.send_command(now);
        if self.window.is_some() {
            self.fill_screen();
        } else if self.options.status {
            let silent = self
                .link
                .last_state
                .map(|t| t.elapsed())
                .filter(|_| self.link.lost);
            self.status.tick(
                &self.station,
                &self.video.counts,
                self.epoch,
                (self.summary.laps.len() + 1, self.lap.metrics().lap_fraction),
                silent,
            );
        }
    }

    /// Takes a state sample; whether it is a new one that the commands
    /// echo.
    fn on_state(&mut self, bytes: &[u8], now: StationStamp) -> bool {
        let state = match VehicleState::decode(bytes) {
            Ok(state) => state,
            Err(e) => {
                self.summary.malformed += 1;
                let reason = decode_reason("state", &e);
                self.refusals.refuse(&reason, &e, Instant::now());
                return false;
            }
        };
        self.recording
            .state(&self.links.keys.state(), bytes, &state);
        let anchor = (state.stamp, state.world_from_vehicle);
        let sample = self.road.sample(&state);
        let (seq, speed) = (state.seq, state.speed);
        let delay = state.measured_delay;
        let safety = state.safety;
        let ours = state.controller_id.as_ref() == Some(self.station.station_id());
        let (refusals, refusal) = (state.holder_refusals, state.holder_refusal.clone());
        match self.station.on_state(state, now) {
            StateOutcome::Dropped => return false,
            StateOutcome::NewBoot => {
                self.last_state_seq = None;
                self.on_restart();
            }
            StateOutcome::Shown => {}
        }
        if let Some(last) = self.last_state_seq {
            self.states_lost += seq.saturating_sub(last + 1);
        }
        self.last_state_seq = Some(seq);
        let t = now.as_nanos() as f64 * 1e-9;
        self.history.push_back(HistoryPoint {
            t,
            delay_ms: delay.map(|d| d.as_secs_f64() * 1e3),
            speed_kmh: speed * 3.6,
        });
        while self
            .history
            .front()
            .is_some_and(|p| p.t < t - HISTORY_SECONDS)
        {
            self.history.pop_front();
        }
        // After a restart's clearing: this state's pose may anchor guidance.
        self.anchors.push_back(anchor);
        if self.anchors.len() > ANCHORS_KEPT {
            self.anchors.pop_front();
        }
        self.on_link_alive();
        if ours {
            self.watch_refusals(refusals, &refusal);
            if safety == SafetyState::Nominal
                && let Some(at) = self.link.restarted_at.take()
            {
                let ms = at.elapsed().as_secs_f64() * 1e3;
                tracing::info!("driving the restarted vehicle again after {ms:.0} ms");
                self.summary.resumed_after_restart_ms.push(ms);
            }
        }
        self.status.shown += 1;
        if let Some(d) = delay {
            self.summary.delays_ms.push(d.as_secs_f64() * 1e3);
        }
        if self.summary.safety.last() != Some(&safety) {
            self.summary.safety.push(safety);
        }
        if self.holding {
            self.note_held(&sample, speed);
            return self.station.echo_source() == EchoSource::State;
        }
        self.lap.add(&sample);
        if self.lap.is_complete() {
            self.summary.laps.push(self.lap.metrics());
            self.lap = LapRecorder::new(self.road.line.clone(), self.road.lane_offset);
        }
        self.station.echo_source() == EchoSource::State
    }

    /// The vehicle restarted: a new session. The lap in progress is dropped
    /// (its metrics would stitch two sessions), the old anchors forgotten,
    /// and control claimed again at once.
    fn on_restart(&mut self) {
        tracing::warn!(
            "the vehicle restarted (a new boot id): new session, claiming control again"
        );
        self.summary.restarts += 1;
        if self.lap.metrics().lap_fraction > 0.0 {
            self.summary.laps_cut += 1;
        }
        self.lap = LapRecorder::new(self.road.line.clone(), self.road.lane_offset);
        self.anchors.clear();
        self.control.claim_at_once();
        self.link.restarted_at = Some(Instant::now());
        self.link.refusals_seen = 0;
    }

    /// A state came: the link is alive (again).
    fn on_link_alive(&mut self) {
        if self.link.lost
            && let Some(last) = self.link.last_state
        {
            tracing::info!(
                "link back after {} ms without a state",
                last.elapsed().as_millis()
            );
        }
        self.link.lost = false;
        self.link.last_state = Some(Instant::now());
    }

    /// Counts the link as lost once no state came for [`LINK_LOST_AFTER`].
    fn watch_link(&mut self) {
        let Some(last) = self.link.last_state else {
            return;
        };
        if !self.link.lost && last.elapsed() >= LINK_LOST_AFTER {
            self.link.lost = true;
            self.summary.link_losses += 1;
            tracing::warn!("link lost: no state for {} ms", last.elapsed().as_millis());
        }
    }

    /// The vehicle reports `count` refusals of this station's commands and
    /// requests in its lease, the last for `reason`: say so (rate-limited)
    /// rather than drive on as if they counted.
    fn watch_refusals(&mut self, count: u64, reason: &str) {
        if count > self.link.refusals_seen {
            self.summary.refused_by_vehicle += count - self.link.refusals_seen;
            let detail = format!("{count} in this lease, the last: {reason}");
            self.refusals
                .refuse("refused by the vehicle", &detail, Instant::now());
        }
        self.link.refusals_seen = count;
    }

    /// Takes an event of the video thread; whether a new frame is on the
    /// screen and the commands echo it.
    fn on_video(&mut self, event: VideoEvent, now: StationStamp) -> bool {
        match event {
            VideoEvent::Received(r) => {
                record_video(&mut self.recording, &r);
                false
            }
            VideoEvent::Shown(capture) => {
                self.station.on_frame(capture, now)
                    && self.station.echo_source() == EchoSource::Video
            }
            VideoEvent::Arrivals(arrivals) => {
                self.report_video(arrivals);
                false
            }
        }
    }

    /// Tells the vehicle when its video's parts arrived.
    fn report_video(&mut self, arrivals: Arrivals) {
        let key = self.links.keys.video_report(&arrivals.camera_id);
        let report = self
            .station
            .video_report(arrivals.camera_id, arrivals.arrivals);
        match report.encode() {
            Ok(bytes) => {
                self.recording.message(&key, &bytes);
                if self.links.put_video_report(&key, bytes) {
                    self.summary.video_reports += 1;
                }
            }
            Err(e) => tracing::error!("video report does not encode: {e}"),
        }
    }

    /// Records the guidance that arrived, drawn from its anchor's pose
    /// where that state is still known.
    fn take_guidance(&mut self) {
        while let Some(sample) = self.links.next_guidance() {
            let bytes = sample.payload().to_bytes();
            match Guidance::decode(&bytes) {
                Ok(g) => {
                    self.summary.guidance += 1;
                    let anchor = self
                        .anchors
                        .iter()
                        .find(|(stamp, _)| *stamp == g.anchor)
                        .map(|(_, p)| *p);
                    self.recording.guidance(
                        &self.links.keys.guidance(),
                        &bytes,
                        &g,
                        anchor.as_ref(),
                    );
                    if self
                        .guidance
                        .as_ref()
                        .is_none_or(|(newest, _)| g.seq > newest.seq)
                    {
                        self.guidance = Some((g, anchor));
                    }
                }
                Err(e) => {
                    self.summary.malformed += 1;
                    let reason = decode_reason("guidance", &e);
                    self.refusals.refuse(&reason, &e, Instant::now());
                }
            }
        }
    }

    /// Whether the newest state says this station holds control.
    fn held(&self) -> bool {
        self.station
            .shown()
            .is_some_and(|s| s.controller_id.as_ref() == Some(self.station.station_id()))
    }

    /// The driver's command for what is on the screen, once something is
    /// (a person's only while this station holds control).
    fn send_command(&mut self, now: StationStamp) {
        let view = self.station.view();
        let seconds = now.as_nanos() as f64 * 1e-9;
        let held = self.held();
        let (input, buttons) = match &mut self.driver {
            // Preparing a run: the foot on the brake, whoever drives.
            _ if self.holding => (run_start::BRAKE, Buttons::DRIVING),
            Driving::Simulated(operator) => {
                (operator.step(seconds, view.as_ref()), Buttons::DRIVING)
            }
            Driving::Person(person) => {
                let (input, buttons, shown) = person.input(seconds, held);
                lock(&person.window.screen).input = Some(shown);
                if !held {
                    return;
                }
                (input, buttons)
            }
        };
        if view.is_none() {
            return;
        }
        let command = self.station.command(&input, now, buttons);
        match command.encode() {
            Ok(bytes) => {
                self.recording.message(&self.links.keys.command(), &bytes);
                if self.links.put_command(bytes) {
                    self.summary.commands += 1;
                    if let Driving::Person(person) = &mut self.driver {
                        person.command_sent();
                    }
                }
            }
            Err(e) => tracing::error!("command does not encode: {e}"),
        }
    }

    /// Sends the window's control requests (and a claim when one is due),
    /// without waiting for the replies, and says which went unanswered.
    fn person_requests(&mut self) {
        let held = self.held();
        let Driving::Person(person) = &mut self.driver else {
            return;
        };
        let claim_pending = person.claim_pending();
        for action in person.actions(held, claim_pending) {
            self.control
                .send_for(person, &mut self.station, &mut self.recording, action);
        }
        for notice in person.unanswered() {
            lock(&person.window.screen).notice(notice);
        }
    }

    /// A control reply the window's requests got.
    fn on_reply(&mut self, bytes: Vec<u8>) {
        let reply = match ControlReply::decode(&bytes) {
            Ok(reply) => reply,
            Err(e) => {
                self.summary.malformed += 1;
                let reason = decode_reason("control reply", &e);
                self.refusals.refuse(&reason, &e, Instant::now());
                return;
            }
        };
        self.recording.message(&self.links.keys.control(), &bytes);
        self.station.on_reply(&reply);
        let Driving::Person(person) = &mut self.driver else {
            return;
        };
        let (notice, set_mode) = person.on_reply(&reply);
        if let Some(notice) = notice {
            lock(&person.window.screen).notice(notice);
        }
        if let Some(mode) = set_mode {
            let action = protocol::ControlAction::SetMode(mode);
            self.control
                .send_for(person, &mut self.station, &mut self.recording, action);
        }
    }

    /// Puts what the window draws into its screen.
    fn fill_screen(&mut self) {
        let held = self.held();
        let Some(window) = &self.window else {
            return;
        };
        let mut screen = lock(&window.screen);
        if let Driving::Person(person) = &self.driver {
            person.fill(&mut screen);
        }
        screen.state = self.station.shown().cloned();
        screen.held = held;
        screen.guidance.clone_from(&self.guidance);
        screen.poses.clear();
        screen.poses.extend(self.anchors.iter().copied());
        screen.history.clone_from(&self.history);
        screen.link_lost_for = self
            .link
            .last_state
            .filter(|_| self.link.lost)
            .map(|t| t.elapsed());
        screen.states_lost = self.states_lost;
        screen.lap = (self.summary.laps.len() + 1, self.lap.metrics().lap_fraction);
        screen.laps.clone_from(&self.summary.laps);
    }

    /// Hands control back (where held), stops the video thread, records what it still
    /// sent, closes the session and sums up.
    fn finish(mut self) -> SessionSummary {
        if matches!(self.driver, Driving::Simulated(_)) || self.held() {
            self.control.release(&mut self.station, &mut self.recording);
        }
        // The video thread ends once the subscriber (its samples' sender) is gone.
        let closing = self.links.stop_video();
        let counts = self.video.join();
        closing.close();
        for item in self.inbox.try_iter() {
            if let Inbound::Video(VideoEvent::Received(r)) = item {
                record_video(&mut self.recording, &r);
            }
        }
        let mut summary = self.summary;
        summary.frames_shown = VideoCounts::get(&counts.shown);
        summary.frames_superseded = VideoCounts::get(&counts.superseded);
        summary.frames_stale = VideoCounts::get(&counts.stale);
        summary.frames_bad = VideoCounts::get(&counts.bad);
        summary.frames_lost = VideoCounts::get(&counts.lost);
        summary.video_bytes = VideoCounts::get(&counts.bytes);
        summary.video_rate = counts.rate();
        summary.malformed += VideoCounts::get(&counts.malformed);
        let received = self.station.received();
        summary.states_shown = received.shown;
        summary.states_stale = received.stale;
        summary.reclaims = self.control.reclaims;
        let progress = self.lap.metrics();
        // A study's run that began counts, however far it got.
        let began =
            progress.lap_fraction > 0.0 || self.options.run_start.is_some() && !self.holding;
        if began
            && self
                .options
                .laps
                .is_none_or(|laps| summary.laps.len() < laps as usize)
        {
            summary.unfinished = Some(progress);
        }
        if let Driving::Person(person) = &self.driver {
            summary
                .input_to_command_ms
                .extend(&lock(&person.window.screen).input_to_command_ms);
        }
        summary.seconds = self.epoch.elapsed().as_secs_f64();
        summary.recording = self.recording.finish();
        if let Some(live) = self.live.take() {
            live.stop();
        }
        summary
    }
}

/// The simulated operator of `participant` on `road`.
fn simulated_operator(
    road: &RoadGeometry,
    participant: &Participant,
    seed: u64,
) -> SimulatedOperator {
    SimulatedOperator::new(
        participant.clone(),
        road.line.clone(),
        road.lane_offset,
        KnownCar {
            max_steer: MAX_STEER,
            wheelbase: WHEELBASE,
        },
        seed,
    )
}

/// Records a video sample as received, with its Foxglove view.
fn record_video(recording: &mut Recording, r: &Received) {
    recording.video_part(&r.key, r.wall, &r.bytes, r.whole.as_ref());
}

/// The status line, once a second: delay, state rate, video rate, speed,
/// mode, safety, lap progress.
#[derive(Debug)]
struct StatusLine {
    last: Instant,
    /// States shown since the last line.
    shown: u64,
    frames_at_last: u64,
}

impl StatusLine {
    fn new() -> Self {
        Self {
            last: Instant::now(),
            shown: 0,
            frames_at_last: 0,
        }
    }

    /// Prints the line if a second has passed; `silent`: how long no state
    /// has come, when the link is lost.
    fn tick(
        &mut self,
        station: &StationCore,
        video: &VideoCounts,
        epoch: Instant,
        (lap, lap_fraction): (usize, f64),
        silent: Option<Duration>,
    ) {
        let elapsed = self.last.elapsed();
        if elapsed < Duration::from_secs(1) {
            return;
        }
        if let Some(silent) = silent {
            tracing::warn!(
                "t {:5.0} s | LINK LOST: no state for {} ms",
                epoch.elapsed().as_secs_f64(),
                silent.as_millis()
            );
            self.last = Instant::now();
            return;
        }
        let rate = self.shown as f64 / elapsed.as_secs_f64();
        let frames = VideoCounts::get(&video.shown);
        let fps = (frames - self.frames_at_last) as f64 / elapsed.as_secs_f64();
        let t = epoch.elapsed().as_secs_f64();
        match station.shown() {
            Some(s) => tracing::info!(
                "t {t:5.0} s | delay {} | {rate:4.1} states/s | video {fps:4.1} fps | {:5.1} km/h | {:?} | {:?} | lap {lap} {:3.0} %",
                s.measured_delay.map_or("–".to_owned(), |d| format!(
                    "{:.0} ms",
                    d.as_secs_f64() * 1e3
                )),
                s.speed * 3.6,
                s.mode,
                s.safety,
                100.0 * lap_fraction,
            ),
            None => tracing::info!("t {t:5.0} s | no state yet"),
        }
        self.last = Instant::now();
        self.shown = 0;
        self.frames_at_last = frames;
    }
}
