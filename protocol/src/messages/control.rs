//! Control: a station's request for the lease, and the vehicle's reply.

use std::time::Duration;

use crate::validate::{at_most, enum_field, id, int_in_range, length, optional_id, required};
use crate::{FieldError, Id, wire};

use super::fleet::id_to_wire;
use super::{ControlMode, LeaseToken, MAX_REASON_BYTES, SafetyState, nanos, token_to_wire};

/// The shortest time an offer of control may give its receiver.
pub const MIN_OFFER_TIMEOUT: Duration = Duration::from_millis(100);
/// The longest time an offer of control may give its receiver.
pub const MAX_OFFER_TIMEOUT: Duration = Duration::from_secs(60);

/// What a station asks of the vehicle through the control queryable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ControlAction {
    /// Take the control lease.
    Claim,
    /// Give the control lease back.
    Release,
    /// Switch between DC and PTGC.
    SetMode(ControlMode),
    /// Latch the emergency stop.
    EngageEStop,
    /// Clear a latched emergency stop (deliberately).
    ReleaseEStop,
    /// Ask a camera's encoder for a key frame.
    RequestKeyFrame {
        /// Which camera.
        camera_id: Id,
    },
    /// Put the simulated car back at the start of its road, at rest (an
    /// experimenter's request between the runs of a study; the holder
    /// only, with the car stopped). Since 1.3.
    ResetToStart,
    /// The holder offers control to another station, which has `timeout`
    /// (100 ms ..= 60 s) to accept and send its first command; until then
    /// the holder keeps control. Since 1.4.
    OfferControl {
        /// The station offered control.
        to: Id,
        /// How long the offer stands.
        timeout: Duration,
    },
    /// The station offered control accepts; the lease passes to it with its
    /// first command. Since 1.4.
    AcceptControl,
    /// Raise a request for an operator's help: the holder, or anyone while
    /// nobody holds control. Since 1.4.
    RequestAssistance {
        /// Why (1 ..= 256 bytes).
        reason: String,
    },
}

/// A station's request to the vehicle's control queryable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControlRequest {
    /// Who asks.
    pub station_id: Id,
    /// Chosen by the station; echoed in the reply.
    pub request_id: u64,
    /// What is asked.
    pub action: ControlAction,
    /// The token of the lease the station holds; `None` before a claim.
    pub lease: Option<LeaseToken>,
}

impl ControlRequest {
    pub(crate) fn from_wire(raw: wire::ControlRequest) -> Result<Self, FieldError> {
        use wire::control_request::Action as W;
        let action = match required("control_request.action", raw.action)? {
            W::Claim(_) => ControlAction::Claim,
            W::Release(_) => ControlAction::Release,
            W::SetMode(m) => ControlAction::SetMode(ControlMode::from_wire(
                "control_request.set_mode.mode",
                m.mode,
            )?),
            W::EngageEStop(_) => ControlAction::EngageEStop,
            W::ReleaseEStop(_) => ControlAction::ReleaseEStop,
            W::RequestKeyFrame(r) => ControlAction::RequestKeyFrame {
                camera_id: id("control_request.request_key_frame.camera_id", r.camera_id)?,
            },
            W::ResetToStart(_) => ControlAction::ResetToStart,
            W::OfferControl(offer) => ControlAction::OfferControl {
                to: id(
                    "control_request.offer_control.to_station_id",
                    offer.to_station_id,
                )?,
                timeout: Duration::from_millis(u64::from(offer.timeout_ms)),
            },
            W::AcceptControl(_) => ControlAction::AcceptControl,
            W::RequestAssistance(r) => ControlAction::RequestAssistance { reason: r.reason },
        };
        Ok(Self {
            station_id: id("control_request.station_id", raw.station_id)?,
            request_id: raw.request_id,
            action,
            lease: LeaseToken::new(raw.lease_token),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        match &self.action {
            ControlAction::OfferControl { timeout, .. } => int_in_range(
                "control_request.offer_control.timeout_ms",
                u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
                millis(MIN_OFFER_TIMEOUT),
                millis(MAX_OFFER_TIMEOUT),
            ),
            ControlAction::RequestAssistance { reason } => length(
                "control_request.request_assistance.reason",
                reason.len(),
                MAX_REASON_BYTES,
            ),
            _ => Ok(()),
        }
    }

    pub(crate) fn to_wire(&self) -> wire::ControlRequest {
        use wire::control_request::Action as W;
        let action = match &self.action {
            ControlAction::Claim => W::Claim(wire::ClaimControl {}),
            ControlAction::Release => W::Release(wire::ReleaseControl {}),
            ControlAction::SetMode(mode) => W::SetMode(wire::SetMode {
                mode: mode.to_wire(),
            }),
            ControlAction::EngageEStop => W::EngageEStop(wire::EngageEStop {}),
            ControlAction::ReleaseEStop => W::ReleaseEStop(wire::ReleaseEStop {}),
            ControlAction::RequestKeyFrame { camera_id } => {
                W::RequestKeyFrame(wire::RequestKeyFrame {
                    camera_id: camera_id.to_string(),
                })
            }
            ControlAction::ResetToStart => W::ResetToStart(wire::ResetToStart {}),
            ControlAction::OfferControl { to, timeout } => W::OfferControl(wire::OfferControl {
                to_station_id: to.to_string(),
                timeout_ms: u32::try_from(timeout.as_millis()).unwrap_or(u32::MAX),
            }),
            ControlAction::AcceptControl => W::AcceptControl(wire::AcceptControl {}),
            ControlAction::RequestAssistance { reason } => {
                W::RequestAssistance(wire::RequestAssistance {
                    reason: reason.clone(),
                })
            }
        };
        wire::ControlRequest {
            station_id: self.station_id.to_string(),
            request_id: self.request_id,
            action: Some(action),
            lease_token: token_to_wire(self.lease),
        }
    }
}

/// Whether the vehicle granted a [`ControlRequest`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReplyStatus {
    /// Done.
    Accepted,
    /// Refused; the reply's `reason` says why.
    Rejected,
}

/// The vehicle's answer to a [`ControlRequest`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControlReply {
    /// The request's id.
    pub request_id: u64,
    /// Granted or refused.
    pub status: ReplyStatus,
    /// Why it was refused (at most 256 bytes; empty when accepted).
    pub reason: String,
    /// The lease holder after the request.
    pub controller_id: Option<Id>,
    /// The control framework after the request.
    pub mode: ControlMode,
    /// The safety gate's state after the request.
    pub safety: SafetyState,
    /// To the station whose claim (or acceptance of an offer) was
    /// granted: its lease's token.
    pub lease: Option<LeaseToken>,
    /// While a lease is live: how long until it lapses unless its holder
    /// is heard from. Since 1.4.
    pub lease_lapses_in: Option<Duration>,
}

impl ControlReply {
    pub(crate) fn from_wire(raw: wire::ControlReply) -> Result<Self, FieldError> {
        let status = enum_field("control_reply.status", raw.status, |status| match status {
            wire::ReplyStatus::Accepted => Some(ReplyStatus::Accepted),
            wire::ReplyStatus::Rejected => Some(ReplyStatus::Rejected),
            wire::ReplyStatus::Unspecified => None,
        })?;
        Ok(Self {
            request_id: raw.request_id,
            status,
            reason: raw.reason,
            controller_id: optional_id("control_reply.controller_id", raw.controller_id)?,
            mode: ControlMode::from_wire("control_reply.mode", raw.mode)?,
            safety: SafetyState::from_wire("control_reply.safety", raw.safety)?,
            lease: LeaseToken::new(raw.lease_token),
            lease_lapses_in: raw.lease_lapses_in_ns.map(Duration::from_nanos),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        at_most("control_reply.reason", self.reason.len(), MAX_REASON_BYTES)
    }

    pub(crate) fn to_wire(&self) -> wire::ControlReply {
        wire::ControlReply {
            request_id: self.request_id,
            status: match self.status {
                ReplyStatus::Accepted => wire::ReplyStatus::Accepted,
                ReplyStatus::Rejected => wire::ReplyStatus::Rejected,
            }
            .into(),
            reason: self.reason.clone(),
            controller_id: id_to_wire(self.controller_id.as_ref()),
            mode: self.mode.to_wire(),
            safety: self.safety.to_wire(),
            lease_token: token_to_wire(self.lease),
            lease_lapses_in_ns: self.lease_lapses_in.map(nanos),
        }
    }
}

fn millis(duration: Duration) -> u64 {
    u64::try_from(duration.as_millis()).unwrap_or(u64::MAX)
}
