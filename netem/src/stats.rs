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

    /// A packet was sent `late` after its scheduled release.
    pub fn sent(&mut self, bytes: usize, late: Duration, duplicate: bool) {
        self.packets_out += 1;
        self.bytes_out += bytes as u64;
        self.duplicates += u64::from(duplicate);
        let _ = self.lateness.record(us(late));
    }

    /// Snapshot for reporting.
    pub fn snapshot(&self, profile: String) -> DirectionSnapshot {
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
            applied_delay: percentiles(&self.applied),
            send_lateness: percentiles(&self.lateness),
        }
    }
}
