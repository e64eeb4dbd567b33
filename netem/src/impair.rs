//! The per-direction impairment engine (sans-IO): one call per packet or chunk.

use std::time::Duration;

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::delay::DelayProcess;
use crate::loss::LossModel;
use crate::outage::Outage;
use crate::profile::Profile;
use crate::rate::RateLimiter;

/// Whether the direction carries a byte stream (TCP) or datagrams (UDP).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// Bytes must all arrive, in order: no loss, no duplication, back-pressure.
    Stream,
    /// Datagrams may be lost, duplicated, tail-dropped and (if asked) reordered.
    Datagram,
}

/// Why a datagram was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// Loss model (or trace loss).
    Loss,
    /// Rate-limit queue full (tail drop).
    Queue,
    /// Outage.
    Outage,
    /// Relay memory cap (`limit_bytes`) reached.
    Overflow,
}

impl DropReason {
    /// Name used in logs and stats.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Loss => "loss",
            Self::Queue => "queue",
            Self::Outage => "outage",
            Self::Overflow => "overflow",
        }
    }
}

/// The decision for one packet or chunk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Deliver at `release` (link time); `duplicate` asks for a second copy.
    Deliver {
        /// Release time since the link epoch.
        release: Duration,
        /// Send a duplicate too.
        duplicate: bool,
    },
    /// Drop (datagrams only).
    Drop(DropReason),
    /// Stream only: the queue is full, do not read more until `until`.
    Wait {
        /// Retry time since the link epoch.
        until: Duration,
    },
}

/// State of one direction.
#[derive(Debug)]
pub struct Impairment {
    profile: Profile,
    transport: Transport,
    installed_at: Duration,
    delay: DelayProcess,
    loss: LossModel,
    rate: Option<RateLimiter>,
    rng: StdRng,
    live_outages: Vec<Outage>,
    prev_release: Duration,
}

impl Impairment {
    /// A direction whose profile starts at `now` (link time).
    pub fn new(profile: Profile, transport: Transport, seed: u64, now: Duration) -> Self {
        let seed = profile.seed.unwrap_or(seed);
        Self {
            delay: DelayProcess::new(&profile.delay, seed),
            loss: LossModel::new(profile.loss),
            rate: profile.rate.map(RateLimiter::new),
            rng: StdRng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)),
            profile,
            transport,
            installed_at: now,
            live_outages: Vec::new(),
            prev_release: Duration::ZERO,
        }
    }

    /// Replace the profile at `now`: the next packet uses it. Order is still kept
    /// (a stream never releases before what was already scheduled).
    pub fn replace(&mut self, profile: Profile, seed: u64, now: Duration) {
        let prev = self.prev_release;
        *self = Self::new(profile, self.transport, seed, now);
        self.prev_release = prev;
    }

    /// The current profile.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// Silence the link from `now` for `duration`.
    pub fn outage_now(&mut self, now: Duration, duration: Duration) {
        self.live_outages.retain(|o| o.at + o.duration > now);
        self.live_outages.push(Outage { at: now, duration });
    }

    /// End of the outage covering `t` (link time), if any.
    fn outage_end(&self, t: Duration) -> Option<Duration> {
        let mut end: Option<Duration> = None;
        let mut probe = t;
        for _ in 0..64 {
            let local = probe.checked_sub(self.installed_at);
            let scheduled = local
                .and_then(|l| self.profile.outages.end_of_outage_at(l))
                .map(|e| e + self.installed_at);
            let live = self
                .live_outages
                .iter()
                .filter(|o| probe >= o.at && probe < o.at + o.duration)
                .map(|o| o.at + o.duration)
                .max();
            match scheduled.max(live) {
                Some(e) if e > probe => {
                    end = Some(e);
                    probe = e;
                }
                _ => break,
            }
        }
        end
    }

    /// Decide the fate of a packet/chunk of `bytes` arriving at `now` (link time).
    /// Returns the verdict and the delay the process drew (for logs).
    pub fn on_packet(&mut self, now: Duration, bytes: usize) -> Verdict {
        let datagram = self.transport == Transport::Datagram;
        if datagram && self.outage_end(now).is_some() {
            return Verdict::Drop(DropReason::Outage);
        }
        let tx_done = match &mut self.rate {
            None => now,
            Some(r) => match r.offer(now, bytes as u64) {
                Ok(done) => done,
                Err(full) if datagram => {
                    let _ = full;
                    return Verdict::Drop(DropReason::Queue);
                }
                Err(full) => {
                    return Verdict::Wait {
                        until: full.retry_at,
                    };
                }
            },
        };
        let local = now.saturating_sub(self.installed_at);
        let sample = self.delay.sample(local);
        if datagram {
            let lost = self.loss.lose(&mut self.rng)
                || (sample.loss > 0.0 && self.rng.random_bool(sample.loss));
            if lost {
                return Verdict::Drop(DropReason::Loss);
            }
        }
        let mut release = tx_done + sample.delay;
        if !(datagram && self.profile.reorder) {
            release = release.max(self.prev_release);
        }
        if let Some(end) = self.outage_end(release) {
            if datagram {
                return Verdict::Drop(DropReason::Outage);
            }
            release = end;
        }
        self.prev_release = self.prev_release.max(release);
        let duplicate = datagram
            && self.profile.duplicate > 0.0
            && self.rng.random_bool(self.profile.duplicate);
        Verdict::Deliver { release, duplicate }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::delay::DelaySpec;
    use crate::outage::OutageSchedule;
    use crate::profile::RawProfile;

    fn profile(text: &str) -> Profile {
        RawProfile::parse(text).unwrap().validate("").unwrap()
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn release(v: Verdict) -> Duration {
        match v {
            Verdict::Deliver { release, .. } => release,
            other => panic!("not delivered: {other:?}"),
        }
    }

    #[test]
    fn stream_keeps_order_under_jitter() {
        let p = profile("delay = { kind = \"uniform\", min_ms = 0, max_ms = 100 }");
        let mut imp = Impairment::new(p, Transport::Stream, 1, Duration::ZERO);
        let mut last = Duration::ZERO;
        let mut held = 0;
        for i in 0..10_000u64 {
            let now = Duration::from_micros(i * 500);
            let r = release(imp.on_packet(now, 100));
            assert!(r >= last && r >= now);
            if r == last {
                held += 1; // its own delay was shorter: it waited behind an earlier chunk
            }
            last = r;
        }
        assert!(
            held > 0,
            "jitter never forced a hold; test is not exercising order"
        );
    }

    #[test]
    fn datagrams_reorder_only_when_asked() {
        let count_inversions = |reorder: bool| {
            let p = profile(&format!(
                "delay = {{ kind = \"uniform\", min_ms = 0, max_ms = 100 }}\nreorder = {reorder}"
            ));
            let mut imp = Impairment::new(p, Transport::Datagram, 2, Duration::ZERO);
            let rel: Vec<Duration> = (0..5000u64)
                .map(|i| release(imp.on_packet(ms(i), 100)))
                .collect();
            rel.windows(2).filter(|w| w[1] < w[0]).count()
        };
        assert_eq!(count_inversions(false), 0);
        assert!(count_inversions(true) > 1000);
    }

    #[test]
    fn outage_drops_datagrams_and_holds_streams() {
        let text = "delay = { kind = \"constant\", ms = 10 }\noutages = [{ at_s = 1.0, duration_s = 2.0 }]";
        let mut udp = Impairment::new(profile(text), Transport::Datagram, 3, Duration::ZERO);
        let mut tcp = Impairment::new(profile(text), Transport::Stream, 3, Duration::ZERO);
        assert_eq!(release(udp.on_packet(ms(500), 10)), ms(510));
        assert_eq!(
            udp.on_packet(ms(995), 10),
            Verdict::Drop(DropReason::Outage)
        ); // released inside
        assert_eq!(
            udp.on_packet(ms(1500), 10),
            Verdict::Drop(DropReason::Outage)
        );
        assert_eq!(release(udp.on_packet(ms(3000), 10)), ms(3010));
        assert_eq!(release(tcp.on_packet(ms(1500), 10)), ms(3000));
        assert_eq!(release(tcp.on_packet(ms(2999), 10)), ms(3009));
    }

    #[test]
    fn live_outage_and_profile_replacement_take_effect_immediately() {
        let mut imp = Impairment::new(
            profile("delay = { kind = \"constant\", ms = 300 }"),
            Transport::Datagram,
            4,
            Duration::ZERO,
        );
        assert_eq!(release(imp.on_packet(ms(0), 1)), ms(300));
        imp.replace(
            profile("delay = { kind = \"constant\", ms = 20 }"),
            4,
            ms(400),
        );
        assert_eq!(release(imp.on_packet(ms(400), 1)), ms(420));
        imp.outage_now(ms(500), ms(100));
        assert_eq!(imp.on_packet(ms(550), 1), Verdict::Drop(DropReason::Outage));
        assert_eq!(release(imp.on_packet(ms(600), 1)), ms(620));
        assert_eq!(imp.profile().delay, DelaySpec::Constant { delay: ms(20) });
        assert_eq!(imp.profile().outages, OutageSchedule::default());
    }

    #[test]
    fn rate_limit_tail_drops_datagrams_and_backpressures_streams() {
        let text = "rate_kbit = 8000\nqueue_bytes = 3000";
        let mut udp = Impairment::new(profile(text), Transport::Datagram, 5, Duration::ZERO);
        let verdicts: Vec<Verdict> = (0..5)
            .map(|_| udp.on_packet(Duration::ZERO, 1000))
            .collect();
        assert_eq!(release(verdicts[2]), ms(3));
        assert_eq!(verdicts[3], Verdict::Drop(DropReason::Queue));
        let mut tcp = Impairment::new(profile(text), Transport::Stream, 5, Duration::ZERO);
        for _ in 0..3 {
            tcp.on_packet(Duration::ZERO, 1000);
        }
        assert_eq!(
            tcp.on_packet(Duration::ZERO, 1000),
            Verdict::Wait { until: ms(1) }
        );
    }

    #[test]
    fn duplication_rate_matches() {
        let mut imp = Impairment::new(
            profile("duplicate = 0.1"),
            Transport::Datagram,
            6,
            Duration::ZERO,
        );
        let n = 100_000;
        let dups = (0..n)
            .filter(|i| {
                matches!(
                    imp.on_packet(Duration::from_micros(*i), 10),
                    Verdict::Deliver {
                        duplicate: true,
                        ..
                    }
                )
            })
            .count() as f64;
        assert!((dups / n as f64 - 0.1).abs() < 0.005, "{dups}");
        let mut tcp = Impairment::new(
            profile("duplicate = 1.0\nloss = { kind = \"bernoulli\", p = 1.0 }"),
            Transport::Stream,
            6,
            Duration::ZERO,
        );
        assert_eq!(
            tcp.on_packet(ms(1), 10),
            Verdict::Deliver {
                release: ms(1),
                duplicate: false
            }
        );
    }
}
