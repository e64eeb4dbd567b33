//! The station's core, sans-IO: it keeps the newest state received (an
//! older one is dropped, never shown late), and turns the operator's input
//! into commands that echo the vehicle stamp of what was on the screen, so
//! the vehicle can measure the loop delay on its own clock. What is on the
//! screen is the state, or the video frame for an operator who drives by
//! the video ([`EchoSource`]).

use std::time::Duration;

use protocol::{
    Command, ControlAction, ControlReply, ControlRequest, Echo, Id, LeaseToken, PartArrival,
    StationStamp, VehicleStamp, VehicleState, VideoReport,
};

use crate::operator::{DriverInput, View};

/// The newest state and when it arrived.
#[derive(Debug, Clone, PartialEq)]
struct Shown {
    state: VehicleState,
    at: StationStamp,
}

/// The buttons a command carries besides the driving input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Buttons {
    /// The emergency stop is pressed.
    pub e_stop: bool,
    /// The deadman button is held.
    pub deadman: bool,
}

impl Buttons {
    /// No emergency stop, the deadman held: what a station without those
    /// buttons (the simulated operator) sends.
    pub const DRIVING: Self = Self {
        e_stop: false,
        deadman: true,
    };
}

/// What a command's echo refers to: what the operator reacts to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum EchoSource {
    /// The newest state (the simulated operator drives by the state).
    #[default]
    State,
    /// The newest video frame shown (a person drives by the video); the
    /// vehicle then measures the loop delay of the video path.
    Video,
}

/// Counts of what the station received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Received {
    /// States shown.
    pub shown: u64,
    /// States older than the one shown (dropped).
    pub stale: u64,
    /// States from another vehicle (ignored).
    pub foreign: u64,
    /// Times the vehicle's software started anew (a new boot id).
    pub boots: u64,
}

/// The station core for one vehicle.
#[derive(Debug, Clone)]
pub struct StationCore {
    station_id: Id,
    vehicle_id: Id,
    seq: u64,
    request_id: u64,
    shown: Option<Shown>,
    /// The capture stamp of the frame on the screen and when it was shown.
    frame: Option<(VehicleStamp, StationStamp)>,
    echo: EchoSource,
    received: Received,
    /// The token of the lease this station holds, from the vehicle's reply
    /// to its claim.
    lease: Option<LeaseToken>,
    /// The vehicle's software start whose states are shown.
    boot_id: Option<u64>,
}

/// What a received state was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateOutcome {
    /// Newer than the one shown: now shown.
    Shown,
    /// The first of a new start of the vehicle's software (a restart): now
    /// shown, and everything of the old session (the state shown, the
    /// frame, the lease) forgotten. Its clock is not compared with the old
    /// one's.
    NewBoot,
    /// Not newer than the one shown, or from another vehicle: dropped.
    Dropped,
}

impl StateOutcome {
    /// Whether the state is now on the screen.
    pub fn is_shown(self) -> bool {
        self != Self::Dropped
    }
}

impl StationCore {
    /// A station `station_id` driving `vehicle_id`.
    pub fn new(station_id: Id, vehicle_id: Id) -> Self {
        Self {
            station_id,
            vehicle_id,
            seq: 0,
            request_id: 0,
            shown: None,
            frame: None,
            echo: EchoSource::State,
            received: Received::default(),
            lease: None,
            boot_id: None,
        }
    }

    /// The same station, echoing `source`.
    #[must_use]
    pub fn echoing(self, source: EchoSource) -> Self {
        Self {
            echo: source,
            ..self
        }
    }

    /// What the commands echo.
    pub fn echo_source(&self) -> EchoSource {
        self.echo
    }

    /// Takes a video frame (its capture stamp) shown at `now`; returns
    /// whether it is newer than the one on the screen.
    pub fn on_frame(&mut self, capture: VehicleStamp, now: StationStamp) -> bool {
        if self.frame.is_some_and(|(shown, _)| capture <= shown) {
            return false;
        }
        self.frame = Some((capture, now));
        true
    }

    /// This station's identifier.
    pub fn station_id(&self) -> &Id {
        &self.station_id
    }

    /// The vehicle this station drives.
    pub fn vehicle_id(&self) -> &Id {
        &self.vehicle_id
    }

    /// What was received so far.
    pub fn received(&self) -> Received {
        self.received
    }

    /// Takes a state received at `now`. A state of another software start
    /// than the one shown begins a new session: stamps are compared only
    /// within one.
    pub fn on_state(&mut self, state: VehicleState, now: StationStamp) -> StateOutcome {
        if state.vehicle_id != self.vehicle_id {
            self.received.foreign += 1;
            return StateOutcome::Dropped;
        }
        let outcome = if self.boot_id.is_some_and(|boot| boot != state.boot_id) {
            self.shown = None;
            self.frame = None;
            self.lease = None;
            self.received.boots += 1;
            StateOutcome::NewBoot
        } else {
            StateOutcome::Shown
        };
        if self
            .shown
            .as_ref()
            .is_some_and(|shown| state.stamp <= shown.state.stamp)
        {
            self.received.stale += 1;
            return StateOutcome::Dropped;
        }
        self.boot_id = Some(state.boot_id);
        self.received.shown += 1;
        self.shown = Some(Shown { state, at: now });
        outcome
    }

    /// Takes the vehicle's reply to one of this station's requests: a
    /// granted claim gives the lease's token.
    pub fn on_reply(&mut self, reply: &ControlReply) {
        if reply.lease.is_some() {
            self.lease = reply.lease;
        }
    }

    /// Whether the station holds a lease token (claimed, not lost to a
    /// restart).
    pub fn has_lease(&self) -> bool {
        self.lease.is_some()
    }

    /// The report of when `camera_id`'s video parts arrived, with this
    /// station's lease token (the vehicle takes the holder's only).
    pub fn video_report(&self, camera_id: Id, arrivals: Vec<PartArrival>) -> VideoReport {
        VideoReport {
            station_id: self.station_id.clone(),
            camera_id,
            lease: self.lease,
            arrivals,
        }
    }

    /// The state on the screen.
    pub fn shown(&self) -> Option<&VehicleState> {
        self.shown.as_ref().map(|s| &s.state)
    }

    /// The state on the screen as the operator sees it.
    pub fn view(&self) -> Option<View> {
        self.shown().map(|s| View {
            position: nalgebra::Point2::new(s.world_from_vehicle.x, s.world_from_vehicle.y),
            yaw: s.world_from_vehicle.yaw,
            speed: s.speed,
            braking: !s.safeguards.braking.is_empty(),
            brakes: s.safeguards.emergency_brakes,
        })
    }

    /// The command for `input` sent at `now`, echoing the state (or the
    /// frame) on the screen and how long it has been there; no echo before
    /// anything was shown. `e_stop` latches the
    /// vehicle's emergency stop; `deadman` says the operator is driving.
    pub fn command(&mut self, input: &DriverInput, now: StationStamp, buttons: Buttons) -> Command {
        self.seq += 1;
        Command {
            station_id: self.station_id.clone(),
            seq: self.seq,
            station_stamp: now,
            // NaN from a broken input: no steering, no throttle, full brake.
            steering: or_if_nan(input.steering, 0.0).clamp(-1.0, 1.0),
            throttle: or_if_nan(input.throttle, 0.0).clamp(0.0, 1.0),
            brake: or_if_nan(input.brake, 1.0).clamp(0.0, 1.0),
            echo: match self.echo {
                EchoSource::State => self.shown.as_ref().map(|s| (s.state.stamp, s.at)),
                EchoSource::Video => self.frame,
            }
            .map(|(vehicle_stamp, at)| Echo {
                vehicle_stamp,
                held: now.checked_since(at).unwrap_or(Duration::ZERO),
            }),
            e_stop: buttons.e_stop,
            deadman: buttons.deadman,
            lease: self.lease,
            reverse: input.reverse,
        }
    }

    /// A control request (claim, release, mode, e-stop) with a fresh id.
    pub fn request(&mut self, action: ControlAction) -> ControlRequest {
        self.request_id += 1;
        ControlRequest {
            station_id: self.station_id.clone(),
            request_id: self.request_id,
            action,
            lease: self.lease,
        }
    }
}

/// `value`, or `fallback` where it is NaN (a broken input device).
fn or_if_nan(value: f64, fallback: f64) -> f64 {
    if value.is_nan() { fallback } else { value }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{ControlMode, Pose2, SafetyState};

    fn state(vehicle: &str, stamp_ms: u64) -> VehicleState {
        VehicleState {
            vehicle_id: Id::new(vehicle).unwrap(),
            seq: stamp_ms,
            stamp: VehicleStamp::from_nanos(stamp_ms * 1_000_000),
            world_from_vehicle: Pose2 {
                x: 1.0,
                y: 2.0,
                yaw: 0.5,
            },
            speed: 3.0,
            yaw_rate: 0.0,
            accel: 0.0,
            steering_angle: 0.0,
            mode: ControlMode::Ptgc,
            safety: SafetyState::Nominal,
            measured_delay: Some(Duration::from_millis(400)),
            controller_id: None,
            boot_id: 0,
            offered_to: None,
            assistance: None,
            safeguards: protocol::Safeguards::default(),
            holder_refusals: 0,
            holder_refusal: String::new(),
        }
    }

    fn at(ms: u64) -> StationStamp {
        StationStamp::from_nanos(ms * 1_000_000)
    }

    #[test]
    fn it_shows_the_newest_state_and_echoes_it_with_the_time_held() {
        let mut station = StationCore::new(Id::new("s").unwrap(), Id::new("car").unwrap());
        let none = station.command(&DriverInput::default(), at(10), Buttons::DRIVING);
        assert_eq!(none.echo, None, "nothing shown yet");
        assert!(station.on_state(state("car", 100), at(5_000)).is_shown());
        assert!(
            !station.on_state(state("car", 50), at(5_010)).is_shown(),
            "older: dropped"
        );
        assert!(!station.on_state(state("other", 200), at(5_020)).is_shown());
        assert_eq!(
            station.received(),
            Received {
                shown: 1,
                stale: 1,
                foreign: 1,
                boots: 0,
            }
        );
        let view = station.view().unwrap();
        assert_eq!((view.position.x, view.yaw), (1.0, 0.5));
        let c = station.command(&DriverInput::default(), at(5_030), Buttons::DRIVING);
        let echo = c.echo.unwrap();
        assert_eq!(echo.vehicle_stamp, VehicleStamp::from_nanos(100_000_000));
        assert_eq!(echo.held, Duration::from_millis(30));
        assert_eq!(c.seq, 2, "one seq per command");
    }

    #[test]
    fn an_operator_driving_by_the_video_echoes_the_frame_on_the_screen() {
        let mut station = StationCore::new(Id::new("s").unwrap(), Id::new("car").unwrap())
            .echoing(EchoSource::Video);
        assert!(station.on_state(state("car", 100), at(5_000)).is_shown());
        let c = station.command(&DriverInput::default(), at(5_001), Buttons::DRIVING);
        assert_eq!(c.echo, None, "no frame shown yet");
        assert!(station.on_frame(VehicleStamp::from_nanos(50_000_000), at(5_010)));
        assert!(
            !station.on_frame(VehicleStamp::from_nanos(40_000_000), at(5_011)),
            "older: not shown"
        );
        let c = station.command(&DriverInput::default(), at(5_030), Buttons::DRIVING);
        let echo = c.echo.unwrap();
        assert_eq!(echo.vehicle_stamp, VehicleStamp::from_nanos(50_000_000));
        assert_eq!(echo.held, Duration::from_millis(20));
    }

    #[test]
    fn a_broken_input_gives_a_safe_command() {
        let mut station = StationCore::new(Id::new("s").unwrap(), Id::new("car").unwrap());
        let input = DriverInput {
            steering: f64::NAN,
            throttle: f64::NAN,
            brake: f64::NAN,
            reverse: false,
        };
        let c = station.command(&input, at(0), Buttons::DRIVING);
        assert_eq!((c.steering, c.throttle, c.brake), (0.0, 0.0, 1.0));
        let wild = DriverInput {
            steering: -7.0,
            throttle: f64::INFINITY,
            brake: -1.0,
            reverse: false,
        };
        let c = station.command(&wild, at(1), Buttons::DRIVING);
        assert_eq!((c.steering, c.throttle, c.brake), (-1.0, 1.0, 0.0));
    }

    #[test]
    fn a_new_boot_starts_a_new_session_and_forgets_the_lease() {
        let mut station = StationCore::new(Id::new("s").unwrap(), Id::new("car").unwrap());
        let claim = station.request(ControlAction::Claim);
        assert_eq!(claim.lease, None, "no token before the claim");
        station.on_reply(&ControlReply {
            request_id: claim.request_id,
            status: protocol::ReplyStatus::Accepted,
            reason: String::new(),
            controller_id: Some(Id::new("s").unwrap()),
            mode: ControlMode::Ptgc,
            safety: SafetyState::Idle,
            lease: LeaseToken::new(42),
            lease_lapses_in: None,
        });
        let mut old = state("car", 40_000);
        old.boot_id = 1;
        assert_eq!(station.on_state(old, at(0)), StateOutcome::Shown);
        let c = station.command(&DriverInput::default(), at(1), Buttons::DRIVING);
        assert_eq!(c.lease, LeaseToken::new(42), "commands carry the token");
        // The vehicle restarted: its clock starts again, far behind.
        let mut new = state("car", 1_000);
        new.boot_id = 2;
        assert_eq!(station.on_state(new.clone(), at(2)), StateOutcome::NewBoot);
        assert_eq!(station.shown().map(|s| s.stamp), Some(new.stamp));
        assert!(!station.has_lease(), "a restarted vehicle knows no lease");
        let c = station.command(&DriverInput::default(), at(3), Buttons::DRIVING);
        assert_eq!(c.lease, None);
        assert_eq!(station.received().boots, 1);
        // Within the new session, stamps are compared as before.
        new.stamp = VehicleStamp::from_nanos(500_000_000);
        assert_eq!(station.on_state(new, at(4)), StateOutcome::Dropped);
    }
}
