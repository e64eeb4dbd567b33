//! `ptgc-lab replay` and `ptgc-lab recover`: the flags, the report.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use protocol::ControlMode;
use recording::read::End;

use crate::replay::{self, Comparison, Drive, Lap, Recorded, Settings};
use crate::report::{self, DrivenPath};

/// `ptgc-lab replay`'s flags.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A vehicle's recording (`vehicle-agent run --record FILE`); one cut
    /// short by a crash replays as far as it is whole.
    file: PathBuf,
    /// Drive the recorded commands in this framework instead (what-if).
    #[arg(long, value_enum)]
    mode: Option<ControlMode>,
    /// Predict with this instead (what-if): mc, m, c or ctra.
    #[arg(long)]
    predictor: Option<predictor::Choice>,
    /// A learned predictor's weights (default: the shipped ones).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// The tracker's gain k instead (what-if).
    #[arg(long)]
    gain: Option<f64>,
    /// The tracker's softening speed instead, m/s (what-if).
    #[arg(long)]
    softening: Option<f64>,
    /// The tracker's yaw-rate damping instead (what-if).
    #[arg(long)]
    yaw_damping: Option<f64>,
    /// Plans anchored at the car's state, not stitched (what-if).
    #[arg(long)]
    no_stitching: bool,
    /// Write the report (replay.md) and the figure of the paths here.
    #[arg(long)]
    out: Option<PathBuf>,
}

impl ReplayArgs {
    /// The what-if settings, if any flag asks for one.
    fn what_if(&self, recorded: &Settings) -> Option<Settings> {
        let asked = self.mode.is_some()
            || self.predictor.is_some()
            || self.weights.is_some()
            || self.gain.is_some()
            || self.softening.is_some()
            || self.yaw_damping.is_some()
            || self.no_stitching;
        asked.then(|| {
            let mut s = recorded.clone();
            s.mode = self.mode.unwrap_or(s.mode);
            if let Some(p) = self.predictor {
                s.predictor = p;
                s.weights = None;
            }
            s.weights = self.weights.clone().or(s.weights);
            s.stanley.gain = self.gain.unwrap_or(s.stanley.gain);
            s.stanley.softening = self.softening.unwrap_or(s.stanley.softening);
            s.stanley.yaw_damping = self.yaw_damping.unwrap_or(s.stanley.yaw_damping);
            if self.no_stitching {
                s.stitching = None;
            }
            s
        })
    }
}

/// `ptgc-lab recover`'s flags.
#[derive(Debug, Args)]
pub struct RecoverArgs {
    /// A recording whose writer was killed (no summary, a last chunk cut).
    file: PathBuf,
    /// Where to write the whole, indexed recording (default: FILE with
    /// `.recovered.mcap`).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// What the file's end says of it.
fn ending(end: &End) -> String {
    match end {
        End::Complete => "whole".to_owned(),
        End::Truncated {
            messages_before,
            reason,
            ..
        } => format!("cut short after {messages_before} messages ({reason})"),
    }
}

/// Runs `ptgc-lab recover`.
pub fn recover(args: &RecoverArgs) -> anyhow::Result<()> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.file.with_extension("recovered.mcap"));
    let readout = recording::read::recover(&args.file, &out)?;
    let total = readout.messages.len();
    println!(
        "{}: {}; {total} messages, {} metadata records and {} attachments written whole to {}",
        args.file.display(),
        ending(&readout.end),
        readout.metadata.len(),
        readout.attachments.len(),
        out.display()
    );
    Ok(())
}

fn lap_line(lap: &Lap) -> String {
    let m = &lap.metrics;
    let invalid = m.invalid();
    let validity = if invalid.is_empty() {
        "valid".to_owned()
    } else {
        let reasons: Vec<String> = invalid.iter().map(ToString::to_string).collect();
        format!("invalid: {}", reasons.join(", "))
    };
    format!(
        "TCT {:.2} s, D2C {:.1} m², SE {:.2}°, mean speed {:.1} km/h, off road {:.1} s ({validity})",
        m.tct,
        m.d2c,
        m.se,
        m.mean_speed * 3.6,
        m.time_off_road
    )
}

fn drive_lines(drive: &Drive, against: Option<(&Drive, Comparison)>) -> String {
    let mut out = String::new();
    for (i, lap) in drive.laps.iter().enumerate() {
        let _ = write!(out, "{:<12} lap {}: {}", drive.label, i + 1, lap_line(lap));
        if let Some((base, _)) = against
            && let Some(b) = base.laps.get(i)
        {
            let pct = |x: f64, y: f64| 100.0 * (x - y) / y;
            let _ = write!(
                out,
                "; against the recorded lap: TCT {:+.2} %, D2C {:+.1} %, SE {:+.1} %",
                pct(lap.metrics.tct, b.metrics.tct),
                pct(lap.metrics.d2c, b.metrics.d2c),
                pct(lap.metrics.se, b.metrics.se)
            );
        }
        out.push('\n');
    }
    // The lap in progress at the end, where no lap was finished.
    if let Some(lap) = drive.unfinished.as_ref().filter(|_| drive.laps.is_empty()) {
        let _ = writeln!(
            out,
            "{:<12} unfinished lap ({:.1} s): {}",
            drive.label,
            lap.span.1 - lap.span.0,
            lap_line(lap)
        );
    }
    if let Some((_, c)) = against {
        let _ = writeln!(
            out,
            "{:<12} path against the recorded: RMS {:.3} m, max {:.3} m over {} states",
            drive.label, c.path_rms, c.path_max, c.states
        );
    }
    out
}

/// Runs `ptgc-lab replay`.
pub fn replay(args: &ReplayArgs) -> anyhow::Result<()> {
    let recorded = Recorded::read(&args.file)?;
    let settings = Settings::recorded(&recorded)?;
    if let (Some((path, hash)), None) = (&recorded.weights, &args.weights)
        && args.predictor.is_none()
    {
        check_weights(path, hash)?;
    }
    let commands = recorded
        .inputs
        .iter()
        .filter(|(_, i)| matches!(i, replay::Input::Command(_)))
        .count();
    let mut text = format!(
        "replay of {} (vehicle {}, {}, {} commands and {} control requests; the file is {})\n",
        args.file.display(),
        recorded.vehicle_id,
        settings.label(),
        commands,
        recorded.inputs.len() - commands,
        ending(&recorded.end)
    );
    if recorded.steps.is_empty() || recorded.plans.is_none() {
        text += "the file does not say when the vehicle's steps ran or when it took its plans \
                 (a recording from before they were recorded): the replay runs the steps on \
                 time and takes each plan at its command, so it drives near the recorded lap, \
                 not on it\n";
    }
    let original = replay::recorded_drive(&recorded)?;
    text += &drive_lines(&original, None);
    let again = replay::replay(&recorded, &settings)?;
    let mut drives = vec![(again.clone(), replay::compare(&original, &again))];
    if let Some(what_if) = args.what_if(&settings) {
        let other = replay::replay(&recorded, &what_if)?;
        let c = replay::compare(&original, &other);
        drives.push((
            Drive {
                label: format!("{} (what-if)", other.label),
                ..other
            },
            c,
        ));
    }
    for (drive, c) in &drives {
        text += &drive_lines(drive, Some((&original, *c)));
    }
    print!("{text}");
    if let Some(dir) = &args.out {
        write_report(dir, &recorded, &original, &drives, &text)?;
    }
    Ok(())
}

/// The weights the recording names, where they are still the ones it used.
fn check_weights(path: &Path, hash: &str) -> anyhow::Result<()> {
    let bytes = std::fs::read(path).with_context(|| {
        format!(
            "the recorded predictor's weights {} (give --weights or --predictor)",
            path.display()
        )
    })?;
    if recording::meta::sha256_hex(&bytes) != hash {
        anyhow::bail!(
            "{} is not the weights file the vehicle used (its hash differs); give --weights \
             with that file, or --predictor for a what-if",
            path.display()
        );
    }
    Ok(())
}

fn write_report(
    dir: &Path,
    recorded: &Recorded,
    original: &Drive,
    drives: &[(Drive, Comparison)],
    text: &str,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let paths: Vec<DrivenPath> = std::iter::once(original)
        .chain(drives.iter().map(|(d, _)| d))
        .map(|d| DrivenPath {
            label: d.label.clone(),
            points: d.path.iter().map(|(_, p)| *p).collect(),
        })
        .collect();
    let figures = report::paths_figure(
        &dir.join("paths"),
        "The recorded commands, driven again, against the lane's centre",
        &recorded.network,
        recorded.start_lane,
        &paths,
    )?;
    let mut md = format!("# Replay\n\n```\n{text}```\n\n");
    for f in figures
        .iter()
        .filter(|f| f.extension().is_some_and(|e| e == "png"))
    {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default();
        let _ = writeln!(md, "![paths]({name})");
    }
    crate::cli::write_file(&dir.join("replay.md"), &md)
}
