//! Live control: a tiny HTTP/1.1 server on a loopback address (one request per
//! connection, `Connection: close`, JSON responses).
//!
//! | request | effect |
//! |---|---|
//! | `GET /stats` | per link, per direction: packets, bytes, drops by reason, applied-delay mean/p50/p95/p99/max, send lateness |
//! | `GET /links` | link names |
//! | `PUT` or `POST /links/<link>/<forward\|reverse\|both>/profile` | body: a direction profile in TOML, or JSON if it starts with `{`; the next packet uses it |
//! | `POST /links/<link>/<forward\|reverse\|both>/outage?duration_ms=N` | silence the direction(s) from now for N ms |
//!
//! Errors: `400` with `{"error": "..."}` naming the field and the allowed values,
//! `404` for unknown links or paths, `405` for wrong methods.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::Arc;
use std::time::Duration;

use crate::profile::RawProfile;
use crate::relay::{DirSel, RelayError, Shared, Stop};

const MAX_HEADER: usize = 16 * 1024;
const MAX_BODY: usize = 1024 * 1024;

pub(crate) fn serve(listener: TcpListener, shared: Arc<Shared>, stop: Arc<Stop>) {
    for conn in listener.incoming() {
        if stop.stopped() {
            return;
        }
        match conn {
            Ok(s) => {
                if let Err(e) = handle(s, &shared) {
                    tracing::debug!("control connection: {e}");
                }
            }
            Err(e) => tracing::warn!("control accept: {e}"),
        }
    }
}

struct Request {
    method: String,
    path: String,
    query: String,
    body: Vec<u8>,
}

fn read_request(stream: &TcpStream) -> Result<Request, (u16, String)> {
    let bad = |m: &str| (400, m.to_string());
    let mut r = BufReader::new(stream.take((MAX_HEADER + MAX_BODY) as u64));
    let mut line = String::new();
    r.read_line(&mut line).map_err(|e| bad(&e.to_string()))?;
    let mut parts = line.split_whitespace();
    let (Some(method), Some(target)) = (parts.next(), parts.next()) else {
        return Err(bad(
            "malformed request line; expected `METHOD /path HTTP/1.1`",
        ));
    };
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let mut content_length = 0usize;
    let mut header_bytes = line.len();
    loop {
        let mut h = String::new();
        let n = r.read_line(&mut h).map_err(|e| bad(&e.to_string()))?;
        header_bytes += n;
        if header_bytes > MAX_HEADER {
            return Err((431, "headers too large".into()));
        }
        if n == 0 || h == "\r\n" || h == "\n" {
            break;
        }
        if let Some((k, v)) = h.split_once(':')
            && k.trim().eq_ignore_ascii_case("content-length")
        {
            content_length = v
                .trim()
                .parse()
                .map_err(|_| bad("Content-Length is not a number"))?;
        }
    }
    if content_length > MAX_BODY {
        return Err((413, format!("body larger than {MAX_BODY} bytes")));
    }
    let mut body = vec![0; content_length];
    r.read_exact(&mut body)
        .map_err(|e| bad(&format!("short body: {e}")))?;
    Ok(Request {
        method: method.to_string(),
        path: path.to_string(),
        query: query.to_string(),
        body,
    })
}

fn json_error(msg: &str) -> String {
    serde_json::json!({ "error": msg }).to_string()
}

fn route(req: &Request, shared: &Shared) -> (u16, String) {
    let segs: Vec<&str> = req.path.trim_matches('/').split('/').collect();
    let m = req.method.as_str();
    match (m, segs.as_slice()) {
        ("GET", ["stats"]) => match serde_json::to_string_pretty(&shared.stats()) {
            Ok(s) => (200, s),
            Err(e) => (500, json_error(&e.to_string())),
        },
        ("GET", ["links"]) => (
            200,
            serde_json::json!({ "links": shared.link_names() }).to_string(),
        ),
        (_, ["links", link, dir, action @ ("profile" | "outage")]) => {
            let Some(dirs) = DirSel::parse(dir) else {
                return (
                    400,
                    json_error(&format!(
                        "direction {dir:?}; allowed: forward, reverse, both"
                    )),
                );
            };
            let result = match (m, *action) {
                ("PUT" | "POST", "profile") => {
                    let text = match std::str::from_utf8(&req.body) {
                        Ok(t) => t,
                        Err(_) => return (400, json_error("body is not UTF-8")),
                    };
                    match RawProfile::parse(text) {
                        Ok(raw) => shared
                            .set_profile(link, dirs, &raw)
                            .map(|d| serde_json::json!({ "ok": true, "profile": d })),
                        Err(e) => Err(RelayError::Profile(e)),
                    }
                }
                ("POST", "outage") => {
                    let ms = req
                        .query
                        .split('&')
                        .find_map(|kv| kv.strip_prefix("duration_ms="))
                        .map(str::parse::<u64>);
                    match ms {
                        Some(Ok(ms)) if (1..=86_400_000).contains(&ms) => shared
                            .outage_now(link, dirs, Duration::from_millis(ms))
                            .map(|()| serde_json::json!({ "ok": true, "outage_ms": ms })),
                        _ => {
                            return (
                                400,
                                json_error(
                                    "query `duration_ms` required; allowed: integer 1..=86400000",
                                ),
                            );
                        }
                    }
                }
                _ => {
                    return (
                        405,
                        json_error("method not allowed; profile: PUT or POST, outage: POST"),
                    );
                }
            };
            match result {
                Ok(v) => (200, v.to_string()),
                Err(e @ RelayError::UnknownLink(_)) => (
                    404,
                    json_error(&format!(
                        "{e}; known links: {}",
                        shared.link_names().join(", ")
                    )),
                ),
                Err(e) => (400, json_error(&e.to_string())),
            }
        }
        _ => (
            404,
            json_error(
                "unknown path; see GET /stats, GET /links, PUT /links/<link>/<dir>/profile, POST /links/<link>/<dir>/outage?duration_ms=N",
            ),
        ),
    }
}

fn handle(mut stream: TcpStream, shared: &Shared) -> std::io::Result<()> {
    stream.set_read_timeout(Some(Duration::from_secs(2)))?;
    stream.set_write_timeout(Some(Duration::from_secs(2)))?;
    let (status, body) = match read_request(&stream) {
        Ok(req) => route(&req, shared),
        Err((s, m)) => (s, json_error(&m)),
    };
    let reason = match status {
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        413 => "Payload Too Large",
        431 => "Request Header Fields Too Large",
        _ => "Internal Server Error",
    };
    let head = format!(
        "HTTP/1.1 {status} {reason}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes())?;
    stream.write_all(body.as_bytes())?;
    stream.flush()
}

/// Minimal blocking HTTP client for the control interface (used by tests and tools).
pub fn request(
    addr: std::net::SocketAddr,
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
