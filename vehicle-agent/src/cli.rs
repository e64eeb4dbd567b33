//! `vehicle-agent`'s command line: the flags, turned into the options of
//! [`crate::node`] and [`crate::preview`], and what each prints at the end.
//!
//! - `vehicle-agent run`: the networked vehicle (simulated car, control
//!   core, Zenoh);
//! - `vehicle-agent sim`: a preview of the simulated world and its sensors.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context as _, bail};
use clap::{Args, Parser, Subcommand};
use protocol::session::Endpoints;
use protocol::{ControlMode, Id};

use crate::node::{self, NodeOptions, NodeSummary};
use crate::preview::{self, PreviewOptions, PreviewSummary};

/// `vehicle-agent`'s flags.
#[derive(Debug, Parser)]
#[command(version, about = "The vehicle side of PTGC teleoperation")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `vehicle-agent run`'s flags.
#[derive(Debug, Args)]
struct RunArgs {
    /// Road file (TOML; format in road/src/lib.rs). Default: the paper's
    /// test road.
    #[arg(long)]
    road: Option<PathBuf>,
    /// The forward lane to start in (0: next to the centre line).
    #[arg(long, default_value_t = 0)]
    lane: u32,
    /// The vehicle's identifier in key expressions.
    #[arg(long, default_value = "car1")]
    vehicle_id: String,
    /// DC or PTGC at start (a station may switch).
    #[arg(long, value_enum, default_value = "ptgc")]
    mode: ControlMode,
    #[command(flatten)]
    endpoints: Endpoints,
    /// Stop after this many seconds (default: until Ctrl-C or SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
    /// Record the session to this MCAP file: every protocol message, the
    /// pose, the predicted trajectories and the LiDAR for Foxglove.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Do not stream the camera.
    #[arg(long)]
    no_camera: bool,
    /// Scheduling of the control loop and its Zenoh threads: realtime
    /// (SCHED_FIFO) keeps the command path punctual when the camera and
    /// other programs keep the cores busy; auto uses it where permitted.
    #[arg(long, value_enum, default_value = "auto")]
    priority: realtime::Priority,
    /// In the secure mode (--secure), a station principal (its certificate's
    /// common name) that may drive (repeatable); nobody else's samples reach
    /// the vehicle.
    #[arg(long = "station-principal", default_value = "station1")]
    stations: Vec<String>,
    /// What predicts the operator's trajectory in PTGC: the learned mc
    /// (motion and context, the shipped weights), m or c, or ctra. A learned
    /// one hands over to CTRA for any input it cannot take, and the log says
    /// so.
    #[arg(long, default_value = "mc")]
    predictor: predictor::Choice,
    /// The learned predictor's weights (default: the shipped ones, in
    /// predictor/weights/); the card NAME.toml must lie beside them.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Serve the session live to Foxglove (its WebSocket protocol) at ADDR,
    /// 127.0.0.1:8765 when the flag comes alone: the channels a recording
    /// has. The protocol has no authentication: an address other than
    /// loopback lets anyone who reaches it watch.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = recording::live::VEHICLE_DEFAULT)]
    foxglove: Option<SocketAddr>,
    /// What kind of vehicle the fleet's list shows (at most 64 bytes).
    #[arg(long, default_value = "sim-sedan")]
    model: String,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the networked vehicle: the simulated car in real time, the control
    /// core (DC or PTGC behind the safety gate) and Zenoh. Peer mode; listens
    /// on tcp/127.0.0.1:7447 unless told otherwise; multicast scouting off
    /// unless --scouting.
    Run(Box<RunArgs>),
    /// Drive the simulated car along a road with a scripted lane follower and
    /// write its sensors' output: camera PNGs, BEV PNGs, the H.264 stream and
    /// the trajectory (CSV).
    Sim(SimArgs),
}

/// `vehicle-agent sim`'s flags.
#[derive(Debug, Args)]
struct SimArgs {
    /// Road file (TOML; format in road/src/lib.rs), e.g.
    /// road/roads/ptgc-test-road.toml.
    #[arg(long)]
    road: PathBuf,
    /// Simulated seconds.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Cruising speed of the scripted driver, m/s.
    #[arg(long, default_value_t = 10.0)]
    speed: f64,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// H.264 bitrate, bit/s.
    #[arg(long, default_value_t = 2_000_000)]
    bitrate: u32,
}

/// Runs what the flags ask for.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(args) => {
            let options = node_options(*args).context("vehicle-agent run")?;
            let stop = process::stop_on_signal().context("cannot handle Ctrl-C")?;
            let summary = node::run(&options, &stop).context("vehicle-agent run")?;
            print_node_summary(&summary);
        }
        Command::Sim(args) => {
            let out = args.out.clone();
            let summary = preview::run(&preview_options(args)).context("vehicle-agent sim")?;
            print_preview_summary(&summary, &out);
        }
    }
    Ok(())
}

fn node_options(args: RunArgs) -> anyhow::Result<NodeOptions> {
    let vehicle_id = Id::new(&args.vehicle_id).context("--vehicle-id")?;
    let duration = match args.seconds {
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => bail!("--seconds is {s}; allowed: more than 0"),
        None => None,
    };
    if args.model.len() > protocol::MAX_MODEL_BYTES {
        bail!(
            "--model is {} bytes long; allowed: at most {}",
            args.model.len(),
            protocol::MAX_MODEL_BYTES
        );
    }
    Ok(NodeOptions {
        road: args.road,
        start_lane: args.lane,
        vehicle_id,
        endpoints: args
            .endpoints
            .or_listen_on_loopback()
            .or_principal(&args.vehicle_id),
        mode: args.mode,
        duration,
        record: args.record,
        camera: !args.no_camera,
        priority: args.priority,
        stations: args.stations,
        predictor: args.predictor,
        weights: args.weights,
        foxglove: args.foxglove,
        model: args.model,
    })
}

fn preview_options(args: SimArgs) -> PreviewOptions {
    PreviewOptions {
        road: args.road,
        seconds: args.seconds,
        out: args.out,
        speed: args.speed,
        seed: args.seed,
        bitrate_bps: args.bitrate,
    }
}

fn print_node_summary(summary: &NodeSummary) {
    let mut refused: Vec<_> = summary.refused.iter().collect();
    refused.sort();
    println!(
        "vehicle-agent: ran {:.1} s, drove {:.0} m, published {} states and {} video frames ({} not made while busy), accepted {} commands, refused {:?}, {} late physics steps, {} plans left to CTRA, {} plans skipped for a newer command's",
        summary.seconds,
        summary.distance,
        summary.states,
        summary.frames,
        summary.frames_dropped,
        summary.commands,
        refused,
        summary.late_steps,
        summary.fallbacks,
        summary.plans_skipped
    );
    let video = &summary.video;
    if video.parts > 0 {
        println!(
            "vehicle-agent: video in {} parts, {} arrival reports taken, {} parts never reported, {} frames held back for a draining queue; at the end the link estimate {:.0} kbit/s, target {:.0} kbit/s, rung {}",
            video.parts,
            video.reports,
            video.lost_parts,
            video.frames_held,
            video.estimate_bps / 1e3,
            video.target_bps / 1e3,
            video.rung + 1
        );
    }
    if let Some(recording) = &summary.recording {
        let total: u64 = recording.messages.iter().map(|(_, n)| n).sum();
        println!(
            "vehicle-agent: recorded {total} messages to {} ({:?})",
            recording.path.display(),
            recording.messages
        );
    }
}

fn print_preview_summary(summary: &PreviewSummary, out: &std::path::Path) {
    println!(
        "wrote {} camera and {} BEV frames, {} KiB of H.264 and the trajectory to {}; \
         drove {:.0} m",
        summary.frames,
        summary.frames,
        summary.h264_bytes / 1024,
        out.display(),
        summary.distance_m
    );
    for event in &summary.events {
        println!("event: {event:?}");
    }
}
