//! What a session gave, summed up when it ends.

use protocol::{SafetyState, VideoRate};
use recording::RecordingSummary;
use station_core::metrics::LapMetrics;

use crate::lock;
use crate::video::{VideoCounts, VideoEvent};

use super::inbound::record_video;
use super::links::Inbound;
use super::{Driving, HandoverSummary, Session};

/// What a session gave.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SessionSummary {
    /// The laps completed, in order.
    pub laps: Vec<LapMetrics>,
    /// The lap in progress when the session ended, if any was started.
    pub unfinished: Option<LapMetrics>,
    /// The loop delays the vehicle reported, ms, one per state shown (in a
    /// study's run, from the start of its lap).
    pub delays_ms: Vec<f64>,
    /// States shown (each newer than the one shown before it).
    pub states_shown: u64,
    /// States dropped because a newer one had been shown.
    pub states_stale: u64,
    /// Samples that did not decode.
    pub malformed: u64,
    /// Guidance messages received.
    pub guidance: u64,
    /// Video frames decoded and shown.
    pub frames_shown: u64,
    /// Video frames decoded but not shown, as a newer one had arrived with
    /// them (never shown late).
    pub frames_superseded: u64,
    /// Video frames not newer than the one shown (dropped).
    pub frames_stale: u64,
    /// Video frames that did not decode.
    pub frames_bad: u64,
    /// Video frames never received whole (gaps in the sequence numbers).
    pub frames_lost: u64,
    /// Video payload bytes received in whole frames.
    pub video_bytes: u64,
    /// Reports of the video's part arrivals sent to the vehicle.
    pub video_reports: u64,
    /// What the vehicle's congestion control last said of the video.
    pub video_rate: Option<VideoRate>,
    /// Commands sent.
    pub commands: u64,
    /// Times control was lost and claimed back.
    pub reclaims: u64,
    /// Times no state came for [`LINK_LOST_AFTER`] (the link was lost).
    pub link_losses: u64,
    /// Times the vehicle's software started anew (a new boot id).
    pub restarts: u64,
    /// Laps in progress when the vehicle restarted: dropped, never stitched
    /// to what came after.
    pub laps_cut: u64,
    /// After each restart, how long from the new vehicle's first state until
    /// this station drove it again (in control, nominal), ms.
    pub resumed_after_restart_ms: Vec<f64>,
    /// This station's commands and requests that the vehicle refused while
    /// it held the lease, as the vehicle reported them.
    pub refused_by_vehicle: u64,
    /// Every safety state the vehicle reported, in order of appearance.
    pub safety: Vec<SafetyState>,
    /// What the vehicle's safety envelope had done by its last state.
    pub safeguards: protocol::Safeguards,
    /// A person drove: from each input change to the first command on the
    /// wire after it, ms (the most recent).
    pub input_to_command_ms: Vec<f64>,
    /// What became of a handover the options asked for.
    pub handover: HandoverSummary,
    /// Seconds the session ran.
    pub seconds: f64,
    /// The recording, when one was made and finished.
    pub recording: Option<RecordingSummary>,
}

impl Session<'_> {
    /// Hands control back (where held), stops the video thread, records what it still
    /// sent, closes the session and sums up.
    pub(super) fn finish(mut self) -> SessionSummary {
        if matches!(self.driver, Driving::Simulated(_)) && self.sends_commands() || self.held() {
            self.control.release(&mut self.station, &mut self.recording);
        }
        // The video thread ends once the subscriber (its samples' sender) is gone.
        let closing = self.links.stop_video();
        let counts = self.video.join();
        closing.close();
        for item in self.inbox.try_iter() {
            if let Inbound::Video(VideoEvent::Received(r)) = item {
                record_video(&mut self.recording, &r);
            }
        }
        let mut summary = self.summary;
        summary.frames_shown = VideoCounts::get(&counts.shown);
        summary.frames_superseded = VideoCounts::get(&counts.superseded);
        summary.frames_stale = VideoCounts::get(&counts.stale);
        summary.frames_bad = VideoCounts::get(&counts.bad);
        summary.frames_lost = VideoCounts::get(&counts.lost);
        summary.video_bytes = VideoCounts::get(&counts.bytes);
        summary.video_rate = counts.rate();
        summary.malformed += VideoCounts::get(&counts.malformed);
        let received = self.station.received();
        summary.states_shown = received.shown;
        summary.states_stale = received.stale;
        summary.reclaims = self.control.reclaims;
        let progress = self.lap.metrics();
        // A study's run that began counts, however far it got.
        let began =
            progress.lap_fraction > 0.0 || self.options.run_start.is_some() && !self.holding;
        if began
            && self
                .options
                .laps
                .is_none_or(|laps| summary.laps.len() < laps as usize)
        {
            summary.unfinished = Some(progress);
        }
        if let Driving::Person(person) = &self.driver {
            summary
                .input_to_command_ms
                .extend(&lock(&person.window.screen).input_to_command_ms);
        }
        summary.seconds = self.epoch.elapsed().as_secs_f64();
        summary.recording = self.recording.finish();
        if let Some(live) = self.live.take() {
            live.stop();
        }
        summary
    }
}
