//! What the vehicle tells the fleet's list (`teleop/<vehicle>/announce`):
//! once a second, and at the next state publication (within 50 ms) after
//! what the list shows changed — who holds control, an offer, a request
//! for help, the framework, the safety state. Each announcement is
//! recorded.

use std::time::{Duration, Instant};

use protocol::{Announce, Id, Message, VehicleStamp};

use super::Node;

/// An announcement goes out at least this often.
pub(super) const ANNOUNCE_EVERY: Duration = Duration::from_secs(1);

/// What the list shows, to tell a change from the time waited going on.
type Shown = (Option<Id>, Option<Id>, Option<String>, String);

/// The vehicle's announcements so far.
#[derive(Debug)]
pub(super) struct Announcer {
    model: String,
    seq: u64,
    last: Option<(Instant, Shown)>,
}

impl Announcer {
    pub(super) fn new(model: String) -> Self {
        Self {
            model,
            seq: 0,
            last: None,
        }
    }

    /// The announcement to send now, if one is due: the first, one a second
    /// after the last, or one after a change.
    fn due(&mut self, mut announce: Announce, at: Instant) -> Option<Announce> {
        let shown = (
            announce.controller_id.clone(),
            announce.offered_to.clone(),
            announce.assistance.as_ref().map(|a| a.reason.clone()),
            format!("{:?} {:?}", announce.mode, announce.safety),
        );
        let due = self.last.as_ref().is_none_or(|(sent, last)| {
            at.duration_since(*sent) >= ANNOUNCE_EVERY || *last != shown
        });
        if !due {
            return None;
        }
        self.seq += 1;
        announce.seq = self.seq;
        self.last = Some((at, shown));
        Some(announce)
    }
}

impl Node {
    /// Sends and records the announcement at `now`, the car at `speed`,
    /// where one is due.
    pub(super) fn announce(&mut self, now: VehicleStamp, speed: f64) {
        let current = self.core.announcement(now, speed, &self.announcer.model);
        let Some(announce) = self.announcer.due(current, Instant::now()) else {
            return;
        };
        match announce.encode() {
            Ok(bytes) => {
                self.recording
                    .message(&self.links.keys().announce(), &bytes);
                if !self.links.put_announce(bytes) {
                    tracing::warn!("announcement not sent");
                }
            }
            Err(e) => tracing::error!("announcement does not encode: {e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use protocol::{Assistance, ControlMode, SafetyState};

    use super::*;

    fn announce() -> Announce {
        Announce {
            vehicle_id: Id::new("car1").unwrap(),
            model: "sim-sedan".into(),
            boot_id: 1,
            seq: 0,
            stamp: VehicleStamp::from_nanos(0),
            controller_id: None,
            offered_to: None,
            mode: ControlMode::Ptgc,
            safety: SafetyState::Idle,
            speed: 0.0,
            assistance: None,
        }
    }

    #[test]
    fn announces_once_a_second_and_at_once_on_a_change() {
        let mut a = Announcer::new("sim-sedan".into());
        let t0 = Instant::now();
        assert_eq!(a.due(announce(), t0).map(|x| x.seq), Some(1));
        assert!(a.due(announce(), t0 + Duration::from_millis(500)).is_none());
        let moving = Announce {
            speed: 8.0,
            ..announce()
        };
        assert!(
            a.due(moving, t0 + Duration::from_millis(600)).is_none(),
            "speed alone waits for the second"
        );
        let help = Announce {
            assistance: Some(Assistance {
                reason: "stopped".into(),
                waited: Duration::ZERO,
            }),
            ..announce()
        };
        assert_eq!(
            a.due(help.clone(), t0 + Duration::from_millis(650))
                .map(|x| x.seq),
            Some(2)
        );
        assert!(
            a.due(help.clone(), t0 + Duration::from_millis(700))
                .is_none()
        );
        assert_eq!(
            a.due(help, t0 + Duration::from_millis(1_650))
                .map(|x| x.seq),
            Some(3)
        );
    }
}
