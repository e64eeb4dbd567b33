//! What arrives at the station: the vehicle's states (decoded, recorded,
//! shown, counted for the lap), the video thread's events, control replies
//! and guidance (drawn from its anchor's pose where that state is known).

use std::time::Instant;

use protocol::refusals::decode_reason;
use protocol::{ControlReply, Guidance, Message, SafetyState, StationStamp, VehicleState};
use recording::Recording;
use station_core::metrics::LapRecorder;
use station_core::station::{EchoSource, StateOutcome};

use crate::lock;
use crate::video::{Received, VideoEvent};

use super::person::{HISTORY_SECONDS, HistoryPoint};
use super::{ANCHORS_KEPT, Driving, Session};

impl Session<'_> {
    /// Takes a state sample; whether it is a new one that the commands
    /// echo.
    pub(super) fn on_state(&mut self, bytes: &[u8], now: StationStamp) -> bool {
        let state = match VehicleState::decode(bytes) {
            Ok(state) => state,
            Err(e) => {
                self.summary.malformed += 1;
                let reason = decode_reason("state", &e);
                self.refusals.refuse(&reason, &e, Instant::now());
                return false;
            }
        };
        self.recording
            .state(&self.links.keys().state(), bytes, &state);
        let anchor = (state.stamp, state.world_from_vehicle);
        let sample = self.road.sample(&state);
        let (seq, speed) = (state.seq, state.speed);
        let delay = state.measured_delay;
        let safety = state.safety;
        let ours = state.controller_id.as_ref() == Some(self.station.station_id());
        let (refusals, refusal) = (state.holder_refusals, state.holder_refusal.clone());
        let safeguards = state.safeguards.clone();
        match self.station.on_state(state, now) {
            StateOutcome::Dropped => return false,
            StateOutcome::NewBoot => {
                self.last_state_seq = None;
                self.on_restart();
            }
            StateOutcome::Shown => {}
        }
        if let Some(last) = self.last_state_seq {
            self.states_lost += seq.saturating_sub(last + 1);
        }
        self.last_state_seq = Some(seq);
        let t = now.as_nanos() as f64 * 1e-9;
        self.history.push_back(HistoryPoint {
            t,
            delay_ms: delay.map(|d| d.as_secs_f64() * 1e3),
            speed_kmh: speed * 3.6,
        });
        while self
            .history
            .front()
            .is_some_and(|p| p.t < t - HISTORY_SECONDS)
        {
            self.history.pop_front();
        }
        // After a restart's clearing: this state's pose may anchor guidance.
        self.anchors.push_back(anchor);
        if self.anchors.len() > ANCHORS_KEPT {
            self.anchors.pop_front();
        }
        self.on_link_alive();
        if ours {
            self.watch_refusals(refusals, &refusal);
            if safety == SafetyState::Nominal
                && let Some(at) = self.link.restarted_at.take()
            {
                let ms = at.elapsed().as_secs_f64() * 1e3;
                tracing::info!("driving the restarted vehicle again after {ms:.0} ms");
                self.summary.resumed_after_restart_ms.push(ms);
            }
        }
        self.status.shown += 1;
        if let Some(d) = delay {
            self.summary.delays_ms.push(d.as_secs_f64() * 1e3);
        }
        if self.summary.safety.last() != Some(&safety) {
            self.summary.safety.push(safety);
        }
        if safeguards.emergency_brakes > self.summary.safeguards.emergency_brakes {
            tracing::warn!("the vehicle braked: {}", safeguards.braking);
        }
        self.summary.safeguards = safeguards;
        if self.holding {
            self.note_held(&sample, speed);
            return self.station.echo_source() == EchoSource::State;
        }
        self.lap.add(&sample);
        if self.lap.is_complete() {
            self.summary.laps.push(self.lap.metrics());
            self.lap = LapRecorder::new(self.road.line.clone(), self.road.lane_offset);
        }
        self.station.echo_source() == EchoSource::State
    }

    /// The vehicle restarted: a new session. The lap in progress is dropped
    /// (its metrics would stitch two sessions), the old anchors forgotten,
    /// and control claimed again at once.
    pub(super) fn on_restart(&mut self) {
        tracing::warn!(
            "the vehicle restarted (a new boot id): new session, claiming control again"
        );
        self.summary.restarts += 1;
        if self.lap.metrics().lap_fraction > 0.0 {
            self.summary.laps_cut += 1;
        }
        self.lap = LapRecorder::new(self.road.line.clone(), self.road.lane_offset);
        self.anchors.clear();
        self.control.claim_at_once();
        self.link.restarted_at = Some(Instant::now());
        self.link.refusals_seen = 0;
    }

    /// Takes an event of the video thread; whether a new frame is on the
    /// screen and the commands echo it.
    pub(super) fn on_video(&mut self, event: VideoEvent, now: StationStamp) -> bool {
        match event {
            VideoEvent::Received(r) => {
                record_video(&mut self.recording, &r);
                false
            }
            VideoEvent::Shown(capture) => {
                self.station.on_frame(capture, now)
                    && self.station.echo_source() == EchoSource::Video
            }
            VideoEvent::Arrivals(arrivals) => {
                self.report_video(arrivals);
                false
            }
        }
    }

    /// A control reply the window's requests got.
    pub(super) fn on_reply(&mut self, bytes: Vec<u8>) {
        let reply = match ControlReply::decode(&bytes) {
            Ok(reply) => reply,
            Err(e) => {
                self.summary.malformed += 1;
                let reason = decode_reason("control reply", &e);
                self.refusals.refuse(&reason, &e, Instant::now());
                return;
            }
        };
        self.recording.message(&self.links.keys().control(), &bytes);
        self.station.on_reply(&reply);
        let Driving::Person(person) = &mut self.driver else {
            return;
        };
        let (notice, set_mode) = person.on_reply(&reply);
        if let Some(notice) = notice {
            lock(&person.window.screen).notice(notice);
        }
        if let Some(mode) = set_mode {
            let action = protocol::ControlAction::SetMode(mode);
            self.control
                .send_for(person, &mut self.station, &mut self.recording, action);
        }
    }

    /// Records the guidance that arrived, drawn from its anchor's pose
    /// where that state is still known.
    pub(super) fn take_guidance(&mut self) {
        while let Some(sample) = self.links.next_guidance() {
            let bytes = sample.payload().to_bytes();
            match Guidance::decode(&bytes) {
                Ok(g) => {
                    self.summary.guidance += 1;
                    let anchor = self
                        .anchors
                        .iter()
                        .find(|(stamp, _)| *stamp == g.anchor)
                        .map(|(_, p)| *p);
                    self.recording.guidance(
                        &self.links.keys().guidance(),
                        &bytes,
                        &g,
                        anchor.as_ref(),
                    );
                    if self
                        .guidance
                        .as_ref()
                        .is_none_or(|(newest, _)| g.seq > newest.seq)
                    {
                        self.guidance = Some((g, anchor));
                    }
                }
                Err(e) => {
                    self.summary.malformed += 1;
                    let reason = decode_reason("guidance", &e);
                    self.refusals.refuse(&reason, &e, Instant::now());
                }
            }
        }
    }
}

/// Records a video sample as received, with its Foxglove view.
pub(super) fn record_video(recording: &mut Recording, r: &Received) {
    recording.video_part(&r.key, r.wall, &r.bytes, r.whole.as_ref());
}
