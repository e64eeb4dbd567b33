//! UDP relay: one listen socket towards clients, one upstream socket per client
//! address (so replies route back), a release scheduler per direction.

use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::sched::Scheduler;
use process::lock;

use super::{Admit, Dir, Link, Threads};

/// A client mapping is removed after this long without traffic either way.
const IDLE: Duration = Duration::from_secs(120);
const POLL: Duration = Duration::from_millis(100);
const MAX_DATAGRAM: usize = 65_536;

struct Client {
    sock: Arc<UdpSocket>,
    last: Mutex<Instant>,
}

enum Out {
    Upstream(Arc<UdpSocket>, Vec<u8>),
    Client(SocketAddr, Vec<u8>),
}

struct UdpLink {
    link: Arc<Link>,
    listen: Arc<UdpSocket>,
    clients: Mutex<HashMap<SocketAddr, Arc<Client>>>,
    fwd: Scheduler<Out>,
    rev: Scheduler<Out>,
}

pub(crate) fn spawn(
    link: Arc<Link>,
    sock: UdpSocket,
    threads: Arc<Threads>,
) -> std::io::Result<()> {
    sock.set_read_timeout(Some(POLL))?;
    let u = Arc::new(UdpLink {
        link: link.clone(),
        listen: Arc::new(sock),
        clients: Mutex::new(HashMap::new()),
        fwd: Scheduler::new(),
        rev: Scheduler::new(),
    });
    for dir in [Dir::Forward, Dir::Reverse] {
        let (u, s) = (u.clone(), threads.clone());
        threads.spawn(
            format!("netem-uw-{}-{}", link.name, dir.as_str()),
            move || write_loop(&u, dir, &s),
        )?;
    }
    let s = threads.clone();
    threads.spawn(format!("netem-udp-{}", link.name), move || {
        listen_loop(u, s)
    })
}

impl UdpLink {
    fn sched(&self, dir: Dir) -> &Scheduler<Out> {
        match dir {
            Dir::Forward => &self.fwd,
            Dir::Reverse => &self.rev,
        }
    }

    /// Impair one datagram and queue it (and its duplicate) for release.
    fn offer(&self, dir: Dir, data: &[u8], out: impl Fn(Vec<u8>) -> Out) {
        let arrival = Instant::now();
        let sched = self.sched(dir);
        let limit = self.link.limit_bytes(dir) as usize;
        if sched.held() + data.len() > limit {
            self.link.overflow(dir, data.len());
            return;
        }
        if let Admit::Deliver { release, duplicate } = self.link.admit(dir, arrival, data.len()) {
            if duplicate {
                sched.push(release, data.len(), true, out(data.to_vec()));
            }
            sched.push(release, data.len(), false, out(data.to_vec()));
        }
    }
}

fn unspecified_like(addr: &SocketAddr) -> SocketAddr {
    let ip = match addr.ip() {
        IpAddr::V4(v) if v.is_loopback() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
        IpAddr::V6(v) if v.is_loopback() => IpAddr::V6(Ipv6Addr::LOCALHOST),
        IpAddr::V6(_) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
    };
    SocketAddr::new(ip, 0)
}

fn new_client(
    u: &Arc<UdpLink>,
    addr: SocketAddr,
    threads: &Arc<Threads>,
) -> std::io::Result<Arc<Client>> {
    let sock = UdpSocket::bind(unspecified_like(&u.link.upstream))?;
    sock.connect(u.link.upstream)?;
    sock.set_read_timeout(Some(POLL))?;
    let c = Arc::new(Client {
        sock: Arc::new(sock),
        last: Mutex::new(Instant::now()),
    });
    let (u2, c2, s2) = (u.clone(), c.clone(), threads.clone());
    threads.spawn(format!("netem-ur-{}", u.link.name), move || {
        reply_loop(&u2, addr, &c2, &s2)
    })?;
    tracing::debug!(link = %u.link.name, client = %addr, "udp mapping created");
    Ok(c)
}

fn listen_loop(u: Arc<UdpLink>, threads: Arc<Threads>) {
    let mut buf = vec![0u8; MAX_DATAGRAM];
    while !threads.stopped() {
        let (n, from) = match u.listen.recv_from(&mut buf) {
            Ok(x) => x,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(e) => {
                // E.g. ICMP port unreachable reported on the socket: keep serving.
                tracing::debug!(link = %u.link.name, "udp recv: {e}");
                continue;
            }
        };
        let existing = lock(&u.clients).get(&from).cloned();
        let client = match existing {
            Some(c) => c,
            None => match new_client(&u, from, &threads) {
                Ok(c) => {
                    lock(&u.clients).insert(from, c.clone());
                    c
                }
                Err(e) => {
                    tracing::warn!(link = %u.link.name, "cannot create upstream socket for {from}: {e}");
                    continue;
                }
            },
        };
        *lock(&client.last) = Instant::now();
        let sock = client.sock.clone();
        u.offer(Dir::Forward, &buf[..n], |d| Out::Upstream(sock.clone(), d));
    }
    u.fwd.close();
    u.rev.close();
}

fn reply_loop(u: &UdpLink, addr: SocketAddr, c: &Client, threads: &Threads) {
    let mut buf = vec![0u8; MAX_DATAGRAM];
    while !threads.stopped() {
        match c.sock.recv(&mut buf) {
            Ok(n) => {
                *lock(&c.last) = Instant::now();
                u.offer(Dir::Reverse, &buf[..n], |d| Out::Client(addr, d));
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                if lock(&c.last).elapsed() > IDLE {
                    lock(&u.clients).remove(&addr);
                    tracing::debug!(link = %u.link.name, client = %addr, "udp mapping idle, removed");
                    return;
                }
            }
            Err(e) => {
                // ECONNREFUSED from an earlier send: upstream not there (yet).
                tracing::debug!(link = %u.link.name, "udp upstream recv: {e}");
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
}

fn write_loop(u: &UdpLink, dir: Dir, threads: &Threads) {
    let sched = u.sched(dir);
    while let Some(due) = sched.pop(threads) {
        let res = match &due.item {
            Out::Upstream(s, d) => s.send(d),
            Out::Client(a, d) => u.listen.send_to(d, a),
        };
        match res {
            Ok(_) => u.link.sent(dir, due.bytes, due.release, due.duplicate),
            Err(e) => tracing::debug!(link = %u.link.name, dir = dir.as_str(), "udp send: {e}"),
        }
    }
}
