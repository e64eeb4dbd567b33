//! The controller and the pacer together, as the vehicle runs them: when to
//! make a frame, how to cut it, which parts leave now.

use std::ops::Range;
use std::time::Duration;

use crate::{Arrival, Config, Controller, Ladder, Pacer, Plan};

/// One part of a queued frame: which bytes of its payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PartRef {
    /// The frame.
    pub seq: u64,
    /// This part, `0 ..< parts`.
    pub part: u32,
    /// How many parts the frame has.
    pub parts: u32,
    /// Its bytes in the frame's payload.
    pub range: Range<usize>,
}

/// The video's sending side; see the crate's documentation.
#[derive(Debug, Clone)]
pub struct VideoSender {
    controller: Controller,
    pacer: Pacer<PartRef>,
    plan: Plan,
    last_frame: Option<Duration>,
    /// A frame much larger than the target's share (a key frame) is being
    /// sent: at the video's share of the link, so it builds no queue.
    large: bool,
}

/// A frame is due this much before its interval has fully passed (the
/// caller offers frames on its own tick).
const FRAME_SLACK: Duration = Duration::from_millis(10);

impl VideoSender {
    /// A sender for `ladder` with `config`, before any report.
    pub fn new(config: Config, ladder: Ladder) -> Self {
        let mut controller = Controller::new(config, ladder);
        let plan = controller.plan(Duration::ZERO);
        Self {
            pacer: Pacer::new(plan.pacing_bps),
            controller,
            plan,
            last_frame: None,
            large: false,
        }
    }

    /// The ladder.
    pub fn ladder(&self) -> &Ladder {
        self.controller.ladder()
    }

    /// Parts reported lost so far.
    pub fn lost(&self) -> u64 {
        self.controller.lost()
    }

    /// The plan as of the last [`Self::update`].
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The vehicle sent `bytes` of something else at `now`.
    pub fn on_other_sent(&mut self, now: Duration, bytes: u64) {
        self.controller.on_other_sent(now, bytes);
    }

    /// Takes a report that reached the vehicle at `now`; the arrivals taken.
    pub fn on_report(&mut self, now: Duration, arrivals: &[Arrival]) -> usize {
        self.controller.on_report(now, arrivals)
    }

    /// The plan at `now`, applied to the pacer.
    pub fn update(&mut self, now: Duration) -> Plan {
        self.plan = self.controller.plan(now);
        self.large &= self.pacer.backlog_bytes() > 0;
        let share = 0.95 * (self.plan.estimate_bps - self.plan.other_bps);
        let rate = if self.large {
            share.max(self.plan.target_bps)
        } else {
            self.plan.pacing_bps
        };
        self.pacer.set_rate(rate);
        if let Some(until) = self.plan.pause_until {
            self.pacer.pause_until(until);
        }
        self.plan
    }

    /// Whether a frame is due at `now`: its rung's frame interval has passed
    /// since the last was asked for, and what is still waiting of the last leaves within
    /// half an interval (by when the camera has made the new one: a frame
    /// does not queue behind another).
    pub fn frame_due(&self, now: Duration) -> bool {
        let fps = self.controller.ladder().rungs()[self.plan.rung].fps;
        let interval = Duration::from_secs_f64(1.0 / fps).saturating_sub(FRAME_SLACK);
        let on_time = self
            .last_frame
            .is_none_or(|t| now.saturating_sub(t) >= interval);
        let free = self.pacer.empty_at(now) <= now + interval / 2;
        on_time && free && self.plan.pause_until.is_none()
    }

    /// The camera was asked for a frame at `now`: the next is due a frame
    /// interval later.
    pub fn frame_requested(&mut self, now: Duration) {
        self.last_frame = Some(now);
    }

    /// Queues frame `seq` of `len` bytes, cut into parts;
    /// returns how many.
    pub fn queue_frame(&mut self, seq: u64, len: usize) -> u32 {
        let fps = self.controller.ladder().rungs()[self.plan.rung].fps;
        let share = self.plan.target_bps / fps / 8.0;
        if len as f64 > 2.0 * share {
            self.large = true;
            self.pacer.set_rate(
                (0.95 * (self.plan.estimate_bps - self.plan.other_bps)).max(self.plan.target_bps),
            );
        }
        // Parts of one size: the gap after a part is paced by its size, the
        // spacing on arrival by the next one's, and the two must compare.
        let parts = len.div_ceil(self.pacer.part_bytes()).max(1);
        let parts_u32 = u32::try_from(parts).unwrap_or(u32::MAX);
        for (part, i) in (0..parts_u32).zip(0..parts) {
            let range = (len * i / parts)..(len * (i + 1) / parts);
            let bytes = range.len();
            self.pacer.push(
                PartRef {
                    seq,
                    part,
                    parts: parts_u32,
                    range,
                },
                bytes,
            );
        }
        parts_u32
    }

    /// The next part to send at `now`, if one is due; it is counted as sent.
    pub fn pop_due(&mut self, now: Duration) -> Option<PartRef> {
        let part = self.pacer.pop_due(now)?.item;
        let bytes = u32::try_from(part.range.len()).unwrap_or(u32::MAX);
        self.controller.on_sent(now, part.seq, part.part, bytes);
        Some(part)
    }

    /// Forgets the frames still waiting (the stream restarts with a key
    /// frame); the caller counts them as dropped.
    pub fn clear(&mut self) {
        self.pacer.clear();
    }
}
