//! `operator-station`'s command line: the flags, turned into a headless
//! session's options, and the summary it prints. Today it runs headless
//! sessions with the simulated operator (`--headless --operator P1`); the
//! window comes with its own issue.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context as _, bail};
use clap::Parser;
use protocol::session::Endpoints;
use protocol::{ControlMode, Id};
use station_core::metrics::percentile;
use station_core::operator::Cohort;
use station_core::station::EchoSource;

use crate::headless::{self, HeadlessOptions, SessionSummary};

/// `operator-station`'s flags.
#[derive(Debug, Parser)]
#[command(
    version,
    about = "The operator side of PTGC teleoperation",
    after_help = "Given no --listen, --connect or --zenoh-config, it connects to tcp/127.0.0.1:7447."
)]
pub struct Cli {
    /// Drive with the simulated operator and no window (the window is not
    /// built yet, so this is required).
    #[arg(long)]
    headless: bool,
    /// The simulated participant (a name in the cohort).
    #[arg(long, default_value = "P1")]
    operator: String,
    /// Cohort file (default: the built-in nine participants).
    #[arg(long)]
    cohort: Option<PathBuf>,
    /// The road the vehicle drives (default: the paper's test road).
    #[arg(long)]
    road: Option<PathBuf>,
    /// The forward lane to keep to (0: next to the centre line).
    #[arg(long, default_value_t = 0)]
    lane: u32,
    /// The vehicle to drive.
    #[arg(long, default_value = "car1")]
    vehicle_id: String,
    /// This station's identifier.
    #[arg(long, default_value = "station1")]
    station_id: String,
    /// DC or PTGC.
    #[arg(long, value_enum, default_value = "ptgc")]
    mode: ControlMode,
    /// Laps to drive.
    #[arg(long, default_value_t = 1)]
    laps: u32,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 600.0)]
    time_limit: f64,
    /// Seed of the operator's motor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    endpoints: Endpoints,
    /// No status line.
    #[arg(long)]
    quiet: bool,
    /// Record the session to this MCAP file: every protocol message sent and
    /// received, the pose and the predicted trajectories for Foxglove.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Scheduling of the command path and its Zenoh threads: realtime
    /// (SCHED_FIFO) answers each state at once when video decoding and
    /// other programs keep the cores busy; auto uses it where permitted.
    #[arg(long, value_enum, default_value = "auto")]
    priority: realtime::Priority,
    /// What the commands echo, so what loop delay the vehicle measures:
    /// the state the simulated operator drives by, or the video frame on
    /// the screen (the delay of the video path).
    #[arg(long, value_enum, default_value = "state")]
    echo: EchoSource,
}

/// Whether every lap asked for was driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// All laps driven.
    Completed,
    /// The session ended before the laps were done (time limit, Ctrl-C).
    Incomplete,
}

/// Runs what the flags ask for.
pub fn run(cli: Cli) -> anyhow::Result<Outcome> {
    let options = options(cli)?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .context("cannot handle Ctrl-C")?;
    let summary = headless::run(&options, &stop)?;
    print_summary(&options, &summary);
    Ok(if summary.laps.len() == options.laps as usize {
        Outcome::Completed
    } else {
        Outcome::Incomplete
    })
}

/// Logs to standard error, at `info` (Zenoh's own at `warn`) unless
/// `RUST_LOG` says otherwise.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let log = tracing_subscriber::fmt().with_env_filter(filter);
    log.with_writer(std::io::stderr).with_target(false).init();
}

fn options(cli: Cli) -> anyhow::Result<HeadlessOptions> {
    if !cli.headless {
        bail!("the window is not built yet; run with --headless --operator <participant>");
    }
    let cohort = match &cli.cohort {
        Some(path) => Cohort::load(path)?,
        None => Cohort::default_cohort(),
    };
    let participant = cohort
        .participant(&cli.operator)
        .context("--operator")?
        .clone();
    if !(cli.time_limit.is_finite() && cli.time_limit > 0.0) {
        bail!("--time-limit is {}; allowed: more than 0 s", cli.time_limit);
    }
    if cli.laps == 0 {
        bail!("--laps is 0; allowed: at least 1");
    }
    Ok(HeadlessOptions {
        road: cli.road,
        lane: cli.lane,
        vehicle_id: Id::new(&cli.vehicle_id).context("--vehicle-id")?,
        station_id: Id::new(&cli.station_id).context("--station-id")?,
        endpoints: cli
            .endpoints
            .or_connect_to_loopback()
            .or_principal(&cli.station_id),
        participant,
        mode: cli.mode,
        laps: cli.laps,
        time_limit: Duration::from_secs_f64(cli.time_limit),
        seed: cli.seed,
        status: !cli.quiet,
        record: cli.record,
        priority: cli.priority,
        echo: cli.echo,
    })
}

fn print_summary(options: &HeadlessOptions, s: &SessionSummary) {
    println!(
        "operator-station: {} in {:?}, {:.0} s: {} of {} laps",
        options.participant.name,
        options.mode,
        s.seconds,
        s.laps.len(),
        options.laps
    );
    for (i, m) in s.laps.iter().enumerate() {
        let invalid: Vec<String> = m.invalid().iter().map(ToString::to_string).collect();
        println!(
            "  lap {}: TCT {:.1} s, D2C {:.1} m², SE {:.2}°, mean speed {:.1} km/h, off road {:.1} s{}",
            i + 1,
            m.tct,
            m.d2c,
            m.se,
            m.mean_speed * 3.6,
            m.time_off_road,
            if invalid.is_empty() {
                String::new()
            } else {
                format!(" (invalid: {})", invalid.join(", "))
            }
        );
    }
    if let Some(m) = &s.unfinished {
        println!(
            "  unfinished lap: {:.0} % in {:.1} s",
            100.0 * m.lap_fraction,
            m.tct
        );
    }
    let at = |q: f64| percentile(&s.delays_ms, q).map_or("–".to_owned(), |d| format!("{d:.0}"));
    println!(
        "  loop delay measured by the vehicle: p50 {} ms, p95 {} ms, max {} ms ({} states)",
        at(0.5),
        at(0.95),
        at(1.0),
        s.delays_ms.len()
    );
    println!(
        "  states shown {}, stale dropped {}, malformed {}, guidance {}, commands sent {}; safety states {:?}",
        s.states_shown, s.states_stale, s.malformed, s.guidance, s.commands, s.safety
    );
    println!(
        "  video frames shown {}, dropped for a newer one {}, older than the one shown {}, undecodable {}",
        s.frames_shown, s.frames_superseded, s.frames_stale, s.frames_bad
    );
    println!(
        "  link losses {}, control claimed back {} times, refused by the vehicle {}; vehicle restarts {} (laps cut {}, driving again after {:?} ms)",
        s.link_losses,
        s.reclaims,
        s.refused_by_vehicle,
        s.restarts,
        s.laps_cut,
        s.resumed_after_restart_ms
            .iter()
            .map(|ms| ms.round())
            .collect::<Vec<_>>()
    );
    if let Some(recording) = &s.recording {
        let total: u64 = recording.messages.iter().map(|(_, n)| n).sum();
        println!(
            "  recorded {total} messages to {} ({:?})",
            recording.path.display(),
            recording.messages
        );
    }
}
