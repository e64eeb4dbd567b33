//! `ptgc-lab`: lock-step experiments with the simulated operator.
//!
//! - `ptgc-lab run --participant P1 --mode ptgc --delay-ms 400`: one lap,
//!   its metrics and delays;
//! - `ptgc-lab table`: DC vs PTGC(CTRA) for the cohort at 0, 200, …, 1000 ms.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand, ValueEnum};
use netem::delay::DelaySpec;
use netem::radio::RadioSpec;
use operator_station::operator::Cohort;
use protocol::ControlMode;
use ptgc_lab::table::{TableConfig, format_table, run_table};
use ptgc_lab::{RunConfig, run};
use road::RoadNetwork;

#[derive(Parser)]
#[command(
    version,
    about = "Lock-step PTGC experiments with the simulated operator"
)]
struct Cli {
    /// Road file (default: the paper's test road).
    #[arg(long, global = true)]
    road: Option<PathBuf>,
    /// Cohort file (default: the built-in nine participants).
    #[arg(long, global = true)]
    cohort: Option<PathBuf>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum Mode {
    Dc,
    Ptgc,
}

#[derive(Subcommand)]
enum Cmd {
    /// One lap of one participant.
    Run {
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
    },
    /// DC vs PTGC(CTRA) for the cohort at each delay level.
    Table {
        /// Loop delays, ms.
        #[arg(long, value_delimiter = ',', default_value = "0,200,400,600,800,1000")]
        levels: Vec<u64>,
        /// Laps per participant, level and framework.
        #[arg(long, default_value_t = 1)]
        repetitions: u32,
        /// Runs at once (default: the cores there are).
        #[arg(long)]
        threads: Option<usize>,
    },
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let network = match &cli.road {
        Some(path) => RoadNetwork::load(path)?,
        None => RoadNetwork::paper_test_road(),
    };
    let cohort = match &cli.cohort {
        Some(path) => Cohort::load(path)?,
        None => Cohort::default_cohort(),
    };
    match cli.command {
        Cmd::Run {
            participant,
            mode,
            delay_ms,
            radio,
            seed,
        } => {
            let participant = cohort.participant(&participant)?.clone();
            let mut config = RunConfig {
                network,
                seed,
                ..RunConfig::paper(mode, Duration::from_millis(delay_ms), participant)
            };
            if radio {
                let spec = DelaySpec::Radio(RadioSpec::paper_one_way());
                config.uplink = spec.clone();
                config.downlink = spec;
            }
            let started = std::time::Instant::now();
            let result = run(&config)?;
            let m = &result.metrics;
            let mut measured: Vec<f64> = result
                .delays
                .iter()
                .map(|d| d.measured.as_secs_f64() * 1e3)
                .collect();
            measured.sort_by(f64::total_cmp);
            let at = |q: f64| {
                measured
                    .get(((measured.len() as f64 - 1.0) * q).round() as usize)
                    .copied()
                    .unwrap_or(f64::NAN)
            };
            println!(
                "{} {:?}: TCT {:.1} s, D2C {:.1} m², SE {:.2}°, mean speed {:.1} km/h, off road {:.1} s (longest {:.1} s), collisions {}, measured t_d p50 {:.0} ms p95 {:.0} ms max {:.0} ms, {} commands rejected",
                config.participant.name,
                mode,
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
            println!(
                "{:.1} s simulated in {:.2} s wall",
                result.sim_time,
                started.elapsed().as_secs_f64()
            );
        }
        Cmd::Table {
            levels,
            repetitions,
            threads,
        } => {
            if levels.is_empty() {
                bail!("--levels needs at least one delay");
            }
            let threads = match threads {
                Some(n) => n,
                None => std::thread::available_parallelism()
                    .context("how many cores")?
                    .get(),
            };
            let levels_ms = if levels.contains(&0) {
                levels
            } else {
                // The improvement is measured against the zero-delay runs.
                std::iter::once(0).chain(levels).collect()
            };
            let config = TableConfig {
                cohort,
                levels_ms,
                repetitions,
                network,
                threads,
            };
            let started = std::time::Instant::now();
            let runs = run_table(&config)?;
            println!(
                "{} participants × {} levels × 2 frameworks × {} repetitions = {} laps in {:.0} s; means of valid runs (§V-D); P = eq. 20, signed (positive: PTGC better), against DC at 0 ms\n",
                config.cohort.participants.len(),
                config.levels_ms.len(),
                repetitions,
                runs.len(),
                started.elapsed().as_secs_f64()
            );
            print!("{}", format_table(&runs, &config.levels_ms));
        }
    }
    Ok(())
}
