//! `vehicle-agent`: the vehicle side of the system (`vehicle-agent --help`).

use std::process::ExitCode;

use clap::Parser as _;
use vehicle_agent::cli::{self, Cli};

fn main() -> ExitCode {
    let flags = Cli::parse();
    process::init_logging();
    match cli::run(flags) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e:#}");
            ExitCode::FAILURE
        }
    }
}
