//! `ptgc-router`: a Zenoh router for one site of a deployment — the
//! operations centre's, the vehicle depot's —, from a configuration file
//! such as `config/mesh/centre.json5` (its mode is set to router whatever
//! the file says), `--listen`/`--connect` replacing the file's endpoints.
//! It is Zenoh's own router (the runtime `zenohd` runs, without plugins),
//! built with the workspace's TLS link, whose read/write race the
//! upstream one still has (`third_party/zenoh-link-tls/PATCHED.md`). It
//! runs until Ctrl-C or SIGTERM.

use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::Context as _;
use clap::Parser;
use protocol::session::Endpoints;
use zenoh::Wait as _;

/// `ptgc-router`'s flags.
#[derive(Debug, Parser)]
#[command(version, about = "A Zenoh router for a site of the PTGC system")]
struct Args {
    #[command(flatten)]
    endpoints: Endpoints,
}

fn main() -> anyhow::Result<()> {
    process::init_logging();
    let args = Args::parse();
    anyhow::ensure!(
        !args.endpoints.client,
        "--client: a router is no client of another; give the other router with --connect"
    );
    let mut config = args.endpoints.config().context("ptgc-router")?;
    config
        .insert_json5("mode", "\"router\"")
        .map_err(|e| anyhow::anyhow!("mode: {e}"))?;
    let stop = process::stop_on_signal().context("cannot handle Ctrl-C")?;
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))
        .context("ptgc-router")?;
    tracing::info!("router {} up", session.zid());
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
    }
    session
        .close()
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    Ok(())
}
