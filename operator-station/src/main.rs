//! `operator-station`: the operator side of the system
//! (`operator-station --help`).

use std::process::ExitCode;

use clap::Parser as _;
use operator_station::cli::{self, Cli, Outcome};

fn main() -> ExitCode {
    let flags = Cli::parse();
    process::init_logging();
    match cli::run(flags) {
        Ok(Outcome::Completed) => ExitCode::SUCCESS,
        Ok(Outcome::Incomplete) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("operator-station: {e:#}");
            ExitCode::FAILURE
        }
    }
}
