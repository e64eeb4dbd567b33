//! TCP relay: per accepted connection, connect upstream and pump both directions.
//! Each chunk read is released at `max(arrival + delay, previous release)`, so the
//! stream keeps its order; a full rate-limit queue stops the reader (back-pressure).

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::sched::Scheduler;
use super::{Admit, Dir, Link, Threads};

/// Segment size used to pace a rate-limited stream (a typical TCP MSS).
const SEGMENT: usize = 1448;
const READ_BUF: usize = 64 * 1024;
/// Most bytes of due chunks coalesced into one write.
const BATCH: usize = 256 * 1024;

pub(crate) fn spawn(
    link: Arc<Link>,
    listener: TcpListener,
    threads: Arc<Threads>,
) -> std::io::Result<()> {
    let st = threads.clone();
    threads.spawn(format!("netem-accept-{}", link.name), move || {
        accept_loop(link, listener, st)
    })
}

fn accept_loop(link: Arc<Link>, listener: TcpListener, threads: Arc<Threads>) {
    for conn in listener.incoming() {
        if threads.stopped() {
            return;
        }
        let client = match conn {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(link = %link.name, "accept failed: {e}");
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
        };
        let (l, s) = (link.clone(), threads.clone());
        let name = format!("netem-conn-{}", link.name);
        if let Err(e) = threads.spawn(name, move || connection(l, client, s)) {
            tracing::error!(link = %link.name, "cannot spawn connection thread: {e}");
        }
    }
}

fn connection(link: Arc<Link>, client: TcpStream, threads: Arc<Threads>) {
    let upstream = match TcpStream::connect_timeout(&link.upstream, Duration::from_secs(3)) {
        Ok(u) => u,
        Err(e) => {
            tracing::warn!(link = %link.name, upstream = %link.upstream, "upstream connect failed, closing client: {e}");
            return;
        }
    };
    let _ = client.set_nodelay(true);
    let _ = upstream.set_nodelay(true);
    let clones = || -> std::io::Result<_> {
        Ok((
            client.try_clone()?,
            client.try_clone()?,
            upstream.try_clone()?,
            upstream.try_clone()?,
        ))
    };
    let (c_read, c_reg, u_write, u_reg) = match clones() {
        Ok(c) => c,
        Err(e) => {
            tracing::warn!(link = %link.name, "cannot clone sockets: {e}");
            return;
        }
    };
    let id = threads.register(vec![c_reg, u_reg]);
    let peer = client.peer_addr().ok();
    tracing::debug!(link = %link.name, ?peer, "connection open");
    let (l, s) = (link.clone(), threads.clone());
    let fwd = threads.spawn(format!("netem-fwd-{}", link.name), move || {
        pump(l, Dir::Forward, c_read, u_write, s)
    });
    if let Err(e) = fwd {
        tracing::error!("cannot spawn pump thread: {e}");
    } else {
        pump(
            link.clone(),
            Dir::Reverse,
            upstream,
            client,
            threads.clone(),
        );
    }
    threads.unregister(id);
    tracing::debug!(link = %link.name, ?peer, "connection closed");
}

/// Read from `from`, impair, and write to `to` (one direction of one connection).
fn pump(link: Arc<Link>, dir: Dir, mut from: TcpStream, to: TcpStream, threads: Arc<Threads>) {
    let sched: Arc<Scheduler<Vec<u8>>> = Arc::new(Scheduler::new());
    let writer = {
        let (sched, link, threads) = (sched.clone(), link.clone(), threads.clone());
        let reader_side = from.try_clone().ok();
        let name = format!("netem-w-{}-{}", link.name, dir.as_str());
        threads.clone().spawn_joinable(name, move || {
            write_loop(&link, dir, &sched, to, reader_side, &threads)
        })
    };
    let writer = match writer {
        Ok(w) => w,
        Err(e) => {
            tracing::error!("cannot spawn writer thread: {e}");
            return;
        }
    };
    let mut buf = vec![0u8; READ_BUF];
    'read: loop {
        let cap = link
            .rate_queue_bytes(dir)
            .map_or(READ_BUF, |q| (q as usize).clamp(SEGMENT, READ_BUF));
        let limit = link.limit_bytes(dir) as usize;
        if !sched.wait_space(cap, limit, &threads) {
            break;
        }
        let n = match from.read(&mut buf[..cap]) {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        let mut arrival = Instant::now();
        let seg = if link.rate_queue_bytes(dir).is_some() {
            SEGMENT
        } else {
            n
        };
        for chunk in buf[..n].chunks(seg) {
            loop {
                match link.admit(dir, arrival, chunk.len()) {
                    Admit::Deliver { release, .. } => {
                        sched.push(release, chunk.len(), false, chunk.to_vec());
                        break;
                    }
                    Admit::Wait { until } => {
                        // Queue full: stop reading (the kernel buffers fill and the
                        // sender's TCP window closes), retry when there is room.
                        if !threads.sleep_until(until) {
                            break 'read;
                        }
                        arrival = Instant::now();
                    }
                    Admit::Drop => break, // streams are never dropped; defensive
                }
            }
        }
    }
    sched.close();
    let _ = writer.join();
}

fn write_loop(
    link: &Link,
    dir: Dir,
    sched: &Scheduler<Vec<u8>>,
    mut to: TcpStream,
    from: Option<TcpStream>,
    threads: &Threads,
) {
    let mut batch = Vec::new();
    let mut out = Vec::with_capacity(BATCH);
    while let Some(first) = sched.pop(threads) {
        // Chunks due together (after a delay step, the order rule releases a burst at
        // one instant) leave in one write, not one system call each.
        out.clear();
        out.extend_from_slice(&first.item);
        batch.push(first);
        while out.len() < BATCH
            && let Some(due) = sched.pop_due()
        {
            out.extend_from_slice(&due.item);
            batch.push(due);
        }
        if let Err(e) = to.write_all(&out) {
            tracing::debug!(link = %link.name, dir = dir.as_str(), "write failed, closing: {e}");
            let _ = to.shutdown(Shutdown::Both);
            sched.close(); // unblock a reader waiting for space
            if let Some(f) = &from {
                let _ = f.shutdown(Shutdown::Both);
            }
            return;
        }
        for due in batch.drain(..) {
            link.sent(dir, due.bytes, due.release, false);
        }
    }
    // Peer finished sending and everything was delivered: pass the FIN on.
    let _ = to.shutdown(Shutdown::Write);
}
