//! What the gate keeps of an offer of control and of a request for help.

use std::time::Duration;

use protocol::{Assistance, Id, LeaseToken, VehicleStamp};

/// The holder's offer of control to another station.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Offer {
    /// The station offered control.
    pub(super) to: Id,
    /// When the offer was made.
    made: VehicleStamp,
    /// How long it stands.
    timeout: Duration,
    /// The new lease's token, given to `to` when it accepted.
    pub(super) token: Option<LeaseToken>,
}

impl Offer {
    pub(super) fn new(to: Id, made: VehicleStamp, timeout: Duration) -> Self {
        Self {
            to,
            made,
            timeout,
            token: None,
        }
    }

    /// Whether the offer still stands at `now`.
    pub(super) fn stands(&self, now: VehicleStamp) -> bool {
        now.checked_since(self.made)
            .is_none_or(|age| age <= self.timeout)
    }
}

/// An open request for an operator's help.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Help {
    pub(super) reason: String,
    since: VehicleStamp,
}

impl Help {
    pub(super) fn new(reason: String, since: VehicleStamp) -> Self {
        Self { reason, since }
    }

    /// The request as sent at `now`.
    pub(super) fn at(&self, now: VehicleStamp) -> Assistance {
        Assistance {
            reason: self.reason.clone(),
            waited: now.checked_since(self.since).unwrap_or_default(),
        }
    }
}
