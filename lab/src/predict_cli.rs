//! `ptgc-predict`: the learned predictor's dataset, training and
//! evaluation (`ptgc-predict --help`).
//!
//! - `dataset`: drives the laps of [`crate::dataset`] and writes their
//!   windows (one safetensors file), printing their number and size.
//! - `train`: trains M, C or MC on the training roads, validating on the
//!   validation roads after each epoch; writes the weights and their card
//!   after each epoch, so `--resume` continues an interrupted run.
//! - `eval`: Tables I and II and minADE on the test roads for CTRA and the
//!   weights given, as Markdown and CSV.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use clap::{Args, Parser, Subcommand, ValueEnum as _};
use predictor::features::{BEV_CELLS, FUTURE_STEPS};
use predictor::model::{Kind, ModelConfig};
use predictor::train::{
    EpochReport, Predictions, TrainConfig, Trainer, Windows, ade_fde, predict_all,
};
use predictor::{Card, Learned};
use protocol::ControlMode;
use station_core::cohort::Cohort;
use vehicle_control::predictor::{Ctra, Horizon, Predictor};
use vehicle_sim::SimConfig;

use crate::batch::available_threads;
use crate::cli::{progress_bar_of, say, write_file};
use crate::dataset::{DatasetConfig, Drivers, Split, split_of};

/// The learned intent predictor: dataset, training, evaluation.
#[derive(Debug, Parser)]
#[command(name = "ptgc-predict", version)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Drive generated roads with sampled operators and write the windows.
    Dataset(DatasetArgs),
    /// Train a model on the training roads' windows.
    Train(TrainArgs),
    /// Tables I and II on the test roads' windows.
    Eval(EvalArgs),
}

#[derive(Debug, Args)]
struct DatasetArgs {
    /// Roads, one lap each (split 3:1:1 by road).
    #[arg(long, default_value_t = 200)]
    roads: u32,
    /// Seeds roads, operators, delays and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Share of laps driven under a constant delay of 200–800 ms. None by
    /// default: PTGC drove best on MC trained without delayed laps
    /// (`lab/results/predictor/experiments.md`).
    #[arg(long, default_value_t = 0.0)]
    delayed_share: f64,
    /// How the delayed laps are driven: dc, or ptgc (with CTRA), so that
    /// the model sees histories of a car that PTGC drives.
    #[arg(long, value_enum, default_value = "dc")]
    delayed_in: ControlMode,
    /// One window every this many commands (20 Hz).
    #[arg(long, default_value_t = 4)]
    stride: usize,
    /// The cohort whose parameter ranges the operators are drawn from
    /// (default: the default cohort).
    #[arg(long)]
    cohort: Option<PathBuf>,
    /// Who drives: operators sampled from the cohort's ranges, or the
    /// cohort's own participants on the test roads only (for `eval`).
    #[arg(long, value_enum, default_value = "sampled")]
    drivers: Drivers,
    /// Cells along each side of the windows' BEVs: the LiDAR's 256 (the
    /// paper's 0.125 m) pooled to a divisor of it; `train` pools further.
    #[arg(long, default_value_t = BEV_CELLS)]
    bev_cells: usize,
    /// Where to write the windows.
    #[arg(long, default_value = "out/predictor/windows.safetensors")]
    out: PathBuf,
}

#[derive(Debug, Args)]
struct TrainArgs {
    /// The windows (`ptgc-predict dataset`); several files, comma-separated,
    /// are trained on together (they must hold different roads: make them
    /// with seeds further apart than their roads).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "out/predictor/windows.safetensors"
    )]
    data: Vec<PathBuf>,
    /// m, c or mc.
    #[arg(long, default_value = "mc")]
    model: Kind,
    /// Trajectories predicted, N. One by default: its path was the most
    /// accurate of N = 1, 3, 6 and PTGC drove best on it
    /// (`lab/results/predictor/experiments.md`).
    #[arg(long, default_value_t = 1)]
    modes: usize,
    /// Cells along each side of the BEV the model reads, a multiple of 16
    /// that divides the windows' (which are pooled to it).
    #[arg(long, default_value_t = BEV_CELLS)]
    bev_cells: usize,
    /// Epochs in all.
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Windows per step.
    #[arg(long, default_value_t = 128)]
    batch: usize,
    /// AdamW's learning rate.
    #[arg(long, default_value_t = 1e-3)]
    learning_rate: f64,
    /// α of eq. 10.
    #[arg(long, default_value_t = 1.0)]
    alpha: f64,
    /// Initialisation and shuffling.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue from the weights and card at --out.
    #[arg(long)]
    resume: bool,
    /// What the data was driven by, for the card.
    #[arg(
        long,
        default_value = "station-core/cohort/default.toml (calibrated operator)"
    )]
    operator_model: String,
    /// Where to write the weights (the card goes beside them).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct EvalArgs {
    /// The windows (`ptgc-predict dataset`).
    #[arg(long, default_value = "out/predictor/windows.safetensors")]
    data: PathBuf,
    /// Weights to evaluate (default: the shipped M, C and MC).
    #[arg(long)]
    weights: Vec<PathBuf>,
    /// Where to write `table1.md`, `table1.csv`, `table2.md`, `table2.csv`
    /// and Fig. 4 (`fig4-predicted-trajectories.png`).
    #[arg(long, default_value = "out/predictor/eval")]
    out: PathBuf,
}

/// Runs the command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Dataset(a) => dataset(a),
        Command::Train(a) => train(a),
        Command::Eval(a) => eval(a),
    }
}

fn dataset(args: DatasetArgs) -> anyhow::Result<()> {
    let cohort = match &args.cohort {
        Some(path) => Cohort::load(path)?,
        None => Cohort::default_cohort(),
    };
    let config = DatasetConfig {
        roads: args.roads,
        seed: args.seed,
        delayed_share: args.delayed_share,
        delayed_in: args.delayed_in,
        stride: args.stride,
        cohort,
        drivers: args.drivers,
        bev_cells: args.bev_cells,
        threads: available_threads(),
    };
    let laps = crate::dataset::laps(&config).len() as u64;
    let bar = progress_bar_of(laps, "dataset", "laps")?;
    let started = Instant::now();
    let windows = crate::dataset::generate(&config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    windows.save(&args.out)?;
    let about = format!(
        "ptgc-predict dataset --roads {} --seed {} --delayed-share {} --delayed-in {} --stride {}{} --drivers {} --bev-cells {}: {} windows",
        args.roads,
        args.seed,
        args.delayed_share,
        args.delayed_in
            .to_possible_value()
            .map_or_else(String::new, |v| v.get_name().to_owned()),
        args.stride,
        args.cohort
            .as_ref()
            .map_or(String::new(), |c| format!(" --cohort {}", c.display())),
        args.drivers
            .to_possible_value()
            .map_or_else(String::new, |v| v.get_name().to_owned()),
        args.bev_cells,
        windows.len()
    );
    std::fs::write(about_path(&args.out), &about)?;
    let bytes = std::fs::metadata(&args.out)?.len();
    let count = |s: Split| {
        (0..windows.len())
            .filter(|&i| split_of(windows.road[i]) == s)
            .count()
    };
    println!(
        "{} windows ({} train, {} validation, {} test) from {} laps in {:.0} s; {} ({:.1} MB)",
        windows.len(),
        count(Split::Train),
        count(Split::Validation),
        count(Split::Test),
        laps,
        started.elapsed().as_secs_f64(),
        args.out.display(),
        bytes as f64 / 1e6
    );
    Ok(())
}

/// Where `dataset` says how it made a windows file.
fn about_path(windows: &Path) -> PathBuf {
    windows.with_extension("txt")
}

fn load_windows(path: &Path) -> anyhow::Result<Windows> {
    Windows::load(path).with_context(|| {
        format!(
            "reading the windows (make them with `ptgc-predict dataset --out {}`)",
            path.display()
        )
    })
}

fn train(args: TrainArgs) -> anyhow::Result<()> {
    let cells = args.bev_cells;
    let split = TrainingData::load(&args.data, cells)?;
    let model = ModelConfig {
        kind: args.model,
        modes: args.modes,
        bev_cells: cells,
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| predictor::shipped(args.model));
    let config = TrainConfig {
        model,
        epochs: args.epochs,
        batch: args.batch,
        learning_rate: args.learning_rate,
        alpha: args.alpha,
        seed: args.seed,
    };
    let mut trainer = Trainer::new(config)?;
    let mut spent = 0.0;
    if args.resume {
        spent = resume(&mut trainer, &out, model)?;
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    println!(
        "training {} (N = {}, BEV {cells} × {cells}) on {} windows, validating on {}",
        model.kind.name(),
        model.modes,
        split.train.len(),
        split.validation.len()
    );
    let batches = split.train.len().div_ceil(args.batch) as u64;
    while trainer.epochs_done < args.epochs {
        let started = Instant::now();
        let bar = progress_bar_of(
            batches,
            &format!("epoch {}", trainer.epochs_done + 1),
            "batches",
        )?;
        let report = trainer.epoch(&split.train, &split.validation, |_, _| bar.inc(1))?;
        bar.finish_and_clear();
        spent += started.elapsed().as_secs_f64();
        trainer.checkpoint(&out)?;
        let card = split.card(&args, model, &report, spent);
        std::fs::write(Card::path(&out), toml::to_string(&card)?)?;
        say(
            &bar,
            format!(
                "epoch {}: train loss {:.4}, validation loss {:.4}, validation minADE {:.3} m ({:.0} s)",
                report.epoch,
                report.train_loss,
                report.validation_loss,
                report.validation_min_ade_m,
                spent
            ),
        );
    }
    println!(
        "written {} and its card ({:.0} s of training)",
        out.display(),
        spent
    );
    Ok(())
}

/// The windows of the training and validation roads of every file, and
/// what made them.
struct TrainingData {
    train: Windows,
    validation: Windows,
    /// How each file was made, joined.
    made: String,
}

impl TrainingData {
    /// The card of weights trained on these data by `args` up to `report`'s
    /// epoch, in `spent` seconds.
    fn card(&self, args: &TrainArgs, model: ModelConfig, report: &EpochReport, spent: f64) -> Card {
        Card {
            model,
            operator_model: args.operator_model.clone(),
            data: format!(
                "{}; {} training windows, {} validation; split 3:1:1 by road",
                self.made,
                self.train.len(),
                self.validation.len()
            ),
            seed: args.seed,
            epochs: report.epoch,
            alpha: args.alpha,
            validation_loss: report.validation_loss,
            validation_min_ade_m: report.validation_min_ade_m,
            training_s: spent,
        }
    }

    fn load(paths: &[PathBuf], cells: usize) -> anyhow::Result<Self> {
        let (mut train, mut validation) = (
            Windows::with_bev_cells(cells),
            Windows::with_bev_cells(cells),
        );
        let mut made = Vec::new();
        for path in paths {
            let all = load_windows(path)?
                .pooled(cells)
                .with_context(|| format!("{}: --bev-cells {cells}", path.display()))?;
            train.extend(&all.on_roads(|r| split_of(r) == Split::Train))?;
            validation.extend(&all.on_roads(|r| split_of(r) == Split::Validation))?;
            made.push(format!(
                "{} ({})",
                path.display(),
                std::fs::read_to_string(about_path(path))
                    .unwrap_or_else(|_| "made by an unknown command".to_owned())
                    .trim()
            ));
        }
        let made = made.join(" + ");
        anyhow::ensure!(
            !train.is_empty() && !validation.is_empty(),
            "{made}: {} training and {} validation windows; both must be some",
            train.len(),
            validation.len()
        );
        Ok(Self {
            train,
            validation,
            made,
        })
    }
}

/// `--resume`: loads the weights at `out` after the epochs its card says,
/// if it is `model`; the seconds of training it already had.
fn resume(trainer: &mut Trainer, out: &Path, model: ModelConfig) -> anyhow::Result<f64> {
    let card_path = Card::path(out);
    let card: Card = toml::from_str(
        &std::fs::read_to_string(&card_path)
            .with_context(|| format!("--resume: reading {}", card_path.display()))?,
    )
    .with_context(|| format!("--resume: {} is not a weights card", card_path.display()))?;
    anyhow::ensure!(
        card.model == model,
        "--resume: {} is {:?}, not {:?}",
        out.display(),
        card.model,
        model
    );
    trainer
        .resume(out, card.epochs)
        .with_context(|| format!("--resume: loading {}", out.display()))?;
    println!("resuming {} after epoch {}", out.display(), card.epochs);
    Ok(card.training_s)
}

/// Horizons of Table I, in points of 0.1 s.
const HORIZONS: [(usize, &str); 3] = [(5, "0.5 s"), (10, "1 s"), (20, "2 s")];
/// Table II's thresholds on the 1 s FDE, m.
const THRESHOLDS: [f64; 5] = [1.0, 1.5, 2.0, 2.5, 3.0];

/// One predictor's errors on the test windows.
#[derive(Debug, Clone)]
pub struct Errors {
    /// Its name.
    pub name: String,
    /// (ADE, FDE) at 0.5, 1 and 2 s, m.
    pub table1: [(f64, f64); 3],
    /// minADE over the N modes at 2 s, m.
    pub min_ade: f64,
    /// Share of 1 s FDE above each threshold.
    pub table2: [f64; 5],
}

/// The errors of `predictions` on `windows`.
pub fn errors(name: &str, windows: &Windows, predictions: &Predictions) -> Errors {
    let n = windows.len().max(1) as f64;
    let mut table1 = [(0.0, 0.0); 3];
    let mut min_ade = 0.0;
    let mut above = [0usize; 5];
    for i in 0..windows.len() {
        let truth = windows.truth(i);
        for (k, (steps, _)) in HORIZONS.iter().enumerate() {
            let (a, f) = ade_fde(&predictions.chosen[i], &truth, *steps);
            table1[k].0 += a / n;
            table1[k].1 += f / n;
        }
        let fde1 = ade_fde(&predictions.chosen[i], &truth, 10).1;
        for (t, count) in THRESHOLDS.iter().zip(&mut above) {
            *count += usize::from(fde1 > *t);
        }
        min_ade += predictions.modes[i]
            .iter()
            .map(|m| ade_fde(m, &truth, FUTURE_STEPS).0)
            .fold(f64::INFINITY, f64::min)
            / n;
    }
    Errors {
        name: name.into(),
        table1,
        min_ade,
        table2: above.map(|c| c as f64 / n),
    }
}

/// CTRA's predictions on the windows, as the vehicle runs it.
pub fn ctra_predictions(windows: &Windows) -> Predictions {
    let mut ctra = Ctra::for_vehicle(&SimConfig::default().vehicle);
    let horizon = Horizon::default();
    let mut p = Predictions::default();
    for i in 0..windows.len() {
        let points: Vec<[f64; 2]> = ctra
            .predict(&windows.input(i), None, &horizon)
            .ok()
            .and_then(|t| t.into_iter().next())
            .map(|t| t.points.iter().skip(1).map(|q| [q.x, q.y]).collect())
            .unwrap_or_else(|| vec![[0.0, 0.0]; FUTURE_STEPS]);
        p.modes.push(vec![points.clone()]);
        p.chosen.push(points);
    }
    p
}

fn eval(args: EvalArgs) -> anyhow::Result<()> {
    let all = load_windows(&args.data)?;
    let test = all.on_roads(|r| split_of(r) == Split::Test);
    anyhow::ensure!(!test.is_empty(), "{}: no test windows", args.data.display());
    let weights = if args.weights.is_empty() {
        Kind::ALL.iter().map(|k| predictor::shipped(*k)).collect()
    } else {
        args.weights.clone()
    };
    let ctra = ctra_predictions(&test);
    let mut rows = vec![errors("CTRA", &test, &ctra)];
    let mut figure = vec![("CTRA".to_owned(), ctra)];
    for path in &weights {
        let learned = Learned::load(path)?;
        let mut name = format!(
            "{} (N = {}",
            learned.card().model.kind.name().to_uppercase(),
            learned.card().model.modes
        );
        if !args.weights.is_empty() {
            // Named files may hold the same kind twice: say which is which.
            let _ = write!(name, ", {}", path.display());
        }
        name.push(')');
        let cells = learned.card().model.bev_cells;
        let seen = test
            .clone()
            .pooled(cells)
            .with_context(|| format!("{}: its BEV of {cells} cells", path.display()))?;
        let predictions = predict_all(learned.model(), &seen)?;
        rows.push(errors(&name, &test, &predictions));
        figure.push((name, predictions));
    }
    let about = std::fs::read_to_string(about_path(&args.data)).unwrap_or_default();
    let drivers = if about.contains("--drivers cohort") {
        "driven by the cohort's own participants, unseen in training"
    } else {
        "operators sampled from the cohort's ranges, not in the training data"
    };
    let (md1, csv1, md2, csv2) = tables(&rows, test.len(), drivers);
    print!("{md1}\n{md2}");
    write_file(&args.out.join("table1.md"), &md1)?;
    write_file(&args.out.join("table1.csv"), &csv1)?;
    write_file(&args.out.join("table2.md"), &md2)?;
    write_file(&args.out.join("table2.csv"), &csv2)?;
    let fig4 = args.out.join("fig4-predicted-trajectories.png");
    crate::fig4::draw(&fig4, &test, &figure)?;
    println!("written {}", fig4.display());
    Ok(())
}

/// Tables I and II as Markdown and CSV; `drivers` says who drove the
/// windows. The first row is the baseline the others' ADE is divided into.
pub fn tables(rows: &[Errors], windows: usize, drivers: &str) -> (String, String, String, String) {
    let mut md1 = format!(
        "Table I on {windows} test windows (test roads, {drivers}), m\n\n\
         | model | ADE 0.5 s | FDE 0.5 s | ADE 1 s | FDE 1 s | ADE 2 s | FDE 2 s | minADE 2 s |\n\
         |---|---|---|---|---|---|---|---|\n"
    );
    let mut csv1 = String::from("model,ade_0.5,fde_0.5,ade_1,fde_1,ade_2,fde_2,min_ade_2\n");
    let mut md2 = format!(
        "Table II: share of 1 s FDE above each error, {windows} test windows\n\n\
         | model | > 1 m | > 1.5 m | > 2 m | > 2.5 m | > 3 m |\n|---|---|---|---|---|---|\n"
    );
    let mut csv2 = String::from("model,above_1,above_1.5,above_2,above_2.5,above_3\n");
    for r in rows {
        // ADE and FDE at each horizon, to `digits` decimals, joined by `sep`.
        let cells = |digits: usize, sep: &str| {
            r.table1
                .iter()
                .flat_map(|(a, f)| [a, f])
                .map(|v| format!("{v:.digits$}"))
                .collect::<Vec<_>>()
                .join(sep)
        };
        let _ = writeln!(
            md1,
            "| {} | {} | {:.3} |",
            r.name,
            cells(3, " | "),
            r.min_ade
        );
        let _ = writeln!(csv1, "{},{},{:.5}", r.name, cells(5, ","), r.min_ade);
        let shares: Vec<String> = r
            .table2
            .iter()
            .map(|s| format!("{:.1} %", 100.0 * s))
            .collect();
        let _ = writeln!(md2, "| {} | {} |", r.name, shares.join(" | "));
        let raw: Vec<String> = r.table2.iter().map(|s| format!("{s:.4}")).collect();
        let _ = writeln!(csv2, "{},{}", r.name, raw.join(","));
    }
    if let Some((base, others)) = rows.split_first() {
        let _ = writeln!(md1, "\n{}'s ADE over each model's:", base.name);
        for r in others {
            let ratios: Vec<String> = HORIZONS
                .iter()
                .zip(base.table1.iter().zip(&r.table1))
                .map(|((_, label), (b, m))| format!("{label} {:.2}", b.0 / m.0))
                .collect();
            let _ = writeln!(md1, "- {}: {}", r.name, ratios.join(", "));
        }
    }
    (md1, csv1, md2, csv2)
}
