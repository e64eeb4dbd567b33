//! The per-direction impairment engine (sans-IO): one call per packet or chunk.

use std::time::Duration;

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::delay::DelayProcess;
use crate::loss::LossModel;
use crate::outage::Outage;
use crate::profile::Profile;
use crate::rate::{RateLimiter, RateSpec};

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
    /// Time 0 of the rate schedule (link time): the install, or the last rate change.
    rate_origin: Duration,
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
            rate: profile.rate.clone().map(RateLimiter::new),
            rate_origin: now,
            rng: StdRng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)),
            profile,
            transport,
            installed_at: now,
            live_outages: Vec::new(),
            prev_release: Duration::ZERO,
        }
    }

    /// Replace the profile at `now`: the next packet uses it. Order is still kept
    /// (a stream never releases before what was already scheduled), and a new rate
    /// limit serves new bytes only once those the old one admitted have left.
    pub fn replace(&mut self, profile: Profile, seed: u64, now: Duration) {
        let prev = self.prev_release;
        let busy = self.rate_busy_until();
        *self = Self::new(profile, self.transport, seed, now);
        self.prev_release = prev;
        self.hold_rate_until(busy);
    }

    /// Change only the capacity (and queue) at `now`; its times count from `now`.
    /// Bytes admitted before keep their release; new bytes queue behind them.
    pub fn set_rate(&mut self, rate: RateSpec, now: Duration) {
        let busy = self.rate_busy_until();
        self.profile.rate = Some(rate.clone());
        self.rate = Some(RateLimiter::new(rate));
        self.rate_origin = now;
        self.hold_rate_until(busy);
    }

    /// When the bytes admitted by the rate limit have all left (link time).
    fn rate_busy_until(&self) -> Option<Duration> {
        self.rate.as_ref().map(|r| self.rate_origin + r.free_at())
    }

    /// Start the rate limit busy until `busy` (link time), if that is later.
    fn hold_rate_until(&mut self, busy: Option<Duration>) {
        if let (Some(r), Some(busy)) = (self.rate.take(), busy) {
            let local = busy.saturating_sub(self.rate_origin);
            self.rate = Some(r.busy_until(local));
        }
    }

    /// The link capacity at `now` (link time), bits per second; `None` without a
    /// rate limit. For a trace, the capacity of the second from `now` on.
    pub fn capacity_bits_per_s(&self, now: Duration) -> Option<f64> {
        self.rate.as_ref().map(|r| {
            r.spec()
                .capacity
                .bits_per_s_at(now.saturating_sub(self.rate_origin))
        })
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
        let origin = self.rate_origin;
        let tx_done = match &mut self.rate {
            None => now,
            Some(r) => match r.offer(now.saturating_sub(origin), bytes as u64) {
                Ok(done) => origin + done,
                Err(_) if datagram => return Verdict::Drop(DropReason::Queue),
                Err(full) => {
                    return Verdict::Wait {
                        until: origin + full.retry_at,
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

    /// Releases of `size`-byte chunks offered from `from` whenever they fit, until `to`.
    fn saturate(imp: &mut Impairment, size: usize, from: Duration, to: Duration) -> Vec<Duration> {
        let mut now = from;
        let mut out = Vec::new();
        while now < to {
            match imp.on_packet(now, size) {
                Verdict::Deliver { release, .. } => out.push(release),
                Verdict::Wait { until } => {
                    assert!(until > now);
                    now = until;
                }
                Verdict::Drop(r) => panic!("stream dropped: {r:?}"),
            }
        }
        out
    }

    fn bytes_in(rel: &[Duration], size: usize, from: Duration, to: Duration) -> usize {
        rel.iter().filter(|r| **r >= from && **r < to).count() * size
    }

    #[test]
    fn rate_steps_count_from_the_install_and_set_rate_from_the_change() {
        // Installed at 10 s: 8000 kbit/s (1 MB/s) for 1 s, then 800 (100 kB/s).
        let p = profile(
            "rate_steps = [{ at_s = 0, kbit = 8000 }, { at_s = 1, kbit = 800 }]\nqueue_bytes = 10000\ndelay = { kind = \"constant\", ms = 50 }",
        );
        let t0 = Duration::from_secs(10);
        let mut imp = Impairment::new(p, Transport::Stream, 7, t0);
        let rel = saturate(&mut imp, 1000, t0, t0 + ms(3000));
        let d = ms(50); // the delay shifts the releases
        let first = bytes_in(&rel, 1000, t0 + d, t0 + d + ms(1000));
        assert!((first as i64 - 1_000_000).abs() <= 1000, "{first}");
        // The 10 kB queued at the step leave at the new rate: 100 kB in each second.
        for s in [1, 2] {
            let a = t0 + d + ms(s * 1000);
            let got = bytes_in(&rel, 1000, a, a + ms(1000));
            assert!((got as i64 - 100_000).abs() <= 1000, "second {s}: {got}");
        }
        assert_eq!(imp.capacity_bits_per_s(t0 + ms(999)), Some(8e6));
        assert_eq!(imp.capacity_bits_per_s(t0 + ms(1000)), Some(8e5));

        // At 13 s: steps from now, 4000 kbit/s then 8000 after 1 s. The delay stays.
        let now = t0 + ms(3000);
        let backlog_done = *rel.last().unwrap() - d;
        let steps = RawProfile::parse(
            "rate_steps = [{ at_s = 0, kbit = 4000 }, { at_s = 1, kbit = 8000 }]",
        )
        .unwrap()
        .validate("")
        .unwrap()
        .rate
        .unwrap();
        imp.set_rate(steps, now);
        assert_eq!(imp.profile().delay, DelaySpec::Constant { delay: d });
        let rel = saturate(&mut imp, 1000, now, now + ms(2000));
        // New bytes wait for the 10 kB queued under the old rate, then 500 kB/s.
        assert!(
            rel[0] >= backlog_done + d,
            "{:?} vs {backlog_done:?}",
            rel[0]
        );
        let first = bytes_in(&rel, 1000, now + d, now + d + ms(1000));
        // The first second at 500 kB/s, less the time the old queue took (~0.1 s).
        let want = (now + ms(1000) - backlog_done).as_secs_f64() * 500_000.0;
        assert!((first as f64 - want).abs() <= 1000.0, "{first} vs {want}");
        let second = bytes_in(&rel, 1000, now + d + ms(1000), now + d + ms(2000));
        assert!((second as i64 - 1_000_000).abs() <= 1000, "{second}");
        assert!(imp.profile().describe().contains("steps 4000@0s, 8000@1s"));
    }

    #[test]
    fn replacing_the_profile_keeps_bytes_admitted_under_the_old_rate_ahead() {
        let mut imp = Impairment::new(
            profile("rate_kbit = 800\nqueue_bytes = 10000"),
            Transport::Datagram,
            8,
            Duration::ZERO,
        );
        for _ in 0..10 {
            imp.on_packet(Duration::ZERO, 1000); // 100 ms of queue at 100 kB/s
        }
        imp.replace(profile("rate_kbit = 8000"), 8, ms(10));
        // The old queue drains until 100 ms; the new rate serves from then on.
        assert_eq!(release(imp.on_packet(ms(10), 1000)), ms(101));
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
