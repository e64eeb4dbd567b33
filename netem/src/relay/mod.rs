//! The relay: OS threads with blocking sockets around the sans-IO [`Impairment`].
//!
//! Why threads and not tokio: tokio's timer wheel has 1 ms resolution (deadlines are
//! rounded up to the next millisecond), which alone would use up the ≤ 1 ms p99
//! budget for release accuracy. Each direction instead has a writer thread that waits
//! on a condition variable with the exact timeout to the next release (futex timeout,
//! tens of µs late), real-time where permitted ([`Priority`]). A Zenoh link has one
//! or two connections, so the thread count (four per TCP connection, two per UDP
//! link plus one per UDP client) stays small.

mod sched;
mod tcp;
mod udp;

use std::collections::HashMap;
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use process::lock;
use serde::Serialize;

use crate::impair::{Impairment, Transport, Verdict};
use crate::log::{LogRow, PacketLog};
use crate::profile::{Profile, ProfileError, RawProfile, RawRate};
use crate::rate::RateSpec;
use crate::stats::{DirectionSnapshot, DirectionStats};

pub use realtime::{Priority, Scheduling};

/// Transport of a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Proto {
    /// TCP stream relay (Zenoh `tcp/`, `tls/`, `ws/`).
    Tcp,
    /// UDP datagram relay (Zenoh `udp/`, `quic/`).
    Udp,
}

impl Proto {
    fn transport(self) -> Transport {
        match self {
            Self::Tcp => Transport::Stream,
            Self::Udp => Transport::Datagram,
        }
    }
}

/// One direction of a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dir {
    /// Client (the side connecting to `listen`) → upstream.
    Forward = 0,
    /// Upstream → client.
    Reverse = 1,
}

impl Dir {
    /// `forward` / `reverse`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Forward => "forward",
            Self::Reverse => "reverse",
        }
    }
}

/// A validated link.
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// Unique name (used in the control URLs and logs).
    pub name: String,
    /// TCP or UDP.
    pub proto: Proto,
    /// Where clients connect (port 0 picks a free port; see [`RelayHandle::listen_addr`]).
    pub listen: SocketAddr,
    /// Where the relay forwards to.
    pub upstream: SocketAddr,
    /// Client → upstream profile.
    pub forward: Profile,
    /// Upstream → client profile.
    pub reverse: Profile,
    /// Seed of this link (each direction derives its own).
    pub seed: u64,
}

/// A validated relay configuration.
#[derive(Debug, Clone, Default)]
pub struct RelayConfig {
    /// Links.
    pub links: Vec<LinkConfig>,
    /// Per-packet CSV log, if any.
    pub log: Option<PathBuf>,
    /// Scheduling of the relay's threads.
    pub priority: Priority,
}

/// Errors starting or controlling the relay.
#[derive(Debug, thiserror::Error)]
pub enum RelayError {
    /// A socket could not be bound.
    #[error("link {link}: cannot listen on {addr}: {error}")]
    Bind {
        /// Link.
        link: String,
        /// Address.
        addr: SocketAddr,
        /// Cause.
        error: std::io::Error,
    },
    /// The log file could not be created.
    #[error("packet log {path}: {error}")]
    Log {
        /// File.
        path: String,
        /// Cause.
        error: std::io::Error,
    },
    /// A thread could not be spawned.
    #[error("cannot spawn thread: {0}")]
    Spawn(std::io::Error),
    /// Real-time scheduling was required and is not permitted.
    #[error(transparent)]
    Realtime(#[from] realtime::Refused),
    /// Unknown link name.
    #[error("unknown link {0:?}")]
    UnknownLink(String),
    /// Invalid profile.
    #[error(transparent)]
    Profile(#[from] ProfileError),
}

pub(crate) struct DirState {
    pub imp: Impairment,
    pub stats: DirectionStats,
    pub seq: u64,
}

pub(crate) struct Direction {
    seed: u64,
    state: Mutex<DirState>,
}

/// Shared state of one link.
pub(crate) struct Link {
    pub name: Arc<str>,
    pub proto: Proto,
    pub listen: SocketAddr,
    pub upstream: SocketAddr,
    pub epoch: Instant,
    dirs: [Direction; 2],
    log: Option<PacketLog>,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("name", &self.name)
            .field("listen", &self.listen)
            .finish_non_exhaustive()
    }
}

/// The outcome of admitting a chunk, for the relay threads.
pub(crate) enum Admit {
    Deliver { release: Instant, duplicate: bool },
    Drop,
    Wait { until: Instant },
}

impl Link {
    fn direction(&self, dir: Dir) -> &Direction {
        &self.dirs[dir as usize]
    }

    pub fn limit_bytes(&self, dir: Dir) -> u64 {
        lock(&self.direction(dir).state).imp.profile().limit_bytes
    }

    /// The rate limit's queue in bytes, if the direction is rate limited.
    pub fn rate_queue_bytes(&self, dir: Dir) -> Option<u64> {
        lock(&self.direction(dir).state)
            .imp
            .profile()
            .rate
            .as_ref()
            .map(|r| r.queue_bytes)
    }

    /// Decide the fate of `bytes` that arrived at `arrival`.
    pub fn admit(&self, dir: Dir, arrival: Instant, bytes: usize) -> Admit {
        let now = arrival.saturating_duration_since(self.epoch);
        let d = self.direction(dir);
        let mut st = lock(&d.state);
        let verdict = st.imp.on_packet(now, bytes);
        if let Verdict::Wait { until } = verdict {
            // Not admitted: the reader retries at `until`; not counted yet.
            return Admit::Wait {
                until: self.epoch + until,
            };
        }
        st.stats.arrived(bytes);
        st.seq += 1;
        let seq = st.seq;
        let (admit, row_verdict, delay) = match verdict {
            Verdict::Deliver { release, duplicate } => {
                let applied = release.saturating_sub(now);
                st.stats.scheduled(applied);
                (
                    Admit::Deliver {
                        release: self.epoch + release,
                        duplicate,
                    },
                    if duplicate { "duplicate" } else { "deliver" },
                    Some(applied),
                )
            }
            Verdict::Drop(reason) => {
                st.stats.dropped(reason);
                (Admit::Drop, reason.as_str(), None)
            }
            Verdict::Wait { until } => (
                Admit::Wait {
                    until: self.epoch + until,
                },
                "wait",
                None,
            ),
        };
        drop(st);
        if let Some(log) = &self.log {
            log.write(LogRow {
                link: self.name.clone(),
                direction: dir.as_str(),
                seq,
                arrival: now,
                bytes,
                verdict: row_verdict,
                delay,
            });
        }
        admit
    }

    /// Count a drop decided by the relay itself (memory cap).
    pub fn overflow(&self, dir: Dir, bytes: usize) {
        let mut st = lock(&self.direction(dir).state);
        st.stats.arrived(bytes);
        st.stats.dropped(crate::impair::DropReason::Overflow);
    }

    /// Count a send.
    pub fn sent(&self, dir: Dir, bytes: usize, release: Instant, duplicate: bool) {
        let now = Instant::now();
        let late = now.saturating_duration_since(release);
        let at = now.saturating_duration_since(self.epoch);
        lock(&self.direction(dir).state)
            .stats
            .sent(at, bytes, late, duplicate);
    }

    fn set_profile(&self, dir: Dir, profile: Profile) {
        let d = self.direction(dir);
        let now = self.epoch.elapsed();
        lock(&d.state).imp.replace(profile, d.seed, now);
    }

    /// Change the capacity of a direction from now; `queue_bytes` unset keeps the
    /// direction's queue. Returns the new capacity in words.
    fn set_rate(&self, dir: Dir, mut spec: RateSpec, queue_bytes: Option<u64>) -> String {
        let mut st = lock(&self.direction(dir).state);
        if queue_bytes.is_none()
            && let Some(current) = &st.imp.profile().rate
        {
            spec.queue_bytes = current.queue_bytes;
        }
        let described = format!("{} queue {} B", spec.capacity.describe(), spec.queue_bytes);
        st.imp.set_rate(spec, self.epoch.elapsed());
        described
    }

    fn outage_now(&self, dir: Dir, duration: Duration) {
        let now = self.epoch.elapsed();
        lock(&self.direction(dir).state)
            .imp
            .outage_now(now, duration);
    }

    fn snapshot(&self) -> LinkSnapshot {
        let now = self.epoch.elapsed();
        let snap = |dir: Dir| {
            let st = lock(&self.direction(dir).state);
            let capacity = st.imp.capacity_bits_per_s(now);
            st.stats
                .snapshot(st.imp.profile().describe(), capacity, now)
        };
        LinkSnapshot {
            name: self.name.to_string(),
            proto: self.proto,
            listen: self.listen.to_string(),
            upstream: self.upstream.to_string(),
            forward: snap(Dir::Forward),
            reverse: snap(Dir::Reverse),
        }
    }
}

/// Stats of one link, as served by `GET /stats`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LinkSnapshot {
    /// Name.
    pub name: String,
    /// Transport.
    pub proto: Proto,
    /// Listen address.
    pub listen: String,
    /// Upstream address.
    pub upstream: String,
    /// Client → upstream.
    pub forward: DirectionSnapshot,
    /// Upstream → client.
    pub reverse: DirectionSnapshot,
}

/// Stats of the whole relay.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StatsSnapshot {
    /// Seconds since start.
    pub uptime_s: f64,
    /// Rows the packet log could not keep up with.
    pub log_rows_dropped: u64,
    /// How the relay's threads are scheduled (see [`Priority`]).
    pub scheduling: Scheduling,
    /// Links.
    pub links: Vec<LinkSnapshot>,
}

/// Which directions a control request addresses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DirSel {
    /// One direction.
    One(Dir),
    /// Both directions.
    Both,
}

impl DirSel {
    /// Parse `forward`, `reverse` or `both`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "forward" => Some(Self::One(Dir::Forward)),
            "reverse" => Some(Self::One(Dir::Reverse)),
            "both" => Some(Self::Both),
            _ => None,
        }
    }

    fn dirs(self) -> &'static [Dir] {
        match self {
            Self::One(Dir::Forward) => &[Dir::Forward],
            Self::One(Dir::Reverse) => &[Dir::Reverse],
            Self::Both => &[Dir::Forward, Dir::Reverse],
        }
    }
}

/// The relay's threads: spawns them, and holds the stop signal and the connections
/// to shut down to honour it.
#[derive(Debug)]
pub(crate) struct Threads {
    scheduling: Scheduling,
    flag: AtomicBool,
    next_id: AtomicU64,
    conns: Mutex<HashMap<u64, Vec<TcpStream>>>,
    spawned: Mutex<Vec<JoinHandle<()>>>,
}

impl Threads {
    fn new(scheduling: Scheduling) -> Self {
        Self {
            scheduling,
            flag: AtomicBool::new(false),
            next_id: AtomicU64::new(0),
            conns: Mutex::default(),
            spawned: Mutex::default(),
        }
    }

    pub fn stopped(&self) -> bool {
        self.flag.load(Ordering::Acquire)
    }

    pub fn register(&self, streams: Vec<TcpStream>) -> u64 {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        lock(&self.conns).insert(id, streams);
        id
    }

    pub fn unregister(&self, id: u64) {
        lock(&self.conns).remove(&id);
    }

    /// Spawn a relay thread (scheduled as the relay is) that the shutdown joins.
    pub fn spawn(&self, name: String, f: impl FnOnce() + Send + 'static) -> std::io::Result<()> {
        let h = self.spawn_joinable(name, f)?;
        let mut spawned = lock(&self.spawned);
        spawned.retain(|t| !t.is_finished());
        spawned.push(h);
        Ok(())
    }

    /// Spawn a relay thread (scheduled as the relay is) that the caller joins.
    pub fn spawn_joinable<T: Send + 'static>(
        &self,
        name: String,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> std::io::Result<JoinHandle<T>> {
        let scheduling = self.scheduling;
        std::thread::Builder::new().name(name).spawn(move || {
            scheduling.apply();
            f()
        })
    }

    /// Sleep until `until` in short slices; false if stopped meanwhile.
    pub fn sleep_until(&self, until: Instant) -> bool {
        loop {
            if self.stopped() {
                return false;
            }
            let now = Instant::now();
            if now >= until {
                return true;
            }
            std::thread::sleep((until - now).min(Duration::from_millis(50)));
        }
    }
}

/// What the relay's links and its handle share.
pub(crate) struct RelayState {
    epoch: Instant,
    scheduling: Scheduling,
    links: Vec<Arc<Link>>,
    log: Option<PacketLog>,
}

impl std::fmt::Debug for RelayState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RelayState")
            .field("links", &self.links)
            .finish_non_exhaustive()
    }
}

/// A running relay's stats and live settings, for its control interface and its
/// users; cloned freely, valid as long as the process (a stopped relay's links keep
/// their last state).
#[derive(Debug, Clone)]
pub struct RelayHandle {
    state: Arc<RelayState>,
}

impl RelayHandle {
    fn link(&self, name: &str) -> Result<&Arc<Link>, RelayError> {
        self.state
            .links
            .iter()
            .find(|l| &*l.name == name)
            .ok_or_else(|| RelayError::UnknownLink(name.to_string()))
    }

    /// The bound listen address of a link.
    pub fn listen_addr(&self, link: &str) -> Option<SocketAddr> {
        self.link(link).ok().map(|l| l.listen)
    }

    /// The instant every link's time 0 refers to.
    pub fn epoch(&self) -> Instant {
        self.state.epoch
    }

    /// Current stats.
    pub fn stats(&self) -> StatsSnapshot {
        StatsSnapshot {
            uptime_s: self.state.epoch.elapsed().as_secs_f64(),
            log_rows_dropped: self.state.log.as_ref().map_or(0, PacketLog::dropped),
            scheduling: self.state.scheduling,
            links: self.state.links.iter().map(|l| l.snapshot()).collect(),
        }
    }

    /// The links' names, in the configuration's order.
    pub fn link_names(&self) -> Vec<String> {
        self.state
            .links
            .iter()
            .map(|l| l.name.to_string())
            .collect()
    }

    /// Replace the profile of a link's direction(s); the next packet uses it.
    /// Returns the profile in words.
    pub fn set_profile(
        &self,
        link: &str,
        dirs: DirSel,
        raw: &RawProfile,
    ) -> Result<String, RelayError> {
        let link = self.link(link)?;
        let profile = raw.validate("profile")?;
        let described = profile.describe();
        for d in dirs.dirs() {
            link.set_profile(*d, profile.clone());
        }
        Ok(described)
    }

    /// Change the capacity (and optionally the queue) of a link's direction(s) from
    /// now, keeping the rest of the profile; step times count from now. Returns, per
    /// direction, the new capacity in words.
    pub fn set_rate(
        &self,
        link: &str,
        dirs: DirSel,
        raw: &RawRate,
    ) -> Result<Vec<(Dir, String)>, RelayError> {
        let link = self.link(link)?;
        let spec = raw.validate("rate", None)?;
        Ok(dirs
            .dirs()
            .iter()
            .map(|d| (*d, link.set_rate(*d, spec.clone(), raw.queue_bytes)))
            .collect())
    }

    /// Silence a link's direction(s) from now for `duration`.
    pub fn outage_now(
        &self,
        link: &str,
        dirs: DirSel,
        duration: Duration,
    ) -> Result<(), RelayError> {
        let link = self.link(link)?;
        for d in dirs.dirs() {
            link.outage_now(*d, duration);
        }
        Ok(())
    }
}

/// A running relay. Dropping it stops all threads.
#[derive(Debug)]
pub struct Relay {
    handle: RelayHandle,
    threads: Arc<Threads>,
    wake: Vec<SocketAddr>,
}

impl Relay {
    /// Bind every link and start relaying.
    pub fn start(cfg: RelayConfig) -> Result<Self, RelayError> {
        let epoch = Instant::now();
        let log = open_log(cfg.log.as_deref())?;
        let scheduling = cfg.priority.decide()?;
        let threads = Arc::new(Threads::new(scheduling));
        let bound = cfg
            .links
            .iter()
            .map(|l| BoundLink::bind(l, epoch, log.as_ref()))
            .collect::<Result<Vec<_>, _>>()?;
        let wake = bound.iter().filter_map(BoundLink::wake_addr).collect();
        let state = Arc::new(RelayState {
            epoch,
            scheduling,
            links: bound.iter().map(|b| b.link.clone()).collect(),
            log,
        });
        for b in bound {
            b.spawn(&threads)?;
        }
        tracing::info!(links = state.links.len(), ?scheduling, "relay started");
        Ok(Self {
            handle: RelayHandle { state },
            threads,
            wake,
        })
    }

    /// Its stats and live settings.
    pub fn handle(&self) -> &RelayHandle {
        &self.handle
    }

    /// Block the calling thread until the process is killed.
    pub fn run_forever(&self) {
        while !self.threads.stopped() {
            std::thread::park_timeout(Duration::from_secs(3600));
        }
    }

    /// Stop all threads and wait for them.
    pub fn shutdown(&mut self) {
        if self.threads.flag.swap(true, Ordering::AcqRel) {
            return;
        }
        for s in lock(&self.threads.conns).values() {
            for t in s {
                let _ = t.shutdown(std::net::Shutdown::Both);
            }
        }
        for a in &self.wake {
            let _ = TcpStream::connect_timeout(a, Duration::from_millis(200));
        }
        loop {
            let h = lock(&self.threads.spawned).pop();
            match h {
                Some(h) => {
                    let _ = h.join();
                }
                None => break,
            }
        }
    }
}

/// Create the per-packet log, if one is configured.
fn open_log(path: Option<&Path>) -> Result<Option<PacketLog>, RelayError> {
    path.map(|p| {
        PacketLog::create(p).map_err(|error| RelayError::Log {
            path: p.display().to_string(),
            error,
        })
    })
    .transpose()
}

/// A link's listen socket, bound but not yet served.
#[derive(Debug)]
enum Listener {
    Tcp(TcpListener),
    Udp(UdpSocket),
}

/// A link with its bound listen socket, before its threads run.
#[derive(Debug)]
struct BoundLink {
    link: Arc<Link>,
    listener: Listener,
}

impl BoundLink {
    /// Bind the link's listen address and set up its shared state.
    fn bind(l: &LinkConfig, epoch: Instant, log: Option<&PacketLog>) -> Result<Self, RelayError> {
        let bind_err = |error| RelayError::Bind {
            link: l.name.clone(),
            addr: l.listen,
            error,
        };
        let (listener, addr) = match l.proto {
            Proto::Tcp => {
                let s = TcpListener::bind(l.listen).map_err(bind_err)?;
                let a = s.local_addr().map_err(bind_err)?;
                (Listener::Tcp(s), a)
            }
            Proto::Udp => {
                let s = UdpSocket::bind(l.listen).map_err(bind_err)?;
                let a = s.local_addr().map_err(bind_err)?;
                (Listener::Udp(s), a)
            }
        };
        let link = Arc::new(Link {
            name: l.name.as_str().into(),
            proto: l.proto,
            listen: addr,
            upstream: l.upstream,
            epoch,
            dirs: [
                Direction::new(l, Dir::Forward, &l.forward),
                Direction::new(l, Dir::Reverse, &l.reverse),
            ],
            log: log.cloned(),
        });
        Ok(Self { link, listener })
    }

    /// The address to connect to on shutdown to wake a blocked `accept` (TCP only).
    fn wake_addr(&self) -> Option<SocketAddr> {
        matches!(self.listener, Listener::Tcp(_)).then_some(self.link.listen)
    }

    /// Spawn the link's relay threads.
    fn spawn(self, threads: &Arc<Threads>) -> Result<(), RelayError> {
        match self.listener {
            Listener::Tcp(s) => tcp::spawn(self.link, s, threads.clone()),
            Listener::Udp(s) => udp::spawn(self.link, s, threads.clone()),
        }
        .map_err(RelayError::Spawn)
    }
}

impl Direction {
    /// One direction of link `l` with profile `p`, seeded from the link's seed.
    fn new(l: &LinkConfig, dir: Dir, p: &Profile) -> Self {
        let seed = l.seed.wrapping_mul(2).wrapping_add(dir as u64);
        Self {
            seed,
            state: Mutex::new(DirState {
                imp: Impairment::new(p.clone(), l.proto.transport(), seed, Duration::ZERO),
                stats: DirectionStats::default(),
                seq: 0,
            }),
        }
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.shutdown();
    }
}
