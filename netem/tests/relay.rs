//! Socket-level tests of the TCP and UDP relays and the control interface
//! (127.0.0.1 only, ports chosen by the OS, every blocking call under a timeout).
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: failed setup should panic"
)]

mod common;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream, UdpSocket};
use std::time::{Duration, Instant};

use common::{UdpEcho, link};
use netem::control::request;
use netem::{ControlServer, DirSel, Proto, Relay, RelayConfig};

const T: Duration = Duration::from_secs(10);

/// Forward stats of link 0 once `done` holds (the writer counts a send just after
/// the bytes left, so a reader can see the data a moment before the counter).
fn forward_stats_when(
    relay: &Relay,
    done: impl Fn(&netem::stats::DirectionSnapshot) -> bool,
) -> netem::stats::DirectionSnapshot {
    let start = Instant::now();
    loop {
        let f = relay.handle().stats().links[0].forward.clone();
        if done(&f) || start.elapsed() > Duration::from_secs(2) {
            return f;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn tcp_keeps_order_under_jitter_and_applies_delay() {
    let sink = TcpListener::bind("127.0.0.1:0").unwrap();
    let jitter = "delay = { kind = \"uniform\", min_ms = 0, max_ms = 60 }";
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "j",
            Proto::Tcp,
            sink.local_addr().unwrap(),
            jitter,
            jitter,
        )],
        ..Default::default()
    })
    .unwrap();
    let mut client =
        TcpStream::connect_timeout(&relay.handle().listen_addr("j").unwrap(), T).unwrap();
    let (mut server, _) = sink.accept().unwrap();
    server.set_read_timeout(Some(T)).unwrap();
    let n = 400u32;
    let writer = std::thread::spawn(move || {
        for i in 0..n {
            client.write_all(&i.to_le_bytes()).unwrap();
            std::thread::sleep(Duration::from_micros(500));
        }
        client
    });
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while got.len() < n as usize * 4 {
        let k = server.read(&mut buf).unwrap();
        assert!(k > 0, "stream closed early");
        got.extend_from_slice(&buf[..k]);
    }
    drop(writer.join().unwrap());
    let values: Vec<u32> = got
        .chunks(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    assert_eq!(
        values,
        (0..n).collect::<Vec<_>>(),
        "stream reordered or corrupted"
    );
    let f = &forward_stats_when(&relay, |f| f.bytes_out == u64::from(n) * 4);
    assert_eq!(f.bytes_out, u64::from(n) * 4);
    // Jitter of 0-60 ms was really applied (mean 30 ms, plus holds behind earlier chunks).
    assert!(
        f.applied_delay.mean_ms > 20.0 && f.applied_delay.max_ms <= 61.0,
        "{:?}",
        f.applied_delay
    );
}

fn udp_inversions(reorder: bool) -> (usize, usize) {
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    sink.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let text =
        format!("delay = {{ kind = \"uniform\", min_ms = 0, max_ms = 40 }}\nreorder = {reorder}");
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "u",
            Proto::Udp,
            sink.local_addr().unwrap(),
            &text,
            &text,
        )],
        ..Default::default()
    })
    .unwrap();
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = relay.handle().listen_addr("u").unwrap();
    for i in 0..300u32 {
        client.send_to(&i.to_le_bytes(), to).unwrap();
        std::thread::sleep(Duration::from_micros(300));
    }
    let mut seen = Vec::new();
    let mut buf = [0u8; 16];
    while let Ok(k) = sink.recv(&mut buf) {
        assert_eq!(k, 4);
        seen.push(u32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]));
    }
    (seen.windows(2).filter(|w| w[1] < w[0]).count(), seen.len())
}

#[test]
fn udp_reorders_only_when_asked() {
    // Under heavy load the kernel may drop a few datagrams at a socket buffer; order
    // is what is checked here.
    let (inv, n) = udp_inversions(false);
    assert!(n >= 250, "{n} of 300 arrived");
    assert_eq!(inv, 0, "datagrams reordered without reorder = true");
    let (inv, n) = udp_inversions(true);
    assert!(n >= 250, "{n} of 300 arrived");
    assert!(
        inv > 30,
        "only {inv} inversions with reorder = true and 0-40 ms jitter"
    );
}

#[test]
fn udp_replies_route_back_to_each_client() {
    let echo = UdpEcho::start();
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "e",
            Proto::Udp,
            echo.addr,
            "delay = { kind = \"constant\", ms = 5 }",
            "",
        )],
        ..Default::default()
    })
    .unwrap();
    let to = relay.handle().listen_addr("e").unwrap();
    let clients: Vec<UdpSocket> = (0..3)
        .map(|_| UdpSocket::bind("127.0.0.1:0").unwrap())
        .collect();
    for (i, c) in clients.iter().enumerate() {
        c.set_read_timeout(Some(T)).unwrap();
        c.send_to(format!("client {i}").as_bytes(), to).unwrap();
    }
    for (i, c) in clients.iter().enumerate() {
        let mut buf = [0u8; 64];
        let (k, from) = c.recv_from(&mut buf).unwrap();
        assert_eq!(from, to);
        assert_eq!(&buf[..k], format!("client {i}").as_bytes());
    }
}

#[test]
fn udp_rate_limit_tail_drops_and_loss_is_counted() {
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    sink.set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    // 800 kbit/s = 100 kB/s; queue 10 kB = 10 datagrams of 1000 B.
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "r",
            Proto::Udp,
            sink.local_addr().unwrap(),
            "rate_kbit = 800\nqueue_bytes = 10000",
            "",
        )],
        ..Default::default()
    })
    .unwrap();
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = relay.handle().listen_addr("r").unwrap();
    let start = Instant::now();
    for _ in 0..500 {
        client.send_to(&[7u8; 1000], to).unwrap();
        std::thread::sleep(Duration::from_micros(100)); // ~80 Mbit/s offered: far above the rate
    }
    let blast = start.elapsed();
    let mut got = 0usize;
    let mut buf = [0u8; 2000];
    while sink.recv(&mut buf).is_ok() {
        got += 1;
    }
    let s = relay.handle().stats();
    let f = &s.links[0].forward;
    // The kernel may drop a few at the relay's socket buffer under load; those never arrive.
    assert!(f.packets_in >= 400, "{f:?}");
    assert_eq!(f.drops_queue + f.packets_out, f.packets_in, "{f:?}");
    assert_eq!(got as u64, f.packets_out);
    // At most the queue plus what the link drained while we were sending.
    let drained = (blast.as_secs_f64() * 100.0).ceil() as usize;
    assert!(got <= 11 + drained, "{got} delivered in {blast:?}");
    assert!(got >= 10);

    // Bernoulli loss 50 % on a second relay: drops counted as loss.
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "l",
            Proto::Udp,
            sink.local_addr().unwrap(),
            "loss = { kind = \"bernoulli\", p = 0.5 }",
            "",
        )],
        ..Default::default()
    })
    .unwrap();
    let to = relay.handle().listen_addr("l").unwrap();
    for _ in 0..400 {
        client.send_to(&[1u8; 10], to).unwrap();
        std::thread::sleep(Duration::from_micros(100));
    }
    std::thread::sleep(Duration::from_millis(200));
    let f = relay.handle().stats().links[0].forward.clone();
    assert_eq!(f.packets_in, 400);
    assert_eq!(f.drops_loss + f.packets_out, 400);
    assert!((140..=260).contains(&f.drops_loss), "{}", f.drops_loss);
}

#[test]
fn tcp_rate_limit_paces_the_stream_without_loss() {
    let sink = TcpListener::bind("127.0.0.1:0").unwrap();
    // 8000 kbit/s = 1 MB/s.
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "r",
            Proto::Tcp,
            sink.local_addr().unwrap(),
            "rate_kbit = 8000\nqueue_bytes = 65536",
            "",
        )],
        ..Default::default()
    })
    .unwrap();
    let mut client =
        TcpStream::connect_timeout(&relay.handle().listen_addr("r").unwrap(), T).unwrap();
    let (mut server, _) = sink.accept().unwrap();
    server.set_read_timeout(Some(T)).unwrap();
    let total = 2_000_000usize;
    let writer = std::thread::spawn(move || {
        let data: Vec<u8> = (0..total).map(|i| (i % 251) as u8).collect();
        client.write_all(&data).unwrap();
        client
    });
    let start = Instant::now();
    let mut got = Vec::with_capacity(total);
    let mut buf = vec![0u8; 65536];
    while got.len() < total {
        let k = server.read(&mut buf).unwrap();
        assert!(k > 0);
        got.extend_from_slice(&buf[..k]);
    }
    let took = start.elapsed();
    drop(writer.join().unwrap());
    assert!(
        got.iter().enumerate().all(|(i, b)| *b == (i % 251) as u8),
        "stream corrupted"
    );
    // 2 MB at 1 MB/s: never faster than the rate allows.
    assert!(took >= Duration::from_millis(1900), "{took:?}");
    let f = forward_stats_when(&relay, |f| f.bytes_out == total as u64);
    assert_eq!(f.bytes_out, total as u64);
    assert_eq!(f.drops_queue + f.drops_loss + f.drops_overflow, 0);
}

#[test]
fn profile_change_through_control_takes_effect_on_next_packet() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("packets.csv");
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    sink.set_read_timeout(Some(T)).unwrap();
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "c",
            Proto::Udp,
            sink.local_addr().unwrap(),
            "delay = { kind = \"constant\", ms = 300 }",
            "",
        )],
        log: Some(log.clone()),
        ..Default::default()
    })
    .unwrap();
    let control =
        ControlServer::start("127.0.0.1:0".parse().unwrap(), relay.handle().clone()).unwrap();
    let ctl = control.addr();
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = relay.handle().listen_addr("c").unwrap();
    let mut buf = [0u8; 16];

    let t = Instant::now();
    client.send_to(b"a", to).unwrap();
    sink.recv(&mut buf).unwrap();
    let first = t.elapsed();
    assert!(first >= Duration::from_millis(300), "{first:?}");

    let (status, body) = request(
        ctl,
        "PUT",
        "/links/c/forward/profile",
        "delay = { kind = \"constant\", ms = 20 }",
    )
    .unwrap();
    assert_eq!(status, 200, "{body}");
    let t = Instant::now();
    client.send_to(b"b", to).unwrap();
    sink.recv(&mut buf).unwrap();
    let second = t.elapsed();
    assert!(
        second >= Duration::from_millis(20) && second < Duration::from_millis(250),
        "{second:?}"
    );

    // JSON works too, on both directions.
    let (status, body) = request(
        ctl,
        "POST",
        "/links/c/both/profile",
        r#"{"preset": "rtt-200"}"#,
    )
    .unwrap();
    assert_eq!(status, 200, "{body}");
    client.send_to(b"c", to).unwrap();
    sink.recv(&mut buf).unwrap();

    // The log shows exactly 300 ms, then 20 ms from the very next packet, then 100 ms.
    drop(relay);
    let text = std::fs::read_to_string(&log).unwrap();
    let delays: Vec<&str> = text
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap())
        .collect();
    assert_eq!(delays, ["300000", "20000", "100000"], "{text}");
    assert!(
        text.starts_with("link,direction,seq,arrival_us,bytes,verdict,delay_us\nc,forward,1,"),
        "{text}"
    );
}

#[test]
fn control_reports_stats_and_rejects_bad_requests() {
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    let relay = Relay::start(RelayConfig {
        links: vec![link(
            "s",
            Proto::Udp,
            sink.local_addr().unwrap(),
            "delay = { kind = \"constant\", ms = 2 }",
            "",
        )],
        ..Default::default()
    })
    .unwrap();
    let control =
        ControlServer::start("127.0.0.1:0".parse().unwrap(), relay.handle().clone()).unwrap();
    let ctl = control.addr();
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    for _ in 0..20 {
        client
            .send_to(&[0u8; 100], relay.handle().listen_addr("s").unwrap())
            .unwrap();
    }
    forward_stats_when(&relay, |f| f.packets_out == 20);
    let (status, body) = request(ctl, "GET", "/stats", "").unwrap();
    assert_eq!(status, 200);
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    let f = &v["links"][0]["forward"];
    assert_eq!(f["packets_out"], 20);
    assert_eq!(f["bytes_out"], 2000);
    let p50 = f["applied_delay"]["p50_ms"].as_f64().unwrap();
    assert!((p50 - 2.0).abs() < 0.01, "{p50}");
    assert!(f["applied_delay"]["p99_ms"].is_number() && f["applied_delay"]["p95_ms"].is_number());
    assert_eq!(v["links"][0]["reverse"]["packets_in"], 0);

    let cases = [
        (
            "PUT",
            "/links/s/forward/profile",
            "delay = { kind = \"normal\", mean_ms = 1, jitter_ms = 1, correlation = 3 }",
            400,
            "delay.correlation",
        ),
        (
            "PUT",
            "/links/s/forward/profile",
            "loss = { kind = \"gilbert\" }",
            400,
            "gilbert-elliott",
        ),
        (
            "PUT",
            "/links/s/sideways/profile",
            "",
            400,
            "forward, reverse, both",
        ),
        (
            "PUT",
            "/links/nope/forward/profile",
            "",
            404,
            "known links: s",
        ),
        ("POST", "/links/s/forward/outage", "", 400, "duration_ms"),
        ("GET", "/links/s/forward/profile", "", 405, "PUT or POST"),
        ("GET", "/nothing", "", 404, "GET /stats"),
    ];
    for (m, path, body, code, needle) in cases {
        let (status, resp) = request(ctl, m, path, body).unwrap();
        assert_eq!(status, code, "{m} {path}: {resp}");
        assert!(resp.contains(needle), "{m} {path}: {resp}");
    }
    // Garbage instead of HTTP gets a 400, and the server keeps serving.
    let mut s = TcpStream::connect(ctl).unwrap();
    s.set_read_timeout(Some(T)).unwrap();
    s.write_all(b"\r\n\r\n").unwrap();
    let mut resp = String::new();
    s.read_to_string(&mut resp).unwrap();
    assert!(resp.starts_with("HTTP/1.1 400"), "{resp}");
    assert_eq!(request(ctl, "GET", "/links", "").unwrap().0, 200);
    // The relay API rejects the same way.
    let bad = netem::RawProfile {
        duplicate: Some(7.0),
        ..Default::default()
    };
    assert!(
        relay
            .handle()
            .set_profile("s", DirSel::Both, &bad)
            .unwrap_err()
            .to_string()
            .contains("profile.duplicate")
    );
}

/// Send `raw` bytes to the control address and read the whole answer.
fn raw_exchange(ctl: std::net::SocketAddr, raw: &[u8]) -> String {
    let mut s = TcpStream::connect_timeout(&ctl, T).unwrap();
    s.set_read_timeout(Some(T)).unwrap();
    s.write_all(raw).unwrap();
    let mut resp = Vec::new();
    s.read_to_end(&mut resp).unwrap();
    String::from_utf8_lossy(&resp).into_owned()
}

#[test]
fn control_limits_bodies_and_headers_and_survives_malformed_requests() {
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut relay = Relay::start(RelayConfig {
        links: vec![link("s", Proto::Udp, sink.local_addr().unwrap(), "", "")],
        ..Default::default()
    })
    .unwrap();
    let control =
        ControlServer::start("127.0.0.1:0".parse().unwrap(), relay.handle().clone()).unwrap();
    let ctl = control.addr();
    let path = "/links/s/forward/profile";

    // A body over 1 MiB: declared and sent, declared only, or chunked.
    let big = "#".repeat(2 * 1024 * 1024);
    let (status, resp) = request(ctl, "PUT", path, &big).unwrap();
    assert_eq!(status, 413, "{resp}");
    assert!(
        resp.contains("\"error\"") && resp.contains("1048576"),
        "{resp}"
    );
    let resp = raw_exchange(
        ctl,
        format!("PUT {path} HTTP/1.1\r\nContent-Length: 2000000\r\nConnection: close\r\n\r\n")
            .as_bytes(),
    );
    assert!(resp.starts_with("HTTP/1.1 413"), "{resp}");
    let chunk = "#".repeat(64 * 1024);
    let mut chunked =
        format!("PUT {path} HTTP/1.1\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n");
    for _ in 0..20 {
        chunked.push_str(&format!("{:x}\r\n{chunk}\r\n", chunk.len()));
    }
    chunked.push_str("0\r\n\r\n");
    let resp = raw_exchange(ctl, chunked.as_bytes());
    assert!(
        resp.starts_with("HTTP/1.1 413") && resp.contains("1048576"),
        "{resp}"
    );

    // A chunked body within the limit is read like any other.
    let resp = raw_exchange(
        ctl,
        format!(
            "PUT {path} HTTP/1.1\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n\
             12\r\npreset = \"rtt-200\"\r\n0\r\n\r\n"
        )
        .as_bytes(),
    );
    assert!(
        resp.starts_with("HTTP/1.1 200") && resp.contains("constant 100 ms"),
        "{resp}"
    );

    // Headers over 16 KiB.
    let resp = raw_exchange(
        ctl,
        format!(
            "GET /links HTTP/1.1\r\nX-Padding: {}\r\nConnection: close\r\n\r\n",
            "p".repeat(20 * 1024)
        )
        .as_bytes(),
    );
    assert!(
        resp.starts_with("HTTP/1.1 431") && resp.contains("16384"),
        "{resp}"
    );

    // A Content-Length that is not a number, a body that is not UTF-8.
    let resp = raw_exchange(
        ctl,
        format!("PUT {path} HTTP/1.1\r\nContent-Length: lots\r\nConnection: close\r\n\r\n")
            .as_bytes(),
    );
    assert!(
        resp.starts_with("HTTP/1.1 400") && resp.contains("Content-Length"),
        "{resp}"
    );
    let mut raw = format!("PUT {path} HTTP/1.1\r\nContent-Length: 2\r\nConnection: close\r\n\r\n")
        .into_bytes();
    raw.extend_from_slice(&[0xff, 0xfe]);
    let resp = raw_exchange(ctl, &raw);
    assert!(
        resp.starts_with("HTTP/1.1 400") && resp.contains("UTF-8"),
        "{resp}"
    );

    // Not HTTP: a request line without a version, a header without a colon.
    for raw in [
        "GET /links\r\n\r\n",
        "GET /links HTTP/1.1\r\nno colon here\r\n\r\n",
    ] {
        let resp = raw_exchange(ctl, raw.as_bytes());
        assert!(resp.starts_with("HTTP/1.1 400"), "{raw:?}: {resp}");
    }
    assert_eq!(request(ctl, "GET", "/links", "").unwrap().0, 200);

    // A body declared absurdly large is left unanswered (tiny_http would abort the
    // process allocating a buffer to discard it), and the server goes on.
    let mut absurd = TcpStream::connect_timeout(&ctl, T).unwrap();
    absurd
        .write_all(
            format!(
                "PUT {path} HTTP/1.1\r\nContent-Length: 99999999999999999\r\nConnection: close\r\n\r\n"
            )
            .as_bytes(),
        )
        .unwrap();
    absurd
        .set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    assert!(absurd.read(&mut [0u8; 64]).is_err(), "an answer came back");
    assert_eq!(request(ctl, "GET", "/links", "").unwrap().0, 200);

    // A client stalled mid-body holds neither the server nor the shutdown.
    let mut stalled = TcpStream::connect_timeout(&ctl, T).unwrap();
    stalled
        .write_all(
            format!(
                "PUT {path} HTTP/1.1\r\nContent-Length: 5000\r\n\r\n{}",
                "#".repeat(2000)
            )
            .as_bytes(),
        )
        .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(request(ctl, "GET", "/links", "").unwrap().0, 200);
    let t = Instant::now();
    drop(control);
    relay.shutdown();
    assert!(
        t.elapsed() < Duration::from_millis(500),
        "{:?}",
        t.elapsed()
    );
    drop(stalled);
}

#[test]
fn udp_outage_silences_link_for_its_duration() {
    let echo = UdpEcho::start();
    let relay = Relay::start(RelayConfig {
        links: vec![link("o", Proto::Udp, echo.addr, "", "")],
        ..Default::default()
    })
    .unwrap();
    let control =
        ControlServer::start("127.0.0.1:0".parse().unwrap(), relay.handle().clone()).unwrap();
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    client
        .set_read_timeout(Some(Duration::from_millis(30)))
        .unwrap();
    let to = relay.handle().listen_addr("o").unwrap();
    let start = Instant::now();
    let mut outage_at = None;
    let mut replies = Vec::new();
    let mut buf = [0u8; 8];
    for i in 0..120u64 {
        if i == 40 {
            let (st, _) = request(
                control.addr(),
                "POST",
                "/links/o/forward/outage?duration_ms=1000",
                "",
            )
            .unwrap();
            assert_eq!(st, 200);
            outage_at = Some(start.elapsed());
        }
        client.send_to(&i.to_le_bytes(), to).unwrap();
        if client.recv(&mut buf).is_ok() {
            replies.push((start.elapsed(), u64::from_le_bytes(buf)));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let o = outage_at.unwrap();
    let during = replies
        .iter()
        .filter(|(t, _)| *t > o && *t < o + Duration::from_millis(1000))
        .count();
    assert_eq!(during, 0, "replies during the outage: {replies:?}");
    assert!(
        replies
            .iter()
            .any(|(t, _)| *t > o + Duration::from_millis(1000)),
        "link did not recover"
    );
    assert!(relay.handle().stats().links[0].forward.drops_outage > 10);
}
