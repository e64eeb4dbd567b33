//! What the station sends: the driver's command, the report of the video's
//! part arrivals, a person's control requests, and the window's screen.

use protocol::{Message, StationStamp};
use station_core::station::Buttons;

use crate::lock;
use crate::video::Arrivals;

use super::run_start;
use super::{Driving, Session};

impl Session<'_> {
    /// The driver's command for what is on the screen, once something is
    /// (a person's only while this station holds control).
    pub(super) fn send_command(&mut self, now: StationStamp) {
        let view = self.station.view();
        let seconds = now.as_nanos() as f64 * 1e-9;
        let held = self.held();
        let (input, buttons) = match &mut self.driver {
            // Preparing a run: the foot on the brake, whoever drives.
            _ if self.holding => (run_start::BRAKE, Buttons::DRIVING),
            Driving::Simulated(operator) => {
                (operator.step(seconds, view.as_ref()), Buttons::DRIVING)
            }
            Driving::Person(person) => {
                let (input, buttons, shown) = person.input(seconds, held);
                lock(&person.window.screen).input = Some(shown);
                if !held {
                    return;
                }
                (input, buttons)
            }
        };
        // Awaiting an offer, the operator watches and learns, and sends
        // nothing.
        if view.is_none() || !self.sends_commands() {
            return;
        }
        let command = self.station.command(&input, now, buttons);
        match command.encode() {
            Ok(bytes) => {
                self.recording.message(&self.links.keys().command(), &bytes);
                if self.links.put_command(bytes) {
                    self.summary.commands += 1;
                    if let Driving::Person(person) = &mut self.driver {
                        person.command_sent();
                    }
                }
            }
            Err(e) => tracing::error!("command does not encode: {e}"),
        }
    }

    /// Tells the vehicle when its video's parts arrived.
    pub(super) fn report_video(&mut self, arrivals: Arrivals) {
        let key = self.links.keys().video_report(&arrivals.camera_id);
        let report = self
            .station
            .video_report(arrivals.camera_id, arrivals.arrivals);
        match report.encode() {
            Ok(bytes) => {
                self.recording.message(&key, &bytes);
                if self.links.put_video_report(&key, bytes) {
                    self.summary.video_reports += 1;
                }
            }
            Err(e) => tracing::error!("video report does not encode: {e}"),
        }
    }

    /// Sends the window's control requests (and a claim when one is due),
    /// without waiting for the replies, and says which went unanswered.
    pub(super) fn person_requests(&mut self) {
        let held = self.held();
        let Driving::Person(person) = &mut self.driver else {
            return;
        };
        let claim_pending = person.claim_pending();
        for action in person.actions(held, claim_pending) {
            self.control
                .send_for(person, &mut self.station, &mut self.recording, action);
        }
        for notice in person.unanswered() {
            lock(&person.window.screen).notice(notice);
        }
    }

    /// Puts what the window draws into its screen.
    pub(super) fn fill_screen(&mut self) {
        let held = self.held();
        let Some(window) = &self.window else {
            return;
        };
        let mut screen = lock(&window.screen);
        if let Driving::Person(person) = &self.driver {
            person.fill(&mut screen);
        }
        screen.state = self.station.shown().cloned();
        screen.held = held;
        screen.guidance.clone_from(&self.guidance);
        screen.poses.clear();
        screen.poses.extend(self.anchors.iter().copied());
        screen.history.clone_from(&self.history);
        screen.link_lost_for = self
            .link
            .last_state
            .filter(|_| self.link.lost)
            .map(|t| t.elapsed());
        screen.states_lost = self.states_lost;
        screen.lap = (self.summary.laps.len() + 1, self.lap.metrics().lap_fraction);
        screen.laps.clone_from(&self.summary.laps);
        if let Some(fleet) = &self.fleet {
            screen.fleet = fleet.table().lines().map(str::to_owned).collect();
        }
    }
}
