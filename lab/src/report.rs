//! The study's report: `report.md` with the paper's Tables III–VII beside
//! ours, and the figures (PNG and SVG, drawn with `plotters`): the driven
//! paths against the lane's centre at 800 ms (the paper's Fig. 9), DC and
//! PTGC per delay with standard errors and significance marks (Fig. 10),
//! and the overall improvement per delay (Fig. 11).
//!
//! Text in the PNGs needs a TrueType font: DejaVu Sans from Debian's
//! `fonts-dejavu-core` (installed by `scripts/setup.sh`), or the file
//! named by `PTGC_FONT`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::Point2;
use plotters::coord::Shift;
use plotters::prelude::*;
use protocol::ControlMode;
use road::{Centerline, RoadNetwork};

use crate::calibrate::{self, LEVELS_MS};
use crate::stats::{
    Analysis, Cell, Effect, Metric, MetricAnalysis, OverallImprovement, RunRow, valid_spread,
};

/// The paper's two-way RM-ANOVA (Tables III–V): (F, P) of Control, Delay
/// and Control × Delay per metric. The paper prints the same F values in
/// all three tables.
const PAPER_ANOVA: [(Metric, [(f64, f64); 3]); 3] = [
    (Metric::D2c, [(30.63, 0.000), (28.61, 0.000), (4.39, 0.002)]),
    (Metric::Tct, [(30.63, 0.000), (28.61, 0.000), (4.39, 0.013)]),
    (Metric::Se, [(30.63, 0.001), (28.61, 0.000), (4.39, 0.005)]),
];
/// The paper's Table VI's P values at [`LEVELS_MS`] (its differences are
/// the calibration's targets, [`calibrate::PAPER_TCT_S`] and beside it).
const PAPER_BASELINE_P: [(Metric, [f64; 5]); 3] = [
    (Metric::D2c, [0.433, 0.008, 0.000, 0.000, 0.000]),
    (Metric::Tct, [1.000, 0.000, 0.000, 0.000, 0.000]),
    (Metric::Se, [1.000, 0.095, 0.000, 0.000, 0.000]),
];
/// The paper's Table VII at 400 … 1000 ms, %: P_D2C, P_TCT, P_SE, P_ove.
const PAPER_IMPROVEMENT: [(u64, [f64; 4]); 4] = [
    (400, [41.0, 48.0, 0.0, 30.0]),
    (600, [59.0, 49.0, 38.0, 49.0]),
    (800, [60.0, 33.0, 28.0, 41.0]),
    (1000, [35.0, 21.0, 23.0, 27.0]),
];

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// No font to write the PNGs' text with.
    #[error(
        "figures need a TrueType font: {path}: {reason}; install Debian's fonts-dejavu-core (scripts/setup.sh does) or set PTGC_FONT to a .ttf file"
    )]
    Font {
        /// The file tried.
        path: String,
        /// Why it failed.
        reason: String,
    },
    /// Drawing or writing a figure failed.
    #[error("figure {path}: {reason}")]
    Draw {
        /// The figure's file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// The output folder could not be made or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// What the report says about how the study was run.
#[derive(Debug, Clone)]
pub struct Context {
    /// The report's title.
    pub title: String,
    /// Where the runs come from, one sentence or more (cohort, road, arms,
    /// seed, runs and time; or the files read).
    pub source: String,
}

fn metric_name(metric: Metric) -> &'static str {
    match metric {
        Metric::Tct => "TCT (s)",
        Metric::D2c => "D2C (m²)",
        Metric::Se => "SE (°)",
    }
}

fn p_text(p: f64) -> String {
    if p < 0.0005 {
        "0.000".to_owned()
    } else {
        format!("{p:.3}")
    }
}

fn effect_row(name: &str, ours: &Effect, paper: (f64, f64)) -> String {
    format!(
        "| {name} | {}, {} | {:.2} | {} | {:.2} | {} |\n",
        ours.df,
        ours.df_error,
        ours.f,
        p_text(ours.p),
        paper.0,
        p_text(paper.1)
    )
}

/// The report where the tests cannot be made (a single participant, runs
/// that are not yet the whole design): `why`, and each task's runs, valid
/// runs and the valid runs' mean ± SD of the three metrics.
pub fn descriptive(context: &Context, rows: &[RunRow], why: &str) -> String {
    let mut out = String::new();
    let participants: std::collections::BTreeSet<&str> =
        rows.iter().map(|r| r.participant.as_str()).collect();
    let _ = writeln!(
        out,
        "# {}\n\n{}\n\n{} runs of {} participant(s) ({}). The paper's tests were not made: {why}\n\n\
         | task | runs | valid | TCT (s) | D2C (m²) | SE (°) |\n|---|---|---|---|---|---|",
        context.title,
        context.source,
        rows.len(),
        participants.len(),
        participants.into_iter().collect::<Vec<_>>().join(", "),
    );
    for cell in cells_of(rows) {
        let runs: Vec<&RunRow> = rows.iter().filter(|r| cell.contains(r)).collect();
        let valid = runs.iter().filter(|r| r.valid).count();
        let _ = write!(out, "| {cell} | {} | {valid} |", runs.len());
        for metric in Metric::ALL {
            let (mean, sd, n) = valid_spread(&runs, metric);
            if n == 0 {
                out.push_str(" – |");
            } else {
                let _ = write!(out, " {mean:.1} ± {sd:.1} |");
            }
        }
        out.push('\n');
    }
    out.push_str(&safety_counts(rows));
    out
}

/// The tasks of `rows`, each once: DC first, then PTGC by predictor, each
/// by delay.
fn cells_of(rows: &[RunRow]) -> Vec<Cell> {
    let mut cells: Vec<Cell> = rows.iter().map(Cell::of).collect();
    cells.sort_by(|a, b| {
        (a.control != ControlMode::Dc, &a.predictor, &a.delay).cmp(&(
            b.control != ControlMode::Dc,
            &b.predictor,
            &b.delay,
        ))
    });
    cells.dedup();
    cells
}

/// Per task: the runs with a collision, the collisions and the emergency
/// brakes, where the runs counted them (nothing where none did).
fn safety_counts(rows: &[RunRow]) -> String {
    if rows
        .iter()
        .all(|r| r.collisions.is_none() && r.emergency_brakes.is_none())
    {
        return String::new();
    }
    let mut out = String::from(
        "\n## Collisions and emergency brakes per task\n\n| task | runs | valid | runs with a collision | collisions | emergency brakes |\n|---|---|---|---|---|---|\n",
    );
    for cell in cells_of(rows) {
        let runs: Vec<&RunRow> = rows.iter().filter(|r| cell.contains(r)).collect();
        let counted = |f: &dyn Fn(&RunRow) -> Option<u64>| {
            let counts: Vec<u64> = runs.iter().filter_map(|r| f(r)).collect();
            if counts.is_empty() {
                ("–".to_owned(), "–".to_owned())
            } else {
                (
                    counts.iter().filter(|&&n| n > 0).count().to_string(),
                    counts.iter().sum::<u64>().to_string(),
                )
            }
        };
        let (with_collision, collisions) = counted(&|r| r.collisions.map(u64::from));
        let (_, brakes) = counted(&|r| r.emergency_brakes);
        let _ = writeln!(
            out,
            "| {cell} | {} | {} | {with_collision} | {collisions} | {brakes} |",
            runs.len(),
            runs.iter().filter(|r| r.valid).count(),
        );
    }
    out
}

/// The report as Markdown: Tables III–VII beside the paper's, the other
/// arms' comparisons, and the figures' files (relative to the report).
pub fn markdown(
    context: &Context,
    rows: &[RunRow],
    analysis: &Analysis,
    overall: &[OverallImprovement],
    figures: &[PathBuf],
) -> String {
    let mut out = String::new();
    let c = &analysis.counts;
    let _ = writeln!(
        out,
        "# {}\n\n{}\n\
         PTGC's predictor here: {}. Analysed: {} records of the design, {} valid, {} used \
         (participants with a valid run in every task: {} of {}).\n",
        context.title,
        context.source,
        analysis.predictor,
        c.records,
        c.valid,
        c.used,
        analysis.participants.len(),
        analysis.participants.len() + analysis.dropped.len(),
    );
    for dropped in &analysis.dropped {
        let cells: Vec<String> = dropped.missing.iter().map(|m| m.cell.to_string()).collect();
        let _ = writeln!(
            out,
            "- dropped {}: no valid run in {}",
            dropped.participant,
            cells.join(", ")
        );
    }
    out.push_str(&means_table(analysis));
    for (metric, paper) in PAPER_ANOVA {
        let m = analysis.metrics.get(metric);
        let _ = write!(
            out,
            "\n## Two-way RM-ANOVA, {} (Table {})\n\n| factor | DF ours | F ours | P ours | F paper | P paper |\n|---|---|---|---|---|---|\n",
            metric_name(metric),
            match metric {
                Metric::D2c => "III",
                Metric::Tct => "IV",
                Metric::Se => "V",
            }
        );
        out.push_str(&effect_row("Control", &m.control, paper[0]));
        out.push_str(&effect_row("Delay", &m.delay, paper[1]));
        out.push_str(&effect_row("Control × Delay", &m.interaction, paper[2]));
    }
    out.push_str(&baseline_table(analysis));
    out.push_str(&improvement_table(analysis));
    out.push_str(
        "\nP_ove per participant (Fig. 11; not set to 0): mean ± SE, t-test against 0\n\n| t_d (ms) | P_ove (%) | P |\n|---|---|---|\n",
    );
    for o in overall {
        let mark = if o.test.p < 0.05 { " *" } else { "" };
        let _ = writeln!(
            out,
            "| {} | {:.0} ± {:.0} | {}{mark} |",
            o.delay_ms,
            100.0 * o.mean,
            100.0 * o.se,
            p_text(o.test.p)
        );
    }
    out.push_str(&other_arms(rows));
    out.push_str(&safety_counts(rows));
    out.push_str("\n## Figures\n\n");
    for figure in figures {
        let _ = writeln!(out, "![{0}]({0})", figure.display());
    }
    out
}

/// DC and PTGC per delay with the LSD pairs (the numbers of Fig. 10).
fn means_table(analysis: &Analysis) -> String {
    let mut out = String::from(
        "\n## DC vs PTGC per delay (Fig. 10): mean ± SE over participants, Fisher's LSD\n\n| t_d (ms) | TCT DC | TCT PTGC | P | D2C DC | D2C PTGC | P | SE DC | SE PTGC | P |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let tct = &analysis.metrics.tct;
    for (i, pair) in tct.lsd.iter().enumerate() {
        let _ = write!(out, "| {} |", pair.delay_ms);
        for metric in [Metric::Tct, Metric::D2c, Metric::Se] {
            let p = &analysis.metrics.get(metric).lsd[i];
            let mark = if p.significant { " *" } else { "" };
            let _ = write!(
                out,
                " {:.1} ± {:.1} | {:.1} ± {:.1} | {}{mark} |",
                p.mean_dc,
                p.se_dc,
                p.mean_ptgc,
                p.se_ptgc,
                p_text(p.p)
            );
        }
        out.push('\n');
    }
    let unprotected: Vec<&str> = [Metric::Tct, Metric::D2c, Metric::Se]
        .into_iter()
        .filter(|m| !analysis.metrics.get(*m).lsd_protected)
        .map(metric_name)
        .collect();
    out.push_str("\n`*`: significant at 0.05 and protected by a significant omnibus F (Control or Control × Delay).\n");
    if !unprotected.is_empty() {
        let _ = writeln!(
            out,
            "Not protected (no significant omnibus F; the pairs' P are shown, not marked): {}.",
            unprotected.join(", ")
        );
    }
    out
}

fn baseline_table(analysis: &Analysis) -> String {
    let mut out = format!(
        "\n## DC against its 0 ms baseline (Table VI): mean difference (0 ms − level), paired t, Bonferroni over {} comparisons\n\n| metric | t_d (ms) | ours | P ours | paper | P paper |\n|---|---|---|---|---|---|\n",
        analysis.comparisons
    );
    for (metric, paper_p) in PAPER_BASELINE_P {
        let paper_difference = match metric {
            Metric::Tct => calibrate::PAPER_TCT_S,
            Metric::D2c => calibrate::PAPER_D2C_M2,
            Metric::Se => calibrate::PAPER_SE_DEG,
        };
        let m: &MetricAnalysis = analysis.metrics.get(metric);
        for b in &m.baseline {
            // The paper prints 0 ms minus the level.
            let theirs = LEVELS_MS
                .iter()
                .position(|&d| d == b.delay_ms)
                .map(|i| (-paper_difference[i], paper_p[i]));
            let (diff, p) = theirs.map_or(("–".to_owned(), "–".to_owned()), |(d, p)| {
                (format!("{d:.2}"), p_text(p))
            });
            let star = |p: f64| if p < 0.05 { "*" } else { "" };
            let _ = writeln!(
                out,
                "| {} | {} | {:.2}{} | {} | {diff}{} | {p} |",
                metric_name(metric),
                b.delay_ms,
                b.mean_difference,
                star(b.p_bonferroni),
                p_text(b.p_bonferroni),
                theirs.map_or("", |(_, p)| star(p)),
            );
        }
    }
    out
}

fn improvement_table(analysis: &Analysis) -> String {
    let mut out = String::from(
        "\n## Normalised improvement of PTGC over DC (eq. 20–21, Table VII), %: ours / paper\n\nSigned (positive: PTGC better; the paper writes absolute values), 0 where the LSD pair is not significant.\n\n| t_d (ms) | P_D2C | P_TCT | P_SE | P_ove |\n|---|---|---|---|---|\n",
    );
    let pct = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{:.0}", 100.0 * v));
    for imp in &analysis.improvement {
        let paper = PAPER_IMPROVEMENT
            .iter()
            .find(|(d, _)| *d == imp.delay_ms)
            .map(|(_, v)| *v);
        let theirs = |i: usize| paper.map_or("–".to_owned(), |v| format!("{:.0}", v[i]));
        let _ = writeln!(
            out,
            "| {} | {} / {} | {} / {} | {} / {} | {} / {} |",
            imp.delay_ms,
            pct(imp.metrics.d2c),
            theirs(0),
            pct(imp.metrics.tct),
            theirs(1),
            pct(imp.metrics.se),
            theirs(2),
            pct(imp.overall),
            theirs(3),
        );
    }
    out
}

/// DC vs PTGC on the delays that are not constant (radio, traces): the
/// means of the valid runs.
fn other_arms(rows: &[RunRow]) -> String {
    let mut named: Vec<String> = rows
        .iter()
        .filter_map(|r| match &r.delay_ms {
            crate::stats::TaskDelay::Named(n) => Some(n.clone()),
            crate::stats::TaskDelay::Constant(_) => None,
        })
        .collect();
    named.sort();
    named.dedup();
    if named.is_empty() {
        return String::new();
    }
    let mut out = String::from(
        "\n## Variable delay: means of the valid runs\n\n| delay | framework | TCT (s) | D2C (m²) | SE (°) | valid |\n|---|---|---|---|---|---|\n",
    );
    for name in &named {
        let named_cells: Vec<Cell> = cells_of(rows)
            .into_iter()
            .filter(|c| matches!(&c.delay, crate::stats::TaskDelay::Named(n) if n == name))
            .collect();
        for cell in named_cells {
            let runs: Vec<&RunRow> = rows.iter().filter(|r| cell.contains(r)).collect();
            let framework =
                crate::framework_label(cell.control, cell.predictor.as_deref().unwrap_or_default());
            let text = |metric| {
                let (mean, _, n) = valid_spread(&runs, metric);
                if n == 0 {
                    "–".to_owned()
                } else {
                    format!("{mean:.1}")
                }
            };
            let _ = writeln!(
                out,
                "| {name} | {framework} | {} | {} | {} | {}/{} |",
                text(Metric::Tct),
                text(Metric::D2c),
                text(Metric::Se),
                runs.iter().filter(|r| r.valid).count(),
                runs.len()
            );
        }
    }
    out
}

/// A driven path for Fig. 9.
#[derive(Debug, Clone)]
pub struct DrivenPath {
    /// "DC" or "PTGC".
    pub label: String,
    /// The rear axle's positions.
    pub points: Vec<Point2<f64>>,
}

static FONT: OnceLock<Result<(), String>> = OnceLock::new();

/// Registers the font once for the PNGs' text.
pub(crate) fn font() -> Result<(), ReportError> {
    let path = std::env::var("PTGC_FONT")
        .unwrap_or_else(|_| "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf".to_owned());
    FONT.get_or_init(|| {
        let bytes = std::fs::read(&path).map_err(|e| e.to_string())?;
        // Once per process: the font lives as long as the figures may.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| "not a TrueType or OpenType font".to_owned())
    })
    .clone()
    .map_err(|reason| ReportError::Font { path, reason })
}

/// Draws the figures into `dir` (each as PNG and SVG; Fig. 9 only where
/// `paths` has some); their paths.
pub fn figures(
    dir: &Path,
    analysis: &Analysis,
    overall: &[OverallImprovement],
    network: &RoadNetwork,
    paths: &[DrivenPath],
) -> Result<Vec<PathBuf>, ReportError> {
    font()?;
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let mut written = Vec::new();
    for (name, size) in [
        ("fig10-dc-vs-ptgc", (1500u32, 450u32)),
        ("fig11-overall-improvement", (600, 450)),
        ("fig9-paths-800ms", (800, 800)),
    ] {
        if name.starts_with("fig9") && paths.is_empty() {
            // No driven paths (a report from runs.csv files): no Fig. 9.
            continue;
        }
        for ext in ["png", "svg"] {
            let path = dir.join(format!("{name}.{ext}"));
            let shown = path.display().to_string();
            let draw_err = |reason: String| ReportError::Draw {
                path: shown.clone(),
                reason,
            };
            if ext == "png" {
                let root = BitMapBackend::new(&path, size).into_drawing_area();
                draw(name, &root, analysis, overall, network, paths).map_err(draw_err)?;
            } else {
                let root = SVGBackend::new(&path, size).into_drawing_area();
                draw(name, &root, analysis, overall, network, paths).map_err(draw_err)?;
            }
            written.push(path);
        }
    }
    Ok(written)
}

fn draw<DB: DrawingBackend>(
    name: &str,
    root: &DrawingArea<DB, Shift>,
    analysis: &Analysis,
    overall: &[OverallImprovement],
    network: &RoadNetwork,
    paths: &[DrivenPath],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    match name {
        "fig10-dc-vs-ptgc" => {
            let panels = root.split_evenly((1, 3));
            for (panel, metric) in panels.iter().zip([Metric::D2c, Metric::Tct, Metric::Se]) {
                metric_bars(panel, analysis, metric).map_err(|e| e.to_string())?;
            }
        }
        "fig11-overall-improvement" => overall_bars(root, overall).map_err(|e| e.to_string())?,
        _ => path_plot(
            root,
            network,
            0,
            "Driven path at 800 ms against the lane's centre",
            paths,
        )
        .map_err(|e| e.to_string())?,
    }
    root.present().map_err(|e| e.to_string())
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

const DC_COLOUR: RGBColor = RGBColor(214, 96, 77);
const PTGC_COLOUR: RGBColor = RGBColor(67, 147, 195);

/// The delay of the category whose middle is at `x` (category i spans
/// i ..< i + 1); nothing elsewhere.
fn delay_label(x: f64, mut delays_ms: impl Iterator<Item = u64>) -> String {
    let i = x.floor();
    if (x - i - 0.5).abs() < 0.01 {
        delays_ms
            .nth(i as usize)
            .map_or(String::new(), |d| format!("{d} ms"))
    } else {
        String::new()
    }
}

fn metric_bars<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    analysis: &Analysis,
    metric: Metric,
) -> DrawResult<DB> {
    let pairs = &analysis.metrics.get(metric).lsd;
    let top = pairs
        .iter()
        .map(|p| (p.mean_dc + p.se_dc).max(p.mean_ptgc + p.se_ptgc))
        .fold(0.0, f64::max)
        * 1.2;
    let mut chart = ChartBuilder::on(area)
        .caption(metric_name(metric), ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..pairs.len() as f64, 0.0..top.max(1e-9))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(pairs.len() * 2 + 1)
        .x_label_formatter(&|x| delay_label(*x, pairs.iter().map(|p| p.delay_ms)))
        .draw()?;
    for (i, p) in pairs.iter().enumerate() {
        let x = i as f64;
        for (offset, mean, se, colour, label) in [
            (0.12, p.mean_dc, p.se_dc, DC_COLOUR, "DC"),
            (0.5, p.mean_ptgc, p.se_ptgc, PTGC_COLOUR, "PTGC"),
        ] {
            let series = chart.draw_series(std::iter::once(Rectangle::new(
                [(x + offset, 0.0), (x + offset + 0.38, mean)],
                colour.filled(),
            )))?;
            if i == 0 {
                series.label(label).legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled())
                });
            }
            chart.draw_series(std::iter::once(ErrorBar::new_vertical(
                x + offset + 0.19,
                mean - se,
                mean,
                mean + se,
                BLACK.filled(),
                8,
            )))?;
        }
        if p.significant {
            let y = (p.mean_dc + p.se_dc).max(p.mean_ptgc + p.se_ptgc) * 1.05;
            chart.draw_series(std::iter::once(Text::new(
                "*",
                (x + 0.45, y),
                ("sans-serif", 24),
            )))?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
}

fn overall_bars<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    overall: &[OverallImprovement],
) -> DrawResult<DB> {
    let pct = |v: f64| 100.0 * v;
    let low = overall
        .iter()
        .map(|o| pct(o.mean - o.se))
        .fold(0.0, f64::min);
    let high = overall
        .iter()
        .map(|o| pct(o.mean + o.se))
        .fold(10.0, f64::max);
    // Room for the marks above and below the bars.
    let (lo, hi) = (low - 0.15 * (high - low), high + 0.15 * (high - low));
    let mut chart = ChartBuilder::on(area)
        .caption("P_ove (%), PTGC over DC, mean ± SE", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..overall.len() as f64, lo..hi)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(overall.len() * 2 + 1)
        .x_label_formatter(&|x| delay_label(*x, overall.iter().map(|o| o.delay_ms)))
        .draw()?;
    for (i, o) in overall.iter().enumerate() {
        let x = i as f64;
        let (mean, se) = (pct(o.mean), pct(o.se));
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x + 0.2, 0.0), (x + 0.8, mean)],
            PTGC_COLOUR.filled(),
        )))?;
        chart.draw_series(std::iter::once(ErrorBar::new_vertical(
            x + 0.5,
            mean - se,
            mean,
            mean + se,
            BLACK.filled(),
            8,
        )))?;
        if o.test.p < 0.05 {
            // Text hangs below its anchor: above a bar, below a negative one.
            let y = if mean >= 0.0 {
                mean + se + 0.08 * (hi - lo)
            } else {
                mean - se - 0.01 * (hi - lo)
            };
            chart.draw_series(std::iter::once(Text::new(
                "*",
                (x + 0.45, y),
                ("sans-serif", 24),
            )))?;
        }
    }
    Ok(())
}

/// Draws `paths` into `stem`.png and `stem`.svg against the centre of
/// `lane` of `network`'s first road, under `caption`; the files written.
pub fn paths_figure(
    stem: &Path,
    caption: &str,
    network: &RoadNetwork,
    lane: u32,
    paths: &[DrivenPath],
) -> Result<Vec<PathBuf>, ReportError> {
    font()?;
    let mut written = Vec::new();
    for ext in ["png", "svg"] {
        let path = stem.with_extension(ext);
        let draw_err = |reason: String| ReportError::Draw {
            path: path.display().to_string(),
            reason,
        };
        if ext == "png" {
            let root = BitMapBackend::new(&path, (800, 800)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| draw_err(e.to_string()))?;
            path_plot(&root, network, lane, caption, paths).map_err(|e| draw_err(e.to_string()))?;
            root.present().map_err(|e| draw_err(e.to_string()))?;
        } else {
            let root = SVGBackend::new(&path, (800, 800)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| draw_err(e.to_string()))?;
            path_plot(&root, network, lane, caption, paths).map_err(|e| draw_err(e.to_string()))?;
            root.present().map_err(|e| draw_err(e.to_string()))?;
        }
        written.push(path);
    }
    Ok(written)
}

/// A path's colour: DC's, a recording's grey, and PTGC's for the first
/// other path, then orange.
fn path_colour(paths: &[DrivenPath], i: usize) -> RGBColor {
    let label = &paths[i].label;
    if label.starts_with("DC") {
        return DC_COLOUR;
    }
    if label.starts_with("recorded") {
        return RGBColor(120, 120, 120);
    }
    let others_before = paths[..i]
        .iter()
        .filter(|p| !p.label.starts_with("DC") && !p.label.starts_with("recorded"))
        .count();
    if others_before == 0 {
        PTGC_COLOUR
    } else {
        RGBColor(230, 130, 20)
    }
}

fn path_plot<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    network: &RoadNetwork,
    lane: u32,
    caption: &str,
    paths: &[DrivenPath],
) -> DrawResult<DB> {
    let road = &network.roads[0];
    let line = Centerline::new(road);
    let lane = line.sample(1.0, road.cross_section.forward_lane_center(lane));
    let all: Vec<&Point2<f64>> = lane
        .iter()
        .chain(paths.iter().flat_map(|p| &p.points))
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &all {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    // Equal scales on both axes.
    let span = (x1 - x0).max(y1 - y0) * 1.05 + 1.0;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(
            cx - span / 2.0..cx + span / 2.0,
            cy - span / 2.0..cy + span / 2.0,
        )?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()?;
    chart
        .draw_series(LineSeries::new(
            lane.iter().map(|p| (p.x, p.y)),
            BLACK.stroke_width(1),
        ))?
        .label("lane centre")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK));
    for (i, path) in paths.iter().enumerate() {
        let colour = path_colour(paths, i);
        chart
            .draw_series(LineSeries::new(
                path.points.iter().map(|p| (p.x, p.y)),
                colour.stroke_width(2),
            ))?
            .label(path.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::TaskDelay;

    fn row(control: ControlMode, rep: u32, collisions: Option<u32>, brakes: Option<u64>) -> RunRow {
        RunRow {
            participant: "P1".to_owned(),
            control,
            predictor: (control == ControlMode::Ptgc).then(|| "mc".to_owned()),
            delay_ms: TaskDelay::Constant(1000),
            repetition: rep,
            tct_s: 100.0,
            d2c_m2: 500.0,
            se_deg: 4.0,
            valid: collisions == Some(0),
            collisions,
            emergency_brakes: brakes,
        }
    }

    #[test]
    fn the_safety_counts_are_per_task_and_only_where_counted() {
        let rows = [
            row(ControlMode::Dc, 1, Some(0), Some(3)),
            row(ControlMode::Dc, 2, Some(2), Some(1)),
            row(ControlMode::Ptgc, 1, None, None),
        ];
        let table = safety_counts(&rows);
        let lines: Vec<&str> = table.lines().filter(|l| l.starts_with("| ")).collect();
        assert_eq!(lines.len(), 3, "{table}");
        // DC: two runs, one valid, one with a collision, 2 collisions, 4 brakes.
        assert!(lines[1].ends_with("| 2 | 1 | 1 | 2 | 4 |"), "{table}");
        // PTGC's run counted nothing.
        assert!(lines[2].ends_with("| 1 | 0 | – | – | – |"), "{table}");
        assert_eq!(
            safety_counts(&rows[2..]),
            "",
            "nothing where no run counted"
        );
    }
}
