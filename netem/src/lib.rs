//! # netem — a user-space network emulator relay
//!
//! This kernel has no `netem` qdisc, so the link between operator station and vehicle
//! is emulated by a relay: clients connect to a *listen* address, the relay connects to
//! the *upstream* address and impairs each direction independently with a seeded,
//! reproducible profile. Zenoh `tcp/` runs through a TCP link; `udp/` and `quic/`
//! through a UDP link.
//!
//! ## Semantics
//! - **One-way delays.** Every delay in a profile or a flag is one-way, per direction.
//!   **Preset names give the round trip** (as the paper measured loop latency):
//!   `rtt-0`, `rtt-200`, `rtt-400`, `rtt-600`, `rtt-800`, `rtt-1000` are constant
//!   0/100/200/300/400/500 ms *each way*; `radio` is 180–550 ms round trip, i.e. each
//!   direction an independent [`delay::radio`] process within 90–275 ms one-way; `lan` is
//!   0.25 ± 0.05 ms each way.
//! - **TCP** (stream): every chunk read is released at `max(arrival + delay, previous
//!   release)`, so the byte stream stays in order and nothing is released before an
//!   earlier chunk. Loss and duplication do not apply (a stream cannot lose bytes);
//!   a full rate-limit queue stops reading (back-pressure); an outage holds data until
//!   it ends. With a rate limit, chunks are paced as 1448-byte segments.
//! - **UDP** (datagrams): per-datagram delay, loss, duplication, tail drop at the
//!   rate-limit queue, drop during outages. Order is kept (`max` rule) unless
//!   `reorder = true`. One upstream socket per client address, so replies route back.
//! - **Delay processes** ([`delay`]): constant, uniform, normal, pareto-normal (with
//!   correlation via a Gaussian copula that keeps the marginal exact), `radio`
//!   (time-correlated, bounded, with spikes), `trace` (CSV replay, looping). Radio and
//!   trace depend only on the seed and the time since the profile was installed.
//! - **Loss** ([`loss`]): Bernoulli, Gilbert–Elliott. **Rate** ([`rate`]): link
//!   capacity + bounded queue; the capacity is constant (`rate_kbit`), stepped
//!   (`rate_steps`) or a looping Mahimahi packet-delivery trace (`rate_trace`,
//!   [`mahimahi`]; `mm-link`'s byte accounting, so recorded cellular traces replay;
//!   `netem/traces/` ships a generated cellular-like pair). **Outages** ([`outage`]):
//!   one-shot and periodic windows, plus live ones through the control interface.
//! - Everything that decides is sans-IO ([`impair::Impairment`] takes `now`) and is
//!   its own crate, `netem-core` (its modules are re-exported here); the relay
//!   ([`relay`]) wraps it with OS threads and blocking sockets (see there for why not
//!   tokio: its 1 ms timer resolution).
//!
//! ## Live control: HTTP/1.1 on loopback
//! `--control 127.0.0.1:9901` (or `control = "…"` in the file; loopback only) serves,
//! with the [`tiny_http`] crate, see [`control`]:
//! ```text
//! GET  /stats
//! GET  /links
//! PUT  /links/<link>/<forward|reverse|both>/profile     body: profile TOML or JSON
//! POST /links/<link>/<forward|reverse|both>/outage?duration_ms=N
//! PUT  /links/<link>/<forward|reverse|both>/rate?kbit=N            capacity from now
//! PUT  /links/<link>/<forward|reverse|both>/rate    body: rate_kbit | rate_steps | rate_trace [, queue_bytes]
//! ```
//! `curl -X PUT --data 'preset = "rtt-800"' http://127.0.0.1:9901/links/zenoh/both/profile`
//! takes effect on the next packet;
//! `curl -X PUT --data 'rate_steps = [{ at_s = 0, kbit = 800 }, { at_s = 20, kbit = 4000 }]' http://127.0.0.1:9901/links/zenoh/reverse/rate`
//! changes only the capacity, with step times counted from the request. `GET /stats`
//! reports per direction packets, bytes, drops by reason, the capacity now
//! (`capacity_kbit`) and the rate delivered over the last second
//! (`delivered_kbit_1s`), and the applied delay (scheduled release − arrival) mean,
//! p50, p95, p99 and max, plus how late the relay actually sent behind the schedule.
//!
//! ## Accuracy and limits (measured on the 2-core shared development VM)
//! - Zero delay, TCP loopback: > 5 Gbit/s through the relay; added one-way latency at
//!   p50 6–80 µs (`cargo bench -p netem --bench relay`).
//! - Scheduled release: the relay's threads run under `SCHED_FIFO` where permitted
//!   (`--priority auto`, the default; `realtime` insists, `normal` opts out; see
//!   [`relay::Priority`]), so a release preempts whatever else runs on the host. At
//!   20 Mbit/s the relay sends p99 0.2–0.8 ms behind schedule, idle or with every core
//!   busy; time-shared, that grows to 3–4 ms on a busy host
//!   (`cargo bench -p netem --bench schedule`). `GET /stats` reports the relay's own
//!   `send_lateness` and its `scheduling`, so the accuracy achieved on a host is
//!   always visible.
//! - Chunks of a TCP stream that fall due together (a burst after a delay step) leave
//!   in one write.
//! - TCP loss/duplication are not emulated (a relay cannot drop bytes of a stream);
//!   Zenoh `tls/`/`ws/` over the TCP relay are expected to work but are untested.
//!
//! ## Per-packet log
//! `--log FILE` writes one CSV row per packet/chunk, see [`log`].
//!
//! ## Profile file (`--profile lab.toml`)
//! ```toml
//! control = "127.0.0.1:9901"      # optional
//! log = "delays.csv"              # optional, relative to this file
//! seed = 1                        # optional
//! [defaults]                      # optional: profile for every link and direction
//! preset = "radio"
//!
//! [[link]]
//! name = "zenoh"                  # optional, default link<i>
//! proto = "tcp"                   # tcp | udp
//! listen = "127.0.0.1:7447"
//! upstream = "127.0.0.1:17447"
//! both = { rate_kbit = 20000 }    # optional, over defaults
//! [link.forward]                  # optional, over both: station → vehicle
//! delay = { kind = "normal", mean_ms = 120, jitter_ms = 15, correlation = 0.3 }
//! rate_steps = [{ at_s = 0, kbit = 4000 }, { at_s = 20, kbit = 800 }, { at_s = 40, kbit = 4000 }]
//! [link.reverse]
//! delay = { kind = "trace", path = "radio-trace.csv" }
//! rate_trace = "cellular-example.up"   # Mahimahi trace, relative to this file
//! ```
//! The direction-profile keys are listed in [`profile`]. Unknown keys, unknown kinds
//! and out-of-range values are errors naming the field and the allowed values.
//!
//! ## Flags
//! `netem --link [NAME@]tcp|udp/LISTEN=UPSTREAM … [--preset P | --delay-ms D
//! [--jitter-ms J --distribution uniform|normal|pareto-normal --correlation C] |
//! --trace CSV] [--loss-pct L] [--duplicate-pct P] [--rate-kbit R | --rate-steps
//! AT_S:KBIT,… | --rate-trace FILE] [--queue-bytes Q] [--reorder] [--seed S]
//! [--control ADDR] [--log FILE] [--priority auto|realtime|normal] [--check]`. Flag
//! impairments apply to both directions of the `--link` links (or, without `--link`,
//! override every link of the `--profile` file).
//!
//! `netem trace-gen [--seed S --seconds N --min-kbit A --max-kbit B --correlation C
//! --out FILE]` writes a seeded, cellular-like Mahimahi trace ([`mahimahi::generate`]);
//! the pair shipped in `netem/traces/` was made with it.

pub mod config;
pub mod control;
pub mod log;
pub mod relay;
pub mod stats;

// The impairment core is its own crate; its modules are netem's too.
pub use netem_core::{delay, impair, loss, mahimahi, outage, profile, rate};

pub use config::{Args, Command, Config, ConfigError};
pub use control::{ControlError, ControlServer};
pub use profile::{Profile, ProfileError, RawProfile};
pub use relay::{
    Dir, DirSel, LinkConfig, Priority, Proto, Relay, RelayConfig, RelayError, RelayHandle,
    Scheduling, StatsSnapshot,
};

/// Why `netem` could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The relay did not start.
    #[error(transparent)]
    Relay(#[from] RelayError),
    /// Its control interface did not start.
    #[error(transparent)]
    Control(#[from] ControlError),
}

/// Start the relay and its control interface, print where each link listens, and
/// serve until killed.
pub fn run(config: Config) -> Result<(), RunError> {
    let relay = Relay::start(config.relay.clone())?;
    let control = config
        .control
        .map(|addr| ControlServer::start(addr, relay.handle().clone()))
        .transpose()?;
    for l in &config.relay.links {
        if let Some(a) = relay.handle().listen_addr(&l.name) {
            tracing::info!(
                link = %l.name, proto = ?l.proto, listen = %a, upstream = %l.upstream,
                forward = %l.forward.describe(), reverse = %l.reverse.describe(), "link ready"
            );
        }
    }
    if let Some(c) = &control {
        tracing::info!("control: http://{}/stats", c.addr());
    }
    relay.run_forever();
    Ok(())
}
