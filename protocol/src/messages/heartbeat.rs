//! Heartbeats, by role.

use crate::validate::{enum_field, id};
use crate::{FieldError, Id, wire};

/// Which side sent a [`Heartbeat`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// An operator station.
    Station,
    /// A vehicle.
    Vehicle,
}

/// A periodic sign of life.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Heartbeat {
    /// Who sends it.
    pub sender_id: Id,
    /// Station or vehicle.
    pub role: Role,
    /// Increases by one per heartbeat.
    pub seq: u64,
    /// On the sender's own clock, ns.
    pub stamp_ns: u64,
}

impl Heartbeat {
    pub(crate) fn from_wire(raw: wire::Heartbeat) -> Result<Self, FieldError> {
        let role = enum_field("heartbeat.role", raw.role, |role| match role {
            wire::Role::Station => Some(Role::Station),
            wire::Role::Vehicle => Some(Role::Vehicle),
            wire::Role::Unspecified => None,
        })?;
        Ok(Self {
            sender_id: id("heartbeat.sender_id", raw.sender_id)?,
            role,
            seq: raw.seq,
            stamp_ns: raw.stamp_ns,
        })
    }

    pub(crate) fn to_wire(&self) -> wire::Heartbeat {
        wire::Heartbeat {
            sender_id: self.sender_id.to_string(),
            role: match self.role {
                Role::Station => wire::Role::Station,
                Role::Vehicle => wire::Role::Vehicle,
            }
            .into(),
            seq: self.seq,
            stamp_ns: self.stamp_ns,
        }
    }
}
