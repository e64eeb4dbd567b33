//! A person drives: the session's side of the window. The window puts the
//! keys held and the buttons pressed into a [`WindowLink`]; the session
//! reads them and the devices right before each command (so an input is on
//! the wire within one command period), sends the window's control requests
//! without waiting for their replies (driving never pauses for one), and
//! puts what the window draws into the link's [`Screen`].

use std::collections::{HashMap, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use protocol::{
    ControlAction, ControlMode, ControlReply, Guidance, Pose2, ReplyStatus, VehicleStamp,
    VehicleState,
};
use station_core::metrics::LapMetrics;
use station_core::operator::DriverInput;
use station_core::station::Buttons;

use crate::input::devices::Devices;
use crate::input::keyboard::Keys;
use crate::input::mapping::Mapping;
use crate::input::replay::{Replay, ReplayError};
use crate::input::{Controls, InputShown};
use crate::lock;
use crate::video::{PictureSlot, VideoCounts};

/// Seconds of delay and speed the window plots.
pub const HISTORY_SECONDS: f64 = 30.0;
/// A control request without a reply for this long is reported unanswered.
const UNANSWERED_AFTER: Duration = Duration::from_secs(3);
/// Notices the window keeps.
const NOTICES_KEPT: usize = 6;

/// How a person drives.
#[derive(Debug, Clone)]
pub struct PersonOptions {
    /// The wheel's, pedals' or gamepad's mapping.
    pub mapping: Mapping,
    /// Play these recorded device events instead of the real devices.
    pub replay: Option<Replay>,
    /// Record the devices' events here.
    pub record_input: Option<PathBuf>,
    /// Claim control at once, without waiting for the button.
    pub claim: bool,
    /// What the session shares with the window.
    pub window: WindowLink,
}

/// What the window asks the vehicle for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Take control (and keep taking it back when it lapses).
    Claim,
    /// Hand control back.
    Release,
    /// Switch the framework.
    SetMode(ControlMode),
    /// Latch the emergency stop.
    EngageEStop,
    /// Release the latched emergency stop (confirmed by the person).
    ReleaseEStop,
}

/// The keys held, and when they last changed.
#[derive(Debug, Clone, Copy, Default)]
pub struct KeysAt {
    /// The keys.
    pub keys: Keys,
    /// When the window saw them change.
    pub changed: Option<Instant>,
}

/// A point of the plot: seconds on the station's clock, the loop delay
/// the vehicle measured (ms) and the speed (km/h).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryPoint {
    /// Seconds.
    pub t: f64,
    /// Loop delay, ms, if measured.
    pub delay_ms: Option<f64>,
    /// Speed, km/h.
    pub speed_kmh: f64,
}

/// Input-to-wire latencies kept (the most recent).
const LATENCIES_KEPT: usize = 2000;

/// What the window draws, as of the session's last turn.
#[derive(Debug, Clone, Default)]
pub struct Screen {
    /// The newest state.
    pub state: Option<VehicleState>,
    /// This station holds control.
    pub held: bool,
    /// The person asked for control (and has not released it).
    pub wants_control: bool,
    /// The framework the person chose.
    pub mode_wanted: Option<ControlMode>,
    /// The newest guidance, and its anchor's pose where known.
    pub guidance: Option<(Guidance, Option<Pose2>)>,
    /// Recent states' poses by stamp (to place the video's overlay).
    pub poses: Vec<(VehicleStamp, Pose2)>,
    /// Delay and speed over the last [`HISTORY_SECONDS`].
    pub history: VecDeque<HistoryPoint>,
    /// How long no state has come, when the link counts as lost.
    pub link_lost_for: Option<Duration>,
    /// States never received (gaps in their sequence numbers).
    pub states_lost: u64,
    /// The input going out.
    pub input: Option<InputShown>,
    /// Recent replies and refusals, newest last.
    pub notices: VecDeque<String>,
    /// The lap in progress (number from 1) and how far along, 0 ..= 1.
    pub lap: (usize, f64),
    /// Laps completed.
    pub laps: Vec<LapMetrics>,
    /// The video's counts.
    pub video: Option<Arc<VideoCounts>>,
    /// A study's word to the participant (what comes next, how the last
    /// run went), shown over the video; None outside a study.
    pub study: Option<StudyPrompt>,
    /// The fleet's list, a line per vehicle (`operator-station fleet`'s
    /// table), in the window's panel.
    pub fleet: Vec<String>,
    /// From an input change (a key change the window saw, a device's event
    /// by its time stamp, a replayed event by its time in the replay) to the
    /// first command after it on the wire, ms, the most recent
    /// [`LATENCIES_KEPT`].
    pub input_to_command_ms: VecDeque<f64>,
}

/// What a study tells the participant; never the delay or the framework.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StudyPrompt {
    /// The words.
    pub text: String,
    /// The run waits for the participant's start (the window's button or
    /// Enter).
    pub waiting: bool,
}

impl Screen {
    /// Keeps `notice` among the recent ones.
    pub fn notice(&mut self, notice: String) {
        tracing::info!("{notice}");
        self.notices.push_back(notice);
        while self.notices.len() > NOTICES_KEPT {
            self.notices.pop_front();
        }
    }
}

/// What the session and the window share.
#[derive(Debug, Clone, Default)]
pub struct WindowLink {
    /// What the window draws.
    pub screen: Arc<Mutex<Screen>>,
    /// The window's requests, in order.
    pub requests: Arc<Mutex<Vec<Request>>>,
    /// The keyboard.
    pub keys: Arc<Mutex<KeysAt>>,
    /// The newest decoded picture.
    pub pictures: PictureSlot,
    /// The person pressed the study's start button (taken by the session).
    pub start: Arc<AtomicBool>,
}

impl WindowLink {
    /// Asks the session for `request`.
    pub fn request(&self, request: Request) {
        lock(&self.requests).push(request);
    }
}

/// The person's side of a session.
#[derive(Debug)]
pub(crate) struct Person {
    pub(crate) window: WindowLink,
    controls: Controls,
    devices: Devices,
    wants_control: bool,
    mode: ControlMode,
    /// When this station first held control, station seconds.
    first_held: Option<f64>,
    /// Requests sent and not answered yet: id → (action, when).
    pending: HashMap<u64, (ControlAction, Instant)>,
    /// When the last claim went out.
    last_claim: Option<Instant>,
    /// The newest input change not yet on the wire.
    unsent_change: Option<Instant>,
    last_keys_change: Option<Instant>,
}

impl Person {
    pub(crate) fn new(options: &PersonOptions, mode: ControlMode) -> Result<Self, ReplayError> {
        let replay = options.replay.clone();
        Ok(Self {
            window: options.window.clone(),
            controls: Controls::new(options.mapping.clone()),
            devices: Devices::open(replay, options.record_input.as_deref())?,
            wants_control: options.claim,
            mode,
            first_held: None,
            pending: HashMap::new(),
            last_claim: None,
            unsent_change: None,
            last_keys_change: None,
        })
    }

    /// The window's requests since the last call, as control actions; a
    /// claim is due when the person wants control, the vehicle says someone
    /// else (or nobody) holds it and no claim went out in the last second
    /// (so a lease that lapsed while the link was down is claimed back).
    pub(crate) fn actions(&mut self, held: bool, claim_pending: bool) -> Vec<ControlAction> {
        let requests = std::mem::take(&mut *lock(&self.window.requests));
        let mut actions = Vec::new();
        for request in requests {
            match request {
                Request::Claim => self.wants_control = true,
                Request::Release => {
                    self.wants_control = false;
                    actions.push(ControlAction::Release);
                }
                Request::SetMode(mode) => {
                    self.mode = mode;
                    actions.push(ControlAction::SetMode(mode));
                }
                Request::EngageEStop => actions.push(ControlAction::EngageEStop),
                Request::ReleaseEStop => actions.push(ControlAction::ReleaseEStop),
            }
        }
        let due = self
            .last_claim
            .is_none_or(|t| t.elapsed() >= Duration::from_secs(1));
        if self.wants_control && !held && !claim_pending && due {
            self.last_claim = Some(Instant::now());
            actions.insert(0, ControlAction::Claim);
        }
        actions
    }

    /// A request went out with `id`.
    pub(crate) fn sent(&mut self, id: u64, action: ControlAction) {
        self.pending.insert(id, (action, Instant::now()));
    }

    /// Whether a claim is on its way.
    pub(crate) fn claim_pending(&self) -> bool {
        self.pending
            .values()
            .any(|(action, _)| *action == ControlAction::Claim)
    }

    /// The vehicle answered: what to say, and whether the framework is to
    /// be set (a granted claim).
    pub(crate) fn on_reply(
        &mut self,
        reply: &ControlReply,
    ) -> (Option<String>, Option<ControlMode>) {
        let Some((action, _)) = self.pending.remove(&reply.request_id) else {
            return (None, None);
        };
        let what = describe(&action);
        match reply.status {
            ReplyStatus::Accepted => {
                let set_mode = matches!(action, ControlAction::Claim).then_some(self.mode);
                (Some(format!("{what}: granted")), set_mode)
            }
            _ => {
                // A refused claim is not retried behind the person's back
                // (another station may hold control): they may ask again.
                if action == ControlAction::Claim {
                    self.wants_control = false;
                }
                (Some(format!("{what}: refused ({})", reply.reason)), None)
            }
        }
    }

    /// Requests that had no answer in time, said once each.
    pub(crate) fn unanswered(&mut self) -> Vec<String> {
        let late: Vec<u64> = self
            .pending
            .iter()
            .filter(|(_, (_, at))| at.elapsed() >= UNANSWERED_AFTER)
            .map(|(id, _)| *id)
            .collect();
        late.into_iter()
            .filter_map(|id| self.pending.remove(&id))
            .map(|(action, _)| format!("{}: no answer from the vehicle", describe(&action)))
            .collect()
    }

    /// Takes the devices' events and the keys, and gives what goes out now;
    /// `now` in station seconds, `held`: this station holds control.
    pub(crate) fn input(&mut self, now: f64, held: bool) -> (DriverInput, Buttons, InputShown) {
        if held && self.first_held.is_none() {
            self.first_held = Some(now);
        }
        for (event, happened) in self.devices.poll(now, self.first_held) {
            self.input_changed(happened);
            self.controls.on_event(&event);
        }
        let keys = *lock(&self.window.keys);
        if let Some(at) = keys.changed
            && keys.changed != self.last_keys_change
        {
            self.last_keys_change = keys.changed;
            self.input_changed(at);
        }
        let (input, buttons) = self.controls.step(now, keys.keys);
        (input, buttons, self.controls.shown(input))
    }

    /// The input changed at `at`: the oldest change not yet on the wire
    /// is the one the next command's latency counts from.
    fn input_changed(&mut self, at: Instant) {
        self.unsent_change = Some(self.unsent_change.map_or(at, |u| u.min(at)));
    }

    /// A command went out: how long the input it carries waited, kept in
    /// the screen.
    pub(crate) fn command_sent(&mut self) {
        if let Some(at) = self.unsent_change.take() {
            let mut screen = lock(&self.window.screen);
            let kept = &mut screen.input_to_command_ms;
            if kept.len() == LATENCIES_KEPT {
                kept.pop_front();
            }
            kept.push_back(at.elapsed().as_secs_f64() * 1e3);
        }
    }

    /// Writes what only the person's side knows into the screen.
    pub(crate) fn fill(&self, screen: &mut Screen) {
        screen.wants_control = self.wants_control;
        screen.mode_wanted = Some(self.mode);
    }
}

fn describe(action: &ControlAction) -> String {
    match action {
        ControlAction::Claim => "claim".into(),
        ControlAction::Release => "release".into(),
        ControlAction::SetMode(mode) => format!("mode {mode:?}"),
        ControlAction::EngageEStop => "emergency stop".into(),
        ControlAction::ReleaseEStop => "emergency stop release".into(),
        ControlAction::RequestKeyFrame { camera_id } => format!("key frame of {camera_id}"),
        ControlAction::ResetToStart => "back to the start".into(),
        ControlAction::OfferControl { to, .. } => format!("offer of control to {to}"),
        ControlAction::AcceptControl => "acceptance of control".into(),
        ControlAction::RequestAssistance { .. } => "request for help".into(),
    }
}

#[cfg(test)]
mod tests {
    use protocol::SafetyState;

    use super::*;

    fn person(claim: bool) -> (Person, tempfile::TempDir) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("none.jsonl");
        std::fs::write(&path, "").unwrap();
        let options = PersonOptions {
            mapping: Mapping::default(),
            replay: Some(Replay::load(&path).unwrap()),
            record_input: None,
            claim,
            window: WindowLink::default(),
        };
        (Person::new(&options, ControlMode::Ptgc).unwrap(), dir)
    }

    fn reply(request_id: u64, status: ReplyStatus) -> ControlReply {
        ControlReply {
            request_id,
            status,
            reason: if status == ReplyStatus::Accepted {
                String::new()
            } else {
                "station2 holds control".into()
            },
            controller_id: None,
            mode: ControlMode::Ptgc,
            safety: SafetyState::Idle,
            lease: None,
            lease_lapses_in: None,
        }
    }

    #[test]
    fn a_granted_claim_sets_the_chosen_mode_and_a_refused_one_is_not_retried() {
        let (mut person, _dir) = person(true);
        let actions = person.actions(false, false);
        assert_eq!(actions, [ControlAction::Claim]);
        person.sent(1, ControlAction::Claim);
        assert!(person.claim_pending());
        assert!(
            person.actions(false, true).is_empty(),
            "one claim at a time"
        );
        let (notice, set_mode) = person.on_reply(&reply(1, ReplyStatus::Accepted));
        assert_eq!(notice.as_deref(), Some("claim: granted"));
        assert_eq!(set_mode, Some(ControlMode::Ptgc));

        // The lease lapsed, and another station took the car: the claim
        // back is refused, said, and not repeated.
        let (mut person, _dir) = self::person(true);
        person.actions(false, false);
        person.sent(7, ControlAction::Claim);
        let (notice, set_mode) = person.on_reply(&reply(7, ReplyStatus::Rejected));
        assert!(notice.unwrap().contains("refused (station2 holds control)"));
        assert_eq!(set_mode, None);
        person.last_claim = None;
        assert!(person.actions(false, false).is_empty());
        // Until the person asks again.
        person.window.request(Request::Claim);
        assert_eq!(person.actions(false, false), [ControlAction::Claim]);
    }

    #[test]
    fn the_windows_requests_become_actions_in_order() {
        let (mut person, _dir) = person(false);
        assert!(person.actions(false, false).is_empty(), "no claim unasked");
        for request in [
            Request::SetMode(ControlMode::Dc),
            Request::EngageEStop,
            Request::ReleaseEStop,
            Request::Release,
        ] {
            person.window.request(request);
        }
        assert_eq!(
            person.actions(true, false),
            [
                ControlAction::SetMode(ControlMode::Dc),
                ControlAction::EngageEStop,
                ControlAction::ReleaseEStop,
                ControlAction::Release,
            ]
        );
        // A reply nobody asked for says nothing.
        assert_eq!(
            person.on_reply(&reply(99, ReplyStatus::Accepted)),
            (None, None)
        );
        let mut screen = Screen::default();
        person.fill(&mut screen);
        assert_eq!(screen.mode_wanted, Some(ControlMode::Dc));
        assert!(!screen.wants_control);
    }
}
