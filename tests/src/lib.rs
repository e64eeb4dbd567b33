//! Support shared by the end-to-end tests and benches: free ports, a relay
//! with a preset, percentiles.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test support: a panic is the failure report"
)]

use std::net::{SocketAddr, TcpListener};

use netem::{LinkConfig, Proto, RawProfile, Relay, RelayConfig};

/// The name of the relay's one link (see [`relay`]).
pub const LINK: &str = "link";

/// A free TCP port on 127.0.0.1 (bound, then released).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A TCP relay from `listen` to `upstream` with netem's `preset` both ways
/// (seed 7); its address is `listen_addr(LINK)`.
pub fn relay(listen: SocketAddr, upstream: SocketAddr, preset: &str) -> Relay {
    let profile = RawProfile::parse(&format!("preset = \"{preset}\""))
        .unwrap()
        .validate("test")
        .unwrap();
    Relay::start(RelayConfig {
        links: vec![LinkConfig {
            name: LINK.into(),
            proto: Proto::Tcp,
            listen,
            upstream,
            forward: profile.clone(),
            reverse: profile,
            seed: 7,
        }],
        ..Default::default()
    })
    .unwrap()
}

/// The `q` quantile (nearest rank) of `values`.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}
