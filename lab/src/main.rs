//! `ptgc-lab`: lock-step experiments with the simulated operator
//! (`ptgc-lab --help`).

use clap::Parser as _;
use ptgc_lab::cli::{self, Cli};

fn main() -> anyhow::Result<()> {
    cli::run(Cli::parse())
}
