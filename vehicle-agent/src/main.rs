//! `vehicle-agent`: the vehicle side of the system.
//!
//! - `vehicle-agent run`: the networked vehicle (simulated car, control
//!   core, Zenoh);
//! - `vehicle-agent sim`: a preview of the simulated world and its sensors.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::{Args, Parser, Subcommand};
use protocol::session::Endpoints;
use protocol::{ControlMode, Id};
use vehicle_agent::node::{self, NodeOptions};
use vehicle_agent::preview::{self, PreviewOptions};

#[derive(Debug, Parser)]
#[command(version, about = "The vehicle side of PTGC teleoperation")]
struct Cli {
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
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the networked vehicle: the simulated car in real time, the control
    /// core (DC or PTGC behind the safety gate) and Zenoh. Peer mode; listens
    /// on tcp/127.0.0.1:7447 unless told otherwise; multicast scouting off
    /// unless --scouting.
    Run(RunArgs),
    /// Drive the simulated car along a road with a scripted lane follower and
    /// write its sensors' output: camera PNGs, BEV PNGs, the H.264 stream and
    /// the trajectory (CSV).
    Sim {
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
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run(args) => run(args),
        Command::Sim {
            road,
            seconds,
            out,
            speed,
            seed,
            bitrate,
        } => sim(PreviewOptions {
            road,
            seconds,
            out,
            speed,
            seed,
            bitrate_bps: bitrate,
        }),
    }
}

fn run(args: RunArgs) -> ExitCode {
    let RunArgs {
        road,
        lane,
        vehicle_id,
        mode,
        endpoints,
        seconds,
        record,
        no_camera,
        priority,
    } = args;
    let endpoints = endpoints.or_listen_on_loopback();
    let camera = !no_camera;
    let vehicle_id = match Id::new(&vehicle_id) {
        Ok(id) => id,
        Err(e) => {
            eprintln!("vehicle-agent run: --vehicle-id: {e}");
            return ExitCode::FAILURE;
        }
    };
    let duration = match seconds {
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => {
            eprintln!("vehicle-agent run: --seconds is {s}; allowed: more than 0");
            return ExitCode::FAILURE;
        }
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("vehicle-agent run: cannot handle Ctrl-C: {e}");
        return ExitCode::FAILURE;
    }
    let options = NodeOptions {
        road,
        start_lane: lane,
        vehicle_id,
        endpoints,
        mode,
        duration,
        record,
        camera,
        priority,
    };
    match node::run(&options, &stop) {
        Ok(summary) => {
            let mut refused: Vec<_> = summary.refused.iter().collect();
            refused.sort();
            println!(
                "vehicle-agent: ran {:.1} s, drove {:.0} m, published {} states and {} video frames ({} not made while busy), accepted {} commands, refused {:?}, {} late physics steps",
                summary.seconds,
                summary.distance,
                summary.states,
                summary.frames,
                summary.frames_dropped,
                summary.commands,
                refused,
                summary.late_steps
            );
            if let Some(recording) = &summary.recording {
                let total: u64 = recording.messages.iter().map(|(_, n)| n).sum();
                println!(
                    "vehicle-agent: recorded {total} messages to {} ({:?})",
                    recording.path.display(),
                    recording.messages
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("vehicle-agent run: {e}");
            ExitCode::FAILURE
        }
    }
}

fn sim(options: PreviewOptions) -> ExitCode {
    let out = options.out.clone();
    match preview::run(&options) {
        Ok(summary) => {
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
            ExitCode::SUCCESS
        }
        Err(error) => {
            eprintln!("vehicle-agent sim: {error}");
            ExitCode::FAILURE
        }
    }
}
