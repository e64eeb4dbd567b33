//! The fleet: what a vehicle announces of itself to every station, and its
//! request for an operator's help. Since 1.4.

use std::time::Duration;

use crate::validate::{at_most, id, in_range, length, optional_id};
use crate::{FieldError, Id, VehicleStamp, wire};

use super::{ControlMode, MAX_REASON_BYTES, MAX_SPEED_MPS, SafetyState, nanos};

/// Longest model name in an [`Announce`], in bytes.
pub const MAX_MODEL_BYTES: usize = 64;

/// A vehicle's open request for an operator's help.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Assistance {
    /// Why (1 ..= 256 bytes).
    pub reason: String,
    /// How long it had waited when the message was sent.
    pub waited: Duration,
}

impl Assistance {
    pub(super) fn from_wire(raw: wire::Assistance) -> Self {
        Self {
            reason: raw.reason,
            waited: Duration::from_nanos(raw.waited_ns),
        }
    }

    pub(super) fn validate(&self, path: &str) -> Result<(), FieldError> {
        length(
            &format!("{path}.reason"),
            self.reason.len(),
            MAX_REASON_BYTES,
        )
    }

    pub(super) fn to_wire(&self) -> wire::Assistance {
        wire::Assistance {
            reason: self.reason.clone(),
            waited_ns: nanos(self.waited),
        }
    }
}

/// What an operations centre's list shows of a vehicle: sent once a second
/// and at once when it changes, on `teleop/<vehicle>/announce`.
#[derive(Debug, Clone, PartialEq)]
pub struct Announce {
    /// Which vehicle.
    pub vehicle_id: Id,
    /// What kind of vehicle (at most 64 bytes).
    pub model: String,
    /// The vehicle's boot (a new one: the vehicle restarted).
    pub boot_id: u64,
    /// Increases by one per announcement.
    pub seq: u64,
    /// When it was sent, on the vehicle's clock.
    pub stamp: VehicleStamp,
    /// Which station holds the control lease.
    pub controller_id: Option<Id>,
    /// The station the holder offered control to, while the offer stands.
    pub offered_to: Option<Id>,
    /// The control framework in use.
    pub mode: ControlMode,
    /// What the safety gate is doing.
    pub safety: SafetyState,
    /// Speed, m/s, -100 ..= 100.
    pub speed: f64,
    /// The open request for help.
    pub assistance: Option<Assistance>,
}

impl Announce {
    pub(crate) fn from_wire(raw: wire::Announce) -> Result<Self, FieldError> {
        Ok(Self {
            vehicle_id: id("announce.vehicle_id", raw.vehicle_id)?,
            model: raw.model,
            boot_id: raw.boot_id,
            seq: raw.seq,
            stamp: VehicleStamp::from_nanos(raw.vehicle_stamp_ns),
            controller_id: optional_id("announce.controller_id", raw.controller_id)?,
            offered_to: optional_id("announce.offered_to", raw.offered_to)?,
            mode: ControlMode::from_wire("announce.mode", raw.mode)?,
            safety: SafetyState::from_wire("announce.safety", raw.safety)?,
            speed: raw.speed_mps,
            assistance: raw.assistance.map(Assistance::from_wire),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        at_most("announce.model", self.model.len(), MAX_MODEL_BYTES)?;
        in_range(
            "announce.speed_mps",
            self.speed,
            -MAX_SPEED_MPS,
            MAX_SPEED_MPS,
        )?;
        self.assistance
            .as_ref()
            .map_or(Ok(()), |a| a.validate("announce.assistance"))
    }

    pub(crate) fn to_wire(&self) -> wire::Announce {
        wire::Announce {
            vehicle_id: self.vehicle_id.to_string(),
            model: self.model.clone(),
            boot_id: self.boot_id,
            seq: self.seq,
            vehicle_stamp_ns: self.stamp.as_nanos(),
            controller_id: id_to_wire(self.controller_id.as_ref()),
            offered_to: id_to_wire(self.offered_to.as_ref()),
            mode: self.mode.to_wire(),
            safety: self.safety.to_wire(),
            speed_mps: self.speed,
            assistance: self.assistance.as_ref().map(Assistance::to_wire),
        }
    }
}

/// An optional identifier on the wire: empty for none.
pub(super) fn id_to_wire(id: Option<&Id>) -> String {
    id.map(Id::to_string).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Message;

    fn announce() -> Announce {
        Announce {
            vehicle_id: Id::new("car1").unwrap(),
            model: "sim-sedan".into(),
            boot_id: 7,
            seq: 3,
            stamp: VehicleStamp::from_nanos(1_000),
            controller_id: None,
            offered_to: None,
            mode: ControlMode::Ptgc,
            safety: SafetyState::Idle,
            speed: 0.0,
            assistance: Some(Assistance {
                reason: "stopped: no commands".into(),
                waited: Duration::from_millis(1500),
            }),
        }
    }

    #[test]
    fn an_empty_reason_or_a_long_model_is_refused_by_field() {
        let mut empty = announce();
        empty.assistance.as_mut().unwrap().reason.clear();
        let error = empty.encode().unwrap_err().to_string();
        assert!(error.contains("announce.assistance.reason"), "{error}");
        let long = Announce {
            model: "m".repeat(MAX_MODEL_BYTES + 1),
            ..announce()
        };
        let error = long.encode().unwrap_err().to_string();
        assert!(error.contains("announce.model"), "{error}");
    }

    #[test]
    fn round_trips() {
        let sample = announce();
        assert_eq!(Announce::decode(&sample.encode().unwrap()).unwrap(), sample);
    }
}
