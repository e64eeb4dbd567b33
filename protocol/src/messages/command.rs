//! The station's command to the vehicle, its echo of a video frame, and the
//! lease token it carries.

use std::time::Duration;

use crate::validate::{id, in_range, int_in_range};
use crate::{FieldError, Id, StationStamp, VehicleStamp, wire};

use super::{nanos, token_to_wire};

/// Longest time a station may report holding a frame before sampling a command.
const MAX_ECHO_HELD: Duration = Duration::from_secs(60);

/// A control lease's token: random per lease, given only to the station
/// whose claim was accepted, and carried by every command and request of
/// that lease. Its `Debug` form hides the value, so logs do not leak it.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct LeaseToken(std::num::NonZeroU64);

impl LeaseToken {
    /// The token `raw`; None for 0, which means "no token" on the wire.
    pub fn new(raw: u64) -> Option<Self> {
        std::num::NonZeroU64::new(raw).map(Self)
    }

    /// The token's value.
    pub fn get(self) -> u64 {
        self.0.get()
    }
}

impl std::fmt::Debug for LeaseToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LeaseToken(…)")
    }
}

/// The station's command to the vehicle, sampled at >= 20 Hz.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// Who sent it.
    pub station_id: Id,
    /// Increases by one per command sent by this station.
    pub seq: u64,
    /// When the operator's input was sampled, on the station's clock.
    pub station_stamp: StationStamp,
    /// Normalised steering, -1 (full right) ..= 1 (full left).
    pub steering: f64,
    /// Throttle, 0 ..= 1.
    pub throttle: f64,
    /// Brake, 0 ..= 1.
    pub brake: f64,
    /// The newest state or frame the station had shown; `None` before the first.
    pub echo: Option<Echo>,
    /// The operator pressed the emergency stop.
    pub e_stop: bool,
    /// The operator's dead-man switch is held.
    pub deadman: bool,
    /// The token of the lease the station holds; `None` before a claim.
    pub lease: Option<LeaseToken>,
    /// Reverse gear: the throttle drives the car backwards (the vehicle
    /// shifts only at rest).
    pub reverse: bool,
}

/// What the station had shown when it sampled a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Echo {
    /// The vehicle stamp of the state or frame shown.
    pub vehicle_stamp: VehicleStamp,
    /// How long it had been on screen (at most 60 s).
    pub held: Duration,
}

impl Command {
    pub(crate) fn from_wire(raw: wire::Command) -> Result<Self, FieldError> {
        Ok(Self {
            station_id: id("command.station_id", raw.station_id)?,
            seq: raw.seq,
            station_stamp: StationStamp::from_nanos(raw.station_stamp_ns),
            steering: raw.steering,
            throttle: raw.throttle,
            brake: raw.brake,
            echo: raw.echo.map(|echo| Echo {
                vehicle_stamp: VehicleStamp::from_nanos(echo.vehicle_stamp_ns),
                held: Duration::from_nanos(echo.held_ns),
            }),
            e_stop: raw.e_stop,
            deadman: raw.deadman,
            lease: LeaseToken::new(raw.lease_token),
            reverse: raw.reverse,
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        in_range("command.steering", self.steering, -1.0, 1.0)?;
        in_range("command.throttle", self.throttle, 0.0, 1.0)?;
        in_range("command.brake", self.brake, 0.0, 1.0)?;
        if let Some(echo) = &self.echo {
            int_in_range(
                "command.echo.held_ns",
                nanos(echo.held),
                0,
                nanos(MAX_ECHO_HELD),
            )?;
        }
        Ok(())
    }

    pub(crate) fn to_wire(&self) -> wire::Command {
        wire::Command {
            station_id: self.station_id.to_string(),
            seq: self.seq,
            station_stamp_ns: self.station_stamp.as_nanos(),
            steering: self.steering,
            throttle: self.throttle,
            brake: self.brake,
            echo: self.echo.map(|echo| wire::Echo {
                vehicle_stamp_ns: echo.vehicle_stamp.as_nanos(),
                held_ns: nanos(echo.held),
            }),
            e_stop: self.e_stop,
            deadman: self.deadman,
            lease_token: token_to_wire(self.lease),
            reverse: self.reverse,
        }
    }
}
