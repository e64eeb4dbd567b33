//! `ptgc-predict`: the learned predictor's dataset, training and evaluation
//! (`ptgc-predict --help`).

use clap::Parser as _;
use ptgc_lab::predict_cli::{self, Cli};

fn main() -> anyhow::Result<()> {
    predict_cli::run(Cli::parse())
}
