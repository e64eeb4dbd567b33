//! Zenoh ping-pong through the relay, shared by the Zenoh tests and the delay bench.
//!
//! The vehicle session (peer) listens on 127.0.0.1:A; the relay listens on B and
//! forwards to A; the station session (client) connects to B only; multicast scouting
//! is off, so all traffic crosses the relay. Both sessions live in this process and
//! share one monotonic clock, so one-way delays are measured directly.

#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use netem::delay::DelayProcess;
use netem::{ControlServer, Proto, Relay, RelayConfig};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use super::{free_tcp_port, free_udp_port, link};

static SERIAL: Mutex<()> = Mutex::new(());

/// Runs one measurement alone (they are serialised), on its own multi-thread
/// runtime, bounded by 90 s.
pub fn serial<F: Future<Output = ()>>(f: F) {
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
pub const PINGS: u64 = 2000;
pub const EVERY: Duration = Duration::from_millis(5);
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
pub struct Round {
    pub seq: u64,
    pub ping_sent: Duration,
    pub ping_recv: Duration,
    pub pong_sent: Duration,
    pub pong_recv: Duration,
}

impl Round {
    pub fn forward(&self) -> Duration {
        self.ping_recv - self.ping_sent
    }
    pub fn reverse(&self) -> Duration {
        self.pong_recv - self.pong_sent
    }
}

pub struct Bench {
    pub relay: Relay,
    pub control: Option<ControlServer>,
    pub station: zenoh::Session,
    pub vehicle: zenoh::Session,
    pub base: Instant,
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

pub async fn bench(proto: Proto, forward: &str, reverse: &str, control: bool) -> Bench {
    bench_scheme(proto, None, forward, reverse, control).await
}

fn certs(name: &str) -> String {
    format!("{}/tests/certs/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// `quic` runs over the UDP relay; other schemes follow the link protocol.
pub async fn bench_scheme(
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
        log: std::env::var_os("NETEM_TEST_LOG").map(Into::into),
        ..Default::default()
    })
    .unwrap();
    let control = control.then(|| {
        ControlServer::start("127.0.0.1:0".parse().unwrap(), relay.handle().clone()).unwrap()
    });
    let relay_addr = relay.handle().listen_addr("z").unwrap();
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
        control,
        station,
        vehicle,
        base: Instant::now(),
    }
}

/// Runs `n` pings every `every`; `during(i)` is called before ping `i`.
pub async fn ping_pong(
    b: &Bench,
    n: u64,
    every: Duration,
    mut during: impl FnMut(u64),
) -> Vec<Round> {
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

pub fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

pub fn p99(v: &[f64]) -> f64 {
    quantile(v, 0.99)
}

/// Expected one-way delays of the profile for packets sent at `sent` (link time),
/// with the relay's order-keeping rule applied.
pub fn expected(spec: &netem::delay::DelaySpec, seed: u64, sent: &[Duration]) -> Vec<f64> {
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

pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

pub fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[(((s.len() as f64) * q).ceil() as usize).clamp(1, s.len()) - 1]
}

/// One direction's trips: the measured one-way delays and those the profile
/// scheduled for the same packets (ms).
#[derive(Debug)]
pub struct Trips {
    pub measured: Vec<f64>,
    pub scheduled: Vec<f64>,
}

/// The forward and reverse trips of `rounds` through a link whose both directions
/// run the profile `p` (link seed 1: forward seed 2, reverse 3, see netem::relay).
pub fn trips(b: &Bench, rounds: &[Round], p: &str) -> (Trips, Trips) {
    let epoch = b.relay.handle().epoch();
    let link_time = |t: Duration| (b.base + t).saturating_duration_since(epoch);
    let spec = super::profile(p).delay;
    let fwd_sent: Vec<Duration> = rounds.iter().map(|r| link_time(r.ping_sent)).collect();
    let rev_sent: Vec<Duration> = rounds.iter().map(|r| link_time(r.pong_sent)).collect();
    (
        Trips {
            measured: rounds.iter().map(|r| ms(r.forward())).collect(),
            scheduled: expected(&spec, 2, &fwd_sent),
        },
        Trips {
            measured: rounds.iter().map(|r| ms(r.reverse())).collect(),
            scheduled: expected(&spec, 3, &rev_sent),
        },
    )
}
