//! Per-direction counters and applied-delay histograms.

use std::time::Duration;

use hdrhistogram::Histogram;
use serde::Serialize;

use crate::impair::DropReason;

/// Highest value the histograms track (µs): one hour.
const MAX_US: u64 = 3_600_000_000;

/// Live counters of one direction (bounded memory: fixed-size histograms).
#[derive(Debug, Clone)]
pub struct DirectionStats {
    packets_in: u64,
    bytes_in: u64,
    packets_out: u64,
    bytes_out: u64,
    duplicates: u64,
    drops: [u64; 4],
    /// Bytes sent per 100 ms of link time, for the delivered rate.
    meter: RateMeter,
    /// Scheduled delay (release − arrival), µs.
    applied: Histogram<u64>,
    /// Lateness of the actual send behind the scheduled release, µs.
    lateness: Histogram<u64>,
}

/// Percentiles of a histogram in milliseconds.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Mean.
    pub mean_ms: f64,
    /// Median.
    pub p50_ms: f64,
    /// 95th percentile.
    pub p95_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Maximum.
    pub max_ms: f64,
}

/// Snapshot of one direction, as served by `GET /stats`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DirectionSnapshot {
    /// Current profile, in words.
    pub profile: String,
    /// Packets (UDP) or chunks (TCP) received.
    pub packets_in: u64,
    /// Bytes received.
    pub bytes_in: u64,
    /// Packets/chunks sent on.
    pub packets_out: u64,
    /// Bytes sent on.
    pub bytes_out: u64,
    /// Duplicates sent.
    pub duplicates: u64,
    /// Drops by loss model.
    pub drops_loss: u64,
    /// Tail drops at the rate-limit queue.
    pub drops_queue: u64,
    /// Drops in outages.
    pub drops_outage: u64,
    /// Drops at the relay memory cap.
    pub drops_overflow: u64,
    /// The link capacity now (kbit/s) when the direction is rate-limited; for a
    /// Mahimahi trace, the capacity of the coming second. `null` without a rate limit.
    pub capacity_kbit: Option<f64>,
    /// Bytes sent on in the last whole second (ten 100-ms bins before the current
    /// one), in kbit/s.
    pub delivered_kbit_1s: f64,
    /// Applied delay (scheduled release − arrival).
    pub applied_delay: Percentiles,
    /// How late the relay actually sent behind the scheduled release.
    pub send_lateness: Percentiles,
}

#[allow(
    clippy::expect_used,
    reason = "the bounds are constants that hdrhistogram accepts"
)]
fn new_hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, MAX_US, 3).expect("valid constant histogram bounds")
}

impl Default for DirectionStats {
    fn default() -> Self {
        Self {
            packets_in: 0,
            bytes_in: 0,
            packets_out: 0,
            bytes_out: 0,
            duplicates: 0,
            drops: [0; 4],
            meter: RateMeter::default(),
            applied: new_hist(),
            lateness: new_hist(),
        }
    }
}

fn us(d: Duration) -> u64 {
    (d.as_micros() as u64).clamp(1, MAX_US)
}

fn percentiles(h: &Histogram<u64>) -> Percentiles {
    let m = |v: f64| v / 1e3;
    Percentiles {
        count: h.len(),
        mean_ms: if h.is_empty() { 0.0 } else { m(h.mean()) },
        p50_ms: m(h.value_at_quantile(0.5) as f64),
        p95_ms: m(h.value_at_quantile(0.95) as f64),
        p99_ms: m(h.value_at_quantile(0.99) as f64),
        max_ms: m(h.max() as f64),
    }
}

impl DirectionStats {
    /// A packet arrived.
    pub fn arrived(&mut self, bytes: usize) {
        self.packets_in += 1;
        self.bytes_in += bytes as u64;
    }

    /// A packet was scheduled with this applied delay.
    pub fn scheduled(&mut self, applied: Duration) {
        let _ = self.applied.record(us(applied));
    }

    /// A packet was dropped.
    pub fn dropped(&mut self, reason: DropReason) {
        self.drops[reason as usize] += 1;
    }

    /// A packet was sent at `now` (link time), `late` after its scheduled release.
    pub fn sent(&mut self, now: Duration, bytes: usize, late: Duration, duplicate: bool) {
        self.packets_out += 1;
        self.bytes_out += bytes as u64;
        self.meter.add(now, bytes as u64);
        self.duplicates += u64::from(duplicate);
        let _ = self.lateness.record(us(late));
    }

    /// Snapshot for reporting at `now` (link time), with the direction's profile in
    /// words and its capacity now.
    pub fn snapshot(
        &self,
        profile: String,
        capacity_bits_per_s: Option<f64>,
        now: Duration,
    ) -> DirectionSnapshot {
        DirectionSnapshot {
            profile,
            packets_in: self.packets_in,
            bytes_in: self.bytes_in,
            packets_out: self.packets_out,
            bytes_out: self.bytes_out,
            duplicates: self.duplicates,
            drops_loss: self.drops[DropReason::Loss as usize],
            drops_queue: self.drops[DropReason::Queue as usize],
            drops_outage: self.drops[DropReason::Outage as usize],
            drops_overflow: self.drops[DropReason::Overflow as usize],
            capacity_kbit: capacity_bits_per_s.map(|b| b / 1e3),
            delivered_kbit_1s: self.meter.last_second(now) as f64 * 8.0 / 1e3,
            applied_delay: percentiles(&self.applied),
            send_lateness: percentiles(&self.lateness),
        }
    }
}

/// Width of a [`RateMeter`] bin.
const BIN: Duration = Duration::from_millis(100);
/// Bins in the window of [`RateMeter::last_second`].
const BINS: usize = 10;

/// Bytes per 100-ms bin of link time, over the last second and the current bin.
#[derive(Debug, Clone, Default)]
struct RateMeter {
    /// The bin (link time / 100 ms) each slot holds.
    bin_of: [u64; BINS + 1],
    bytes: [u64; BINS + 1],
}

impl RateMeter {
    fn bin(t: Duration) -> u64 {
        (t.as_nanos() / BIN.as_nanos()) as u64
    }

    fn add(&mut self, now: Duration, bytes: u64) {
        let b = Self::bin(now);
        let slot = (b % (BINS as u64 + 1)) as usize;
        if self.bin_of[slot] != b {
            self.bin_of[slot] = b;
            self.bytes[slot] = 0;
        }
        self.bytes[slot] += bytes;
    }

    /// Bytes in the [`BINS`] whole bins before the one `now` falls in.
    fn last_second(&self, now: Duration) -> u64 {
        let current = Self::bin(now);
        (1..=BINS as u64)
            .filter_map(|back| current.checked_sub(back))
            .map(|b| {
                let slot = (b % (BINS as u64 + 1)) as usize;
                if self.bin_of[slot] == b {
                    self.bytes[slot]
                } else {
                    0
                }
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meter_counts_the_last_whole_second() {
        let ms = Duration::from_millis;
        let mut m = RateMeter::default();
        for t in 0..2000 {
            m.add(ms(t), 10); // 10 kB/s
        }
        assert_eq!(m.last_second(ms(2000)), 10_000);
        assert_eq!(m.last_second(ms(2050)), 10_000);
        assert_eq!(m.last_second(ms(2500)), 5_000);
        assert_eq!(m.last_second(ms(3100)), 0);
        let mut s = DirectionStats::default();
        s.sent(ms(100), 1000, Duration::ZERO, false);
        let snap = s.snapshot("x".into(), Some(8e6), ms(300));
        assert_eq!(
            (snap.capacity_kbit, snap.delivered_kbit_1s),
            (Some(8000.0), 8.0)
        );
    }
}
