//! The capacity estimate and the plan it gives: target, pacing rate, rung,
//! and a pause while a standing queue drains.

use std::collections::VecDeque;
use std::time::Duration;

use crate::ladder::{Climb, Ladder};

/// The controller's constants.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The lowest target, bit/s.
    pub min_bps: f64,
    /// The highest target, bit/s (twice what the camera streamed at before it
    /// adapted, room for a fast link).
    pub max_bps: f64,
    /// The estimate before the first report, bit/s.
    pub start_bps: f64,
    /// The encoder's target is this share of the estimate (the rest is
    /// headroom for the state, the guidance and the encoder's overshoot).
    pub margin: f64,
    /// While a queue stands, the target is this share of what it would be.
    pub drain: f64,
    /// Parts are paced at this multiple of the estimate: a little above, so
    /// every frame tells whether the link is slower or faster.
    pub probe: f64,
    /// While frames arrive as fast as they were sent, the estimate grows by
    /// at most this factor per second.
    pub growth_per_s: f64,
    /// A frame met the bottleneck when its parts arrived spread over this
    /// much longer than they were sent.
    pub limited_ratio: f64,
    /// A queueing delay above this, in a frame that met the bottleneck, is a
    /// standing queue: the video pauses until it has drained.
    pub standing_queue: Duration,
    /// Without reports for this long while sending, the estimate halves
    /// (and again each such period).
    pub feedback_timeout: Duration,
    /// The one-way delay's minimum over this window is the base the queueing
    /// delay is measured from.
    pub base_window: Duration,
    /// What a part costs on the link beyond its payload (the message's
    /// other fields, Zenoh's and TCP's headers), bytes.
    pub part_overhead_bytes: u32,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            min_bps: 100e3,
            max_bps: 4e6,
            start_bps: 1e6,
            margin: 0.8,
            drain: 0.7,
            probe: 1.25,
            growth_per_s: 1.5,
            limited_ratio: 1.1,
            standing_queue: Duration::from_millis(60),
            feedback_timeout: Duration::from_secs(1),
            base_window: Duration::from_secs(3),
            part_overhead_bytes: 100,
        }
    }
}

/// When one part reached the station (the station's clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arrival {
    /// The frame.
    pub seq: u64,
    /// The part.
    pub part: u32,
    /// When it arrived, on the station's clock.
    pub at: Duration,
    /// Its size as the station counted it, bytes.
    pub bytes: u32,
}

/// What the video should do now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    /// What the link is estimated to deliver, bit/s.
    pub estimate_bps: f64,
    /// What the vehicle sends besides the video, bit/s (the last second).
    pub other_bps: f64,
    /// The encoder's target, bit/s.
    pub target_bps: f64,
    /// The pacer's rate, bit/s.
    pub pacing_bps: f64,
    /// The rung of the ladder.
    pub rung: usize,
    /// The queueing delay last measured.
    pub queue_delay: Duration,
    /// Send nothing before this (a standing queue drains), if set.
    pub pause_until: Option<Duration>,
}

#[derive(Debug, Clone)]
struct Sent {
    seq: u64,
    part: u32,
    at: Duration,
    bytes: u32,
    arrived: Option<Duration>,
}

/// How long sent parts are remembered.
const SENT_WINDOW: Duration = Duration::from_secs(5);
/// A part not reported this long after a later part was is lost.
const LOSS_AFTER: Duration = Duration::from_millis(500);
/// Link-limited capacity samples kept.
const SAMPLES: usize = 3;
/// The longest pause for a queue to drain, s.
const MAX_PAUSE_S: f64 = 3.0;
/// How far one report's sample moves the estimate.
const FILTER_GAIN: f64 = 0.25;

/// The video's congestion controller; see the crate's documentation.
#[derive(Debug, Clone)]
pub struct Controller {
    config: Config,
    ladder: Ladder,
    climb: Climb,
    estimate_bps: f64,
    sent: VecDeque<Sent>,
    /// Capacity samples of frames that met the bottleneck, newest last.
    samples: VecDeque<f64>,
    /// (send time, one-way delay) with increasing delays: a windowed minimum.
    base: VecDeque<(Duration, f64)>,
    queue_delay: Duration,
    /// The last pause between frames did not reach the station: a queue is
    /// standing, and the video sends less until it has drained.
    standing: bool,
    pause_until: Option<Duration>,
    last_report: Option<Duration>,
    last_growth: Option<Duration>,
    last_loss_cut: Option<Duration>,
    lost: u64,
    /// (time, bytes) of what else the vehicle sent, as long as parts are
    /// remembered.
    other: VecDeque<(Duration, u64)>,
}

impl Controller {
    /// A controller for `ladder` with `config`.
    pub fn new(config: Config, ladder: Ladder) -> Self {
        let estimate_bps = config.start_bps;
        let rung = ladder.highest_for(config.margin * estimate_bps);
        Self {
            climb: Climb::new(rung),
            config,
            ladder,
            estimate_bps,
            sent: VecDeque::new(),
            samples: VecDeque::new(),
            base: VecDeque::new(),
            queue_delay: Duration::ZERO,
            standing: false,
            pause_until: None,
            last_report: None,
            last_growth: None,
            last_loss_cut: None,
            lost: 0,
            other: VecDeque::new(),
        }
    }

    /// The ladder.
    pub fn ladder(&self) -> &Ladder {
        &self.ladder
    }

    /// Parts reported lost so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Part `part` of frame `seq`, `bytes` long, was sent at `now`.
    pub fn on_sent(&mut self, now: Duration, seq: u64, part: u32, bytes: u32) {
        self.sent.push_back(Sent {
            seq,
            part,
            at: now,
            bytes,
            arrived: None,
        });
        while self
            .sent
            .front()
            .is_some_and(|s| now.saturating_sub(s.at) > SENT_WINDOW)
        {
            self.sent.pop_front();
        }
    }

    /// The vehicle sent `bytes` of something else (state, guidance) at `now`:
    /// the video leaves room for it.
    pub fn on_other_sent(&mut self, now: Duration, bytes: u64) {
        self.other.push_back((now, bytes));
        self.forget_other(now);
    }

    fn forget_other(&mut self, now: Duration) {
        while self
            .other
            .front()
            .is_some_and(|(t, _)| now.saturating_sub(*t) > SENT_WINDOW)
        {
            self.other.pop_front();
        }
    }

    /// A report of arrivals reached the vehicle at `now`. Arrivals of parts
    /// it did not send (or not with that size) are ignored; the count of
    /// those it took is returned.
    pub fn on_report(&mut self, now: Duration, arrivals: &[Arrival]) -> usize {
        let mut taken = Vec::new();
        for arrival in arrivals {
            let Some(i) = self.sent.iter().rposition(|s| {
                s.seq == arrival.seq && s.part == arrival.part && s.arrived.is_none()
            }) else {
                continue;
            };
            if self.sent[i].bytes != arrival.bytes {
                continue;
            }
            self.sent[i].arrived = Some(arrival.at);
            let owd = arrival.at.as_secs_f64() - self.sent[i].at.as_secs_f64();
            self.note_delay(self.sent[i].at, owd);
            taken.push(i);
        }
        if taken.is_empty() {
            return 0;
        }
        self.last_report = Some(now);
        let Some(&newest) = taken.iter().max_by_key(|&&i| self.sent[i].at) else {
            return 0;
        };
        let measured = self.sent[newest].at;
        if let Some(owd) = self.owd(newest) {
            let base = self.base.front().map_or(owd, |b| b.1);
            self.queue_delay = Duration::from_secs_f64((owd - base).max(0.0));
        }
        let count = taken.len();
        let before = self.estimate_bps;
        let limited = self.estimate(now, &taken);
        self.count_losses(now);
        // The link slowed down under a queue of what it was sent before:
        // let that drain first. (A path delay that wanders, or a spike of it,
        // raises the queueing delay too, but not together with a drop.)
        let dropped = limited && self.estimate_bps < 0.7 * before;
        if (dropped || self.standing) && self.queue_delay > self.config.standing_queue {
            self.pause_for_drain(now, measured);
        }
        count
    }

    fn owd(&self, i: usize) -> Option<f64> {
        let s = &self.sent[i];
        s.arrived.map(|a| a.as_secs_f64() - s.at.as_secs_f64())
    }

    /// Updates the estimate from the parts just reported (indices into
    /// `sent`), each against the part sent before it in its frame. Summed
    /// over the report (one pair's spacing is as noisy as the path's
    /// jitter), parts that arrived further apart than they were sent, most
    /// of the pairs among them, met the bottleneck, and their spacing on
    /// arrival is the link's rate; parts that arrived as they were sent show
    /// the link is at least that fast.
    /// Returns whether they met the bottleneck.
    fn estimate(&mut self, now: Duration, taken: &[usize]) -> bool {
        let spacing = self.spacing(taken);
        if spacing.pairs == 0 || spacing.sent_span <= 0.0 {
            return false;
        }
        // The bottleneck spreads every pair; one stall of a host on the path
        // spreads one and closes up the next as it catches up. A report
        // carries one to four pairs, and on a shared VM whose CPUs were away
        // 11 % of the time, reports on a link twice as fast as the video
        // arrived 0.6 to 1.6 times as far apart as they were sent: so most of
        // the report's pairs must be spread, not only their sum.
        let limited = spacing.arrival_span
            > spacing.sent_span * self.config.limited_ratio + 0.000_5 * f64::from(spacing.pairs)
            && 2 * spacing.spread > spacing.pairs;
        if limited {
            self.slow_to(spacing.bits / spacing.arrival_span);
        } else {
            self.grow_towards(now, spacing.bits / spacing.sent_span);
        }
        self.last_growth = Some(now);
        self.estimate_bps = self.estimate_bps.clamp(
            self.config.min_bps / self.config.margin,
            self.config.max_bps / self.config.margin * 1.5,
        );
        limited
    }

    /// The spacing of the reported parts `taken`, summed over the pairs of
    /// one frame; across the pause between two frames, whether a queue
    /// stands (it closes the pause up).
    fn spacing(&mut self, taken: &[usize]) -> Spacing {
        let overhead = f64::from(self.config.part_overhead_bytes);
        let mut sum = Spacing::default();
        for &j in taken {
            let later = &self.sent[j];
            let Some(earlier) = j.checked_sub(1).map(|i| &self.sent[i]) else {
                continue;
            };
            let (Some(a0), Some(a1)) = (earlier.arrived, later.arrived) else {
                continue;
            };
            let sent_gap = later.at.saturating_sub(earlier.at).as_secs_f64();
            let arrival_gap = a1.saturating_sub(a0).as_secs_f64();
            if earlier.seq != later.seq {
                // Across the pause between two frames: a queue that drained
                // meanwhile keeps the pause; one still standing closes it up.
                if sent_gap > 0.005 {
                    self.standing = arrival_gap < 0.5 * sent_gap;
                }
                continue;
            }
            // What else was sent between the two waited between them too.
            let between: u64 = self
                .other
                .iter()
                .filter(|(t, _)| *t > earlier.at && *t <= later.at)
                .map(|(_, b)| b)
                .sum();
            sum.bits += 8.0 * (f64::from(later.bytes) + overhead + between as f64);
            sum.sent_span += sent_gap;
            sum.arrival_span += arrival_gap;
            sum.pairs += 1;
            if arrival_gap > sent_gap * self.config.limited_ratio + 0.000_5 {
                sum.spread += 1;
            }
        }
        sum
    }

    /// The parts met the bottleneck: `sample` (bit/s) is the link's rate.
    /// Filtered into the estimate, or taken at once when two reports in a
    /// row were far below it.
    fn slow_to(&mut self, sample: f64) {
        let e = self.estimate_bps;
        self.samples.push_back(sample);
        while self.samples.len() > SAMPLES {
            self.samples.pop_front();
        }
        let recent_low =
            self.samples.len() >= 2 && self.samples.iter().rev().take(2).all(|s| *s < 0.6 * e);
        // Two reports in a row far below: the link slowed down, no time
        // to average. (One alone may be a spike of the path's delay.)
        self.estimate_bps = if recent_low {
            self.samples
                .iter()
                .rev()
                .take(2)
                .copied()
                .fold(0.0, f64::max)
        } else {
            e + FILTER_GAIN * (sample - e)
        };
    }

    /// The link is at least as fast as the parts were sent (`sent_bps`):
    /// grow towards that, no faster than the growth rate allows.
    fn grow_towards(&mut self, now: Duration, sent_bps: f64) {
        let e = self.estimate_bps;
        let since = self.last_growth.map_or(0.05, |t| {
            now.saturating_sub(t).as_secs_f64().clamp(0.0, 0.5)
        });
        let bound = e * self.config.growth_per_s.powf(since);
        self.estimate_bps = e.max(sent_bps.min(bound));
        self.samples.clear();
    }

    /// The plan at `now`.
    pub fn plan(&mut self, now: Duration) -> Plan {
        self.check_feedback(now);
        self.forget_other(now);
        let other_bps = self.other_bps(now);
        let c = &self.config;
        let drain = if self.standing { c.drain } else { 1.0 };
        let target_bps =
            (drain * c.margin * (self.estimate_bps - other_bps)).clamp(c.min_bps, c.max_bps);
        let pacing_bps = (c.probe * self.estimate_bps).max(c.probe * c.min_bps);
        let rung = self.climb.update(&self.ladder, now, target_bps);
        if self.pause_until.is_some_and(|t| t <= now) {
            self.pause_until = None;
        }
        Plan {
            estimate_bps: self.estimate_bps,
            other_bps,
            target_bps,
            pacing_bps,
            rung,
            queue_delay: self.queue_delay,
            pause_until: self.pause_until,
        }
    }

    fn note_delay(&mut self, at: Duration, owd: f64) {
        while self.base.back().is_some_and(|b| b.1 >= owd) {
            self.base.pop_back();
        }
        self.base.push_back((at, owd));
        while self
            .base
            .front()
            .is_some_and(|b| at.saturating_sub(b.0) > self.config.base_window)
        {
            self.base.pop_front();
        }
    }

    /// Parts still unreported well after a later part arrived are lost; a
    /// tenth of a window lost cuts the estimate by 15 % (at most twice a
    /// second).
    fn count_losses(&mut self, now: Duration) {
        let Some(latest) = self
            .sent
            .iter()
            .filter(|s| s.arrived.is_some())
            .map(|s| s.at)
            .max()
        else {
            return;
        };
        let mut lost = 0;
        let mut arrived = 0;
        self.sent.retain(|s| {
            if s.arrived.is_some() {
                arrived += 1;
                true
            } else if s.at + LOSS_AFTER < latest {
                lost += 1;
                false
            } else {
                true
            }
        });
        self.lost += lost;
        let window = lost + arrived;
        if lost > 0
            && lost * 10 >= window
            && self
                .last_loss_cut
                .is_none_or(|t| now.saturating_sub(t) >= Duration::from_millis(500))
        {
            self.estimate_bps *= 0.85;
            self.last_loss_cut = Some(now);
        }
    }

    /// A standing queue: send nothing until what is queued (the queueing
    /// delay measured on the part sent at `measured`, and every byte sent
    /// after it) has left at the estimated rate.
    fn pause_for_drain(&mut self, now: Duration, measured: Duration) {
        let overhead = u64::from(self.config.part_overhead_bytes);
        let behind: u64 = self
            .sent
            .iter()
            .filter(|s| s.at > measured)
            .map(|s| u64::from(s.bytes) + overhead)
            .sum();
        // The queue drains at what the link gives beyond the state and the
        // guidance, which keep coming.
        let e = self.estimate_bps;
        let free = (e - self.other_bps(now)).max(0.2 * e);
        let queued = self.queue_delay.as_secs_f64() * e + behind as f64 * 8.0;
        let until = measured + Duration::from_secs_f64((queued / free).min(MAX_PAUSE_S));
        if until > now {
            self.pause_until = Some(self.pause_until.map_or(until, |p| p.max(until)));
        }
    }

    /// What else the vehicle sent in the last second, bit/s.
    fn other_bps(&self, now: Duration) -> f64 {
        let bytes: u64 = self
            .other
            .iter()
            .filter(|(t, _)| now.saturating_sub(*t) <= Duration::from_secs(1))
            .map(|(_, b)| b)
            .sum();
        bytes as f64 * 8.0
    }

    /// Sending without reports: the estimate halves each timeout.
    fn check_feedback(&mut self, now: Duration) {
        let sending = self
            .sent
            .back()
            .is_some_and(|s| now.saturating_sub(s.at) < self.config.feedback_timeout);
        let heard = self.last_report.or(self.sent.front().map(|s| s.at));
        if sending && heard.is_some_and(|t| now.saturating_sub(t) >= self.config.feedback_timeout) {
            self.estimate_bps =
                (self.estimate_bps / 2.0).max(self.config.min_bps / self.config.margin);
            self.last_report = Some(now);
        }
    }
}

/// The spacing of a report's pairs of parts of one frame, summed.
#[derive(Debug, Default)]
struct Spacing {
    /// Bits that crossed between the two parts of each pair (the later
    /// part's, its overhead's and whatever else was sent between them).
    bits: f64,
    /// How far apart they were sent, s.
    sent_span: f64,
    /// How far apart they arrived, s.
    arrival_span: f64,
    /// How many pairs.
    pairs: u32,
    /// How many of them arrived further apart than they were sent.
    spread: u32,
}
