//! Zero-delay relay overhead on loopback (divan).
//!
//! `cargo bench -p netem --bench relay`
//! - `tcp_throughput`: 16 MiB pushed through a TCP link with a passthrough profile
//!   (divan prints the throughput), and `direct` the same without the relay.
//! - `tcp_one_way_latency`: one 64-byte message client → relay → server, both ends on
//!   the bench thread; the median is the p50 one-way latency; subtract `direct`.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: failed setup should panic"
)]

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use divan::Bencher;
use divan::counter::BytesCount;
use netem::{LinkConfig, Profile, Proto, Relay, RelayConfig};

fn main() {
    divan::main();
}

/// A connected (client, server) pair, through a zero-delay relay or direct.
fn pair(through_relay: bool) -> (Option<Relay>, TcpStream, TcpStream) {
    let sink = TcpListener::bind("127.0.0.1:0").unwrap();
    let (relay, addr) = if through_relay {
        let relay = Relay::start(RelayConfig {
            links: vec![LinkConfig {
                name: "b".into(),
                proto: Proto::Tcp,
                listen: "127.0.0.1:0".parse().unwrap(),
                upstream: sink.local_addr().unwrap(),
                forward: Profile::passthrough(),
                reverse: Profile::passthrough(),
                seed: 1,
            }],
            ..Default::default()
        })
        .unwrap();
        let a = relay.handle().listen_addr("b").unwrap();
        (Some(relay), a)
    } else {
        (None, sink.local_addr().unwrap())
    };
    let client = TcpStream::connect(addr).unwrap();
    let (server, _) = sink.accept().unwrap();
    client.set_nodelay(true).unwrap();
    server.set_nodelay(true).unwrap();
    (relay, client, server)
}

const CHUNK: usize = 16 << 20;

#[divan::bench(args = [true, false], sample_count = 20, sample_size = 1)]
fn tcp_throughput(bencher: Bencher, through_relay: bool) {
    let (relay, mut client, mut server) = pair(through_relay);
    let got = Arc::new(AtomicU64::new(0));
    let g = got.clone();
    let reader = std::thread::spawn(move || {
        let mut buf = vec![0u8; 256 * 1024];
        while let Ok(n) = server.read(&mut buf) {
            if n == 0 {
                break;
            }
            g.fetch_add(n as u64, Ordering::Release);
        }
    });
    let data = vec![0xa5u8; CHUNK];
    let mut target = 0u64;
    bencher.counter(BytesCount::new(CHUNK)).bench_local(|| {
        client.write_all(&data).unwrap();
        target += CHUNK as u64;
        while got.load(Ordering::Acquire) < target {
            std::thread::yield_now();
        }
    });
    drop(client);
    let _ = reader.join();
    drop(relay);
}

#[divan::bench(args = [true, false], sample_count = 2000, sample_size = 1)]
fn tcp_one_way_latency(bencher: Bencher, through_relay: bool) {
    let (relay, mut client, mut server) = pair(through_relay);
    let msg = [7u8; 64];
    let mut buf = [0u8; 64];
    bencher.bench_local(|| {
        client.write_all(&msg).unwrap();
        server.read_exact(&mut buf).unwrap();
    });
    drop(relay);
}
