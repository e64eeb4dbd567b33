//! The safety gate between the controllers and the car: who may drive (a
//! lease held by one station at a time), what happens when commands stop (a
//! watchdog: degraded with a speed cap, then a minimal-risk stop), a latched
//! emergency stop that only a deliberate release clears, and steering-rate
//! and acceleration limits on whatever DC or PTGC asks for.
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
//!   rest.
//!
//! In the minimal-risk stop the gate brakes; what it does with steering is
//! the caller's: in PTGC the tracker keeps following the rest of the last
//! predicted path ([`GateOutput::follow_path`]), in DC the last steering is
//! held.

use std::time::Duration;

use protocol::{
    Command, ControlAction, ControlMode, ControlReply, ControlRequest, Id, LeaseToken, ReplyStatus,
    SafetyState, VehicleStamp,
};

use crate::vehicle::{Controls, VehicleParams};

/// Below this speed the car counts as at rest, m/s.
const AT_REST: f64 = 0.1;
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
    /// Fastest change of normalised steering, 1/s.
    pub max_steering_rate: f64,
    /// Largest acceleration the throttle may cause, m/s².
    pub max_accel: f64,
}

impl GateConfig {
    /// Defaults for `params`' car: degraded after 250 ms (five commands at
    /// 20 Hz), stop after 1 s, 5 m/s cap, 4 m/s² stop, full lock in 0.5 s,
    /// 3 m/s² at most.
    pub fn for_vehicle(params: &VehicleParams) -> Self {
        let stop_decel = 4.0;
        Self {
            degraded_after: Duration::from_millis(250),
            stop_after: Duration::from_secs(1),
            lease_timeout: Duration::from_secs(5),
            degraded_speed: 5.0,
            stop_decel,
            stop_brake: (stop_decel * params.mass / params.max_brake_force).clamp(0.0, 1.0),
            max_steering_rate: 2.0,
            max_accel: 3.0,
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
    /// The controls to apply to the car.
    pub controls: Controls,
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
    applied: Controls,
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
            applied: Controls {
                brake: 1.0,
                ..Controls::default()
            },
        }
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
    /// a granted claim carries the lease's token; no other reply does.
    pub fn on_request(
        &mut self,
        request: &ControlRequest,
        now: VehicleStamp,
        fresh: LeaseToken,
        speed: f64,
    ) -> (ControlReply, LeaseChange) {
        let station = &request.station_id;
        let holder = self.controller(now).cloned();
        let is_holder = self.holds(station, request.lease, now);
        let mut change = LeaseChange::None;
        let outcome: Result<(), String> = match &request.action {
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
            ControlAction::ResetToStart if is_holder && speed.abs() < AT_REST => Ok(()),
            ControlAction::ResetToStart if is_holder => Err(format!(
                "the car is moving ({:.1} m/s): it is put back at the start only at rest",
                speed.abs()
            )),
            ControlAction::Release
            | ControlAction::SetMode(_)
            | ControlAction::ReleaseEStop
            | ControlAction::ResetToStart => Err(not_the_holder(holder.as_ref(), station)),
        };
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
        let granted_claim =
            status == ReplyStatus::Accepted && request.action == ControlAction::Claim;
        let reply = ControlReply {
            request_id: request.request_id,
            status,
            reason,
            controller_id: self.controller(now).cloned(),
            mode: self.mode,
            safety: self.state(now),
            lease: self
                .lease
                .as_ref()
                .filter(|_| granted_claim)
                .map(|lease| lease.token),
        };
        (reply, change)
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

    /// Limits `wanted` (what DC or PTGC asks for) for the car at `speed`
    /// and `accel` over a step of `dt` seconds.
    pub fn apply(
        &mut self,
        now: VehicleStamp,
        wanted: Controls,
        speed: f64,
        accel: f64,
        dt: f64,
    ) -> GateOutput {
        let state = self.state(now);
        let wanted = wanted.sanitized();
        let c = self.config;
        let hold = Controls {
            steering: self.applied.steering,
            throttle: 0.0,
            brake: 1.0,
        };
        let mut controls = match state {
            SafetyState::EStop | SafetyState::Idle => hold,
            SafetyState::MinimalRiskStop => Controls {
                steering: if self.mode == ControlMode::Ptgc {
                    wanted.steering
                } else {
                    self.applied.steering
                },
                throttle: 0.0,
                brake: if speed.abs() < AT_REST {
                    1.0
                } else {
                    // Press harder while the car decelerates less than asked.
                    let shortfall = c.stop_decel + accel;
                    (c.stop_brake + STOP_BRAKE_GAIN * shortfall).clamp(c.stop_brake / 2.0, 1.0)
                },
            },
            SafetyState::Degraded if speed > c.degraded_speed => Controls {
                throttle: 0.0,
                brake: wanted
                    .brake
                    .max((0.25 * (speed - c.degraded_speed)).min(c.stop_brake)),
                ..wanted
            },
            SafetyState::Degraded | SafetyState::Nominal => wanted,
        };
        if accel > c.max_accel && controls.throttle > 0.0 {
            controls.throttle *= c.max_accel / accel;
        }
        let step = c.max_steering_rate * dt;
        controls.steering =
            self.applied.steering + (controls.steering - self.applied.steering).clamp(-step, step);
        self.applied = controls;
        GateOutput {
            state,
            controls,
            follow_path: state == SafetyState::MinimalRiskStop && self.mode == ControlMode::Ptgc,
        }
    }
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
mod tests {
    use std::collections::HashMap;

    use super::*;
    use protocol::StationStamp;

    fn id(name: &str) -> Id {
        Id::new(name).unwrap()
    }

    fn at(ms: u64) -> VehicleStamp {
        VehicleStamp::from_nanos(ms * 1_000_000)
    }

    /// The gate and the lease tokens stations were given.
    struct Bench {
        gate: SafetyGate,
        tokens: HashMap<String, LeaseToken>,
        next_token: u64,
        /// The car's speed the requests see, m/s.
        speed: f64,
    }

    impl Bench {
        fn new() -> Self {
            Self {
                gate: SafetyGate::new(
                    GateConfig::for_vehicle(&VehicleParams::default()),
                    ControlMode::Ptgc,
                ),
                tokens: HashMap::new(),
                next_token: 0xC0FFEE,
                speed: 0.0,
            }
        }

        /// `station` asks for `action` with the token it was given, if any.
        fn ask(&mut self, station: &str, action: ControlAction, now: u64) -> ControlReply {
            let lease = self.tokens.get(station).copied();
            self.send(station, action, lease, now)
        }

        /// Someone asks for `action` in `station`'s name, with `lease`.
        fn send(
            &mut self,
            station: &str,
            action: ControlAction,
            lease: Option<LeaseToken>,
            now: u64,
        ) -> ControlReply {
            self.next_token += 1;
            let request = ControlRequest {
                station_id: id(station),
                request_id: 1,
                action,
                lease,
            };
            let fresh = LeaseToken::new(self.next_token).unwrap();
            let (reply, _) = self.gate.on_request(&request, at(now), fresh, self.speed);
            if let Some(token) = reply.lease {
                self.tokens.insert(station.to_owned(), token);
            }
            reply
        }

        /// `station`'s command, with the token it was given, if any.
        fn command(&self, station: &str, e_stop: bool) -> Command {
            Command {
                station_id: id(station),
                seq: 1,
                station_stamp: StationStamp::from_nanos(0),
                steering: 0.5,
                throttle: 0.6,
                brake: 0.0,
                echo: None,
                e_stop,
                deadman: true,
                lease: self.tokens.get(station).copied(),
            }
        }
    }

    #[test]
    fn one_station_holds_the_lease_until_it_releases_or_lapses() {
        let mut b = Bench::new();
        // Before anyone holds control, any station's reports steer the video.
        assert!(b.gate.may_steer_feedback(&id("b"), None, at(0)));
        let reply = b.ask("a", ControlAction::Claim, 0);
        assert_eq!(reply.status, ReplyStatus::Accepted);
        assert!(reply.lease.is_some(), "the claimer gets its token");
        let reply = b.ask("b", ControlAction::Claim, 100);
        assert_eq!(
            (reply.status, reply.reason.as_str(), reply.lease),
            (ReplyStatus::Rejected, "a holds control", None)
        );
        assert!(b.gate.admits(&b.command("a", false), at(100)));
        assert!(!b.gate.admits(&b.command("b", false), at(100)));
        let reply = b.ask("b", ControlAction::SetMode(ControlMode::Dc), 200);
        assert_eq!(reply.status, ReplyStatus::Rejected);
        assert_eq!(b.gate.mode(), ControlMode::Ptgc);
        // Silent for longer than the lease: another station may take over.
        let reply = b.ask("b", ControlAction::Claim, 5_300);
        assert_eq!(reply.status, ReplyStatus::Accepted);
        assert_eq!(reply.controller_id, Some(id("b")));
        let reply = b.ask("b", ControlAction::Release, 5_400);
        assert_eq!(
            (reply.status, reply.controller_id),
            (ReplyStatus::Accepted, None)
        );
        assert_eq!(b.gate.state(at(5_400)), SafetyState::Idle);
    }

    #[test]
    fn the_holder_identity_without_its_token_is_no_credential() {
        let mut b = Bench::new();
        b.ask("a", ControlAction::Claim, 0);
        b.gate.on_command(&b.command("a", false), at(10));
        let real = b.tokens["a"];
        // A forger says "a" but has no token, or a guessed one.
        for lease in [None, LeaseToken::new(real.get() ^ 1)] {
            for action in [
                ControlAction::SetMode(ControlMode::Dc),
                ControlAction::Release,
                ControlAction::Claim,
            ] {
                let reply = b.send("a", action.clone(), lease, 20);
                assert_eq!(reply.status, ReplyStatus::Rejected, "{action:?}");
                assert_eq!(reply.lease, None);
            }
            let mut forged = b.command("a", false);
            forged.lease = lease;
            assert!(!b.gate.admits(&forged, at(20)));
        }
        assert_eq!(b.gate.mode(), ControlMode::Ptgc);
        assert_eq!(b.gate.controller(at(20)), Some(&id("a")));
        assert_eq!(b.tokens["a"], real);
        // Nor does it steer the video's rate; the holder does.
        assert!(!b.gate.may_steer_feedback(&id("a"), None, at(20)));
        assert!(!b.gate.may_steer_feedback(&id("b"), Some(real), at(20)));
        assert!(b.gate.may_steer_feedback(&id("a"), Some(real), at(20)));
        // The holder renews its claim with its token and keeps it.
        let reply = b.ask("a", ControlAction::Claim, 30);
        assert_eq!(
            (reply.status, reply.lease),
            (ReplyStatus::Accepted, Some(real))
        );
        // What the holder sends and is refused is reported to it.
        b.gate.note_holder_refusal(at(40), "stale");
        assert_eq!(b.gate.holder_refusals(at(40)), (1, "stale"));
    }

    #[test]
    fn the_watchdog_degrades_then_stops() {
        let mut b = Bench::new();
        b.ask("a", ControlAction::Claim, 0);
        assert_eq!(b.gate.state(at(10)), SafetyState::Idle, "no command yet");
        b.gate.on_command(&b.command("a", false), at(50));
        assert_eq!(b.gate.state(at(100)), SafetyState::Nominal);
        assert_eq!(b.gate.state(at(400)), SafetyState::Degraded);
        assert_eq!(b.gate.state(at(1_100)), SafetyState::MinimalRiskStop);
        b.gate.on_command(&b.command("a", false), at(1_150));
        assert_eq!(
            b.gate.state(at(1_160)),
            SafetyState::Nominal,
            "commands are back"
        );
        // Commands from another station do not feed the watchdog.
        b.gate.on_command(&b.command("b", false), at(1_500));
        assert_eq!(b.gate.state(at(1_500)), SafetyState::Degraded);
        // Nor do commands without the dead-man switch held.
        let mut loose = b.command("a", false);
        loose.deadman = false;
        b.gate.on_command(&loose, at(2_100));
        assert_eq!(b.gate.state(at(2_200)), SafetyState::MinimalRiskStop);
    }

    #[test]
    fn only_the_holder_has_the_car_put_back_and_only_at_rest() {
        let mut b = Bench::new();
        let reply = b.ask("a", ControlAction::ResetToStart, 0);
        assert_eq!(reply.status, ReplyStatus::Rejected);
        assert_eq!(reply.reason, "claim control first");
        b.ask("a", ControlAction::Claim, 10);
        let reply = b.ask("b", ControlAction::ResetToStart, 20);
        assert_eq!(reply.reason, "a holds control");
        b.speed = 3.0;
        let reply = b.ask("a", ControlAction::ResetToStart, 30);
        assert_eq!(reply.status, ReplyStatus::Rejected);
        assert!(
            reply.reason.contains("moving (3.0 m/s)"),
            "{}",
            reply.reason
        );
        b.speed = 0.02;
        let reply = b.ask("a", ControlAction::ResetToStart, 40);
        assert_eq!(reply.status, ReplyStatus::Accepted, "{}", reply.reason);
    }

    #[test]
    fn the_e_stop_latches_until_a_deliberate_release_by_the_holder() {
        let mut b = Bench::new();
        b.ask("a", ControlAction::Claim, 0);
        b.gate.on_command(&b.command("a", false), at(10));
        b.gate.on_command(&b.command("b", true), at(20));
        assert_eq!(
            b.gate.state(at(20)),
            SafetyState::EStop,
            "anyone may stop the car"
        );
        b.gate.on_command(&b.command("a", false), at(30));
        assert_eq!(
            b.gate.state(at(30)),
            SafetyState::EStop,
            "commands do not clear it"
        );
        let out = b.gate.apply(at(30), command_controls(), 3.0, 0.0, 0.01);
        assert_eq!((out.controls.throttle, out.controls.brake), (0.0, 1.0));
        let reply = b.ask("b", ControlAction::ReleaseEStop, 40);
        assert_eq!(reply.status, ReplyStatus::Rejected);
        // Nor may anyone who only says it is the holder.
        let reply = b.send("a", ControlAction::ReleaseEStop, None, 45);
        assert_eq!(reply.status, ReplyStatus::Rejected);
        assert_eq!(b.gate.state(at(45)), SafetyState::EStop);
        let reply = b.ask("a", ControlAction::ReleaseEStop, 50);
        assert_eq!(
            (reply.status, reply.safety),
            (ReplyStatus::Accepted, SafetyState::Nominal)
        );
    }

    fn command_controls() -> Controls {
        Controls {
            steering: 1.0,
            throttle: 1.0,
            brake: 0.0,
        }
    }

    #[test]
    fn steering_rate_acceleration_and_degraded_speed_are_limited() {
        let mut b = Bench::new();
        b.ask("a", ControlAction::Claim, 0);
        b.gate.on_command(&b.command("a", false), at(0));
        let gate = &mut b.gate;
        let out = gate.apply(at(10), command_controls(), 2.0, 0.0, 0.01);
        assert!(
            (out.controls.steering - 0.02).abs() < 1e-12,
            "2/s over 10 ms"
        );
        let out = gate.apply(at(20), command_controls(), 2.0, 6.0, 0.01);
        assert!(
            (out.controls.throttle - 0.5).abs() < 1e-12,
            "6 m/s² halved to 3"
        );
        let out = gate.apply(at(400), command_controls(), 9.0, 0.0, 0.01);
        assert_eq!(out.state, SafetyState::Degraded);
        assert_eq!(out.controls.throttle, 0.0);
        assert!(out.controls.brake > 0.0, "brakes down to the cap");
        let out = gate.apply(at(1_200), command_controls(), 9.0, 0.0, 0.01);
        assert!(out.follow_path && out.controls.brake > 0.4);
    }
}
