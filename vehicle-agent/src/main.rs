//! `vehicle-agent`: the vehicle side of the system.
//!
//! Today it previews the simulated world (`vehicle-agent sim`); the networked
//! agent (Zenoh I/O, control core) comes with its own issues.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use vehicle_agent::preview::{self, PreviewOptions};

#[derive(Debug, Parser)]
#[command(version, about = "The vehicle side of PTGC teleoperation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Drive the simulated car along a road with a scripted lane follower and
    /// write its sensors' output: camera PNGs, BEV PNGs, the H.264 stream and
    /// the trajectory (CSV).
    Sim {
        /// Road file (TOML; see vehicle-agent/src/road/mod.rs), e.g.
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
    let Command::Sim {
        road,
        seconds,
        out,
        speed,
        seed,
        bitrate,
    } = cli.command;
    let options = PreviewOptions {
        road,
        seconds,
        out: out.clone(),
        speed,
        seed,
        bitrate_bps: bitrate,
    };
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
