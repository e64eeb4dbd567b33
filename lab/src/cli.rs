//! `ptgc-lab`'s command line: the flags, the runs they ask for and what is
//! printed.
//!
//! - `ptgc-lab run --participant P1 --mode ptgc --delay-ms 400`: one lap,
//!   its metrics and delays;
//! - `ptgc-lab table`: DC vs PTGC(CTRA) for the cohort at 0, 200, …, 1000 ms;
//! - `ptgc-lab study`: the paper's study, its statistics, report and
//!   figures;
//! - `ptgc-lab calibrate --out FILE`: fits the cohort's delay adaptation to
//!   the paper's DC results and writes the calibrated cohort;
//! - `ptgc-lab compare FILE`: network runs beside their lock-step twins;
//! - `ptgc-lab perturb-cohort`, `ptgc-lab generate-road`: a cohort and a
//!   road the calibration did not see.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use anyhow::{Context as _, bail};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use netem_core::delay::DelaySpec;
use netem_core::delay::radio::RadioSpec;
use protocol::ControlMode;
use road::RoadNetwork;
use station_core::cohort::Cohort;
use station_core::metrics::percentile;

use crate::batch::available_threads;
use crate::calibrate::{self, Calibration, CalibrationConfig, Evaluation};
use crate::compare;
use crate::diagnose::{self, DiagnoseConfig};
use crate::report::{self, DrivenPath};
use crate::stats::{self, Analysis, Cell, RunRow};
use crate::study::{self, Arm, StudyConfig, StudyRun};
use crate::table::{TableConfig, format_table, run_table};
use crate::tune;
use crate::{PredictorSpec, RunConfig, RunResult};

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
    /// The paper's study: 9 participants × 11 tasks × 3 repetitions in a
    /// shuffled order, with statistics, report and figures.
    Study(StudyArgs),
    /// Analyse runs.csv files — one per participant of a study with people
    /// (`operator-station study`), or a simulated cohort's — together, as
    /// `study` analyses its own: report.md (report-PREDICTOR.md for a
    /// predictor other than CTRA) and the figures.
    Report(ReportArgs),
    /// Runs over the network (a runs.csv of scripts/network-study.sh)
    /// beside the same tasks run lock-step.
    Compare(CompareArgs),
    /// Write a cohort the calibration did not see: the cohort's parameters
    /// each perturbed by a seeded factor in 1 ± BY.
    PerturbCohort(PerturbArgs),
    /// Write a generated loop road (not the test road) as a road file.
    GenerateRoad(GenerateRoadArgs),
    /// Fit the cohort's delay adaptation to the paper's DC results (Table
    /// VI) and write the calibrated cohort file.
    Calibrate(CalibrateArgs),
    /// Where the steering effort comes from: DC and PTGC logged (road
    /// wheels and operator's wheel by band, plan jumps, the tracker's
    /// terms, time at the limit), and each DC lap's commands replayed
    /// open-loop through PTGC.
    Diagnose(DiagnoseArgs),
    /// Drive one DC lap and write the commands as the vehicle received
    /// them (`t_ns,envelope hex`), for open-loop replays and tests.
    RecordCommands(RecordCommandsArgs),
    /// Drive a vehicle's recording again through its core, lock-stepped:
    /// the recorded lap's metrics beside the replay's, and, with --mode,
    /// --predictor or the tracker's settings, a what-if beside both.
    Replay(crate::replay_cli::ReplayArgs),
    /// Rewrite a recording whose writer was killed as a whole, indexed MCAP.
    Recover(crate::replay_cli::RecoverArgs),
    /// Choose PTGC's tracker: a grid of gains in PTGC(CTRA) against DC,
    /// with operators drawn from the cohort's ranges on generated loops
    /// (never the cohort, never the test road).
    TuneTracker(TuneArgs),
    /// Drive at a parked car and a barrier in the lane
    /// (`road/roads/obstacles-in-lane.toml`) at each speed, framework and
    /// delay: where the vehicle's collision check stopped the car.
    Obstacle(crate::obstacle::ObstacleArgs),
    /// What each of the vehicle's safeguards does in the study's laps at
    /// one delay level: none, each alone and all, and how the operator and
    /// the tracker disagree.
    Safeguards(crate::safeguards::SafeguardsArgs),
}

/// `ptgc-lab tune-tracker`'s flags: the grid is every combination.
#[derive(Debug, Args)]
struct TuneArgs {
    /// k, 1/s.
    #[arg(long, value_delimiter = ',', default_value = "0.5,1,1.5")]
    gains: Vec<f64>,
    /// k_yaw, s.
    #[arg(long, value_delimiter = ',', default_value = "0,0.1,0.2")]
    yaw_damping: Vec<f64>,
    /// Time constants of the steering low-pass, s.
    #[arg(long, value_delimiter = ',', default_value = "0,0.15")]
    filters: Vec<f64>,
    /// Stitching off and/or on (Apollo's 0.5 m / 2.5 m).
    #[arg(long, value_delimiter = ',', default_value = "false,true")]
    stitching: Vec<bool>,
    /// The plan validator off, or refusing for at most this many seconds.
    #[arg(long, value_delimiter = ',', default_value = "0.5")]
    plan_hold: Vec<tune::PlanHold>,
    /// Generated loops, one drawn operator each.
    #[arg(long, default_value_t = 6)]
    roads: u32,
    /// Loop delays (round trip), ms.
    #[arg(long, value_delimiter = ',', default_value = "400,600,800,1000")]
    levels: Vec<u64>,
    /// Seed of the roads, the operators and the laps.
    #[arg(long, default_value_t = 500)]
    seed: u64,
    /// Where the Markdown table goes (also printed).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs at once (default: the cores there are).
    #[arg(long)]
    threads: Option<usize>,
}

/// `ptgc-lab diagnose`'s flags.
#[derive(Debug, Args)]
struct DiagnoseArgs {
    /// Participants of the cohort.
    #[arg(long, value_delimiter = ',', default_value = "P1,P3,P5")]
    participants: Vec<String>,
    /// Loop delays (round trip), ms.
    #[arg(long, value_delimiter = ',', default_value = "400,600,800,1000")]
    levels: Vec<u64>,
    /// PTGC's predictors.
    #[arg(long, value_delimiter = ',', default_value = "ctra,mc")]
    predictors: Vec<predictor::Choice>,
    /// Seed of the laps.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where the Markdown table goes (also printed).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs at once (default: the cores there are).
    #[arg(long)]
    threads: Option<usize>,
}

/// `ptgc-lab record-commands`' flags.
#[derive(Debug, Args)]
struct RecordCommandsArgs {
    /// The participant's name in the cohort.
    #[arg(long, default_value = "P1")]
    participant: String,
    /// Constant loop delay (round trip, split evenly), ms.
    #[arg(long, default_value_t = 600)]
    delay_ms: u64,
    /// Seed of the motor noise and the delay processes.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Only the commands that arrived in the lap's first this many
    /// seconds (default: all).
    #[arg(long)]
    seconds: Option<f64>,
    /// Where to write the commands.
    #[arg(long)]
    out: PathBuf,
}

/// `ptgc-lab study`'s flags.
#[derive(Debug, Args)]
struct StudyArgs {
    /// The arms: `ctra` (the paper's design with PTGC(CTRA)), `mc` (the
    /// same with the shipped learned MC), `radio` (DC and PTGC(CTRA) on the
    /// 180–550 ms radio delay), `trace=FILE` (on a one-way delay trace, CSV
    /// `t_ms,delay_ms`); with `mc`, the radio and trace arms drive
    /// PTGC(MC) too.
    #[arg(long, value_delimiter = ',', default_value = "ctra,radio")]
    arms: Vec<Arm>,
    /// Where runs.csv, report.md and the figures go.
    #[arg(long, default_value = "out/study")]
    out: PathBuf,
    /// Repetitions of each task.
    #[arg(long, default_value_t = 3)]
    repetitions: u32,
    /// Seed of the schedules and the runs.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Runs at once (default: the cores there are).
    #[arg(long)]
    threads: Option<usize>,
}

/// `ptgc-lab report`'s flags.
#[derive(Debug, Args)]
struct ReportArgs {
    /// The runs.csv files (their runs together; a run in two files is
    /// refused).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Where the reports and the figures go.
    #[arg(long)]
    out: PathBuf,
}

/// `ptgc-lab compare`'s flags.
#[derive(Debug, Args)]
struct CompareArgs {
    /// The network runs (the study's runs.csv format).
    runs: PathBuf,
    /// Lock-step laps per task.
    #[arg(long, default_value_t = 3)]
    repetitions: u32,
    /// Runs at once (default: the cores there are).
    #[arg(long)]
    threads: Option<usize>,
}

/// `ptgc-lab perturb-cohort`'s flags.
#[derive(Debug, Args)]
struct PerturbArgs {
    /// Where to write the cohort.
    #[arg(long)]
    out: PathBuf,
    /// The largest relative change of a parameter (0.3: ±30 %).
    #[arg(long, default_value_t = 0.3)]
    by: f64,
    /// Seed of the factors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// `ptgc-lab generate-road`'s flags.
#[derive(Debug, Args)]
struct GenerateRoadArgs {
    /// Where to write the road file.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the generator.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// `ptgc-lab calibrate`'s flags.
#[derive(Debug, Args)]
struct CalibrateArgs {
    /// Where to write the calibrated cohort.
    #[arg(long, default_value = "out/calibrated-cohort.toml")]
    out: PathBuf,
    /// Laps per participant and level for each candidate.
    #[arg(long, default_value_t = 2)]
    repetitions: u32,
    /// Nelder–Mead iterations at most.
    #[arg(long, default_value_t = 40)]
    iterations: u64,
    /// Seed of the laps (the same for every candidate).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Runs at once (default: the cores there are).
    #[arg(long)]
    threads: Option<usize>,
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
    #[command(flatten)]
    predictor: PredictorArgs,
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
    #[command(flatten)]
    predictor: PredictorArgs,
}

/// Which predictor PTGC runs with.
#[derive(Debug, Args)]
struct PredictorArgs {
    /// The learned mc, m or c (CTRA where it cannot predict), or ctra.
    #[arg(long, default_value = "mc")]
    predictor: predictor::Choice,
    /// A learned predictor's weights (default: the shipped ones).
    #[arg(long)]
    weights: Option<PathBuf>,
}

impl PredictorArgs {
    fn spec(&self) -> anyhow::Result<PredictorSpec> {
        PredictorSpec::load(self.predictor, self.weights.as_deref()).context("--predictor")
    }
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
        Cmd::Study(args) => study(args, network, cohort, cli.cohort.as_deref()),
        Cmd::Report(args) => report_runs(&args, &network),
        Cmd::Compare(args) => compare_runs(&args, &network, &cohort),
        Cmd::PerturbCohort(args) => perturb(&args, &cohort, cli.cohort.as_deref()),
        Cmd::GenerateRoad(args) => {
            let road = road::generate::network(road::generate::Kind::Loop, args.seed);
            write_file(&args.out, &road.to_toml())
        }
        Cmd::Calibrate(args) => calibrate(args, network, cohort, cli.cohort.as_deref()),
        Cmd::Diagnose(args) => diagnose(&args, network, &cohort),
        Cmd::RecordCommands(args) => record_commands(&args, network, &cohort),
        Cmd::TuneTracker(args) => tune_tracker(&args, cohort),
        Cmd::Obstacle(args) => crate::obstacle::obstacle(&args, &cohort),
        Cmd::Safeguards(args) => crate::safeguards::safeguards(&args, network, cohort),
        Cmd::Replay(args) => crate::replay_cli::replay(&args),
        Cmd::Recover(args) => crate::replay_cli::recover(&args),
    }
}

fn diagnose(args: &DiagnoseArgs, network: RoadNetwork, cohort: &Cohort) -> anyhow::Result<()> {
    let participants = args
        .participants
        .iter()
        .map(|name| cohort.participant(name).cloned())
        .collect::<Result<Vec<_>, _>>()?;
    let predictors = args
        .predictors
        .iter()
        .map(|&choice| {
            let spec = PredictorArgs {
                predictor: choice,
                weights: None,
            }
            .spec()?;
            Ok((choice.to_string().to_uppercase(), spec))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let config = DiagnoseConfig {
        network,
        participants,
        levels_ms: args.levels.clone(),
        predictors,
        seed: args.seed,
        threads: args.threads.unwrap_or_else(available_threads),
    };
    let cells = (config.levels_ms.len() * config.participants.len()) as u64;
    let bar = progress_bar_of(cells, "diagnose", "participant-levels")?;
    let started = std::time::Instant::now();
    let rows = diagnose::diagnose(&config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let text = format!(
        "`ptgc-lab diagnose` on {}, participants {}, seed {}; means over the participants; {:.0} s\n\n{}",
        config.network.name,
        args.participants.join(", "),
        args.seed,
        started.elapsed().as_secs_f64(),
        diagnose::format_rows(&rows)
    );
    print!("{text}");
    match &args.out {
        Some(path) => write_file(path, &text),
        None => Ok(()),
    }
}

fn tune_tracker(args: &TuneArgs, cohort: Cohort) -> anyhow::Result<()> {
    let candidates = tune::grid(
        &crate::Tracker::shipped(),
        &args.gains,
        &args.yaw_damping,
        &args.filters,
        &args.stitching,
        &args.plan_hold,
    )?;
    let config = tune::SweepConfig {
        candidates,
        roads: args.roads,
        levels_ms: args.levels.clone(),
        cohort,
        seed: args.seed,
        threads: args.threads.unwrap_or_else(available_threads),
    };
    let laps = (config.candidates.len() + 1) * config.roads as usize * config.levels_ms.len();
    let bar = progress_bar(laps as u64, "tune-tracker")?;
    let started = std::time::Instant::now();
    let (scores, dc) = tune::sweep(&config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let text = format!(
        "`ptgc-lab tune-tracker`: PTGC(CTRA) against DC, {} generated loops (seed {} + r) each with an operator drawn from the cohort's ranges, at {} ms; {laps} laps in {:.0} s\n\n{}",
        args.roads,
        args.seed,
        args.levels
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        started.elapsed().as_secs_f64(),
        tune::format_scores(&scores, dc)
    );
    print!("{text}");
    match &args.out {
        Some(path) => write_file(path, &text),
        None => Ok(()),
    }
}

fn record_commands(
    args: &RecordCommandsArgs,
    network: RoadNetwork,
    cohort: &Cohort,
) -> anyhow::Result<()> {
    let participant = cohort.participant(&args.participant)?.clone();
    let config = RunConfig {
        network,
        seed: args.seed,
        ..RunConfig::paper(
            ControlMode::Dc,
            Duration::from_millis(args.delay_ms),
            participant,
        )
    };
    let (result, _, mut arrivals) = diagnose::run_logged(&config)?;
    print_lap(&config, &result);
    if let Some(seconds) = args.seconds {
        arrivals.retain(|a| a.t_ns as f64 <= seconds * 1e9);
    }
    let header = format!(
        "Commands as the vehicle received them: {} in DC at {} ms on {}, seed {} (`ptgc-lab record-commands`).\nt_ns (simulated time from the start), the command's protocol envelope in hex.",
        args.participant, args.delay_ms, config.network.name, args.seed
    );
    diagnose::write_arrivals(&args.out, &header, &arrivals)?;
    println!(
        "{} commands written to {}",
        arrivals.len(),
        args.out.display()
    );
    Ok(())
}

/// The figures' paths relative to the report's directory `out`.
fn relative_to(out: &Path, figures: &[PathBuf]) -> Vec<PathBuf> {
    figures
        .iter()
        .filter_map(|f| f.strip_prefix(out).ok().map(Path::to_path_buf))
        .collect()
}

/// The runs of `files` together; a run in two of them is refused.
fn read_all_runs(files: &[PathBuf]) -> anyhow::Result<Vec<RunRow>> {
    let mut rows: Vec<RunRow> = Vec::new();
    let mut seen: HashMap<(String, Cell, u32), &Path> = HashMap::new();
    for file in files {
        for row in stats::read_runs(file)? {
            let key = (row.participant.clone(), Cell::of(&row), row.repetition);
            if let Some(first) = seen.insert(key, file) {
                bail!(
                    "{}: {} {} repetition {} is also in {}",
                    file.display(),
                    row.participant,
                    Cell::of(&row),
                    row.repetition,
                    first.display()
                );
            }
            rows.push(row);
        }
    }
    Ok(rows)
}

fn report_runs(args: &ReportArgs, network: &RoadNetwork) -> anyhow::Result<()> {
    let rows = read_all_runs(&args.runs)?;
    let predictors: BTreeSet<&str> = rows.iter().filter_map(|r| r.predictor.as_deref()).collect();
    if predictors.is_empty() {
        bail!("the files have no PTGC run to set beside DC");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let files: Vec<String> = args.runs.iter().map(|f| f.display().to_string()).collect();
    let context = report::Context {
        title: "The paper's study, from runs.csv files".to_owned(),
        source: format!("Runs: {}.", files.join(", ")),
    };
    for predictor in predictors {
        let suffix = if predictor == study::PREDICTOR {
            String::new()
        } else {
            format!("-{predictor}")
        };
        let text = match Analysis::new(&rows, predictor) {
            Ok(analysis) => {
                let overall = stats::overall_by_participant(&rows, &analysis)?;
                let figures = report::figures(
                    &args.out.join(format!("figures{suffix}")),
                    &analysis,
                    &overall,
                    network,
                    &[],
                )?;
                let relative = relative_to(&args.out, &figures);
                report::markdown(&context, &rows, &analysis, &overall, &relative)
            }
            Err(e) => {
                let of_predictor: Vec<RunRow> = rows
                    .iter()
                    .filter(|r| r.predictor.as_deref().is_none_or(|p| p == predictor))
                    .cloned()
                    .collect();
                report::descriptive(&context, &of_predictor, &e.to_string())
            }
        };
        let path = args.out.join(format!("report{suffix}.md"));
        std::fs::write(&path, &text).with_context(|| format!("writing {}", path.display()))?;
        print!("{text}");
        println!("\n{} written", path.display());
    }
    Ok(())
}

fn compare_runs(args: &CompareArgs, network: &RoadNetwork, cohort: &Cohort) -> anyhow::Result<()> {
    let network_rows = stats::read_runs(&args.runs)?;
    let twin = compare::lock_step_twin(
        &network_rows,
        cohort,
        network,
        args.repetitions,
        args.threads.unwrap_or_else(available_threads),
        &|| {},
    )?;
    print!("{}", compare::format_comparison(&network_rows, &twin));
    Ok(())
}

fn perturb(args: &PerturbArgs, cohort: &Cohort, from: Option<&Path>) -> anyhow::Result<()> {
    if !(0.0..0.95).contains(&args.by) {
        bail!("--by must be in 0 ..< 0.95, not {}", args.by);
    }
    let other = calibrate::perturbed(cohort, args.by, args.seed);
    let text = toml::to_string(&other).context("the cohort as TOML")?;
    let header = format!(
        "# {} perturbed by up to ±{:.0} % per parameter, seed {} (`ptgc-lab perturb-cohort`).\n",
        from.map_or("The default cohort".to_owned(), |p| p.display().to_string()),
        100.0 * args.by,
        args.seed
    );
    write_file(&args.out, &(header + &text))
}

fn study(
    args: StudyArgs,
    network: RoadNetwork,
    cohort: Cohort,
    from: Option<&Path>,
) -> anyhow::Result<()> {
    let config = StudyConfig {
        cohort,
        network,
        arms: args.arms.clone(),
        repetitions: args.repetitions,
        seed: args.seed,
        threads: args.threads.unwrap_or_else(available_threads),
        mc: if args.arms.contains(&Arm::Mc) {
            Some(
                PredictorArgs {
                    predictor: predictor::Choice::Learned(predictor::Kind::Mc),
                    weights: None,
                }
                .spec()?,
            )
        } else {
            None
        },
    };
    let laps = study::schedule(&config)?.len();
    let bar = progress_bar(laps as u64, "study")?;
    let started = std::time::Instant::now();
    let runs = study::run_study(&config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let rows: Vec<RunRow> = runs.iter().map(StudyRun::row).collect();
    let csv = args.out.join("runs.csv");
    stats::write_runs(&csv, &rows)?;
    // One analysis and report per predictor of the design: CTRA's in
    // report.md, the learned MC's in report-mc.md.
    let mut written = Vec::new();
    for (predictor, suffix) in [("ctra", ""), ("mc", "-mc")] {
        let wanted = match predictor {
            "ctra" => args.arms.contains(&Arm::Ctra),
            _ => args.arms.contains(&Arm::Mc),
        };
        if wanted {
            let path = study_report(
                &args, &config, from, &runs, &rows, predictor, suffix, seconds,
            )?;
            written.push(path.display().to_string());
        }
    }
    println!(
        "\n{laps} laps in {seconds:.0} s; {} and {} written",
        csv.display(),
        written.join(", ")
    );
    Ok(())
}

/// The analysis of `predictor`'s design in `rows`: `report{suffix}.md` and
/// `figures{suffix}/` in the study's folder; its path.
#[allow(clippy::too_many_arguments, reason = "the parts of one study")]
fn study_report(
    args: &StudyArgs,
    config: &StudyConfig,
    from: Option<&Path>,
    runs: &[StudyRun],
    rows: &[RunRow],
    predictor: &str,
    suffix: &str,
    seconds: f64,
) -> anyhow::Result<PathBuf> {
    let analysis = Analysis::new(rows, predictor)?;
    let overall = stats::overall_by_participant(rows, &analysis)?;
    let paths = paths_at(runs, &analysis, 800, predictor);
    let figures = report::figures(
        &args.out.join(format!("figures{suffix}")),
        &analysis,
        &overall,
        &config.network,
        &paths,
    )?;
    let relative = relative_to(&args.out, &figures);
    let context = report::Context {
        title: "The paper's study with the simulated cohort (lock-step)".to_owned(),
        source: format!(
            "Cohort: {}; road: {}; arms: {}; seed {}; {} runs in {seconds:.0} s.",
            from.map_or("the default cohort".to_owned(), |p| p.display().to_string()),
            config.network.name,
            args.arms
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", "),
            args.seed,
            rows.len(),
        ),
    };
    let text = report::markdown(&context, rows, &analysis, &overall, &relative);
    let report_path = args.out.join(format!("report{suffix}.md"));
    std::fs::write(&report_path, &text)
        .with_context(|| format!("writing {}", report_path.display()))?;
    print!("{text}");
    Ok(report_path)
}

/// DC's and PTGC's (with `predictor`) path at `delay_ms` of the first
/// participant the analysis kept, first repetition (the paper's Fig. 9).
fn paths_at(
    runs: &[StudyRun],
    analysis: &Analysis,
    delay_ms: u64,
    predictor: &str,
) -> Vec<DrivenPath> {
    let Some(who) = analysis.participants.first() else {
        return Vec::new();
    };
    runs.iter()
        .filter(|r| {
            &r.job.participant.name == who
                && r.job.repetition == 0
                && r.job.delay.constant_ms() == Some(delay_ms)
                && (r.job.mode == ControlMode::Dc || r.job.predictor.name() == predictor)
        })
        .map(|r| DrivenPath {
            label: format!("{:?} ({who})", r.job.mode).to_uppercase(),
            points: r.result.path.clone(),
        })
        .collect()
}

fn calibrate(
    args: CalibrateArgs,
    network: RoadNetwork,
    cohort: Cohort,
    from: Option<&Path>,
) -> anyhow::Result<()> {
    if args.repetitions == 0 {
        bail!("--repetitions must be at least 1");
    }
    let config = CalibrationConfig {
        cohort,
        network,
        repetitions: args.repetitions,
        iterations: args.iterations,
        threads: args.threads.unwrap_or_else(available_threads),
        seed: args.seed,
    };
    let laps = (calibrate::LEVELS_MS.len() + 1)
        * config.cohort.participants.len()
        * args.repetitions as usize;
    let bar = progress_bar(laps as u64, "candidate")?;
    let started = std::time::Instant::now();
    let evaluated = AtomicUsize::new(0);
    let fit = calibrate::calibrate(&config, &|| bar.inc(1), &|e| {
        let n = evaluated.fetch_add(1, Ordering::Relaxed) + 1;
        say(
            &bar,
            format!(
                "candidate {n}: loss {:.2}, factors {}",
                e.loss,
                factors_text(&e.factors)
            ),
        );
        bar.reset();
    })?;
    bar.finish_and_clear();
    write_cohort(&args.out, &fit, &config, from, started.elapsed())?;
    print!("{}", calibration_table(&fit.best));
    println!(
        "{} candidates in {:.0} s; best loss {:.2}, factors {}; written to {}",
        fit.evaluations,
        started.elapsed().as_secs_f64(),
        fit.best.loss,
        factors_text(&fit.best.factors),
        args.out.display()
    );
    Ok(())
}

fn factors_text(factors: &[f64]) -> String {
    calibrate::FITTED
        .iter()
        .zip(factors)
        .map(|(name, f)| format!("{name} ×{f:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Prints `line` above the bar, or on stderr where the bar is hidden (not
/// a terminal), so logs keep it.
pub(crate) fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// A progress bar of `len` steps, or an error naming the template.
pub(crate) fn progress_bar(len: u64, what: &str) -> anyhow::Result<ProgressBar> {
    progress_bar_of(len, what, "laps")
}

/// A progress bar of `len` `unit`s.
pub(crate) fn progress_bar_of(len: u64, what: &str, unit: &str) -> anyhow::Result<ProgressBar> {
    let style = ProgressStyle::with_template(&format!(
        "{what} {{bar:40}} {{pos}}/{{len}} {unit}, {{elapsed}} elapsed, {{eta}} left"
    ))
    .context("progress bar template")?;
    Ok(ProgressBar::new(len).with_style(style))
}

/// Ours against the paper's Table VI, as Markdown.
pub fn calibration_table(best: &Evaluation) -> String {
    let mut out = String::from(
        "| t_d (ms) | ΔTCT ours / paper (s) | ΔD2C ours / paper (m²) | ΔSE ours / paper (°) | valid |\n|---|---|---|---|---|\n",
    );
    out.push_str(&format!(
        "| 0 | – | – | – | {:.0} % |\n",
        100.0 * best.baseline_valid
    ));
    for (i, level) in best.levels.iter().enumerate() {
        out.push_str(&format!(
            "| {} | {:+.1} / {:+.1} | {:+.0} / {:+.0} | {:+.2} / {:+.2} | {:.0} % |\n",
            level.delay_ms,
            level.tct,
            calibrate::PAPER_TCT_S[i],
            level.d2c,
            calibrate::PAPER_D2C_M2[i],
            level.se,
            calibrate::PAPER_SE_DEG[i],
            100.0 * level.valid,
        ));
    }
    out
}

/// Writes `text` to `path`, making its folder.
pub(crate) fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    println!("written {}", path.display());
    Ok(())
}

/// Writes the calibrated cohort with a header saying how it was fitted.
fn write_cohort(
    path: &Path,
    fit: &Calibration,
    config: &CalibrationConfig,
    from: Option<&Path>,
    took: Duration,
) -> anyhow::Result<()> {
    let body = toml::to_string(&fit.cohort).context("the calibrated cohort as TOML")?;
    let table: String = calibration_table(&fit.best)
        .lines()
        .map(|l| format!("# {l}\n"))
        .collect();
    let header = format!(
        "# Calibrated by `ptgc-lab calibrate` to the paper's DC results (Table VI) only;\n\
         # PTGC was never run. Started from {}, on {}, {} laps per participant and level,\n\
         # seed {}, {} candidates in {:.0} s; loss {:.2}.\n\
         # Factors on every participant's value: {}.\n\
         # Units: s, m, m/s, m/s², rad/√s; gains are per radian (station-core/src/operator.rs).\n#\n{table}\n",
        from.map_or("the built-in cohort".to_owned(), |p| p
            .display()
            .to_string()),
        config.network.name,
        config.repetitions,
        config.seed,
        fit.evaluations,
        took.as_secs_f64(),
        fit.best.loss,
        factors_text(&fit.best.factors),
    );
    write_file(path, &(header + &body))
}

fn one_lap(args: RunArgs, network: RoadNetwork, cohort: &Cohort) -> anyhow::Result<()> {
    let participant = cohort.participant(&args.participant)?.clone();
    let mut config = RunConfig {
        network,
        seed: args.seed,
        predictor: args.predictor.spec()?,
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
        "{} {:?}: TCT {:.1} s, D2C {:.1} m², SE {:.2}°, mean speed {:.1} km/h, off road {:.1} s (longest {:.1} s), collisions {}, emergency brakes {} (backed up {} times), plans refused {}, measured t_d p50 {} ms p95 {} ms max {} ms, {} commands rejected",
        config.participant.name,
        config.mode,
        m.tct,
        m.d2c,
        m.se,
        m.mean_speed * 3.6,
        m.time_off_road,
        m.longest_off_road,
        m.collisions,
        result.emergency_brakes,
        result.backups,
        result.plans_refused,
        at(0.5),
        at(0.95),
        at(1.0),
        result.rejected,
    );
    println!(
        "the operator's perceived lag: steering {:.0} ms, pedals {:.0} ms (means over the lap)",
        result.perceived_lag.0 * 1e3,
        result.perceived_lag.1 * 1e3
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
        predictor: args.predictor.spec()?,
        modes: vec![ControlMode::Dc, ControlMode::Ptgc],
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
