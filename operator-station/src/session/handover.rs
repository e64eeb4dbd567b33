//! Handing control over between stations, as the session drives: the
//! holder offers control to a named station after driving a while
//! ([`Handover::Offer`]) and ends its session once the vehicle's state
//! shows the other station in control, or drives on if the offer lapsed
//! untaken; a station that awaits an offer ([`Handover::Await`]) watches
//! the vehicle without sending commands, accepts when the state shows the
//! offer made to it, and drives from its first command (with which the
//! vehicle passes it the lease).

use std::time::{Duration, Instant};

use protocol::{ControlAction, Id, ReplyStatus};

use super::Session;

/// What the session does about handing control over.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Handover {
    /// Offer control to `to` after driving for `after`; the offer stands
    /// for `timeout`.
    Offer {
        /// The station offered control.
        to: Id,
        /// How long this station drives first.
        after: Duration,
        /// How long the offer stands.
        timeout: Duration,
    },
    /// Drive only when offered control: watch, accept, then drive.
    Await,
}

/// Where a handover stands in a session.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Progress {
    /// Nothing asked for, or not yet due.
    Idle,
    /// Offered at this instant.
    Offered(Instant),
    /// The offer lapsed untaken: this station keeps driving.
    Lapsed,
    /// Control passed to the other station: the session ends.
    HandedOver,
    /// Awaiting an offer: no command goes out.
    Awaiting,
    /// Accepted an offer: driving, the vehicle's state not yet showing
    /// this station in control.
    Accepted,
}

/// What the summary says of a handover.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HandoverSummary {
    /// The offer went out after this many seconds of driving, the car at
    /// this speed (m/s).
    pub offered: Option<(f64, f64)>,
    /// Control passed this many seconds after the offer.
    pub handed_over_after_s: Option<f64>,
    /// The offer lapsed untaken.
    pub lapsed: bool,
    /// This station accepted an offer after awaiting it this many seconds.
    pub accepted_after_s: Option<f64>,
}

/// The offer is taken as lapsed this long after its timeout, for the
/// state that would show the hand-over to arrive over a slow link.
const LAPSE_SLACK: Duration = Duration::from_secs(2);

impl Session<'_> {
    /// Whether commands go out: not while awaiting an offer, nor after
    /// control was handed over.
    pub(super) fn sends_commands(&self) -> bool {
        !matches!(self.handover, Progress::Awaiting | Progress::HandedOver)
    }

    /// Whether a lease this station lost may be claimed back: not while
    /// awaiting an offer, nor after handing control over; while an offer
    /// is under way only where nobody holds control any more (a lease
    /// lapsed before the hand-over).
    pub(super) fn may_reclaim(&self) -> bool {
        match self.handover {
            Progress::Idle | Progress::Lapsed => true,
            Progress::Offered(_) | Progress::Accepted => self
                .station
                .shown()
                .is_some_and(|s| s.controller_id.is_none()),
            Progress::HandedOver | Progress::Awaiting => false,
        }
    }

    /// One turn's step of the handover the options ask for.
    pub(super) fn hand_over(&mut self) {
        match (&self.options.handover, self.handover.clone()) {
            (Some(Handover::Await), Progress::Accepted) if self.held() => {
                // Taken over: from here on a session like any other.
                self.handover = Progress::Idle;
            }
            (Some(Handover::Await), Progress::Awaiting) => {
                let me = self.station.station_id();
                if self.station.shown().and_then(|s| s.offered_to.as_ref()) == Some(me) {
                    self.accept();
                }
            }
            (Some(Handover::Offer { to, after, timeout }), Progress::Idle)
                if self.held() && self.lap_started.elapsed() >= *after =>
            {
                self.offer(to.clone(), *timeout);
            }
            (Some(Handover::Offer { to, timeout, .. }), Progress::Offered(at)) => {
                self.watch_offer(&to.clone(), *timeout, at);
            }
            _ => {}
        }
    }

    /// Offers control to `to` for `timeout`, without waiting for the reply.
    fn offer(&mut self, to: Id, timeout: Duration) {
        let speed = self.station.shown().map_or(0.0, |s| s.speed);
        let action = ControlAction::OfferControl {
            to: to.clone(),
            timeout,
        };
        match self
            .control
            .send(&mut self.station, &mut self.recording, action)
        {
            Ok(_) => {
                tracing::info!("offering control to {to} at {speed:.1} m/s");
                self.handover = Progress::Offered(Instant::now());
                self.summary.handover.offered =
                    Some((self.lap_started.elapsed().as_secs_f64(), speed));
            }
            Err(e) => tracing::warn!("offer not sent: {e}"),
        }
    }

    /// After the offer made `at`: has `to` taken control, or did the offer
    /// lapse?
    fn watch_offer(&mut self, to: &Id, timeout: Duration, at: Instant) {
        let holder = self.station.shown().and_then(|s| s.controller_id.clone());
        if holder.as_ref() == Some(to) {
            let after = at.elapsed().as_secs_f64();
            tracing::info!("handed control to {to} {after:.2} s after the offer");
            self.summary.handover.handed_over_after_s = Some(after);
            self.handover = Progress::HandedOver;
        } else if at.elapsed() > timeout + LAPSE_SLACK
            && holder.as_ref() == Some(self.station.station_id())
        {
            tracing::warn!(
                "{to} did not take control within {:.1} s; keeping control",
                timeout.as_secs_f64()
            );
            self.summary.handover.lapsed = true;
            self.handover = Progress::Lapsed;
        }
    }

    /// Accepts the offer the state shows: the reply carries the lease's
    /// token, and the next command takes control.
    fn accept(&mut self) {
        match self.control.request(
            &mut self.station,
            &mut self.recording,
            ControlAction::AcceptControl,
        ) {
            Ok(reply) if reply.status == ReplyStatus::Accepted => {
                let after = self.lap_started.elapsed().as_secs_f64();
                tracing::info!(
                    "accepted control of {} after awaiting it {after:.1} s",
                    self.options.vehicle_id
                );
                self.summary.handover.accepted_after_s = Some(after);
                self.handover = Progress::Accepted;
                // The lap counts from here: the time limit too.
                self.lap_started = Instant::now();
            }
            Ok(reply) => tracing::warn!("acceptance refused: {}", reply.reason),
            Err(e) => tracing::warn!("acceptance not answered: {e}"),
        }
    }
}
