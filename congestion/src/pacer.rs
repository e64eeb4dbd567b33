//! Sends queued parts at a rate, never in a burst.

use std::collections::VecDeque;
use std::time::Duration;

/// A part waiting to be sent, and its size on the link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part<T> {
    /// What the caller sends.
    pub item: T,
    /// Its size, bytes.
    pub bytes: usize,
}

/// Smallest part: a few of them fit a typical 1500-byte MTU's worth of time.
const MIN_PART_BYTES: usize = 1000;
/// Largest part.
const MAX_PART_BYTES: usize = 16_000;
/// A part popped this late is taken as sent on time (a caller's tick).
const LATE: Duration = Duration::from_millis(10);
/// A part takes about this long to send at the pacing rate.
const PART_TIME: Duration = Duration::from_millis(8);

/// A leaky bucket in front of the link: a part leaves when the previous one's
/// bytes have had their time at the pacing rate.
#[derive(Debug, Clone)]
pub struct Pacer<T> {
    queue: VecDeque<Part<T>>,
    queued_bytes: usize,
    rate_bps: f64,
    next_at: Duration,
}

impl<T> Pacer<T> {
    /// An empty pacer sending at `rate_bps` (at least 1 bit/s).
    pub fn new(rate_bps: f64) -> Self {
        Self {
            queue: VecDeque::new(),
            queued_bytes: 0,
            rate_bps: rate_bps.max(1.0),
            next_at: Duration::ZERO,
        }
    }

    /// Sends at `rate_bps` from now on.
    pub fn set_rate(&mut self, rate_bps: f64) {
        if rate_bps.is_finite() {
            self.rate_bps = rate_bps.max(1.0);
        }
    }

    /// The pacing rate, bit/s.
    pub fn rate_bps(&self) -> f64 {
        self.rate_bps
    }

    /// How big the parts of a frame should be at the current rate: about
    /// 8 ms of sending each, 1 000 ..= 16 000 bytes.
    pub fn part_bytes(&self) -> usize {
        let bytes = self.rate_bps * PART_TIME.as_secs_f64() / 8.0;
        (bytes as usize).clamp(MIN_PART_BYTES, MAX_PART_BYTES)
    }

    /// Queues a part behind the others.
    pub fn push(&mut self, item: T, bytes: usize) {
        self.queued_bytes += bytes;
        self.queue.push_back(Part { item, bytes });
    }

    /// The next part if it is due at `now`.
    pub fn pop_due(&mut self, now: Duration) -> Option<Part<T>> {
        if now < self.next_at {
            return None;
        }
        let part = self.queue.pop_front()?;
        self.queued_bytes -= part.bytes;
        // A caller that looks on its own tick takes parts a little late; the
        // next part's time still counts from when this one was due, or the
        // tick would eat into the rate. A pacer idle for longer than that does
        // not bank the time it was idle.
        let start = if now > self.next_at + LATE {
            now
        } else {
            self.next_at
        };
        self.next_at = start + self.time_of(part.bytes);
        Some(part)
    }

    /// Sends nothing before `until` (a standing queue drains meanwhile).
    pub fn pause_until(&mut self, until: Duration) {
        self.next_at = self.next_at.max(until);
    }

    /// Bytes waiting.
    pub fn backlog_bytes(&self) -> usize {
        self.queued_bytes
    }

    /// When everything queued will have been sent, at the current rate.
    pub fn empty_at(&self, now: Duration) -> Duration {
        self.next_at.max(now) + self.time_of(self.queued_bytes)
    }

    /// Forgets what is queued (a new stream starts with a key frame).
    pub fn clear(&mut self) {
        self.queue.clear();
        self.queued_bytes = 0;
    }

    fn time_of(&self, bytes: usize) -> Duration {
        Duration::from_secs_f64(bytes as f64 * 8.0 / self.rate_bps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn parts_leave_at_the_rate_and_idle_time_is_not_banked() {
        // 1 Mbit/s: 1 250 bytes take 10 ms.
        let mut pacer = Pacer::new(1e6);
        for i in 0..4 {
            pacer.push(i, 1250);
        }
        assert_eq!(pacer.backlog_bytes(), 5000);
        assert_eq!(pacer.empty_at(ms(0)), ms(40));
        let mut sent = Vec::new();
        for t in 0..60 {
            while let Some(part) = pacer.pop_due(ms(t)) {
                sent.push((t, part.item));
            }
        }
        assert_eq!(sent, vec![(0, 0), (10, 1), (20, 2), (30, 3)]);
        // Looked at on a 4 ms tick, parts still leave at the rate on average.
        for i in 10..14 {
            pacer.push(i, 1250);
        }
        let times: Vec<u64> = (100..160)
            .step_by(4)
            .filter(|t| pacer.pop_due(ms(*t)).is_some())
            .collect();
        assert_eq!(times, vec![100, 112, 120, 132]);
        // Idle until 1 s: two parts pushed then leave 10 ms apart, not at once.
        pacer.push(4, 1250);
        pacer.push(5, 1250);
        assert_eq!(pacer.pop_due(ms(1000)).map(|p| p.item), Some(4));
        assert_eq!(pacer.pop_due(ms(1005)), None);
        assert_eq!(pacer.pop_due(ms(1010)).map(|p| p.item), Some(5));
    }

    #[test]
    fn a_pause_holds_parts_and_the_part_size_follows_the_rate() {
        let mut pacer = Pacer::new(1e6);
        pacer.push((), 100);
        pacer.pause_until(ms(500));
        assert!(pacer.pop_due(ms(499)).is_none());
        assert!(pacer.pop_due(ms(500)).is_some());
        assert_eq!(pacer.part_bytes(), 1000);
        pacer.set_rate(4e6);
        assert_eq!(pacer.part_bytes(), 4000);
        pacer.set_rate(1e9);
        assert_eq!(pacer.part_bytes(), 16_000);
        pacer.set_rate(f64::NAN);
        assert_eq!(pacer.rate_bps(), 1e9);
        pacer.push((), 10);
        pacer.clear();
        assert_eq!(pacer.backlog_bytes(), 0);
    }
}
