//! How a run of a study begins (`operator-station study`): the session
//! holds control with the foot on the brake until the car is at rest, has
//! the vehicle put it back at the start (`ResetToStart`), waits for the
//! states that show it there, and then for the participant's start — the
//! window's button or Enter for a person, at once for a simulated
//! participant standing in. Only then does the lap count and its time
//! limit run. What the window says meanwhile never names the delay or the
//! framework.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use protocol::ReplyStatus;
use station_core::metrics::{LapRecorder, Sample};
use station_core::operator::DriverInput;

use super::person::StudyPrompt;
use super::{Driver, Driving, Session, StationError, simulated_operator};
use crate::lock;

/// The foot on the brake, the wheel straight.
pub(super) const BRAKE: DriverInput = DriverInput {
    steering: 0.0,
    throttle: 0.0,
    brake: 1.0,
    reverse: false,
};
/// How long the car may take to stop and be put back before the run fails.
const PREPARE_TIMEOUT: Duration = Duration::from_secs(60);
/// At rest below this speed, m/s (the vehicle grants the reset below 0.1).
const AT_REST: f64 = 0.05;
/// Back at the start: this close to the start of the lane, m.
const AT_START: f64 = 1.0;
/// States at the start and at rest before the run may begin: 2.25 s at
/// 20 Hz, so the reset is done, the suspension settled, and the 2 s of
/// history a learned predictor reads (forgotten at the reset) are the car at
/// rest at the start rather than missing (it would leave the first 2 s of
/// the lap to CTRA).
const SETTLED_STATES: u32 = 45;
/// How long a study's run waits for a lease that is not its own to lapse
/// (the vehicle lets a silent one go after 5 s): its station's own, when it
/// was restarted after a crash.
pub(super) const LAPSE_WAIT: Duration = Duration::from_secs(15);
/// How often a refused reset (the car still rolling) is asked for again.
const RESET_RETRY: Duration = Duration::from_millis(500);

/// How a run of a study begins.
#[derive(Debug, Clone)]
pub struct RunStart {
    /// What the window says until the run begins (what comes next).
    pub prompt: String,
    /// What the run is, written into its recording's metadata record
    /// `ptgc.study` (participant, task, repetition, …).
    pub metadata: Vec<(String, String)>,
}

impl Session<'_> {
    /// Puts the car back at the start and waits for the participant; the
    /// lap counts from the end of this.
    pub(super) fn prepare(
        &mut self,
        start: &RunStart,
        stop: &AtomicBool,
    ) -> Result<(), StationError> {
        self.holding = true;
        self.recording
            .with(|r| r.metadata("ptgc.study", &start.metadata));
        self.say(&start.prompt, false);
        self.turn_until(stop, "the car to stop", Some(PREPARE_TIMEOUT), |s| {
            s.at_rest()
        })?;
        self.reset_car(stop)?;
        self.settled = 0;
        self.turn_until(
            stop,
            "the car back at the start",
            Some(PREPARE_TIMEOUT),
            |s| s.settled >= SETTLED_STATES,
        )?;
        if let (Driving::Person(_), Some(window)) = (&self.driver, &self.window) {
            window.start.store(false, Ordering::Relaxed);
            self.say(&start.prompt, true);
            // A person takes their time.
            self.turn_until(stop, "the participant's start", None, |s| {
                s.window
                    .as_ref()
                    .is_some_and(|w| w.start.swap(false, Ordering::Relaxed))
            })?;
        }
        self.begin_lap();
        Ok(())
    }

    /// Turns until `done`, `stop` or `timeout`.
    fn turn_until(
        &mut self,
        stop: &AtomicBool,
        what: &str,
        timeout: Option<Duration>,
        done: impl Fn(&Self) -> bool,
    ) -> Result<(), StationError> {
        let since = Instant::now();
        while !done(self) {
            if stop.load(Ordering::Relaxed) {
                return Err(self.control.error(format!("stopped waiting for {what}")));
            }
            if timeout.is_some_and(|t| since.elapsed() > t) {
                return Err(self
                    .control
                    .error(format!("gave up waiting for {what} after {timeout:?}")));
            }
            self.turn();
        }
        Ok(())
    }

    /// Whether the newest state says this station holds the car, at rest.
    fn at_rest(&self) -> bool {
        self.held()
            && self
                .station
                .shown()
                .is_some_and(|s| s.speed.abs() < AT_REST)
    }

    /// Asks the vehicle to put the car back until it does (it refuses while
    /// the car still rolls).
    fn reset_car(&mut self, stop: &AtomicBool) -> Result<(), StationError> {
        let since = Instant::now();
        loop {
            let why = match self
                .control
                .reset_to_start(&mut self.station, &mut self.recording)
            {
                Ok(reply) if reply.status == ReplyStatus::Accepted => return Ok(()),
                Ok(reply) => reply.reason,
                Err(e) => e.to_string(),
            };
            if since.elapsed() > PREPARE_TIMEOUT {
                return Err(self
                    .control
                    .error(format!("the car was not put back at the start: {why}")));
            }
            let retry = Instant::now() + RESET_RETRY;
            self.turn_until(stop, "the car to stop", None, |_| Instant::now() >= retry)?;
        }
    }

    /// A state while the run is prepared: counts the states in a row that
    /// show the car at the start and at rest.
    pub(super) fn note_held(&mut self, sample: &Sample, speed: f64) {
        let start = self.road.line.point_at(0.0, self.road.lane_offset);
        if (sample.position - start).norm() < AT_START && speed.abs() < AT_REST {
            self.settled += 1;
        } else {
            self.settled = 0;
        }
    }

    /// The run begins: a fresh lap and, for a simulated participant, a
    /// fresh operator (it has seen nothing of the car at rest); the delays
    /// counted are the lap's.
    fn begin_lap(&mut self) {
        self.holding = false;
        self.lap = LapRecorder::new(self.road.line.clone(), self.road.lane_offset);
        self.summary.delays_ms.clear();
        self.summary.laps.clear();
        if let (
            Driving::Simulated(operator),
            Driver::Simulated {
                participant, seed, ..
            },
        ) = (&mut self.driver, &self.options.driver)
        {
            **operator = simulated_operator(&self.road, participant, *seed);
        }
        if let Some(window) = &self.window {
            lock(&window.screen).study = None;
        }
        self.lap_started = Instant::now();
    }

    /// Shows `text` to the participant; `waiting`: the start button is live.
    fn say(&self, text: &str, waiting: bool) {
        if let Some(window) = &self.window {
            lock(&window.screen).study = Some(StudyPrompt {
                text: text.to_owned(),
                waiting,
            });
        }
    }
}
