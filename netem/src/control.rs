//! Live control: an HTTP/1.1 server on a loopback address, served by the
//! [`tiny_http`] crate, with JSON responses.
//!
//! | request | effect |
//! |---|---|
//! | `GET /stats` | per link, per direction: packets, bytes, drops by reason, applied-delay mean/p50/p95/p99/max, send lateness |
//! | `GET /links` | link names |
//! | `PUT` or `POST /links/<link>/<forward\|reverse\|both>/profile` | body: a direction profile in TOML, or JSON if it starts with `{`; the next packet uses it |
//! | `POST /links/<link>/<forward\|reverse\|both>/outage?duration_ms=N` | silence the direction(s) from now for N ms |
//! | `PUT` or `POST /links/<link>/<forward\|reverse\|both>/rate?kbit=N` | set the capacity to N kbit/s from now, keeping the rest of the profile |
//! | `PUT` or `POST /links/<link>/<forward\|reverse\|both>/rate` | body (TOML, or JSON if it starts with `{`): exactly one of `rate_kbit = N`, `rate_steps = [{ at_s = 0, kbit = … }, …]` (times from now, the last step holds), `rate_trace = "FILE"` (a Mahimahi trace, from now; a relative path is relative to the relay's working directory), and optionally `queue_bytes` (unset: the direction's current queue) |
//!
//! A rate change keeps the delay, loss and outages of the profile and only replaces
//! its capacity; `GET /stats` then shows it in `profile` and `capacity_kbit`. Bytes
//! admitted before the change keep their release time (they were already scheduled);
//! new bytes queue behind them at the new capacity.
//!
//! Errors carry `{"error": "..."}` naming what was wrong: `400` for a bad field (with
//! the allowed values), a body that is not UTF-8 or a `Content-Length` that is not a
//! number; `404` for unknown links or paths; `405` for wrong methods; `413` for a body
//! over 1 MiB (tiny_http then reads and discards the rest of it as it arrives); `431`
//! for headers over 16 KiB (checked once tiny_http has read them: it buffers headers of
//! any size). A request that is not HTTP at all (no request line, a header without a
//! colon) is answered by tiny_http itself: `400` with an empty body, and the connection
//! is closed. A request declaring a body over 64 MiB is left unanswered: tiny_http
//! would allocate the whole declared length to discard it, and abort the process.
//!
//! [`ControlServer::start`] serves a running relay through its [`RelayHandle`]; the
//! serving thread waits for requests in slices of 50 ms and returns once the server
//! is dropped. Each request is handled on a short-lived thread of its own: tiny_http has no
//! socket timeouts, so a client that stalls mid-body holds that thread only, never the
//! server or the relay's shutdown.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tiny_http::{Header, Request, Response, Server};

use crate::profile::{RawProfile, RawRate};
use crate::relay::{DirSel, RelayError, RelayHandle};

const MAX_HEADER: usize = 16 * 1024;
const MAX_BODY: usize = 1024 * 1024;
/// Above this declared body length a request is never dropped: tiny_http 0.12 discards
/// an unread body on drop into one buffer of the whole remaining length (tiny-http
/// issue #252), and an allocation that large fails and aborts the process.
const MAX_DISCARD: usize = 64 * 1024 * 1024;
/// How long the serving thread waits for a request before it looks at the stop flag.
const POLL: Duration = Duration::from_millis(50);
/// Pause before serving again after tiny_http's accept thread gave up (e.g. `EMFILE`).
const RESTART_AFTER: Duration = Duration::from_secs(1);

/// The control interface could not be started.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// Its address could not be bound.
    #[error("control interface: cannot listen on {addr}: {error}")]
    Bind {
        /// Address.
        addr: SocketAddr,
        /// Cause.
        error: std::io::Error,
    },
    /// Its thread could not be spawned.
    #[error("control interface: cannot spawn its thread: {0}")]
    Spawn(std::io::Error),
}

/// The HTTP control interface of a relay, served until dropped.
#[derive(Debug)]
pub struct ControlServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl ControlServer {
    /// Bind `addr` and serve `relay` from a thread of its own.
    pub fn start(addr: SocketAddr, relay: RelayHandle) -> Result<Self, ControlError> {
        let bind_err = |error| ControlError::Bind { addr, error };
        let listener = TcpListener::bind(addr).map_err(bind_err)?;
        let bound = listener.local_addr().map_err(bind_err)?;
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::Builder::new()
            .name("netem-control".into())
            .spawn(move || serve(&listener, &relay, &s))
            .map_err(ControlError::Spawn)?;
        Ok(Self {
            addr: bound,
            stop,
            thread: Some(thread),
        })
    }

    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

impl Drop for ControlServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Serve until `stop`, serving again after [`RESTART_AFTER`] when accepting fails.
fn serve(listener: &TcpListener, relay: &RelayHandle, stop: &AtomicBool) {
    let stopped = || stop.load(Ordering::Acquire);
    while !stopped() {
        // tiny_http takes the listener; a clone keeps the socket for a restart.
        match listener.try_clone() {
            Ok(l) => match Server::from_listener(l, None) {
                Ok(server) => serve_until_error(&server, relay, stop),
                Err(e) => tracing::warn!("control: cannot serve: {e}"),
            },
            Err(e) => tracing::warn!("control: cannot serve: {e}"),
        }
        let again = Instant::now() + RESTART_AFTER;
        while !stopped() && Instant::now() < again {
            std::thread::sleep(POLL);
        }
    }
}

/// Hand each request to a thread of its own until `stop` or accepting fails.
fn serve_until_error(server: &Server, relay: &RelayHandle, stop: &AtomicBool) {
    while !stop.load(Ordering::Acquire) {
        match server.recv_timeout(POLL) {
            Ok(Some(req)) => {
                if let Some(n) = req.body_length()
                    && n > MAX_DISCARD
                {
                    tracing::warn!("control: a request declares a {n}-byte body; left unanswered");
                    // Leaks the connection (its descriptors, and the tiny_http thread of
                    // a keep-alive one) rather than risk the abort; no honest client
                    // sends this.
                    std::mem::forget(req);
                    continue;
                }
                let relay = relay.clone();
                let spawned = std::thread::Builder::new()
                    .name("netem-control-request".into())
                    .spawn(move || handle(req, &relay));
                if let Err(e) = spawned {
                    tracing::warn!("control: cannot spawn a request thread: {e}");
                }
            }
            Ok(None) => {}
            Err(e) => {
                tracing::warn!("control accept: {e}; serving again in {RESTART_AFTER:?}");
                return;
            }
        }
    }
}

/// The body, at most [`MAX_BODY`] bytes, or the status and message to refuse it with.
fn read_body(req: &mut Request) -> Result<Vec<u8>, (u16, String)> {
    let header_bytes: usize = req.url().len()
        + req
            .headers()
            .iter()
            .map(|h| h.field.as_str().len() + h.value.len() + 4)
            .sum::<usize>();
    if header_bytes > MAX_HEADER {
        return Err((431, format!("headers larger than {MAX_HEADER} bytes")));
    }
    // tiny_http treats an unparsable Content-Length as "no body".
    let has = |name| req.headers().iter().any(|h| h.field.equiv(name));
    if req.body_length().is_none() && has("Content-Length") && !has("Transfer-Encoding") {
        return Err((400, "Content-Length is not a number".into()));
    }
    let too_large = || (413, format!("body larger than {MAX_BODY} bytes"));
    if req.body_length().is_some_and(|n| n > MAX_BODY) {
        return Err(too_large());
    }
    let mut body = Vec::new();
    req.as_reader()
        .take(MAX_BODY as u64 + 1)
        .read_to_end(&mut body)
        .map_err(|e| (400, format!("cannot read the body: {e}")))?;
    if body.len() > MAX_BODY {
        return Err(too_large());
    }
    Ok(body)
}

fn json_error(msg: &str) -> String {
    serde_json::json!({ "error": msg }).to_string()
}

/// Answer a request: its status and JSON body.
fn route(m: &str, target: &str, body: &[u8], relay: &RelayHandle) -> (u16, String) {
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let segs: Vec<&str> = path.trim_matches('/').split('/').collect();
    match (m, segs.as_slice()) {
        ("GET", ["stats"]) => get_stats(relay),
        ("GET", ["links"]) => (
            200,
            serde_json::json!({ "links": relay.link_names() }).to_string(),
        ),
        (_, ["links", link, dir, action @ ("profile" | "outage" | "rate")]) => {
            link_request(m, link, dir, action, query, body, relay)
        }
        _ => (
            404,
            json_error(
                "unknown path; see GET /stats, GET /links, PUT /links/<link>/<dir>/profile, PUT /links/<link>/<dir>/rate, POST /links/<link>/<dir>/outage?duration_ms=N",
            ),
        ),
    }
}

/// `GET /stats`: the relay's stats as pretty JSON.
fn get_stats(relay: &RelayHandle) -> (u16, String) {
    match serde_json::to_string_pretty(&relay.stats()) {
        Ok(s) => (200, s),
        Err(e) => (500, json_error(&e.to_string())),
    }
}

/// `/links/<link>/<dir>/<action>`: check the direction and method, then act.
fn link_request(
    m: &str,
    link: &str,
    dir: &str,
    action: &str,
    query: &str,
    body: &[u8],
    relay: &RelayHandle,
) -> (u16, String) {
    let Some(dirs) = DirSel::parse(dir) else {
        return (
            400,
            json_error(&format!(
                "direction {dir:?}; allowed: forward, reverse, both"
            )),
        );
    };
    match (m, action) {
        ("PUT" | "POST", "profile") => put_profile(link, dirs, body, relay),
        ("POST", "outage") => post_outage(link, dirs, query, relay),
        ("PUT" | "POST", "rate") => put_rate(link, dirs, query, body, relay),
        _ => (
            405,
            json_error("method not allowed; profile and rate: PUT or POST, outage: POST"),
        ),
    }
}

/// `PUT`/`POST /links/<link>/<dir>/profile`: replace the profile with the body's.
fn put_profile(link: &str, dirs: DirSel, body: &[u8], relay: &RelayHandle) -> (u16, String) {
    let Ok(text) = std::str::from_utf8(body) else {
        return (400, json_error("body is not UTF-8"));
    };
    let result = RawProfile::parse(text)
        .map_err(RelayError::Profile)
        .and_then(|raw| relay.set_profile(link, dirs, &raw))
        .map(|d| serde_json::json!({ "ok": true, "profile": d }));
    link_reply(result, relay)
}

/// `PUT`/`POST /links/<link>/<dir>/rate[?kbit=N]`: change the capacity from now.
fn put_rate(
    link: &str,
    dirs: DirSel,
    query: &str,
    body: &[u8],
    relay: &RelayHandle,
) -> (u16, String) {
    let Ok(text) = std::str::from_utf8(body) else {
        return (400, json_error("body is not UTF-8"));
    };
    let raw = match rate_from_query(query) {
        Ok(None) => RawRate::parse(text),
        Ok(Some(_)) if !text.trim().is_empty() => {
            return (
                400,
                json_error("give the rate in the query (`?kbit=N`) or in the body, not both"),
            );
        }
        Ok(Some(raw)) => Ok(raw),
        Err(msg) => return (400, json_error(&msg)),
    };
    let result = raw
        .map_err(RelayError::Profile)
        .and_then(|raw| relay.set_rate(link, dirs, &raw))
        .map(|set| {
            let per_dir: serde_json::Map<String, serde_json::Value> = set
                .into_iter()
                .map(|(d, s)| (d.as_str().to_string(), s.into()))
                .collect();
            serde_json::json!({ "ok": true, "rate": per_dir })
        });
    link_reply(result, relay)
}

/// The rate of a `?kbit=N[&queue_bytes=Q]` query (`None` without `kbit`).
fn rate_from_query(query: &str) -> Result<Option<RawRate>, String> {
    let get = |key: &str| {
        query
            .split('&')
            .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
    };
    let Some(kbit) = get("kbit") else {
        return match get("queue_bytes") {
            Some(_) => {
                Err("query `queue_bytes` needs `kbit`, e.g. ?kbit=800&queue_bytes=65536".into())
            }
            None => Ok(None),
        };
    };
    let kbit = kbit.parse::<f64>().map_err(|_| {
        format!("query `kbit` = {kbit:?} is not a number; allowed: 1 ≤ kbit/s ≤ 100000000")
    })?;
    let queue_bytes = get("queue_bytes")
        .map(|q| {
            q.parse::<u64>().map_err(|_| {
                format!("query `queue_bytes` = {q:?} is not an integer; allowed: ≥ 1500")
            })
        })
        .transpose()?;
    Ok(Some(RawRate {
        rate_kbit: Some(kbit),
        queue_bytes,
        ..RawRate::default()
    }))
}

/// `POST /links/<link>/<dir>/outage?duration_ms=N`: silence the link from now.
fn post_outage(link: &str, dirs: DirSel, query: &str, relay: &RelayHandle) -> (u16, String) {
    let ms = query
        .split('&')
        .find_map(|kv| kv.strip_prefix("duration_ms="))
        .map(str::parse::<u64>);
    let Some(Ok(ms @ 1..=86_400_000)) = ms else {
        return (
            400,
            json_error("query `duration_ms` required; allowed: integer 1..=86400000"),
        );
    };
    let result = relay
        .outage_now(link, dirs, Duration::from_millis(ms))
        .map(|()| serde_json::json!({ "ok": true, "outage_ms": ms }));
    link_reply(result, relay)
}

/// The response to a link request: `404` listing the known links for an unknown one.
fn link_reply(result: Result<serde_json::Value, RelayError>, relay: &RelayHandle) -> (u16, String) {
    match result {
        Ok(v) => (200, v.to_string()),
        Err(e @ RelayError::UnknownLink(_)) => (
            404,
            json_error(&format!(
                "{e}; known links: {}",
                relay.link_names().join(", ")
            )),
        ),
        Err(e) => (400, json_error(&e.to_string())),
    }
}

fn handle(mut req: Request, relay: &RelayHandle) {
    let (status, body) = match read_body(&mut req) {
        Ok(body) => route(req.method().as_str(), req.url(), &body, relay),
        Err((s, m)) => (s, json_error(&m)),
    };
    let mut response = Response::from_string(body)
        .with_status_code(status)
        // Always `Content-Length`, never chunked, however large `/stats` grows.
        .with_chunked_threshold(usize::MAX);
    if let Ok(h) = Header::from_bytes("Content-Type", "application/json") {
        response.add_header(h);
    }
    if let Err(e) = req.respond(response) {
        tracing::debug!("control response: {e}");
    }
}

/// Minimal blocking HTTP client for the control interface (used by tests and tools).
pub fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: &str,
) -> std::io::Result<(u16, String)> {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(2))?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )?;
    let mut resp = String::new();
    s.read_to_string(&mut resp)?;
    let status = resp
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = resp
        .split_once("\r\n\r\n")
        .map(|x| x.1.to_string())
        .unwrap_or_default();
    Ok((status, body))
}
