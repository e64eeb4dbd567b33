//! Watching the link (a state at least every [`LINK_LOST_AFTER`], and the
//! refusals the vehicle reports for this station) and the status line.

use std::time::{Duration, Instant};

use station_core::station::StationCore;

use crate::video::VideoCounts;

use super::{LINK_LOST_AFTER, Session};

/// When the last state came, whether the link is counted as lost, and what
/// of the vehicle's own reports the station has seen.
#[derive(Debug, Default)]
pub(super) struct LinkWatch {
    pub(super) last_state: Option<Instant>,
    pub(super) lost: bool,
    /// When the vehicle was seen to restart, until this station drives again.
    pub(super) restarted_at: Option<Instant>,
    /// The holder refusals the vehicle last reported for this station.
    pub(super) refusals_seen: u64,
}

impl Session<'_> {
    /// A state came: the link is alive (again).
    pub(super) fn on_link_alive(&mut self) {
        if self.link.lost
            && let Some(last) = self.link.last_state
        {
            tracing::info!(
                "link back after {} ms without a state",
                last.elapsed().as_millis()
            );
        }
        self.link.lost = false;
        self.link.last_state = Some(Instant::now());
    }

    /// Counts the link as lost once no state came for [`LINK_LOST_AFTER`].
    pub(super) fn watch_link(&mut self) {
        let Some(last) = self.link.last_state else {
            return;
        };
        if !self.link.lost && last.elapsed() >= LINK_LOST_AFTER {
            self.link.lost = true;
            self.summary.link_losses += 1;
            tracing::warn!("link lost: no state for {} ms", last.elapsed().as_millis());
        }
    }

    /// The vehicle reports `count` refusals of this station's commands and
    /// requests in its lease, the last for `reason`: say so (rate-limited)
    /// rather than drive on as if they counted.
    pub(super) fn watch_refusals(&mut self, count: u64, reason: &str) {
        if count > self.link.refusals_seen {
            self.summary.refused_by_vehicle += count - self.link.refusals_seen;
            let detail = format!("{count} in this lease, the last: {reason}");
            self.refusals
                .refuse("refused by the vehicle", &detail, Instant::now());
        }
        self.link.refusals_seen = count;
    }
}

/// The status line, once a second: delay, state rate, video rate, speed,
/// mode, safety, lap progress.
#[derive(Debug)]
pub(super) struct StatusLine {
    pub(super) last: Instant,
    /// States shown since the last line.
    pub(super) shown: u64,
    pub(super) frames_at_last: u64,
}

impl StatusLine {
    pub(super) fn new() -> Self {
        Self {
            last: Instant::now(),
            shown: 0,
            frames_at_last: 0,
        }
    }

    /// Prints the line if a second has passed; `silent`: how long no state
    /// has come, when the link is lost.
    pub(super) fn tick(
        &mut self,
        station: &StationCore,
        video: &VideoCounts,
        epoch: Instant,
        (lap, lap_fraction): (usize, f64),
        silent: Option<Duration>,
    ) {
        let elapsed = self.last.elapsed();
        if elapsed < Duration::from_secs(1) {
            return;
        }
        if let Some(silent) = silent {
            tracing::warn!(
                "t {:5.0} s | LINK LOST: no state for {} ms",
                epoch.elapsed().as_secs_f64(),
                silent.as_millis()
            );
            self.last = Instant::now();
            return;
        }
        let rate = self.shown as f64 / elapsed.as_secs_f64();
        let frames = VideoCounts::get(&video.shown);
        let fps = (frames - self.frames_at_last) as f64 / elapsed.as_secs_f64();
        let t = epoch.elapsed().as_secs_f64();
        match station.shown() {
            Some(s) => tracing::info!(
                "t {t:5.0} s | delay {} | {rate:4.1} states/s | video {fps:4.1} fps | {:5.1} km/h | {:?} | {:?}{} | lap {lap} {:3.0} %",
                s.measured_delay.map_or("–".to_owned(), |d| format!(
                    "{:.0} ms",
                    d.as_secs_f64() * 1e3
                )),
                s.speed * 3.6,
                s.mode,
                s.safety,
                if s.safeguards.braking.is_empty() {
                    String::new()
                } else {
                    format!(" | {}", s.safeguards.braking)
                },
                100.0 * lap_fraction,
            ),
            None => tracing::info!("t {t:5.0} s | no state yet"),
        }
        self.last = Instant::now();
        self.shown = 0;
        self.frames_at_last = frames;
    }
}
