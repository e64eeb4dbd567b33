//! Zenoh ping-pong through the relay (the "Done when" items).
//!
//! The vehicle session (peer) listens on 127.0.0.1:A; the relay listens on B and
//! forwards to A; the station session (client) connects to B only; multicast scouting
//! is off, so all traffic crosses the relay. Both sessions live in this process and
//! share one monotonic clock, so one-way delays are measured directly. Tests are
//! serialised and each is bounded by a timeout.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: failed setup should panic"
)]

mod common;

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{free_tcp_port, free_udp_port, link};
use netem::delay::DelayProcess;
use netem::{Proto, Relay, RelayConfig};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

static SERIAL: Mutex<()> = Mutex::new(());

/// Run one Zenoh test alone (tests in this binary are serialised), on its own
/// multi-thread runtime, bounded by 90 s (three tries of a delay test and the
/// pauses between them fit).
fn serial<F: Future<Output = ()>>(f: F) {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The endpoints run as the relay does: real-time where permitted. Threads inherit
    // the policy, so the runtime's workers and Zenoh's own threads do too, and the
    // host's time-sharing wake-ups are not charged to the relay (as `chrt -f` would).
    let priority = netem::Priority::Auto.resolve().unwrap();
    if let Some(why) = &priority.fallback {
        eprintln!("endpoints and relay time-shared: {why}");
    }
    priority.scheduling.apply();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        tokio::time::timeout(Duration::from_secs(90), f)
            .await
            .expect("test timed out")
    });
}
const PING: &str = "netem/test/ping";
/// Pings per delay test, one every [`EVERY`]: 10 s, so that one stall of the host
/// (tens of ms, seen now and then on a shared VM) cannot move the p99 on its own.
const PINGS: u64 = 2000;
const EVERY: Duration = Duration::from_millis(5);
const PONG: &str = "netem/test/pong";

fn config(mode: &str, listen: &[String], connect: &[String]) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    let j = |v: &[String]| serde_json::to_string(v).unwrap();
    c.insert_json5("mode", &format!("{mode:?}")).unwrap();
    c.insert_json5("listen/endpoints", &j(listen)).unwrap();
    c.insert_json5("connect/endpoints", &j(connect)).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("scouting/gossip/enabled", "false").unwrap();
    c
}

/// One ping-pong: times since `base`.
#[derive(Debug, Clone, Copy)]
struct Round {
    seq: u64,
    ping_sent: Duration,
    ping_recv: Duration,
    pong_sent: Duration,
    pong_recv: Duration,
}

impl Round {
    fn forward(&self) -> Duration {
        self.ping_recv - self.ping_sent
    }
    fn reverse(&self) -> Duration {
        self.pong_recv - self.pong_sent
    }
}

struct Bench {
    relay: Relay,
    station: zenoh::Session,
    vehicle: zenoh::Session,
    base: Instant,
}

fn enc(v: &[u64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
fn dec(b: &[u8]) -> Vec<u64> {
    b.chunks(8)
        .map(|c| u64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}
fn nanos(base: Instant) -> u64 {
    base.elapsed().as_nanos() as u64
}

async fn bench(proto: Proto, forward: &str, reverse: &str, control: bool) -> Bench {
    bench_scheme(proto, None, forward, reverse, control).await
}

fn certs(name: &str) -> String {
    format!("{}/tests/certs/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// `quic` runs over the UDP relay; other schemes follow the link protocol.
async fn bench_scheme(
    proto: Proto,
    quic: Option<()>,
    forward: &str,
    reverse: &str,
    control: bool,
) -> Bench {
    let (scheme, port) = match (proto, quic) {
        (Proto::Tcp, _) => ("tcp", free_tcp_port()),
        (Proto::Udp, None) => ("udp", free_udp_port()),
        (Proto::Udp, Some(())) => ("quic", free_udp_port()),
    };
    let vehicle_addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let relay = Relay::start(RelayConfig {
        links: vec![link("z", proto, vehicle_addr, forward, reverse)],
        control: control.then(|| "127.0.0.1:0".parse().unwrap()),
        log: std::env::var_os("NETEM_TEST_LOG").map(Into::into),
        ..Default::default()
    })
    .unwrap();
    let relay_addr = relay.listen_addr("z").unwrap();
    let mut vc = config("peer", &[format!("{scheme}/{vehicle_addr}")], &[]);
    let mut sc = config("client", &[], &[format!("{scheme}/{relay_addr}")]);
    if scheme == "quic" {
        let q = |p: &str| format!("{:?}", certs(p));
        vc.insert_json5("transport/link/tls/listen_private_key", &q("server.key"))
            .unwrap();
        vc.insert_json5("transport/link/tls/listen_certificate", &q("server.pem"))
            .unwrap();
        sc.insert_json5("transport/link/tls/root_ca_certificate", &q("ca.pem"))
            .unwrap();
    }
    let vehicle = zenoh::open(vc).await.unwrap();
    let station = zenoh::open(sc).await.unwrap();
    Bench {
        relay,
        station,
        vehicle,
        base: Instant::now(),
    }
}

/// Runs `n` pings every `every`; `during(i)` is called before ping `i`.
async fn ping_pong(b: &Bench, n: u64, every: Duration, mut during: impl FnMut(u64)) -> Vec<Round> {
    let base = b.base;
    // Vehicle: answer each ping with a pong carrying the vehicle-side stamps.
    let sub = b.vehicle.declare_subscriber(PING).await.unwrap();
    let vpub = b
        .vehicle
        .declare_publisher(PONG)
        .express(true)
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
    let responder = tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            let recv = nanos(base);
            let v = dec(&s.payload().to_bytes());
            vpub.put(enc(&[v[0], v[1], recv, nanos(base)]))
                .await
                .unwrap();
        }
    });
    let rounds: Arc<Mutex<Vec<Round>>> = Arc::default();
    let r2 = rounds.clone();
    let pongs = b
        .station
        .declare_subscriber(PONG)
        .callback(move |s| {
            let recv = nanos(base);
            let v = dec(&s.payload().to_bytes());
            let d = Duration::from_nanos;
            r2.lock().unwrap().push(Round {
                seq: v[0],
                ping_sent: d(v[1]),
                ping_recv: d(v[2]),
                pong_sent: d(v[3]),
                pong_recv: d(recv),
            });
        })
        .await
        .unwrap();
    let spub = b
        .station
        .declare_publisher(PING)
        .express(true)
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
    // Warm up until declarations crossed the relay (a pong came back).
    let mut warm = 0u64;
    while rounds.lock().unwrap().is_empty() {
        spub.put(enc(&[u64::MAX - warm, nanos(base)]))
            .await
            .unwrap();
        warm += 1;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_millis(1500)).await;
    rounds.lock().unwrap().clear();
    let mut tick = tokio::time::interval(every);
    for i in 0..n {
        tick.tick().await;
        during(i);
        spub.put(enc(&[i, nanos(base)])).await.unwrap();
    }
    // Drain: wait until every ping answered or 5 s of silence.
    let mut last = 0;
    for _ in 0..50 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let k = rounds.lock().unwrap().iter().filter(|r| r.seq < n).count();
        if k as u64 == n
            || (k == last
                && k > 0
                && rounds
                    .lock()
                    .unwrap()
                    .last()
                    .is_some_and(|r| base.elapsed() > r.pong_recv + Duration::from_secs(3)))
        {
            break;
        }
        last = k;
    }
    responder.abort();
    pongs.undeclare().wait().unwrap();
    let mut v: Vec<Round> = rounds
        .lock()
        .unwrap()
        .iter()
        .copied()
        .filter(|r| r.seq < n)
        .collect();
    v.sort_by_key(|r| r.seq);
    v
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn p99(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() as f64 * 0.99).ceil() as usize).min(s.len()) - 1]
}

/// Expected one-way delays of the profile for packets sent at `sent` (link time),
/// with the relay's order-keeping rule applied.
fn expected(spec: &netem::delay::DelaySpec, seed: u64, sent: &[Duration]) -> Vec<f64> {
    let mut p = DelayProcess::new(spec, seed);
    let mut prev = Duration::ZERO;
    sent.iter()
        .map(|t| {
            let release = (*t + p.sample(*t).delay).max(prev);
            prev = release;
            ms(release - *t)
        })
        .collect()
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[(((s.len() as f64) * q).ceil() as usize).clamp(1, s.len()) - 1]
}

/// The criteria: mean within 2 % and p99 within 5 ms of the profile's (an
/// error names the miss); and no packet arrives before the delay the profile
/// scheduled for it (less 1 ms of clock noise): the relay never releases early.
fn check(name: &str, measured: &[f64], expected: &[f64]) -> Result<(), String> {
    let (mm, me) = (mean(measured), mean(expected));
    let (pm, pe) = (p99(measured), p99(expected));
    let (dm, de) = (median(measured), median(expected));
    let (qm, qe) = (quantile(measured, 0.9), quantile(expected, 0.9));
    let diffs: Vec<f64> = measured
        .iter()
        .zip(expected)
        .map(|(m, e)| (m - e).abs())
        .collect();
    eprintln!(
        "{name}: n {} mean {mm:.3} ms (profile {me:.3}), median {dm:.3} (profile {de:.3}), p90 {qm:.3} (profile {qe:.3}), p99 {pm:.3} ms (profile {pe:.3}), per-packet |error| p99 {:.3} ms",
        measured.len(),
        p99(&diffs)
    );
    let early = measured
        .iter()
        .zip(expected)
        .filter(|(m, e)| **m < **e - 1.0)
        .count();
    assert_eq!(
        early, 0,
        "{name}: {early} packets arrived before their scheduled delay"
    );
    if (mm - me).abs() > 0.02 * me {
        return Err(format!("{name}: mean {mm:.3} ms vs profile {me:.3}"));
    }
    if (pm - pe).abs() > 5.0 {
        return Err(format!("{name}: p99 {pm:.3} ms vs profile {pe:.3}"));
    }
    Ok(())
}

/// Watches the host while a measurement runs: a thread scheduled like the endpoints
/// and the relay sleeps 1 ms at a time and notes each wake-up more than
/// [`STALL`] late. Shared VMs (CI's too) now and then stall every thread for
/// milliseconds to tens of ms, the real-time relay's included; a ping in flight
/// then is late through no fault of the relay's, so the delay criteria judge only
/// the pings the host let run on time.
struct HostWatch {
    stop: Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<Vec<(Duration, Duration)>>,
}

/// Fewer judged rounds than this say little of the relay (a p99 rests on five).
const JUDGED_AT_LEAST: usize = 500;

/// A wake-up this late is a stall of the host.
const STALL: Duration = Duration::from_millis(2);

impl HostWatch {
    fn start(base: Instant) -> Self {
        let stop: Arc<std::sync::atomic::AtomicBool> = Arc::default();
        let s2 = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut stalls = Vec::new();
            while !s2.load(std::sync::atomic::Ordering::Relaxed) {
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
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

/// Which rounds are judged: those whose trips the host let run on time. A stall
/// matters to a trip when it overlaps its sending (the stamp is taken, the packet
/// not yet sent) or the span from its scheduled arrival (`expected`, ms) to its
/// real one (the relay released it, or the receiver read it, late). An error when
/// fewer than [`JUDGED_AT_LEAST`] rounds are left: the run then says little of the
/// relay.
fn on_time(
    name: &str,
    rounds: &[Round],
    expected: (&[f64], &[f64]),
    stalls: &[(Duration, Duration)],
) -> Result<Vec<bool>, String> {
    let margin = Duration::from_millis(1);
    let trip_ok = |sent: Duration, recv: Duration, expected_ms: f64| {
        let due = sent + Duration::from_secs_f64(expected_ms / 1e3);
        !touched(stalls, sent.saturating_sub(margin), sent + margin)
            && !touched(stalls, due.saturating_sub(margin), recv.max(due))
    };
    let judged: Vec<bool> = rounds
        .iter()
        .zip(expected.0.iter().zip(expected.1))
        .map(|(r, (f, v))| {
            trip_ok(r.ping_sent, r.ping_recv, *f) && trip_ok(r.pong_sent, r.pong_recv, *v)
        })
        .collect();
    let left_out = judged.iter().filter(|j| !**j).count();
    let what = format!(
        "{name}: {}, touching {left_out} of {} rounds",
        stall_summary(stalls),
        rounds.len()
    );
    eprintln!("{what}; those are not judged");
    if rounds.len() - left_out < JUDGED_AT_LEAST {
        return Err(what);
    }
    Ok(judged)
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

/// The values of the judged rounds.
fn judged(v: &[f64], judged: &[bool]) -> Vec<f64> {
    v.iter()
        .zip(judged)
        .filter(|(_, j)| **j)
        .map(|(x, _)| *x)
        .collect()
}

/// Tries a measurement up to three times, until one meets the timing criteria,
/// pausing a few seconds after a miss. A host busy with other work (a shared CI
/// machine; seen: 500 stalls of up to 35 ms in 10 s, in three runs back to back)
/// slows the endpoints and the relay alike for seconds, longer than one stall the
/// watch can leave out; a relay that is really off misses every run. Losses and
/// early packets fail at once.
async fn up_to_three_times<F, Fut>(run: F)
where
    F: Fn() -> Fut,
    Fut: Future<Output = Result<(), String>>,
{
    let mut missed = Vec::new();
    while missed.len() < 3 {
        match run().await {
            Ok(()) => return,
            Err(e) => {
                eprintln!("missed the criteria ({e})");
                missed.push(e);
                tokio::time::sleep(Duration::from_secs(3)).await;
            }
        }
    }
    panic!("missed the criteria in three runs: {}", missed.join("; "));
}

#[test]
fn zenoh_tcp_one_way_delay_matches_rtt400_profile() {
    serial(up_to_three_times(|| async {
        let p = "preset = \"rtt-400\"";
        let b = bench(Proto::Tcp, p, p, false).await;
        let watch = HostWatch::start(b.base);
        let rounds = ping_pong(&b, PINGS, EVERY, |_| {}).await;
        let stalls = watch.stop();
        let missing: Vec<u64> = (0..PINGS)
            .filter(|i| !rounds.iter().any(|r| r.seq == *i))
            .collect();
        assert_eq!(
            rounds.len() as u64,
            PINGS,
            "pings lost over TCP: {missing:?}"
        );
        let flat = vec![200.0; rounds.len()];
        let ok = on_time("tcp rtt-400", &rounds, (&flat, &flat), &stalls)?;
        let fwd = judged(
            &rounds.iter().map(|r| ms(r.forward())).collect::<Vec<_>>(),
            &ok,
        );
        let rev = judged(
            &rounds.iter().map(|r| ms(r.reverse())).collect::<Vec<_>>(),
            &ok,
        );
        check("tcp rtt-400 forward", &fwd, &vec![200.0; fwd.len()])?;
        check("tcp rtt-400 reverse", &rev, &vec![200.0; rev.len()])?;
        let rtt = judged(
            &rounds
                .iter()
                .map(|r| ms(r.pong_recv - r.ping_sent))
                .collect::<Vec<_>>(),
            &ok,
        );
        assert!(
            (median(&rtt) - 400.0).abs() < 8.0,
            "round trip {}",
            median(&rtt)
        );
        let s = b.relay.stats();
        eprintln!(
            "relay send lateness forward {:?}",
            s.links[0].forward.send_lateness
        );
        assert!((s.links[0].forward.applied_delay.p50_ms - 200.0).abs() < 0.5);
        Ok(())
    }));
}

#[test]
fn zenoh_udp_one_way_delay_matches_radio_profile() {
    serial(up_to_three_times(|| async {
        let p = "preset = \"radio\"";
        let b = bench(Proto::Udp, p, p, false).await;
        let watch = HostWatch::start(b.base);
        let rounds = ping_pong(&b, PINGS, EVERY, |_| {}).await;
        let stalls = watch.stop();
        assert!(
            rounds.len() as u64 >= PINGS * 99 / 100,
            "only {} of {PINGS} pings answered over UDP",
            rounds.len()
        );
        let epoch = b.relay.epoch();
        let link_time = |t: Duration| (b.base + t).saturating_duration_since(epoch);
        let spec = common::profile(p).delay;
        let fwd_sent: Vec<Duration> = rounds.iter().map(|r| link_time(r.ping_sent)).collect();
        let rev_sent: Vec<Duration> = rounds.iter().map(|r| link_time(r.pong_sent)).collect();
        // Link seed 1: forward direction seed 2, reverse 3 (see netem::relay).
        let fwd: Vec<f64> = rounds.iter().map(|r| ms(r.forward())).collect();
        let rev: Vec<f64> = rounds.iter().map(|r| ms(r.reverse())).collect();
        let (ef, er) = (expected(&spec, 2, &fwd_sent), expected(&spec, 3, &rev_sent));
        let st = b.relay.stats();
        eprintln!(
            "relay forward: applied delay {:?}; send lateness {:?}",
            st.links[0].forward.applied_delay, st.links[0].forward.send_lateness
        );
        let ok = on_time("udp radio", &rounds, (&ef, &er), &stalls)?;
        check("udp radio forward", &judged(&fwd, &ok), &judged(&ef, &ok))?;
        check("udp radio reverse", &judged(&rev, &ok), &judged(&er, &ok))?;
        // And the profile is the paper's radio: round trip within 180-550 ms.
        for (r, _) in rounds.iter().zip(&ok).filter(|(_, j)| **j) {
            let rtt = ms(r.forward() + r.reverse());
            assert!((180.0..=560.0).contains(&rtt), "round trip {rtt}");
        }
        Ok(())
    }));
}

#[test]
fn zenoh_quic_one_way_delay_matches_rtt200_profile() {
    serial(up_to_three_times(|| async {
        let p = "preset = \"rtt-200\"";
        let b = bench_scheme(Proto::Udp, Some(()), p, p, false).await;
        let watch = HostWatch::start(b.base);
        let rounds = ping_pong(&b, PINGS, EVERY, |_| {}).await;
        let stalls = watch.stop();
        assert!(
            rounds.len() as u64 >= PINGS * 99 / 100,
            "only {} of {PINGS} pings answered over QUIC",
            rounds.len()
        );
        let flat = vec![100.0; rounds.len()];
        let ok = on_time("quic rtt-200", &rounds, (&flat, &flat), &stalls)?;
        let fwd = judged(
            &rounds.iter().map(|r| ms(r.forward())).collect::<Vec<_>>(),
            &ok,
        );
        let rev = judged(
            &rounds.iter().map(|r| ms(r.reverse())).collect::<Vec<_>>(),
            &ok,
        );
        let st = b.relay.stats();
        eprintln!(
            "relay send lateness forward {:?}, reverse {:?}",
            st.links[0].forward.send_lateness, st.links[0].reverse.send_lateness
        );
        check("quic rtt-200 forward", &fwd, &vec![100.0; fwd.len()])?;
        check("quic rtt-200 reverse", &rev, &vec![100.0; rev.len()])?;
        assert!(st.links[0].forward.packets_out > PINGS);
        Ok(())
    }));
}

/// An outage silences both directions, and traffic recovers to the profile. The
/// silence and the losses fail at once; the recovered round trip is judged on the
/// rounds no stall of the host touched, as the delay tests are.
async fn outage_recovers(proto: Proto) -> Result<(), String> {
    let p = "delay = { kind = \"constant\", ms = 10 }";
    let b = bench(proto, p, p, true).await;
    let watch = HostWatch::start(b.base);
    let ctl = b.relay.control_addr().unwrap();
    let outage_at: Arc<Mutex<Option<(Duration, Duration)>>> = Arc::default();
    let o2 = outage_at.clone();
    let base = b.base;
    let rounds = ping_pong(&b, 200, Duration::from_millis(20), move |i| {
        if i == 50 {
            let before = base.elapsed();
            let (status, body) =
                netem::control::request(ctl, "POST", "/links/z/both/outage?duration_ms=1500", "")
                    .unwrap();
            assert_eq!(status, 200, "{body}");
            *o2.lock().unwrap() = Some((before, base.elapsed()));
        }
    })
    .await;
    let stalls = watch.stop();
    // The outage began somewhere between `before` and `o` (the request's round trip);
    // (o + 20 ms, before + 1500 ms) is certainly inside it.
    let (before, o) = outage_at.lock().unwrap().unwrap();
    let end = before + Duration::from_millis(1500);
    let silent: Vec<&Round> = rounds
        .iter()
        .filter(|r| {
            (r.pong_recv > o + Duration::from_millis(20) && r.pong_recv < end)
                || (r.ping_recv > o + Duration::from_millis(20) && r.ping_recv < end)
        })
        .collect();
    assert!(
        silent.is_empty(),
        "traffic crossed during the outage: {silent:?}"
    );
    let after: Vec<&Round> = rounds
        .iter()
        .filter(|r| r.ping_sent > end + Duration::from_millis(300))
        .collect();
    assert!(
        after.len() >= 40,
        "traffic did not recover: {} rounds after the outage",
        after.len()
    );
    // Back to the profile's 20 ms round trip, on the rounds the host let run on time.
    let on_time: Vec<&&Round> = after
        .iter()
        .filter(|r| !touched(&stalls, r.ping_sent, r.pong_recv))
        .collect();
    let what = format!(
        "{}, touching {} of {} rounds after the outage",
        stall_summary(&stalls),
        after.len() - on_time.len(),
        after.len()
    );
    eprintln!("{what}; those are not judged");
    if on_time.len() < 20 {
        return Err(what);
    }
    let mut rtts: Vec<f64> = on_time
        .iter()
        .map(|r| ms(r.pong_recv - r.ping_sent))
        .collect();
    rtts.sort_by(f64::total_cmp);
    let median = rtts[rtts.len() / 2];
    if !(20.0..25.0).contains(&median) {
        return Err(format!(
            "median round trip after recovery {median:.3} ms ({what}): {rtts:?}"
        ));
    }
    let during = rounds
        .iter()
        .filter(|r| r.ping_sent > o && r.ping_sent < end)
        .count();
    match proto {
        // TCP holds the stream: every ping is answered, those sent during the outage late.
        Proto::Tcp => assert_eq!(rounds.len(), 200, "TCP lost pings"),
        // UDP drops datagrams sent into the outage.
        Proto::Udp => assert!(
            during <= 2,
            "{during} pings sent during the UDP outage were answered"
        ),
    }
    let s = b.relay.stats();
    if proto == Proto::Udp {
        assert!(
            s.links[0].forward.drops_outage >= 50,
            "{:?}",
            s.links[0].forward
        );
    }
    Ok(())
}

#[test]
fn zenoh_tcp_outage_silences_link_and_traffic_recovers() {
    serial(up_to_three_times(|| outage_recovers(Proto::Tcp)));
}

#[test]
fn zenoh_udp_outage_silences_link_and_traffic_recovers() {
    serial(up_to_three_times(|| outage_recovers(Proto::Udp)));
}
