//! The safety gate between the controllers and the car: who may drive (a
//! lease held by one station at a time), what happens when commands stop (a
//! watchdog: degraded with a speed cap, then a minimal-risk stop), a latched
//! emergency stop that only a deliberate release clears, the emergency
//! brake's full brake while it holds, and the command envelope
//! ([`crate::envelope`]) on whatever DC, PTGC or the gate itself asks for.
//!
//! Sans-IO: every call takes `now` on the vehicle's clock. The state it
//! reports ([`SafetyGate::state`]) is what the vehicle publishes in
//! `VehicleState.safety`, so every transition is visible at the station.
//!
//! Who may do what (the station identity alone is never a credential):
//! - a claim of a vehicle nobody holds (or whose lease lapsed) is granted
//!   with a fresh random [`LeaseToken`], told only in the reply to that
//!   claim; a claim while a lease is live is granted only to its holder
//!   presenting its token (a renewal);
//! - commands drive the car, and release, mode changes and the release of
//!   the emergency stop are granted, only with the holder's identity *and*
//!   its lease's token;
//! - anyone whose samples reach the vehicle may *engage* the emergency stop
//!   (by request or a command's flag): stopping is always safe. Which peers
//!   can reach it at all is the link's policy — in the secure mode only
//!   authenticated station principals (Zenoh's access control);
//! - anyone may ask for a key frame;
//! - only the holder may have the car put back at the start, and only at
//!   rest;
//! - the holder may offer control to another station
//!   ([`ControlAction::OfferControl`]); only that station may accept, and
//!   only while the offer stands; its acceptance is answered with the new
//!   lease's token, and the lease passes to it with its first command
//!   carrying that token — from that step on the old holder's commands are
//!   refused, and at no step is there no holder or two; an offer that nobody
//!   took up in its time lapses, the holder keeping control throughout;
//! - the holder, or anyone while nobody holds control, may raise a request
//!   for an operator's help; the gate raises one itself when a minimal-risk
//!   stop has brought the car to rest; the next lease granted answers it.
//!
//! In the minimal-risk stop the gate brakes; what it does with steering is
//! the caller's: in PTGC the tracker keeps following the rest of the last
//! predicted path ([`GateOutput::follow_path`]), in DC the last steering is
//! held.

use std::time::Duration;

use protocol::{
    Assistance, Command, ControlAction, ControlMode, ControlReply, ControlRequest, Id, LeaseToken,
    ReplyStatus, SafetyState, VehicleStamp,
};

use crate::envelope::{Clamped, Envelope, EnvelopeConfig};
use crate::vehicle::{AT_REST, Controls, VehicleParams};

mod handover;

use handover::{Help, Offer};

/// Extra brake pedal per m/s² the minimal-risk stop falls short of its
/// deceleration.
const STOP_BRAKE_GAIN: f64 = 0.15;

/// The gate's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateConfig {
    /// Without a fresh command for this long the link is degraded.
    pub degraded_after: Duration,
    /// Without a fresh command for this long the car stops.
    pub stop_after: Duration,
    /// The lease lapses after this long without a command or request from
    /// its holder; another station may then claim control.
    pub lease_timeout: Duration,
    /// Speed cap while degraded, m/s.
    pub degraded_speed: f64,
    /// Deceleration of the minimal-risk stop, m/s².
    pub stop_decel: f64,
    /// Brake pedal that should give [`Self::stop_decel`] (the gate presses
    /// harder when the car decelerates less).
    pub stop_brake: f64,
    /// The limits every command passes.
    pub envelope: EnvelopeConfig,
}

impl GateConfig {
    /// Defaults for `params`' car: degraded after 250 ms (five commands at
    /// 20 Hz), stop after 1 s, 5 m/s cap, 4 m/s² stop, Autoware's envelope.
    pub fn for_vehicle(params: &VehicleParams) -> Self {
        let stop_decel = 4.0;
        Self {
            degraded_after: Duration::from_millis(250),
            stop_after: Duration::from_secs(1),
            lease_timeout: Duration::from_secs(5),
            degraded_speed: 5.0,
            stop_decel,
            stop_brake: (stop_decel * params.mass / params.max_brake_force).clamp(0.0, 1.0),
            envelope: EnvelopeConfig::for_vehicle(params),
        }
    }

    /// The furthest the car travels from `speed` after the last command
    /// before it is at rest: at most `speed` until the stop begins, then the
    /// braking distance at [`Self::stop_decel`], plus 20 % for the brake's lag.
    pub fn stop_distance(&self, speed: f64) -> f64 {
        let v = speed.abs();
        1.2 * (v * self.stop_after.as_secs_f64() + v * v / (2.0 * self.stop_decel))
    }
}

/// What the gate lets through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateOutput {
    /// The gate's state.
    pub state: SafetyState,
    /// The controls to apply to the car, within the envelope.
    pub controls: Controls,
    /// Which of the envelope's limits acted on them.
    pub clamped: Clamped,
    /// In the minimal-risk stop: keep steering along the last predicted path
    /// (PTGC) rather than holding the last steering (DC).
    pub follow_path: bool,
}

/// Who holds control, with which token, since when it was last heard of,
/// and what of its was refused.
#[derive(Debug, Clone, PartialEq)]
struct Lease {
    holder: Id,
    token: LeaseToken,
    last_heard: VehicleStamp,
    refusals: u64,
    last_refusal: String,
}

impl Lease {
    fn is(&self, station: &Id, token: Option<LeaseToken>) -> bool {
        self.holder == *station && token == Some(self.token)
    }
}

/// What a control request did to the lease.
#[derive(Debug, Clone, PartialEq)]
pub enum LeaseChange {
    /// Nothing.
    None,
    /// A new lease was granted to this station.
    Granted(Id),
}

/// The gate.
#[derive(Debug, Clone)]
pub struct SafetyGate {
    config: GateConfig,
    mode: ControlMode,
    lease: Option<Lease>,
    last_command: Option<VehicleStamp>,
    e_stop: bool,
    /// The limits, with the command let through last.
    envelope: Envelope,
    offer: Option<Offer>,
    help: Option<Help>,
}

impl SafetyGate {
    /// A gate with no station in control, in `mode`.
    pub fn new(config: GateConfig, mode: ControlMode) -> Self {
        Self {
            config,
            mode,
            lease: None,
            last_command: None,
            e_stop: false,
            envelope: Envelope::new(
                config.envelope,
                Controls {
                    brake: 1.0,
                    ..Controls::default()
                },
            ),
            offer: None,
            help: None,
        }
    }

    /// The station the holder offered control to, while the offer stands
    /// at `now`.
    pub fn offered_to(&self, now: VehicleStamp) -> Option<&Id> {
        self.live_offer(now).map(|offer| &offer.to)
    }

    fn live_offer(&self, now: VehicleStamp) -> Option<&Offer> {
        self.live_lease(now)?;
        self.offer.as_ref().filter(|offer| offer.stands(now))
    }

    /// The open request for help, and how long it has waited at `now`.
    pub fn assistance(&self, now: VehicleStamp) -> Option<Assistance> {
        self.help.as_ref().map(|help| help.at(now))
    }

    /// Passes the lease to the station `command` comes from, if it accepted
    /// the standing offer and the command carries the token it was given:
    /// true where it did (a new lease: its commands count afresh).
    pub fn take_over(&mut self, command: &Command, now: VehicleStamp) -> bool {
        let Some(token) = self
            .live_offer(now)
            .filter(|offer| offer.to == command.station_id)
            .and_then(|offer| offer.token)
            .filter(|&token| command.lease == Some(token))
        else {
            return false;
        };
        // The watchdog runs on from the old holder's last command: the car
        // never waits for the new one's.
        self.lease = Some(Lease {
            holder: command.station_id.clone(),
            token,
            last_heard: now,
            refusals: 0,
            last_refusal: String::new(),
        });
        self.offer = None;
        self.help = None;
        true
    }

    /// The control framework in use.
    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    /// The station holding control, if its lease has not lapsed at `now`.
    pub fn controller(&self, now: VehicleStamp) -> Option<&Id> {
        self.live_lease(now).map(|lease| &lease.holder)
    }

    fn live_lease(&self, now: VehicleStamp) -> Option<&Lease> {
        self.lease.as_ref().filter(|lease| {
            now.checked_since(lease.last_heard)
                .is_none_or(|quiet| quiet <= self.config.lease_timeout)
        })
    }

    /// Whether `command` may drive the car at `now`: its station holds the
    /// live lease and the command carries that lease's token.
    pub fn admits(&self, command: &Command, now: VehicleStamp) -> bool {
        self.holds(&command.station_id, command.lease, now)
    }

    /// Whether `station` may steer what the vehicle sends it (the video's
    /// rate) at `now`: anyone while nobody holds control, else only the
    /// holder with its lease's token.
    pub fn may_steer_feedback(
        &self,
        station: &Id,
        token: Option<LeaseToken>,
        now: VehicleStamp,
    ) -> bool {
        self.live_lease(now).is_none() || self.holds(station, token, now)
    }

    fn holds(&self, station: &Id, token: Option<LeaseToken>, now: VehicleStamp) -> bool {
        self.live_lease(now)
            .is_some_and(|lease| lease.is(station, token))
    }

    /// The live lease holder's refusals in this lease and why the last one
    /// was refused, for the state the vehicle publishes.
    pub fn holder_refusals(&self, now: VehicleStamp) -> (u64, &str) {
        self.live_lease(now).map_or((0, ""), |lease| {
            (lease.refusals, lease.last_refusal.as_str())
        })
    }

    /// Counts a refusal of something the live lease holder sent (with its
    /// token), so the holder learns from the state why it does not drive.
    pub fn note_holder_refusal(&mut self, now: VehicleStamp, reason: &str) {
        let live = self.live_lease(now).is_some();
        if let Some(lease) = self.lease.as_mut().filter(|_| live) {
            lease.refusals += 1;
            lease.last_refusal = truncated(reason, 256);
        }
    }

    /// Takes an accepted (aligned) command from the lease holder: it keeps
    /// the watchdog and the lease alive while the operator holds the dead-man
    /// switch, and its e-stop flag latches the emergency stop. Commands from
    /// any other station change nothing.
    pub fn on_command(&mut self, command: &Command, now: VehicleStamp) {
        if command.e_stop {
            self.e_stop = true;
        }
        if !self.admits(command, now) {
            return;
        }
        if let Some(lease) = self.lease.as_mut() {
            lease.last_heard = now;
        }
        if command.deadman {
            self.last_command = Some(now);
        }
    }

    /// Answers a control request; `fresh` is the token a new lease gets
    /// (random, from the caller), `speed` the car's now (m/s). The reply to
    /// a granted claim carries the lease's token, and so does the reply to
    /// a granted acceptance of an offer (the new lease's); no other reply
    /// does.
    pub fn on_request(
        &mut self,
        request: &ControlRequest,
        now: VehicleStamp,
        fresh: LeaseToken,
        speed: f64,
    ) -> (ControlReply, LeaseChange) {
        let station = &request.station_id;
        let is_holder = self.holds(station, request.lease, now);
        let (outcome, change) = self.decide(request, now, fresh, speed);
        if is_holder && let Some(lease) = self.lease.as_mut() {
            lease.last_heard = now;
        }
        let (status, reason) = match outcome {
            Ok(()) => (ReplyStatus::Accepted, String::new()),
            Err(reason) => (ReplyStatus::Rejected, reason),
        };
        if status == ReplyStatus::Rejected && is_holder {
            self.note_holder_refusal(now, &reason);
        }
        let granted_claim = status == ReplyStatus::Accepted
            && matches!(
                request.action,
                ControlAction::Claim | ControlAction::AcceptControl
            );
        let token = match request.action {
            ControlAction::AcceptControl => self.offer.as_ref().and_then(|offer| offer.token),
            _ => self.lease.as_ref().map(|lease| lease.token),
        };
        let reply = ControlReply {
            request_id: request.request_id,
            status,
            reason,
            controller_id: self.controller(now).cloned(),
            mode: self.mode,
            safety: self.state(now),
            lease: token.filter(|_| granted_claim),
            lease_lapses_in: self.lapses_in(now),
        };
        (reply, change)
    }

    /// What `request` does (the gate changed accordingly), or why it is
    /// refused; and what became of the lease.
    fn decide(
        &mut self,
        request: &ControlRequest,
        now: VehicleStamp,
        fresh: LeaseToken,
        speed: f64,
    ) -> (Result<(), String>, LeaseChange) {
        let station = &request.station_id;
        let holder = self.controller(now).cloned();
        let is_holder = self.holds(station, request.lease, now);
        let mut change = LeaseChange::None;
        let outcome = match &request.action {
            ControlAction::Claim => self
                .claim(station, request.lease, now, fresh)
                .map(|granted| {
                    if granted {
                        change = LeaseChange::Granted(station.clone());
                    }
                }),
            ControlAction::Release if is_holder => {
                self.lease = None;
                self.last_command = None;
                self.offer = None;
                Ok(())
            }
            ControlAction::SetMode(mode) if is_holder => {
                self.mode = *mode;
                Ok(())
            }
            // Anyone may stop the car.
            ControlAction::EngageEStop => {
                self.e_stop = true;
                Ok(())
            }
            ControlAction::ReleaseEStop if is_holder => {
                self.e_stop = false;
                Ok(())
            }
            ControlAction::RequestKeyFrame { .. } => Ok(()),
            ControlAction::OfferControl { to, .. } if is_holder && to == station => {
                Err("control is offered to another station, not to its holder".to_owned())
            }
            ControlAction::OfferControl { to, timeout } if is_holder => {
                self.offer = Some(Offer::new(to.clone(), now, *timeout));
                Ok(())
            }
            ControlAction::AcceptControl => self.accept(station, now, fresh),
            ControlAction::RequestAssistance { reason } if is_holder || holder.is_none() => {
                self.raise_help(reason, now);
                Ok(())
            }
            ControlAction::ResetToStart if is_holder && speed.abs() < AT_REST => Ok(()),
            ControlAction::ResetToStart if is_holder => Err(format!(
                "the car is moving ({:.1} m/s): it is put back at the start only at rest",
                speed.abs()
            )),
            ControlAction::Release
            | ControlAction::SetMode(_)
            | ControlAction::ReleaseEStop
            | ControlAction::ResetToStart
            | ControlAction::OfferControl { .. }
            | ControlAction::RequestAssistance { .. } => {
                Err(not_the_holder(holder.as_ref(), station))
            }
        };
        (outcome, change)
    }

    /// How long until the live lease lapses unless its holder is heard
    /// from.
    fn lapses_in(&self, now: VehicleStamp) -> Option<Duration> {
        let lease = self.live_lease(now)?;
        let quiet = now.checked_since(lease.last_heard).unwrap_or_default();
        Some(self.config.lease_timeout.saturating_sub(quiet))
    }

    /// `station` accepts the standing offer: the new lease's token (the
    /// same one if it accepts again, its first answer lost).
    fn accept(&mut self, station: &Id, now: VehicleStamp, fresh: LeaseToken) -> Result<(), String> {
        let live = self.live_offer(now).is_some();
        match self.offer.as_mut() {
            Some(offer) if live && offer.to == *station => {
                offer.token.get_or_insert(fresh);
                Ok(())
            }
            Some(offer) if live => Err(format!("control is offered to {}", offer.to)),
            _ => Err(format!("no offer of control to {station} stands")),
        }
    }

    /// Raises a request for help, or gives an open one its new reason (it
    /// keeps waiting from when it was raised).
    fn raise_help(&mut self, reason: &str, now: VehicleStamp) {
        let reason = truncated(reason, 256);
        match self.help.as_mut() {
            Some(help) => help.reason = reason,
            None => self.help = Some(Help::new(reason, now)),
        }
    }

    /// A claim by `station` with `token`: a new lease (true) where none is
    /// live, a renewal (false) by the holder with its token, else refused.
    fn claim(
        &mut self,
        station: &Id,
        token: Option<LeaseToken>,
        now: VehicleStamp,
        fresh: LeaseToken,
    ) -> Result<bool, String> {
        match self.live_lease(now) {
            Some(lease) if lease.is(station, token) => Ok(false),
            Some(lease) if lease.holder == *station => Err(format!(
                "{station} holds control; claiming it again needs that lease's token"
            )),
            Some(lease) => Err(format!("{} holds control", lease.holder)),
            None => {
                self.lease = Some(Lease {
                    holder: station.clone(),
                    token: fresh,
                    last_heard: now,
                    refusals: 0,
                    last_refusal: String::new(),
                });
                // A new lease starts without a command: the car holds still
                // until the first one arrives.
                self.last_command = None;
                self.offer = None;
                // A station took the car: whoever asked for help has it.
                self.help = None;
                Ok(true)
            }
        }
    }

    /// The gate's state at `now`.
    pub fn state(&self, now: VehicleStamp) -> SafetyState {
        if self.e_stop {
            return SafetyState::EStop;
        }
        if self.live_lease(now).is_none() {
            return SafetyState::Idle;
        }
        let Some(last) = self.last_command else {
            // Control claimed, no command yet: nothing to follow.
            return SafetyState::Idle;
        };
        match now.checked_since(last) {
            Some(quiet) if quiet > self.config.stop_after => SafetyState::MinimalRiskStop,
            Some(quiet) if quiet > self.config.degraded_after => SafetyState::Degraded,
            _ => SafetyState::Nominal,
        }
    }

    /// What the car gets of `wanted` (what DC or PTGC asks for) at `now`,
    /// the car at `speed` and `accel`, over a step of `dt` seconds: the
    /// gate's state decides, the emergency brake (`emergency_brake`: the
    /// collision check's, [`crate::collision`]) presses the brake fully,
    /// and the envelope limits the result.
    pub fn apply(
        &mut self,
        now: VehicleStamp,
        wanted: Controls,
        car: Motion,
        dt: f64,
        emergency_brake: bool,
    ) -> GateOutput {
        let state = self.state(now);
        let speed = car.speed;
        if state == SafetyState::MinimalRiskStop && speed.abs() < AT_REST && self.help.is_none() {
            let holder = self
                .controller(now)
                .map_or("nobody".to_owned(), Id::to_string);
            self.raise_help(
                &format!("minimal-risk stop: no commands from {holder}"),
                now,
            );
        }
        let mut controls = self.by_state(state, wanted.sanitized(), car);
        if emergency_brake {
            controls.throttle = 0.0;
            controls.brake = 1.0;
        }
        let (controls, clamped) = self.envelope.apply(controls, speed, dt);
        GateOutput {
            state,
            controls,
            clamped,
            follow_path: state == SafetyState::MinimalRiskStop && self.mode == ControlMode::Ptgc,
        }
    }

    /// What the gate in `state` makes of `wanted`.
    fn by_state(&self, state: SafetyState, wanted: Controls, car: Motion) -> Controls {
        let c = self.config;
        let applied = self.envelope.previous();
        let Motion { speed, accel } = car;
        match state {
            SafetyState::EStop | SafetyState::Idle => Controls {
                steering: applied.steering,
                throttle: 0.0,
                brake: 1.0,
                reverse: applied.reverse,
            },
            SafetyState::MinimalRiskStop => Controls {
                steering: if self.mode == ControlMode::Ptgc {
                    wanted.steering
                } else {
                    applied.steering
                },
                throttle: 0.0,
                brake: if speed.abs() < AT_REST {
                    1.0
                } else {
                    // Press harder while the car decelerates less than asked.
                    let shortfall = c.stop_decel + accel;
                    (c.stop_brake + STOP_BRAKE_GAIN * shortfall).clamp(c.stop_brake / 2.0, 1.0)
                },
                reverse: applied.reverse,
            },
            SafetyState::Degraded if speed > c.degraded_speed => Controls {
                throttle: 0.0,
                brake: wanted
                    .brake
                    .max((0.25 * (speed - c.degraded_speed)).min(c.stop_brake)),
                ..wanted
            },
            SafetyState::Degraded | SafetyState::Nominal => wanted,
        }
    }

    /// The envelope's limits and what they did.
    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }
}

/// The car's motion as the gate needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Speed, m/s.
    pub speed: f64,
    /// Longitudinal acceleration, m/s².
    pub accel: f64,
}

/// Why a request that needs the lease is refused.
fn not_the_holder(holder: Option<&Id>, station: &Id) -> String {
    match holder {
        Some(holder) if holder == station => "no valid lease token".to_owned(),
        Some(holder) => format!("{holder} holds control"),
        None => "claim control first".to_owned(),
    }
}

/// `text` cut to at most `max` bytes, at a character boundary.
fn truncated(text: &str, max: usize) -> String {
    let mut end = text.len().min(max);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    text[..end].to_owned()
}

#[cfg(test)]
mod tests;
