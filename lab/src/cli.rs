//! `ptgc-lab`'s command line: the flags, the runs they ask for and what is
//! printed.
//!
//! - `ptgc-lab run --participant P1 --mode ptgc --delay-ms 400`: one lap,
//!   its metrics and delays;
//! - `ptgc-lab table`: DC vs PTGC(CTRA) for the cohort at 0, 200, …, 1000 ms.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context as _, bail};
use clap::{Args, Parser, Subcommand};
use netem::delay::DelaySpec;
use netem::radio::RadioSpec;
use protocol::ControlMode;
use road::RoadNetwork;
use station_core::metrics::percentile;
use station_core::operator::Cohort;

use crate::table::{TableConfig, format_table, run_table};
use crate::{RunConfig, RunResult};

/// `ptgc-lab`'s flags.
#[derive(Debug, Parser)]
#[command(
    version,
    about = "Lock-step PTGC experiments with the simulated operator"
)]
pub struct Cli {
    /// Road file (default: the paper's test road).
    #[arg(long, global = true)]
    road: Option<PathBuf>,
    /// Cohort file (default: the built-in nine participants).
    #[arg(long, global = true)]
    cohort: Option<PathBuf>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// One lap of one participant.
    Run(RunArgs),
    /// DC vs PTGC(CTRA) for the cohort at each delay level.
    Table(TableArgs),
}

/// `ptgc-lab run`'s flags.
#[derive(Debug, Args)]
struct RunArgs {
    /// The participant's name in the cohort.
    #[arg(long, default_value = "P1")]
    participant: String,
    /// The framework.
    #[arg(long, value_enum, default_value = "ptgc")]
    mode: ControlMode,
    /// Constant loop delay (round trip, split evenly), ms.
    #[arg(long, default_value_t = 400, conflicts_with = "radio")]
    delay_ms: u64,
    /// The paper's radio instead: 180–550 ms round trip, varying.
    #[arg(long)]
    radio: bool,
    /// Seed of the motor noise and the delay processes.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// `ptgc-lab table`'s flags.
#[derive(Debug, Args)]
struct TableArgs {
    /// Loop delays, ms.
    #[arg(long, value_delimiter = ',', default_value = "0,200,400,600,800,1000")]
    levels: Vec<u64>,
    /// Laps per participant, level and framework.
    #[arg(long, default_value_t = 1)]
    repetitions: u32,
    /// Runs at once (default: the cores there are).
    #[arg(long)]
    threads: Option<usize>,
}

/// Runs what the flags ask for.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    let network = RoadNetwork::load_or_test_road(cli.road.as_deref())?;
    let cohort = match &cli.cohort {
        Some(path) => Cohort::load(path)?,
        None => Cohort::default_cohort(),
    };
    match cli.command {
        Cmd::Run(args) => one_lap(args, network, &cohort),
        Cmd::Table(args) => table(args, network, cohort),
    }
}

fn one_lap(args: RunArgs, network: RoadNetwork, cohort: &Cohort) -> anyhow::Result<()> {
    let participant = cohort.participant(&args.participant)?.clone();
    let mut config = RunConfig {
        network,
        seed: args.seed,
        ..RunConfig::paper(args.mode, Duration::from_millis(args.delay_ms), participant)
    };
    if args.radio {
        let spec = DelaySpec::Radio(RadioSpec::paper_one_way());
        config.uplink = spec.clone();
        config.downlink = spec;
    }
    let started = std::time::Instant::now();
    let result = crate::run(&config)?;
    print_lap(&config, &result);
    println!(
        "{:.1} s simulated in {:.2} s wall",
        result.sim_time,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn print_lap(config: &RunConfig, result: &RunResult) {
    let m = &result.metrics;
    let measured: Vec<f64> = result
        .delays
        .iter()
        .map(|d| d.measured.as_secs_f64() * 1e3)
        .collect();
    let at = |q: f64| percentile(&measured, q).map_or("–".to_owned(), |d| format!("{d:.0}"));
    println!(
        "{} {:?}: TCT {:.1} s, D2C {:.1} m², SE {:.2}°, mean speed {:.1} km/h, off road {:.1} s (longest {:.1} s), collisions {}, measured t_d p50 {} ms p95 {} ms max {} ms, {} commands rejected",
        config.participant.name,
        config.mode,
        m.tct,
        m.d2c,
        m.se,
        m.mean_speed * 3.6,
        m.time_off_road,
        m.longest_off_road,
        m.collisions,
        at(0.5),
        at(0.95),
        at(1.0),
        result.rejected,
    );
    let invalid = m.invalid();
    if invalid.is_empty() {
        println!("valid run");
    } else {
        let reasons: Vec<String> = invalid.iter().map(ToString::to_string).collect();
        println!("invalid run: {}", reasons.join(", "));
    }
}

fn table(args: TableArgs, network: RoadNetwork, cohort: Cohort) -> anyhow::Result<()> {
    if args.levels.is_empty() {
        bail!("--levels needs at least one delay");
    }
    let threads = match args.threads {
        Some(n) => n,
        None => std::thread::available_parallelism()
            .context("how many cores")?
            .get(),
    };
    let levels_ms = if args.levels.contains(&0) {
        args.levels
    } else {
        // The improvement is measured against the zero-delay runs.
        std::iter::once(0).chain(args.levels).collect()
    };
    let config = TableConfig {
        cohort,
        levels_ms,
        repetitions: args.repetitions,
        network,
        threads,
    };
    let started = std::time::Instant::now();
    let runs = run_table(&config)?;
    println!(
        "{} participants × {} levels × 2 frameworks × {} repetitions = {} laps in {:.0} s; means of valid runs (§V-D); P = eq. 20, signed (positive: PTGC better), against DC at 0 ms\n",
        config.cohort.participants.len(),
        config.levels_ms.len(),
        config.repetitions,
        runs.len(),
        started.elapsed().as_secs_f64()
    );
    print!("{}", format_table(&runs, &config.levels_ms));
    Ok(())
}
