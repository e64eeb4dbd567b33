//! Rate limiter with a bounded queue (sans-IO).
//!
//! A packet of `n` bytes occupies the emulated link for `8 n / rate` seconds after the
//! previous one left. The queue holds what is waiting to be transmitted; when the
//! backlog plus the new packet would exceed `queue_bytes`, the packet does not fit:
//! UDP drops it (tail drop), TCP stops reading until [`Full::retry_at`].

use std::time::Duration;

/// A link rate and the size of the queue in front of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateSpec {
    /// Bits per second, > 0.
    pub bits_per_s: f64,
    /// Queue size in bytes.
    pub queue_bytes: u64,
}

/// The packet does not fit in the queue now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Full {
    /// Earliest time at which a packet of the same size fits.
    pub retry_at: Duration,
}

/// Running limiter state.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    spec: RateSpec,
    free_at: Duration,
}

impl RateLimiter {
    /// An idle link.
    pub fn new(spec: RateSpec) -> Self {
        Self {
            spec,
            free_at: Duration::ZERO,
        }
    }

    fn tx_time(&self, bytes: u64) -> Duration {
        Duration::from_secs_f64(bytes as f64 * 8.0 / self.spec.bits_per_s)
    }

    /// Bytes queued (not yet transmitted) at `now`.
    pub fn backlog_bytes(&self, now: Duration) -> u64 {
        let wait = self.free_at.saturating_sub(now).as_secs_f64();
        (wait * self.spec.bits_per_s / 8.0).round() as u64
    }

    /// Offer a packet arriving at `now`; on success returns when its last bit has left.
    pub fn offer(&mut self, now: Duration, bytes: u64) -> Result<Duration, Full> {
        let backlog = self.backlog_bytes(now);
        if backlog > 0 && backlog + bytes > self.spec.queue_bytes {
            let room_needed = (backlog + bytes - self.spec.queue_bytes).min(backlog);
            let retry_at = now + self.tx_time(room_needed);
            return Err(Full { retry_at });
        }
        let start = self.free_at.max(now);
        self.free_at = start + self.tx_time(bytes);
        Ok(self.free_at)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paces_packets_at_the_rate() {
        // 8 Mbit/s: 1000 bytes take 1 ms.
        let mut r = RateLimiter::new(RateSpec {
            bits_per_s: 8e6,
            queue_bytes: 10_000,
        });
        let t0 = Duration::from_secs(1);
        assert_eq!(r.offer(t0, 1000), Ok(t0 + Duration::from_millis(1)));
        assert_eq!(r.offer(t0, 1000), Ok(t0 + Duration::from_millis(2)));
        // After the link drained, a packet starts at its arrival.
        let later = t0 + Duration::from_secs(1);
        assert_eq!(r.offer(later, 500), Ok(later + Duration::from_micros(500)));
    }

    #[test]
    fn tail_drops_when_queue_full_and_recovers() {
        let mut r = RateLimiter::new(RateSpec {
            bits_per_s: 8e6,
            queue_bytes: 3000,
        });
        let t0 = Duration::ZERO;
        for _ in 0..3 {
            assert!(r.offer(t0, 1000).is_ok());
        }
        let full = r.offer(t0, 1000).unwrap_err();
        assert_eq!(full.retry_at, Duration::from_millis(1));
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
}
