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
//! the start and waits for the participant before its lap counts. A
//! headless session may offer control to another station after a while,
//! or drive only when offered it (`handover`).
//!
//! A session is a list of named steps (`Session::turn`): wait for the
//! inbox, take the states, the video's events and control replies, then —
//! for something new on the screen, or every 50 ms — take the guidance,
//! take the handover's step, claim control back if it lapsed (the control
//! client, or the person's requests), send the driver's command and print
//! the status or fill the window's screen (with the fleet's list). What
//! arrives is taken in `inbound`, what goes out is
//! sent in `outbound`, the link is watched and the status line printed in
//! `status`; the options and errors are in `options`, the summary in
//! `summary`.

mod control;
pub(crate) mod geometry;
mod handover;
mod inbound;
mod links;
mod options;
mod outbound;
pub mod person;
mod recorded;
mod run_start;
mod status;
mod summary;

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::time::{Duration, Instant};

use protocol::refusals::Refusals;
use protocol::{Guidance, Id, Pose2, StationStamp, VehicleStamp};
use recording::Recording;
use recording::live::LiveServer;
use station_core::cohort::Participant;
use station_core::metrics::LapRecorder;
use station_core::operator::{KnownCar, SimulatedOperator};
use station_core::station::StationCore;
use vehicle_control::vehicle::VehicleParams;

use crate::fleet::FleetWatch;
use crate::lock;
use crate::video::{VideoSample, VideoThread};
use control::ControlClient;
pub use control::RequestError;
use geometry::RoadGeometry;
use handover::Progress;
pub use handover::{Handover, HandoverSummary};
use links::{Inbound, Links};
pub use options::{Driver, SessionOptions, StationError};
use person::{HistoryPoint, Person, WindowLink};
pub use run_start::RunStart;
use status::{LinkWatch, StatusLine};
pub use summary::SessionSummary;

/// Commands per second.
pub const COMMAND_HZ: u32 = 20;
/// States whose poses are kept for drawing guidance (2.5 s at 20 Hz, more
/// than the largest loop delay accepted).
const ANCHORS_KEPT: usize = 50;
/// Without a state for this long the link counts as lost, and the status
/// says so (checked at least every command period, so within 250 ms).
pub const LINK_LOST_AFTER: Duration = Duration::from_millis(200);

/// Runs a session until its laps are done, the time limit passes or `stop`
/// is set. The simulated operator's session, and a study's run whoever
/// drives, claim control first (an error if the vehicle refuses or does not
/// answer); a person outside a study claims it from the window. A study's
/// run is prepared ([`RunStart`]) before its lap counts.
pub fn run(options: &SessionOptions, stop: &AtomicBool) -> Result<SessionSummary, StationError> {
    let mut session = Session::start(options)?;
    if options.handover == Some(Handover::Await) {
        session.handover = Progress::Awaiting;
    } else if matches!(session.driver, Driving::Simulated(_)) || options.run_start.is_some() {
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
        && session.handover != Progress::HandedOver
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

impl Driving {
    /// The options' driver on `road`.
    fn of(options: &SessionOptions, road: &RoadGeometry) -> Result<Self, StationError> {
        Ok(match &options.driver {
            Driver::Simulated {
                participant, seed, ..
            } => Self::Simulated(Box::new(simulated_operator(road, participant, *seed))),
            Driver::Person(person) => Self::Person(Box::new(Person::new(person, options.mode)?)),
        })
    }
}

/// Starts the video thread: its events go to `inbox`, the samples it
/// decodes come from the returned sender, and its key-frame requests to the
/// returned receiver, on their own so they go out while control is still
/// being claimed (a station joins a running stream).
fn start_video(
    options: &SessionOptions,
    window: Option<&WindowLink>,
    inbox: &Sender<Inbound>,
) -> Result<(VideoThread, Sender<VideoSample>, Receiver<Id>), StationError> {
    let (sample_tx, samples) = mpsc::channel();
    let (key_tx, key_frames) = mpsc::channel();
    let to_inbox = inbox.clone();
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
        window.map(|w| w.pictures.clone()),
    )?;
    Ok((video, sample_tx, key_frames))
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
    /// Where a handover the options ask for stands.
    handover: Progress,
    /// The fleet's list, for the window's panel.
    fleet: Option<FleetWatch>,
}

impl<'a> Session<'a> {
    /// Starts the video thread, takes the scheduling policy (before Zenoh's
    /// threads start: they inherit it), opens Zenoh, creates the recording.
    fn start(options: &'a SessionOptions) -> Result<Self, StationError> {
        let road = RoadGeometry::load(options.road.as_deref(), options.lane)?;
        let window = options.driver.window().cloned();
        let (inbox_tx, inbox) = mpsc::channel::<Inbound>();
        let (video, sample_tx, key_frames) = start_video(options, window.as_ref(), &inbox_tx)?;
        // Before the real-time policy is taken: its threads must not inherit it.
        let live = options
            .foxglove
            .map(|addr| LiveServer::serve(addr, &format!("station {}", options.station_id)))
            .transpose()?;
        options.priority.take()?;
        let replies = inbox_tx.clone();
        let links = Links::open(&options.endpoints, &options.vehicle_id, inbox_tx, sample_tx)?;
        let station = StationCore::new(options.station_id.clone(), options.vehicle_id.clone())
            .echoing(options.echo);
        let control = ControlClient::new(
            links.session(),
            links.keys().control(),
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
        let driver = Driving::of(options, &road)?;
        let fleet = window
            .as_ref()
            .map(|_| FleetWatch::open(&links.session()))
            .transpose()?;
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
            handover: Progress::Idle,
            fleet,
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
        self.hand_over();
        match self.driver {
            Driving::Simulated(_) if self.may_reclaim() => self
                .control
                .reclaim_if_lost(&mut self.station, &mut self.recording),
            Driving::Simulated(_) => {}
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

    /// Whether the newest state says this station holds control.
    fn held(&self) -> bool {
        self.station
            .shown()
            .is_some_and(|s| s.controller_id.as_ref() == Some(self.station.station_id()))
    }
}

/// What the operator learned of the car in training: the simulated car's
/// full lock and wheelbase (the station sees the car's steering only as an
/// angle).
fn known_car() -> KnownCar {
    let car = VehicleParams::default();
    KnownCar {
        max_steer: car.max_steer,
        wheelbase: car.wheelbase,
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
        known_car(),
        seed,
    )
}
