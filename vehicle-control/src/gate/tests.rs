//! The gate's rules, each tried as a station (or a forger) would.

use std::collections::HashMap;

use super::*;
use crate::envelope::Limit;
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
            reverse: false,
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
    let out = b
        .gate
        .apply(at(30), command_controls(), motion(3.0, 0.0), 0.01, false);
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
        reverse: false,
    }
}

fn motion(speed: f64, accel: f64) -> Motion {
    Motion { speed, accel }
}

#[test]
fn commands_pass_the_envelope_and_the_degraded_speed_cap() {
    let mut b = Bench::new();
    b.ask("a", ControlAction::Claim, 0);
    b.gate.on_command(&b.command("a", false), at(0));
    let gate = &mut b.gate;
    let out = gate.apply(at(10), command_controls(), motion(2.0, 0.0), 0.01, false);
    let params = VehicleParams::default();
    assert!(
        (out.controls.steering * params.max_steer - 0.01).abs() < 1e-12,
        "1 rad/s over 10 ms"
    );
    assert!(out.clamped.by(Limit::SteerRate));
    assert_eq!(gate.envelope().counts().of(Limit::SteerRate), 1);
    let out = gate.apply(at(400), command_controls(), motion(9.0, 0.0), 0.01, false);
    assert_eq!(out.state, SafetyState::Degraded);
    assert_eq!(out.controls.throttle, 0.0);
    assert!(out.controls.brake > 0.0, "brakes down to the cap");
    let out = gate.apply(at(1_200), command_controls(), motion(9.0, 0.0), 0.01, false);
    assert!(out.follow_path && out.controls.brake > 0.4);
}

#[test]
fn the_emergency_brake_presses_fully_in_every_state() {
    let mut b = Bench::new();
    b.ask("a", ControlAction::Claim, 0);
    b.gate.on_command(&b.command("a", false), at(0));
    for now in [10, 400, 1_200] {
        let out = b
            .gate
            .apply(at(now), command_controls(), motion(9.0, 0.0), 0.01, true);
        assert_eq!((out.controls.throttle, out.controls.brake), (0.0, 1.0));
    }
}

fn offer(to: &str, ms: u64) -> ControlAction {
    ControlAction::OfferControl {
        to: id(to),
        timeout: Duration::from_millis(ms),
    }
}

/// `station`'s command taken as the agent takes it: a hand-over first.
fn drive(b: &mut Bench, station: &str, now: u64) -> bool {
    let command = b.command(station, false);
    b.gate.take_over(&command, at(now));
    let admitted = b.gate.admits(&command, at(now));
    b.gate.on_command(&command, at(now));
    admitted
}

#[test]
fn control_passes_with_the_receiver_s_first_command_never_without_a_holder() {
    let mut b = Bench::new();
    b.ask("a", ControlAction::Claim, 0);
    assert!(drive(&mut b, "a", 50));
    assert_eq!(
        b.ask("a", offer("b", 5_000), 100).status,
        ReplyStatus::Accepted
    );
    assert_eq!(b.gate.offered_to(at(150)), Some(&id("b")));
    let accepted = b.ask("b", ControlAction::AcceptControl, 200);
    assert_eq!(
        accepted.status,
        ReplyStatus::Accepted,
        "{}",
        accepted.reason
    );
    let token = accepted
        .lease
        .expect("the receiver gets the new lease's token");
    assert_ne!(Some(token), b.gate.lease.as_ref().map(|l| l.token));
    // Accepting again (the first answer lost) gives the same token.
    assert_eq!(
        b.ask("b", ControlAction::AcceptControl, 210).lease,
        Some(token)
    );
    // Until the receiver's first command, the holder drives.
    assert_eq!(accepted.controller_id, Some(id("a")));
    assert!(drive(&mut b, "a", 250));
    assert!(
        drive(&mut b, "b", 300),
        "the receiver's first command drives"
    );
    assert_eq!(b.gate.controller(at(300)), Some(&id("b")));
    assert_eq!(b.gate.offered_to(at(300)), None);
    // The watchdog ran on: the car was never without a command to follow.
    assert_eq!(b.gate.state(at(300)), SafetyState::Nominal);
    // From that step on, the old holder's commands are refused.
    assert!(!drive(&mut b, "a", 310));
    assert_eq!(
        b.ask("a", ControlAction::Release, 320).reason,
        "b holds control"
    );
    assert!(drive(&mut b, "b", 350));
}

#[test]
fn an_offer_nobody_takes_up_leaves_the_holder_in_control() {
    let mut b = Bench::new();
    b.ask("a", ControlAction::Claim, 0);
    drive(&mut b, "a", 10);
    // Only the holder offers, and not to itself.
    assert_eq!(b.ask("b", offer("c", 1_000), 20).reason, "a holds control");
    assert_eq!(
        b.ask("a", offer("a", 1_000), 30).status,
        ReplyStatus::Rejected
    );
    b.ask("a", offer("b", 1_000), 100);
    // Another station cannot take it up, nor can a forged token.
    assert_eq!(
        b.ask("c", ControlAction::AcceptControl, 200).reason,
        "control is offered to b"
    );
    b.tokens.insert("b".into(), LeaseToken::new(42).unwrap());
    assert!(!drive(&mut b, "b", 250));
    // The offer lapses: too late to accept, and the holder drove on.
    drive(&mut b, "a", 1_000);
    assert_eq!(b.gate.offered_to(at(1_101)), None);
    let late = b.ask("b", ControlAction::AcceptControl, 1_150);
    assert_eq!(
        (late.status, late.reason.as_str(), late.lease),
        (
            ReplyStatus::Rejected,
            "no offer of control to b stands",
            None
        )
    );
    assert_eq!(b.gate.controller(at(1_200)), Some(&id("a")));
    assert!(drive(&mut b, "a", 1_200));
    // An accepted offer whose receiver never drives lapses the same way.
    b.ask("a", offer("b", 500), 1_300);
    b.ask("b", ControlAction::AcceptControl, 1_350);
    drive(&mut b, "a", 1_700);
    assert!(!drive(&mut b, "b", 1_900), "the offer lapsed at 1.8 s");
    assert_eq!(b.gate.controller(at(1_900)), Some(&id("a")));
    // Releasing withdraws an offer.
    b.ask("a", offer("b", 5_000), 2_000);
    b.ask("a", ControlAction::Release, 2_100);
    assert_eq!(b.gate.offered_to(at(2_100)), None);
}

#[test]
fn help_is_asked_for_by_the_holder_or_a_stopped_car_and_answered_by_a_claim() {
    let mut b = Bench::new();
    // Anyone while nobody holds control.
    let ask = |reason: &str| ControlAction::RequestAssistance {
        reason: reason.to_owned(),
    };
    assert_eq!(
        b.ask("x", ask("blocked lane"), 0).status,
        ReplyStatus::Accepted
    );
    let help = b.gate.assistance(at(1_500)).unwrap();
    assert_eq!(
        (help.reason.as_str(), help.waited),
        ("blocked lane", Duration::from_millis(1_500))
    );
    // The first claim takes it; the second is refused.
    assert_eq!(
        b.ask("a", ControlAction::Claim, 2_000).status,
        ReplyStatus::Accepted
    );
    assert_eq!(
        b.ask("b", ControlAction::Claim, 2_001).status,
        ReplyStatus::Rejected
    );
    assert_eq!(b.gate.assistance(at(2_001)), None, "answered");
    // While a lease is live, only its holder asks.
    assert_eq!(b.ask("b", ask("me"), 2_100).reason, "a holds control");
    assert_eq!(
        b.ask("a", ask("hand me over"), 2_200).status,
        ReplyStatus::Accepted
    );
    b.ask("a", ControlAction::Release, 2_300);
    assert!(
        b.gate.assistance(at(2_300)).is_some(),
        "open until answered"
    );
    b.ask("c", ControlAction::Claim, 2_400);
    assert_eq!(b.gate.assistance(at(2_400)), None);
}

#[test]
fn a_car_the_watchdog_stopped_asks_for_help_and_a_refused_claim_says_when_the_lease_lapses() {
    let mut b = Bench::new();
    b.ask("a", ControlAction::Claim, 0);
    drive(&mut b, "a", 100);
    let controls = Controls::default();
    b.gate
        .apply(at(1_200), controls, motion(3.0, -4.0), 0.005, false);
    assert_eq!(b.gate.assistance(at(1_200)), None, "still moving");
    b.gate
        .apply(at(2_000), controls, motion(0.0, 0.0), 0.005, false);
    let help = b.gate.assistance(at(2_000)).unwrap();
    assert_eq!(help.reason, "minimal-risk stop: no commands from a");
    // A restarted station a, without its token, learns how long to wait.
    b.tokens.clear();
    let refused = b.ask("a", ControlAction::Claim, 3_000);
    assert_eq!(
        (refused.status, refused.lease_lapses_in),
        (ReplyStatus::Rejected, Some(Duration::from_millis(2_100)))
    );
    let claimed = b.ask("a", ControlAction::Claim, 5_200);
    assert_eq!(claimed.status, ReplyStatus::Accepted);
    assert_eq!(b.gate.assistance(at(5_200)), None);
}
