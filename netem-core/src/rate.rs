//! Rate limiter with a bounded queue, under a capacity that may change over time
//! (sans-IO).
//!
//! The link serves one FIFO queue. Its capacity is a [`Capacity`]:
//! - **constant** (`rate_kbit`): a packet of `n` bytes occupies the link for
//!   `8 n / rate` seconds after the previous one left;
//! - **steps** (`rate_steps`): the same fluid service with a rate that changes at
//!   given times (the first at 0, the last holds); a packet straddling a step is
//!   served at each rate for the part of it sent then;
//! - **a Mahimahi trace** (`rate_trace`, [`crate::mahimahi`]): each timestamp is an
//!   opportunity to deliver 1500 bytes. As in `mm-link`, the bytes of a packet may
//!   span opportunities, a packet leaves at the opportunity that carries its last
//!   byte, and the bytes of an opportunity that find the queue empty are lost, not
//!   banked. An opportunity at time `T` serves bytes that arrived at or before `T`.
//!   The trace repeats with the period of its last timestamp.
//!
//! Times are relative to when the schedule was installed (the limiter's time 0).
//!
//! The queue holds what is waiting to be transmitted: its backlog is the bytes not yet
//! delivered. When the backlog plus the new packet would exceed `queue_bytes`, the
//! packet does not fit: UDP drops it (tail drop), TCP stops reading until
//! [`Full::retry_at`], the earliest time at which the same packet fits. A packet
//! always fits an empty queue, however large.

use std::sync::Arc;
use std::time::Duration;

use crate::mahimahi::{DeliveryTrace, OPPORTUNITY_BYTES};

/// One step of a stepped capacity: `bits_per_s` from `at` until the next step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateStep {
    /// Start of the step, since the schedule was installed.
    pub at: Duration,
    /// Bits per second, > 0.
    pub bits_per_s: f64,
}

/// The capacity of the link over time.
#[derive(Debug, Clone, PartialEq)]
pub enum Capacity {
    /// One rate forever.
    Constant {
        /// Bits per second, > 0.
        bits_per_s: f64,
    },
    /// Rate steps: the first at 0, strictly increasing times, the last holds.
    Steps(Arc<[RateStep]>),
    /// A Mahimahi packet-delivery trace, looping.
    Trace(Arc<DeliveryTrace>),
}

impl Capacity {
    /// The capacity at `t` (since installed), bits per second. For a trace, the
    /// capacity of the second from `t` on (its opportunities in `[t, t + 1 s)`).
    pub fn bits_per_s_at(&self, t: Duration) -> f64 {
        match self {
            Self::Constant { bits_per_s } => *bits_per_s,
            Self::Steps(steps) => steps[segment(steps, t)].bits_per_s,
            Self::Trace(trace) => {
                let n = trace.first_at_or_after(t + Duration::from_secs(1))
                    - trace.first_at_or_after(t);
                (n * OPPORTUNITY_BYTES * 8) as f64
            }
        }
    }

    /// Short description for stats.
    pub fn describe(&self) -> String {
        let kbit = |b: f64| b / 1e3;
        match self {
            Self::Constant { bits_per_s } => format!("{} kbit/s", kbit(*bits_per_s)),
            Self::Steps(steps) => {
                let s: Vec<String> = steps
                    .iter()
                    .map(|s| format!("{}@{}s", kbit(s.bits_per_s), s.at.as_secs_f64()))
                    .collect();
                format!("steps {} kbit/s", s.join(", "))
            }
            Self::Trace(t) => format!(
                "trace {} ({} opportunities, period {} s, mean {:.0} kbit/s)",
                t.name(),
                t.len(),
                t.period().as_secs_f64(),
                kbit(t.mean_bits_per_s())
            ),
        }
    }
}

/// A link capacity and the size of the queue in front of it.
#[derive(Debug, Clone, PartialEq)]
pub struct RateSpec {
    /// Capacity over time.
    pub capacity: Capacity,
    /// Queue size in bytes.
    pub queue_bytes: u64,
}

impl RateSpec {
    /// A constant rate.
    pub fn constant(bits_per_s: f64, queue_bytes: u64) -> Self {
        Self {
            capacity: Capacity::Constant { bits_per_s },
            queue_bytes,
        }
    }
}

/// The packet does not fit in the queue now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Full {
    /// Earliest time at which a packet of the same size fits.
    pub retry_at: Duration,
}

/// Where the last admitted byte sits in a trace: opportunity `k`, of which `used`
/// bytes are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Cursor {
    k: u64,
    used: u64,
}

/// Running limiter state.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    spec: RateSpec,
    /// New bytes start no earlier (the link is busy with bytes admitted before).
    not_before: Duration,
    /// Fluid capacities: when the last admitted byte leaves.
    free_at: Duration,
    /// Trace capacity: the opportunity of the last admitted byte.
    cursor: Option<Cursor>,
}

impl RateLimiter {
    /// An idle link.
    pub fn new(spec: RateSpec) -> Self {
        Self {
            spec,
            not_before: Duration::ZERO,
            free_at: Duration::ZERO,
            cursor: None,
        }
    }

    /// The link is busy until `t` with bytes this limiter does not count (admitted
    /// under an earlier schedule): new bytes start at `t` at the earliest. Only bytes
    /// this limiter admits count against its queue.
    pub fn busy_until(mut self, t: Duration) -> Self {
        self.not_before = t;
        self
    }

    /// The schedule.
    pub fn spec(&self) -> &RateSpec {
        &self.spec
    }

    /// When the last admitted byte leaves (or the `busy_until` time, if later).
    pub fn free_at(&self) -> Duration {
        let last = match (&self.spec.capacity, self.cursor) {
            (Capacity::Trace(t), Some(c)) => t.opportunity_at(c.k),
            (Capacity::Trace(_), None) => Duration::ZERO,
            _ => self.free_at,
        };
        last.max(self.not_before)
    }

    /// Bytes queued (not yet delivered) at `now`.
    pub fn backlog_bytes(&self, now: Duration) -> u64 {
        match &self.spec.capacity {
            Capacity::Trace(trace) => match self.cursor {
                Some(c) if trace.opportunity_at(c.k) > now => {
                    // Our bytes start at `not_before` at the earliest.
                    let first_pending = trace
                        .first_after(now)
                        .max(trace.first_at_or_after(self.not_before));
                    (c.k - first_pending.min(c.k)) * OPPORTUNITY_BYTES + c.used
                }
                _ => 0,
            },
            fluid => {
                let from = now.max(self.not_before);
                if self.free_at <= from {
                    return 0;
                }
                with_steps(fluid, |steps| {
                    // The tolerance absorbs float rounding, so that at `retry_at` the
                    // packet does fit.
                    (served(steps, from, self.free_at) + 1e-6).floor() as u64
                })
            }
        }
    }

    /// Offer a packet arriving at `now`; on success returns when its last byte has left.
    pub fn offer(&mut self, now: Duration, bytes: u64) -> Result<Duration, Full> {
        let backlog = self.backlog_bytes(now);
        let queue = self.spec.queue_bytes;
        if backlog > 0 && backlog + bytes > queue {
            return Err(Full {
                retry_at: self.fits_again(queue.saturating_sub(bytes)),
            });
        }
        let start = now.max(self.not_before);
        match &self.spec.capacity {
            Capacity::Trace(trace) => {
                let trace = trace.clone();
                Ok(self.offer_trace(&trace, start, bytes))
            }
            fluid => {
                let start = start.max(self.free_at);
                self.free_at = with_steps(fluid, |steps| advance(steps, start, bytes));
                Ok(self.free_at)
            }
        }
    }

    /// The earliest time the backlog is at most `target` bytes.
    fn fits_again(&self, target: u64) -> Duration {
        match (&self.spec.capacity, self.cursor) {
            (Capacity::Trace(trace), Some(c)) => {
                if target < c.used {
                    return trace.opportunity_at(c.k);
                }
                // Left after opportunity j: (k − j − 1) full ones plus `used`.
                let whole = (target - c.used) / OPPORTUNITY_BYTES;
                trace.opportunity_at(c.k.saturating_sub(whole + 1))
            }
            (Capacity::Trace(_), None) => Duration::ZERO,
            (fluid, _) => with_steps(fluid, |steps| rewind(steps, self.free_at, target)),
        }
    }

    /// Admit `bytes` starting at `start` on a trace; returns the release.
    fn offer_trace(&mut self, trace: &DeliveryTrace, start: Duration, bytes: u64) -> Duration {
        let mut c = match self.cursor {
            // Still busy at `start`: continue in the last opportunity used.
            Some(c) if trace.opportunity_at(c.k) >= start => c,
            // Idle: the first opportunity from `start`, whole.
            _ => Cursor {
                k: trace.first_at_or_after(start),
                used: 0,
            },
        };
        if c.used == OPPORTUNITY_BYTES && bytes > 0 {
            c = Cursor {
                k: c.k + 1,
                used: 0,
            };
        }
        let room = OPPORTUNITY_BYTES - c.used;
        if bytes <= room {
            c.used += bytes;
        } else {
            let rest = bytes - room;
            let extra = rest.div_ceil(OPPORTUNITY_BYTES);
            c = Cursor {
                k: c.k + extra,
                used: rest - (extra - 1) * OPPORTUNITY_BYTES,
            };
        }
        self.cursor = Some(c);
        trace.opportunity_at(c.k).max(start)
    }
}

/// Run `f` on the steps of a fluid capacity (a constant is one step).
fn with_steps<T>(capacity: &Capacity, f: impl FnOnce(&[RateStep]) -> T) -> T {
    match capacity {
        Capacity::Constant { bits_per_s } => f(&[RateStep {
            at: Duration::ZERO,
            bits_per_s: *bits_per_s,
        }]),
        Capacity::Steps(steps) => f(steps),
        // Not fluid; callers handle traces first. One step of 1 bit/s keeps this total.
        Capacity::Trace(_) => f(&[RateStep {
            at: Duration::ZERO,
            bits_per_s: 1.0,
        }]),
    }
}

/// Index of the step in force at `t`.
fn segment(steps: &[RateStep], t: Duration) -> usize {
    steps.partition_point(|s| s.at <= t).saturating_sub(1)
}

/// When `bytes` sent from `start` on have all left.
fn advance(steps: &[RateStep], start: Duration, bytes: u64) -> Duration {
    let mut t = start;
    let mut bits = bytes as f64 * 8.0;
    let mut i = segment(steps, t);
    loop {
        let r = steps[i].bits_per_s;
        match steps.get(i + 1) {
            Some(next) => {
                let room = (next.at - t).as_secs_f64() * r;
                if bits <= room {
                    return (t + Duration::from_secs_f64(bits / r)).min(next.at);
                }
                bits -= room;
                t = next.at;
                i += 1;
            }
            None => return t + Duration::from_secs_f64(bits / r),
        }
    }
}

/// Bytes the link serves in `[from, to)`.
fn served(steps: &[RateStep], from: Duration, to: Duration) -> f64 {
    let mut bits = 0.0;
    let mut t = from;
    let mut i = segment(steps, from);
    while t < to {
        let end = steps.get(i + 1).map_or(to, |n| n.at.min(to));
        bits += (end - t).as_secs_f64() * steps[i].bits_per_s;
        t = end;
        i += 1;
    }
    bits / 8.0
}

/// The latest time `t ≤ end` from which the link serves `bytes` by `end`.
fn rewind(steps: &[RateStep], end: Duration, bytes: u64) -> Duration {
    let mut t = end;
    let mut bits = bytes as f64 * 8.0;
    let mut i = steps.partition_point(|s| s.at < end).saturating_sub(1);
    loop {
        let s = steps[i];
        let room = (t - s.at.min(t)).as_secs_f64() * s.bits_per_s;
        if bits <= room || i == 0 {
            return t
                .saturating_sub(Duration::from_secs_f64(bits / s.bits_per_s))
                .max(s.at.min(t));
        }
        bits -= room;
        t = s.at;
        i -= 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn steps(spec: &[(f64, f64)], queue_bytes: u64) -> RateSpec {
        RateSpec {
            capacity: Capacity::Steps(
                spec.iter()
                    .map(|&(at_s, kbit)| RateStep {
                        at: Duration::from_secs_f64(at_s),
                        bits_per_s: kbit * 1e3,
                    })
                    .collect(),
            ),
            queue_bytes,
        }
    }

    fn trace(text: &str, queue_bytes: u64) -> RateSpec {
        RateSpec {
            capacity: Capacity::Trace(Arc::new(DeliveryTrace::parse(text, "t").unwrap())),
            queue_bytes,
        }
    }

    /// Saturate the link with `size`-byte packets (offered whenever they fit, as the
    /// TCP relay does) until `until`; returns each packet's release.
    fn saturate(r: &mut RateLimiter, size: u64, until: Duration) -> Vec<Duration> {
        let mut out = Vec::new();
        let mut now = Duration::ZERO;
        while now < until {
            match r.offer(now, size) {
                Ok(release) => out.push(release),
                Err(full) => {
                    assert!(
                        full.retry_at > now,
                        "retry_at {:?} ≤ now {now:?}",
                        full.retry_at
                    );
                    now = full.retry_at;
                }
            }
        }
        out
    }

    /// Bytes released in `[from, to)`.
    fn delivered(releases: &[Duration], size: u64, from: Duration, to: Duration) -> u64 {
        releases.iter().filter(|r| **r >= from && **r < to).count() as u64 * size
    }

    #[test]
    fn paces_packets_at_the_rate() {
        // 8 Mbit/s: 1000 bytes take 1 ms.
        let mut r = RateLimiter::new(RateSpec::constant(8e6, 10_000));
        let t0 = Duration::from_secs(1);
        assert_eq!(r.offer(t0, 1000), Ok(t0 + ms(1)));
        assert_eq!(r.offer(t0, 1000), Ok(t0 + ms(2)));
        // After the link drained, a packet starts at its arrival.
        let later = t0 + Duration::from_secs(1);
        assert_eq!(r.offer(later, 500), Ok(later + Duration::from_micros(500)));
    }

    #[test]
    fn tail_drops_when_queue_full_and_recovers() {
        let mut r = RateLimiter::new(RateSpec::constant(8e6, 3000));
        let t0 = Duration::ZERO;
        for _ in 0..3 {
            assert!(r.offer(t0, 1000).is_ok());
        }
        let full = r.offer(t0, 1000).unwrap_err();
        assert_eq!(full.retry_at, ms(1));
        assert!(r.offer(full.retry_at, 1000).is_ok());
        // Long-run throughput never exceeds the rate.
        let mut sent = 0u64;
        let mut t = Duration::ZERO;
        for _ in 0..100_000 {
            t += Duration::from_micros(50); // offered 160 Mbit/s
            if r.offer(t, 1000).is_ok() {
                sent += 1000;
            }
        }
        let rate = sent as f64 * 8.0 / t.as_secs_f64();
        assert!((rate - 8e6).abs() / 8e6 < 0.01, "{rate}");
    }

    #[test]
    fn steps_deliver_each_rate_in_its_window() {
        // 4000 → 800 → 4000 kbit/s, switching every 2 s, saturated with 1448 B.
        let spec = steps(&[(0.0, 4000.0), (2.0, 800.0), (4.0, 4000.0)], 20_000);
        let mut r = RateLimiter::new(spec);
        let rel = saturate(&mut r, 1448, Duration::from_secs(6));
        for (second, kbit) in [4000.0, 4000.0, 800.0, 800.0, 4000.0, 4000.0]
            .iter()
            .enumerate()
        {
            let s = second as u64;
            let got = delivered(&rel, 1448, ms(s * 1000), ms(s * 1000 + 1000));
            let want = kbit * 1e3 / 8.0;
            // One packet of granularity at each edge of the window.
            assert!(
                (got as f64 - want).abs() <= 1448.0,
                "second {s}: {got} B vs {want}"
            );
        }
        // A packet straddling the step at 2 s: sent partly at each rate.
        let mut r = RateLimiter::new(steps(&[(0.0, 8000.0), (2.0, 800.0)], 1 << 20));
        let t = Duration::from_secs(2) - Duration::from_micros(500); // 500 B at 1 MB/s
        assert_eq!(
            r.offer(t, 1500),
            Ok(Duration::from_secs(2) + ms(10)) // 1000 B at 100 kB/s
        );
    }

    #[test]
    fn step_down_drains_the_queue_at_the_new_rate_and_retry_at_is_exact() {
        // 8000 kbit/s (1 MB/s) for 1 s, then 800 (100 kB/s); queue 10 000 B.
        let mut r = RateLimiter::new(steps(&[(0.0, 8000.0), (1.0, 800.0)], 10_000));
        let t = ms(995); // 5 ms before the step: 5000 B leave at 1 MB/s, the rest at 100 kB/s
        for _ in 0..10 {
            r.offer(t, 1000).unwrap();
        }
        assert_eq!(r.backlog_bytes(t), 10_000);
        assert_eq!(r.free_at(), Duration::from_secs(1) + ms(50));
        let full = r.offer(t, 1000).unwrap_err();
        // Room for 1000 B once 1000 B have left: at 1 MB/s, 1 ms later.
        assert_eq!(full.retry_at, ms(996));
        assert!(
            r.offer(full.retry_at - Duration::from_micros(10), 1000)
                .is_err()
        );
        assert_eq!(
            r.offer(full.retry_at, 1000),
            Ok(Duration::from_secs(1) + ms(60))
        );
        // After the step the same room takes 10 ms to free up.
        let after = Duration::from_secs(1);
        assert_eq!(r.backlog_bytes(after), 6000);
        for _ in 0..4 {
            r.offer(after, 1000).unwrap();
        }
        let full = r.offer(after, 1000).unwrap_err();
        assert_eq!(full.retry_at, after + ms(10));
        assert!(r.offer(full.retry_at, 1000).is_ok());
        // A packet larger than the queue waits for an empty queue.
        let full = r.offer(after, 20_000).unwrap_err();
        assert_eq!(full.retry_at, r.free_at());
    }

    #[test]
    fn retry_at_is_the_earliest_time_the_packet_fits() {
        // Seeded random steps, sizes and arrivals: whenever a packet does not fit, it
        // fits at retry_at and not 1 ms before (all rates ≥ 1 Mbit/s: 125 B a ms).
        let mut seed = 0x5eed_u64;
        let mut rand = move |n: u64| {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (seed >> 33) % n
        };
        let spec: Vec<(f64, f64)> = (0..20)
            .map(|i| (i as f64 * 0.25, 1000.0 + rand(9000) as f64))
            .collect();
        let mut r = RateLimiter::new(steps(&spec, 30_000));
        let mut now = Duration::ZERO;
        let mut fulls = 0;
        for _ in 0..20_000 {
            now += Duration::from_micros(rand(400));
            let size = 1 + rand(3000);
            if let Err(full) = r.offer(now, size) {
                fulls += 1;
                assert!(full.retry_at > now);
                let before = full.retry_at.saturating_sub(ms(1)).max(now);
                if before > now {
                    assert!(r.backlog_bytes(before) + size > 30_000);
                }
                let b = r.backlog_bytes(full.retry_at);
                assert!(b == 0 || b + size <= 30_000, "{b} + {size}");
            }
        }
        assert!(
            fulls > 1000,
            "{fulls}: the test is not exercising a full queue"
        );
    }

    #[test]
    fn trace_bytes_span_opportunities_and_unused_bytes_are_lost() {
        // Opportunities at 1, 2, 2, 5 ms; period 5 ms (lap 2: 6, 7, 7, 10 ms).
        let mut r = RateLimiter::new(trace("1\n2\n2\n5\n", 1 << 20));
        // 1000 B at 0: opportunity 1 ms; its other 500 B go to the next packet.
        assert_eq!(r.offer(ms(0), 1000), Ok(ms(1)));
        assert_eq!(r.offer(ms(0), 1000), Ok(ms(2)));
        // 3000 more: 1000 left at 2 ms, 1500 in the second 2-ms one, 500 at 5 ms.
        assert_eq!(r.offer(ms(0), 3000), Ok(ms(5)));
        assert_eq!(r.backlog_bytes(ms(0)), 5000);
        assert_eq!(r.backlog_bytes(ms(2)), 500);
        assert_eq!(r.backlog_bytes(ms(5)), 0);
        // At 5 ms exactly a packet still uses the 1000 B left in that opportunity...
        assert_eq!(r.offer(ms(5), 500), Ok(ms(5)));
        // ...but from 5.5 ms on they are lost: the next packet starts at 6 ms.
        assert_eq!(r.offer(Duration::from_micros(5500), 1500), Ok(ms(6)));
        // A packet bigger than an opportunity spans several: 4000 B from 7 ms.
        assert_eq!(r.offer(Duration::from_micros(6500), 4000), Ok(ms(10)));
    }

    #[test]
    fn trace_queue_full_and_retry_at_follow_the_opportunities() {
        // One opportunity every 10 ms (1.2 Mbit/s); queue of 3000 B.
        let mut r = RateLimiter::new(trace("10\n", 3000));
        assert_eq!(r.offer(ms(0), 1500), Ok(ms(10)));
        assert_eq!(r.offer(ms(0), 1500), Ok(ms(20)));
        let full = r.offer(ms(0), 1500).unwrap_err();
        assert_eq!(full.retry_at, ms(10));
        assert!(r.offer(ms(9), 1500).is_err());
        assert_eq!(r.offer(full.retry_at, 1500), Ok(ms(30)));
        // Half-used opportunity: 1000 B fit once the backlog is ≤ 2000 B.
        let mut r = RateLimiter::new(trace("10\n", 3000));
        r.offer(ms(0), 2500).unwrap(); // 10 ms full, 1000 B of 20 ms
        let full = r.offer(ms(0), 1000).unwrap_err();
        assert_eq!(full.retry_at, ms(10));
        assert_eq!(r.offer(ms(10), 1000), Ok(ms(30))); // 500 B at 20 ms, 500 at 30
        let full = r.offer(ms(10), 1500).unwrap_err();
        assert_eq!(full.retry_at, ms(20));
        // Seeded random packets: at retry_at it fits, 1 ns before it does not.
        let mut r = RateLimiter::new(trace("1\n1\n3\n4\n4\n4\n9\n", 10_000));
        let mut now = Duration::ZERO;
        let mut x = 17u64;
        let mut fulls = 0;
        for _ in 0..10_000 {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            now += Duration::from_micros((x >> 40) % 700);
            let size = 1 + (x >> 20) % 4000;
            if let Err(full) = r.offer(now, size) {
                fulls += 1;
                let b = r.backlog_bytes(full.retry_at);
                assert!(b == 0 || b + size <= 10_000, "{b} + {size}");
                let just_before = full.retry_at - Duration::from_nanos(1);
                if just_before >= now {
                    let b = r.backlog_bytes(just_before);
                    assert!(
                        b > 0 && b + size > 10_000,
                        "{b} + {size} at {just_before:?}"
                    );
                }
            }
        }
        assert!(fulls > 500, "{fulls}");
    }

    #[test]
    fn saturated_trace_delivers_exactly_its_opportunities() {
        // A varying trace: 20 opportunities in each lap's first 100 ms (at 0 = the
        // previous lap's 200, 5, …, 95), 5 in the next 100 (100, 120, …, 180).
        let mut text = String::new();
        for i in 1..=20 {
            text += &format!("{}\n", i * 5);
        }
        for i in 0..5 {
            text += &format!("{}\n", 100 + (i + 1) * 20);
        }
        let mut r = RateLimiter::new(trace(&text, 64 * 1024));
        let rel = saturate(&mut r, 1448, Duration::from_secs(2));
        // Ten laps of 200 ms: per 100-ms window, 20 × 1500 B then 5 × 1500 B.
        for lap in 1..9u64 {
            let a = ms(lap * 200);
            let fast = delivered(&rel, 1448, a, a + ms(100));
            let slow = delivered(&rel, 1448, a + ms(100), a + ms(200));
            assert!((fast as i64 - 30_000).abs() <= 1448, "lap {lap}: {fast}");
            assert!((slow as i64 - 7_500).abs() <= 1448, "lap {lap}: {slow}");
        }
        assert_eq!(
            Capacity::Trace(Arc::new(DeliveryTrace::parse(&text, "t").unwrap()))
                .bits_per_s_at(Duration::ZERO),
            // [0, 1 s): 5 laps of 25 opportunities, less the one at 1 s
            (124 * 1500 * 8) as f64
        );
    }

    #[test]
    fn busy_until_holds_new_bytes_behind_earlier_ones() {
        let mut r = RateLimiter::new(RateSpec::constant(8e6, 10_000)).busy_until(ms(50));
        assert_eq!(r.offer(ms(0), 1000), Ok(ms(51)));
        let mut r = RateLimiter::new(trace("10\n", 10_000)).busy_until(ms(25));
        assert_eq!(r.offer(ms(0), 1000), Ok(ms(30)));
        assert_eq!(r.free_at(), ms(30));
    }
}
