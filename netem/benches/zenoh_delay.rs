//! How closely Zenoh's one-way delays through the relay match the profile: the
//! relay's precision, with the host's scheduling in it.
//!
//! `cargo bench -p netem --bench zenoh_delay`
//!
//! For each link (TCP rtt-400, UDP radio, QUIC rtt-200), 2000 ping-pongs as in
//! `tests/zenoh.rs`; a row per direction with the measured mean, median, p90 and p99
//! against the profile's schedule for the same packets, over all trips and over the
//! trips no stall of the host touched. The target: mean within 2 % and p99 within
//! 5 ms of the profile's. Exits with 1 when a row on the untouched trips misses it;
//! too few untouched trips (a host whose CPUs are often away) say nothing of the
//! relay and are reported as such.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: failed setup should panic"
)]

#[path = "../tests/common/mod.rs"]
mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::pingpong::{
    EVERY, PINGS, Round, Trips, bench_scheme, mean, median, ms, p99, ping_pong, quantile, serial,
    trips,
};
use netem::Proto;

fn main() {
    let links = [
        ("tcp rtt-400", Proto::Tcp, None, "preset = \"rtt-400\""),
        ("udp radio", Proto::Udp, None, "preset = \"radio\""),
        ("quic rtt-200", Proto::Udp, Some(()), "preset = \"rtt-200\""),
    ];
    println!(
        "| link | direction | trips | judged | mean ms (profile) | median | p90 | p99 ms (profile) | target |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut missed = false;
    for (name, proto, quic, p) in links {
        serial(async {
            let b = bench_scheme(proto, quic, p, p, false).await;
            let watch = HostWatch::start(b.base);
            let rounds = ping_pong(&b, PINGS, EVERY, |_| {}).await;
            let stalls = watch.stop();
            let (fwd, rev) = trips(&b, &rounds, p);
            let untouched = on_time(&rounds, (&fwd, &rev), &stalls);
            let n = untouched.iter().filter(|u| **u).count();
            for (direction, t) in [("forward", &fwd), ("reverse", &rev)] {
                println!("{}", row(name, direction, "all", t, None));
                let judged = Trips {
                    measured: kept(&t.measured, &untouched),
                    scheduled: kept(&t.scheduled, &untouched),
                };
                let verdict = if n < JUDGED_AT_LEAST {
                    "not judged: the host stalled under too many trips".to_string()
                } else {
                    match meets_target(&judged) {
                        Ok(()) => "met".to_string(),
                        Err(e) => {
                            missed = true;
                            format!("missed: {e}")
                        }
                    }
                };
                println!(
                    "{}",
                    row(name, direction, "untouched", &judged, Some(&verdict))
                );
            }
            eprintln!(
                "{name}: {}, under {} of {} rounds; relay send lateness forward {:?}",
                stall_summary(&stalls),
                rounds.len() - n,
                rounds.len(),
                b.relay.handle().stats().links[0].forward.send_lateness
            );
        });
    }
    if missed {
        std::process::exit(1);
    }
}

fn row(name: &str, direction: &str, set: &str, t: &Trips, verdict: Option<&str>) -> String {
    if t.measured.is_empty() {
        return format!(
            "| {name} | {direction} | {set} | 0 | | | | | {} |",
            verdict.unwrap_or("")
        );
    }
    format!(
        "| {name} | {direction} | {set} | {} | {:.2} ({:.2}) | {:.2} ({:.2}) | {:.2} ({:.2}) | {:.2} ({:.2}) | {} |",
        t.measured.len(),
        mean(&t.measured),
        mean(&t.scheduled),
        median(&t.measured),
        median(&t.scheduled),
        quantile(&t.measured, 0.9),
        quantile(&t.scheduled, 0.9),
        p99(&t.measured),
        p99(&t.scheduled),
        verdict.unwrap_or("")
    )
}

/// The target: mean within 2 % and p99 within 5 ms of the profile's.
fn meets_target(t: &Trips) -> Result<(), String> {
    let (mm, me) = (mean(&t.measured), mean(&t.scheduled));
    let (pm, pe) = (p99(&t.measured), p99(&t.scheduled));
    if (mm - me).abs() > 0.02 * me {
        return Err(format!("mean {mm:.3} ms vs profile {me:.3}"));
    }
    if (pm - pe).abs() > 5.0 {
        return Err(format!("p99 {pm:.3} ms vs profile {pe:.3}"));
    }
    Ok(())
}

/// Fewer untouched rounds than this say little of the relay (a p99 rests on five).
const JUDGED_AT_LEAST: usize = 500;

/// A wake-up this late is a stall of the host.
const STALL: Duration = Duration::from_millis(2);

/// Watches the host while a measurement runs: a thread scheduled like the endpoints
/// and the relay sleeps 1 ms at a time and notes each wake-up more than [`STALL`]
/// late. Shared VMs now and then stall threads for milliseconds to tens of ms, the
/// real-time relay's included; a ping in flight then is late through no fault of the
/// relay's.
struct HostWatch {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Vec<(Duration, Duration)>>,
}

impl HostWatch {
    fn start(base: Instant) -> Self {
        let stop: Arc<AtomicBool> = Arc::default();
        let s2 = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut stalls = Vec::new();
            while !s2.load(Ordering::Relaxed) {
                let t0 = base.elapsed();
                std::thread::sleep(Duration::from_millis(1));
                let t1 = base.elapsed();
                if t1 - t0 > Duration::from_millis(1) + STALL {
                    stalls.push((t0, t1));
                }
            }
            stalls
        });
        Self { stop, thread }
    }

    /// The stalls seen, as (last on-time moment, wake-up) since the bench's base.
    fn stop(self) -> Vec<(Duration, Duration)> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

/// Which rounds no stall touched. A stall matters to a trip when it overlaps its
/// sending (the stamp is taken, the packet not yet sent) or the span from its
/// scheduled arrival to its real one (the relay released it, or the receiver read
/// it, late).
fn on_time(
    rounds: &[Round],
    (fwd, rev): (&Trips, &Trips),
    stalls: &[(Duration, Duration)],
) -> Vec<bool> {
    let margin = Duration::from_millis(1);
    let trip_ok = |sent: Duration, recv: Duration, scheduled_ms: f64| {
        let due = sent + Duration::from_secs_f64(scheduled_ms / 1e3);
        !touched(stalls, sent.saturating_sub(margin), sent + margin)
            && !touched(stalls, due.saturating_sub(margin), recv.max(due))
    };
    rounds
        .iter()
        .zip(fwd.scheduled.iter().zip(&rev.scheduled))
        .map(|(r, (f, v))| {
            trip_ok(r.ping_sent, r.ping_recv, *f) && trip_ok(r.pong_sent, r.pong_recv, *v)
        })
        .collect()
}

/// Whether a stall overlaps the span from `a` to `b`.
fn touched(stalls: &[(Duration, Duration)], a: Duration, b: Duration) -> bool {
    stalls.iter().any(|(s, e)| *s < b && *e > a)
}

fn stall_summary(stalls: &[(Duration, Duration)]) -> String {
    let longest = stalls.iter().map(|(s, e)| ms(*e - *s)).fold(0.0, f64::max);
    format!(
        "the host stalled {} times (longest {longest:.1} ms)",
        stalls.len()
    )
}

fn kept(v: &[f64], keep: &[bool]) -> Vec<f64> {
    v.iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(x, _)| *x)
        .collect()
}
