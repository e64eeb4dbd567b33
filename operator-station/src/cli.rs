//! `operator-station`'s command line: the flags, turned into a session's
//! options, and the summary it prints. Without `--headless` a person drives
//! at the window ([`crate::window`]); with it, the simulated operator
//! (`--headless --operator P1`).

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

use crate::input::mapping::Mapping;
use crate::input::replay::Replay;
use crate::session::geometry::RoadGeometry;
use crate::session::person::{PersonOptions, WindowLink};
use crate::session::{self, Driver, SessionOptions, SessionSummary};
use crate::window::{self, WindowOptions, WindowReport};

/// `operator-station`'s flags.
#[derive(Debug, Parser)]
#[command(
    version,
    about = "The operator side of PTGC teleoperation",
    after_help = "Given no --listen, --connect or --zenoh-config, it connects to tcp/127.0.0.1:7447."
)]
pub struct Cli {
    /// Drive with the simulated operator and no window (without it, a
    /// person drives at the window).
    #[arg(long)]
    headless: bool,
    /// The window: claim control at once, rather than at the button.
    #[arg(long, conflicts_with = "headless")]
    claim: bool,
    /// The window: the mapping file of the wheel, pedals or gamepad
    /// (default: a gamepad's standard layout; see the README).
    #[arg(long, value_name = "FILE", conflicts_with = "headless")]
    input_map: Option<PathBuf>,
    /// The window: play these recorded input events (JSON lines, as
    /// --record-input writes them) instead of the real devices.
    #[arg(long, value_name = "FILE", conflicts_with = "headless")]
    input_replay: Option<PathBuf>,
    /// The window: record the devices' events to this file.
    #[arg(long, value_name = "FILE", conflicts_with = "headless")]
    record_input: Option<PathBuf>,
    /// The window: write it as a PNG (and what was drawn as FILE.json)
    /// after --seconds, then close.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "headless",
        requires = "seconds"
    )]
    screenshot: Option<PathBuf>,
    /// Seconds after which the screenshot is taken; given several times,
    /// one each (FILE-1.png, FILE-2.png, …).
    #[arg(long, value_name = "N", requires = "screenshot")]
    seconds: Vec<f64>,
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
    /// Laps to drive (headless: default 1; the window: until closed).
    #[arg(long)]
    laps: Option<u32>,
    /// Give up after this many seconds (headless: default 600; the window:
    /// none).
    #[arg(long)]
    time_limit: Option<f64>,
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
    /// the screen (the delay of the video path). Default: state headless,
    /// video at the window (a person drives by the video).
    #[arg(long, value_enum)]
    echo: Option<EchoSource>,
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
    let window = (!cli.headless).then(|| WindowOptions {
        screenshot: cli.screenshot.clone(),
        seconds: cli.seconds.clone(),
        title: format!(
            "PTGC operator station: {} → {}",
            cli.station_id, cli.vehicle_id
        ),
    });
    let options = options(cli)?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .context("cannot handle Ctrl-C")?;
    let summary = match window {
        None => session::run(&options, &stop)?,
        Some(window) => {
            let (summary, report) = run_window(&options, window, &stop)?;
            print_window_report(&report);
            summary
        }
    };
    print_summary(&options, &summary);
    Ok(
        if options
            .laps
            .is_none_or(|laps| summary.laps.len() == laps as usize)
        {
            Outcome::Completed
        } else {
            Outcome::Incomplete
        },
    )
}

/// The session on its own thread, the window on this one (windowing
/// systems want the main thread).
fn run_window(
    options: &SessionOptions,
    window: WindowOptions,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<(SessionSummary, WindowReport)> {
    let Driver::Person(person) = &options.driver else {
        bail!("the window needs a person's driver");
    };
    let link = person.window.clone();
    let road = RoadGeometry::load(options.road.as_deref(), options.lane)?;
    let session = {
        let options = options.clone();
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("station-session".into())
            .spawn(move || {
                let result = session::run(&options, &stop);
                // The window closes when the session ends.
                stop.store(true, Ordering::Relaxed);
                result
            })
            .context("cannot start the session's thread")?
    };
    // A panic in the windowing stack (winit panics when the X server
    // destroys its window under it) must still end the session cleanly, so
    // the recording is finished, not cut.
    let report = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        window::run(window, &road, link, stop.clone())
    }));
    stop.store(true, Ordering::Relaxed);
    let summary = session
        .join()
        .map_err(|_| anyhow::anyhow!("the session's thread panicked"))??;
    let report = report.map_err(|_| anyhow::anyhow!("the window failed (see the panic above); the session was ended and its recording finished"))?;
    Ok((summary, report?))
}

fn print_window_report(report: &WindowReport) {
    let line = |name: &str, p: &window::Percentiles| {
        println!(
            "  {name}: p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms ({})",
            p.p50, p.p95, p.max, p.count
        );
    };
    println!("operator-station window: {} frames", report.frames);
    line("frame CPU time", &report.frame_cpu_ms);
    line("frame interval", &report.frame_interval_ms);
    line("video arrival to screen", &report.video_to_screen_ms);
    line("input to command on the wire", &report.input_to_command_ms);
}

/// Logs to standard error, at `info` (Zenoh's own at `warn`) unless
/// `RUST_LOG` says otherwise.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let log = tracing_subscriber::fmt().with_env_filter(filter);
    log.with_writer(std::io::stderr).with_target(false).init();
}

/// A session without a time limit still ends some day.
const NO_TIME_LIMIT: Duration = Duration::from_secs(366 * 24 * 3600);

fn options(cli: Cli) -> anyhow::Result<SessionOptions> {
    let driver = if cli.headless {
        let cohort = match &cli.cohort {
            Some(path) => Cohort::load(path)?,
            None => Cohort::default_cohort(),
        };
        let participant = cohort
            .participant(&cli.operator)
            .context("--operator")?
            .clone();
        Driver::Simulated {
            participant,
            seed: cli.seed,
        }
    } else {
        if let Some(bad) = cli.seconds.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            bail!("--seconds is {bad}; allowed: more than 0 s");
        }
        if cli.seconds.windows(2).any(|w| w[1] <= w[0]) {
            bail!("--seconds are {:?}; allowed: increasing times", cli.seconds);
        }
        let mapping = match &cli.input_map {
            Some(path) => Mapping::load(path)?,
            None => Mapping::default(),
        };
        Driver::Person(Box::new(PersonOptions {
            mapping,
            replay: cli.input_replay.as_deref().map(Replay::load).transpose()?,
            record_input: cli.record_input.clone(),
            claim: cli.claim,
            window: WindowLink::default(),
        }))
    };
    let laps = match (cli.laps, cli.headless) {
        (Some(0), _) => bail!("--laps is 0; allowed: at least 1"),
        (Some(laps), _) => Some(laps),
        (None, true) => Some(1),
        (None, false) => None,
    };
    let time_limit = match (cli.time_limit, cli.headless) {
        (Some(t), _) if !(t.is_finite() && t > 0.0 && t < NO_TIME_LIMIT.as_secs_f64()) => {
            bail!("--time-limit is {t}; allowed: more than 0 s, less than a year")
        }
        (Some(t), _) => Duration::from_secs_f64(t),
        (None, true) => Duration::from_secs(600),
        (None, false) => NO_TIME_LIMIT,
    };
    let echo = cli.echo.unwrap_or(if cli.headless {
        EchoSource::State
    } else {
        EchoSource::Video
    });
    Ok(SessionOptions {
        road: cli.road,
        lane: cli.lane,
        vehicle_id: Id::new(&cli.vehicle_id).context("--vehicle-id")?,
        station_id: Id::new(&cli.station_id).context("--station-id")?,
        endpoints: cli
            .endpoints
            .or_connect_to_loopback()
            .or_principal(&cli.station_id),
        driver,
        mode: cli.mode,
        laps,
        time_limit,
        status: cli.headless && !cli.quiet,
        record: cli.record,
        priority: cli.priority,
        echo,
    })
}

fn print_summary(options: &SessionOptions, s: &SessionSummary) {
    let driver = match &options.driver {
        Driver::Simulated { participant, .. } => participant.name.clone(),
        Driver::Person(_) => "a person".to_owned(),
    };
    let asked = options
        .laps
        .map_or(String::new(), |laps| format!(" of {laps}"));
    println!(
        "operator-station: {driver} in {:?}, {:.0} s: {}{asked} laps",
        options.mode,
        s.seconds,
        s.laps.len(),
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
        "  video frames shown {}, dropped for a newer one {}, older than the one shown {}, undecodable {}, lost {}; {:.0} kbit/s received, {} arrival reports sent",
        s.frames_shown,
        s.frames_superseded,
        s.frames_stale,
        s.frames_bad,
        s.frames_lost,
        s.video_bytes as f64 * 8.0 / s.seconds.max(1e-3) / 1e3,
        s.video_reports
    );
    if let Some(rate) = &s.video_rate {
        println!(
            "  the vehicle's video at the end: link estimate {:.0} kbit/s, target {:.0} kbit/s, rung {} of {}, queueing {} ms",
            f64::from(rate.link_estimate_bps) / 1e3,
            f64::from(rate.target_bps) / 1e3,
            rate.rung + 1,
            rate.rungs,
            rate.queue_delay_ms
        );
    }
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
