//! `operator-station`'s command line: the flags, turned into a session's
//! options, and the summary it prints. Without `--headless` a person drives
//! at the window ([`crate::window`]); with it, the simulated operator
//! (`--headless --operator P1`). `operator-station study` runs the paper's
//! protocol around one participant ([`crate::study`]).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context as _, bail};
use clap::{Args, Parser, Subcommand};
use protocol::session::Endpoints;
use protocol::{ControlMode, Id};
use station_core::cohort::{Cohort, Participant};
use station_core::metrics::percentile;
use station_core::station::EchoSource;

use crate::fleet::Pick;
use crate::input::mapping::Mapping;
use crate::input::replay::Replay;
use crate::session::geometry::RoadGeometry;
use crate::session::person::{PersonOptions, WindowLink};
use crate::session::{self, Driver, Handover, SessionOptions, SessionSummary};
use crate::study::{self, StudyOptions};
use crate::window::{self, WindowOptions, WindowReport};

/// `operator-station`'s flags.
#[derive(Debug, Parser)]
#[command(
    version,
    about = "The operator side of PTGC teleoperation",
    after_help = "Given no --listen, --connect or --zenoh-config, it connects to tcp/127.0.0.1:7447.",
    args_conflicts_with_subcommands = true
)]
pub struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    drive: DriveArgs,
}

/// What else the station does.
#[derive(Debug, Subcommand)]
enum Command {
    /// The paper's study protocol around one participant: a training, then
    /// the 11 tasks × 3 repetitions in the participant's shuffled order,
    /// each with the relay's delay and the vehicle's framework set, the car
    /// put back at the start, validity decided, runs.csv appended; the same
    /// command again resumes an interrupted session.
    Study(Box<StudyArgs>),
    /// The operations centre's list of vehicles: one line per vehicle,
    /// beginning with its id (model, who holds control, framework, safety
    /// state, speed, an offer of control, a request for help and how long
    /// it has waited), printed again each time it changes. A vehicle
    /// leaves the list at once when its Zenoh session goes, or 3 s after
    /// its last announcement.
    Fleet(FleetArgs),
}

/// `operator-station fleet`'s flags.
#[derive(Debug, Args)]
struct FleetArgs {
    /// Exit after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    seconds: Option<f64>,
    /// This station's identifier (its certificate in the secure mode).
    #[arg(long, default_value = "station1")]
    station_id: String,
    #[command(flatten)]
    endpoints: Endpoints,
}

/// The flags of both driving and a study.
#[derive(Debug, Args)]
struct Common {
    /// The simulated participant (a name in the cohort).
    #[arg(long)]
    operator: Option<String>,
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
    /// The window: the mapping file of the wheel, pedals or gamepad
    /// (default: a gamepad's standard layout; see the README).
    #[arg(long, value_name = "FILE")]
    input_map: Option<PathBuf>,
    /// The window: write it as a PNG (and what was drawn as FILE.json)
    /// after --seconds, then close.
    #[arg(long, value_name = "FILE", requires = "seconds")]
    screenshot: Option<PathBuf>,
    /// Seconds after which the screenshot is taken; given several times,
    /// one each (FILE-1.png, FILE-2.png, …).
    #[arg(long, value_name = "N", requires = "screenshot")]
    seconds: Vec<f64>,
    #[command(flatten)]
    endpoints: Endpoints,
    /// Scheduling of the command path and its Zenoh threads: realtime
    /// (SCHED_FIFO) answers each state at once when video decoding and
    /// other programs keep the cores busy; auto uses it where permitted.
    #[arg(long, value_enum, default_value = "auto")]
    priority: realtime::Priority,
    /// What the commands echo, so what loop delay the vehicle measures:
    /// the state the simulated operator drives by, or the video frame on
    /// the screen (the delay of the video path). Default: state for the
    /// simulated operator, video for a person at the window.
    #[arg(long, value_enum)]
    echo: Option<EchoSource>,
}

/// `operator-station study`'s flags.
#[derive(Debug, Args)]
struct StudyArgs {
    /// The participant's id, ending in their number (P1 … P9, H07): the
    /// number and --seed pick the order of the runs, as in `ptgc-lab study`.
    #[arg(long)]
    participant: String,
    /// Where runs.csv, session.toml, experimenter.log and the recordings go
    /// (a directory of another session is refused).
    #[arg(long)]
    out: PathBuf,
    /// The netem relay's HTTP control (`netem --control ADDR`), host:port.
    #[arg(long, value_name = "ADDR")]
    relay_control: String,
    /// The relay's link between station and vehicle (default: its only one).
    #[arg(long, value_name = "NAME")]
    relay_link: Option<String>,
    /// Seed of the design's order.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Add the radio tasks (DC and PTGC on netem's `radio` profile).
    #[arg(long)]
    radio: bool,
    /// PTGC's predictor as runs.csv names it: the vehicle's --predictor.
    #[arg(long, default_value = "mc")]
    predictor: String,
    /// Training runs before the scored ones (0 ..= 3: DC at 0 ms, DC and
    /// PTGC at 600 ms).
    #[arg(long, default_value_t = 3)]
    training_runs: usize,
    /// A run not finished in this many seconds ends unfinished (invalid).
    #[arg(long, default_value_t = 300.0)]
    run_time_limit: f64,
    /// Without a window: the simulated participant of --operator drives.
    #[arg(long, requires = "operator")]
    headless: bool,
    #[command(flatten)]
    common: Common,
}

/// The flags of driving.
#[derive(Debug, Args)]
struct DriveArgs {
    /// Drive with the simulated operator and no window (without it, a
    /// person drives at the window).
    #[arg(long)]
    headless: bool,
    /// The window: claim control at once, rather than at the button.
    #[arg(long, conflicts_with = "headless")]
    claim: bool,
    /// The window: play these recorded input events (JSON lines, as
    /// --record-input writes them) instead of the real devices.
    #[arg(long, value_name = "FILE", conflicts_with = "headless")]
    input_replay: Option<PathBuf>,
    /// The window: record the devices' events to this file.
    #[arg(long, value_name = "FILE", conflicts_with = "headless")]
    record_input: Option<PathBuf>,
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
    /// No status line.
    #[arg(long)]
    quiet: bool,
    /// Record the session to this MCAP file: every protocol message sent and
    /// received, the pose and the predicted trajectories for Foxglove.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Serve the session live to Foxglove (its WebSocket protocol) at ADDR,
    /// 127.0.0.1:8766 when the flag comes alone: the channels a recording
    /// has. The protocol has no authentication: an address other than
    /// loopback lets anyone who reaches it watch.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = recording::live::STATION_DEFAULT)]
    foxglove: Option<SocketAddr>,
    /// Headless: offer control to this station after --offer-after
    /// seconds of driving; the session ends when it has taken control, and
    /// drives on if it does not within --offer-timeout.
    #[arg(long, value_name = "STATION", requires = "headless")]
    offer_to: Option<String>,
    /// Seconds of driving before the offer.
    #[arg(long, default_value_t = 10.0, requires = "offer_to")]
    offer_after: f64,
    /// Seconds the offer stands (0.1 ..= 60).
    #[arg(long, default_value_t = 5.0, requires = "offer_to")]
    offer_timeout: f64,
    /// Headless: drive --vehicle-id only when offered control (watch it
    /// until then, sending nothing).
    #[arg(long, requires = "headless", conflicts_with = "offer_to")]
    await_offer: bool,
    /// Headless: wait for a vehicle of the fleet to ask for help, and
    /// drive the one that has waited longest (instead of --vehicle-id),
    /// claiming it once its lease lapses; if another station took it
    /// first, wait for the next.
    #[arg(long, requires = "headless", conflicts_with_all = ["offer_to", "await_offer"])]
    answer_help: bool,
    /// Headless: drive the first vehicle of the fleet (by id) that nobody
    /// holds and that asks for nothing (instead of --vehicle-id); if
    /// another station took it first, the next.
    #[arg(long, requires = "headless", conflicts_with_all = ["offer_to", "await_offer", "answer_help"])]
    first_free: bool,
    #[command(flatten)]
    common: Common,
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
    let stop = process::stop_on_signal().context("cannot handle Ctrl-C")?;
    match cli.command {
        Some(Command::Study(args)) => study(*args, &stop),
        Some(Command::Fleet(args)) => {
            let seconds = args.seconds.map(|t| seconds("--seconds", t)).transpose()?;
            let endpoints = args
                .endpoints
                .or_connect_to_loopback()
                .or_principal(&args.station_id);
            crate::fleet::run(&endpoints, seconds, &stop)?;
            Ok(Outcome::Completed)
        }
        None if cli.drive.answer_help => from_fleet(cli.drive, Pick::Help, &stop),
        None if cli.drive.first_free => from_fleet(cli.drive, Pick::Free, &stop),
        None => drive(cli.drive, &stop),
    }
}

/// Drives a session (`operator-station` without a subcommand).
fn drive(args: DriveArgs, stop: &Arc<AtomicBool>) -> anyhow::Result<Outcome> {
    let window = (!args.headless).then(|| window_options(&args.common, false));
    let options = options(args)?;
    let summary = match window {
        None => session::run(&options, stop)?,
        Some(window) => {
            let Some(link) = options.driver.window().cloned() else {
                bail!("the window needs a person's driver");
            };
            let (summary, report) = with_window(&options, window, link, stop, {
                let options = options.clone();
                move |stop| Ok(session::run(&options, stop)?)
            })?;
            print_window_report(&report);
            summary
        }
    };
    print_summary(&options, &summary);
    // A station that handed control over did what it was asked.
    Ok(
        if summary.handover.handed_over_after_s.is_some()
            || options
                .laps
                .is_none_or(|laps| summary.laps.len() == laps as usize)
        {
            Outcome::Completed
        } else {
            Outcome::Incomplete
        },
    )
}

/// Runs a participant's study session (`operator-station study`).
fn study(args: StudyArgs, stop: &Arc<AtomicBool>) -> anyhow::Result<Outcome> {
    let window = (!args.headless).then(|| window_options(&args.common, true));
    let link = window.as_ref().map(|_| WindowLink::default());
    let options = study_options(args, link.clone())?;
    let summary = match (window, link) {
        (Some(window), Some(link)) => {
            let (summary, report) = with_window(&options.session, window, link, stop, {
                let options = options.clone();
                move |stop| Ok(study::run(&options, stop)?)
            })?;
            print_window_report(&report);
            summary
        }
        _ => study::run(&options, stop)?,
    };
    Ok(if summary.scored.0 == summary.scored.1 {
        Outcome::Completed
    } else {
        Outcome::Incomplete
    })
}

fn window_options(common: &Common, study: bool) -> WindowOptions {
    WindowOptions {
        screenshot: common.screenshot.clone(),
        seconds: common.seconds.clone(),
        title: format!(
            "PTGC operator station: {} → {}",
            common.station_id, common.vehicle_id
        ),
        study,
    }
}

/// `work` on its own thread, the window on this one (windowing systems
/// want the main thread); the window closes when `work` ends.
fn with_window<T: Send + 'static>(
    options: &SessionOptions,
    window: WindowOptions,
    link: WindowLink,
    stop: &Arc<AtomicBool>,
    work: impl FnOnce(&AtomicBool) -> anyhow::Result<T> + Send + 'static,
) -> anyhow::Result<(T, WindowReport)> {
    let road = RoadGeometry::load(options.road.as_deref(), options.lane)?;
    let worker = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("station-session".into())
            .spawn(move || {
                let result = work(&stop);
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
    let result = worker
        .join()
        .map_err(|_| anyhow::anyhow!("the session's thread panicked"))??;
    let report = report.map_err(|_| anyhow::anyhow!("the window failed (see the panic above); the session was ended and its recording finished"))?;
    Ok((result, report?))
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

/// A session without a time limit still ends some day.
const NO_TIME_LIMIT: Duration = Duration::from_secs(366 * 24 * 3600);

/// The simulated participant `--operator` names.
fn participant(common: &Common, name: &str) -> anyhow::Result<Participant> {
    let cohort = match &common.cohort {
        Some(path) => Cohort::load(path)?,
        None => Cohort::default_cohort(),
    };
    Ok(cohort.participant(name).context("--operator")?.clone())
}

/// A person at the window: the mapping, and the screenshots' times checked.
fn person(
    common: &Common,
    replay: Option<&Path>,
    record_input: Option<PathBuf>,
    claim: bool,
    window: WindowLink,
) -> anyhow::Result<Driver> {
    let mapping = match &common.input_map {
        Some(path) => Mapping::load(path)?,
        None => Mapping::default(),
    };
    Ok(Driver::Person(Box::new(PersonOptions {
        mapping,
        replay: replay.map(Replay::load).transpose()?,
        record_input,
        claim,
        window,
    })))
}

/// The screenshots' times, checked; the window's flags refused headless.
fn check_window_flags(common: &Common, headless: bool) -> anyhow::Result<()> {
    if headless {
        for (given, flag) in [
            (common.input_map.is_some(), "--input-map"),
            (common.screenshot.is_some(), "--screenshot"),
        ] {
            if given {
                bail!("{flag} is for the window; not with --headless");
            }
        }
    }
    if let Some(bad) = common
        .seconds
        .iter()
        .find(|s| !(s.is_finite() && **s > 0.0))
    {
        bail!("--seconds is {bad}; allowed: more than 0 s");
    }
    if common.seconds.windows(2).any(|w| w[1] <= w[0]) {
        bail!(
            "--seconds are {:?}; allowed: increasing times",
            common.seconds
        );
    }
    Ok(())
}

/// The session's options from the flags both kinds of session have.
fn session_options(common: Common, driver: Driver) -> anyhow::Result<SessionOptions> {
    // A person drives by the video; the simulated operator by the state,
    // at the window too.
    let echo = common.echo.unwrap_or(match driver {
        Driver::Person(_) => EchoSource::Video,
        Driver::Simulated { .. } => EchoSource::State,
    });
    Ok(SessionOptions {
        road: common.road,
        lane: common.lane,
        vehicle_id: Id::new(&common.vehicle_id).context("--vehicle-id")?,
        station_id: Id::new(&common.station_id).context("--station-id")?,
        endpoints: common
            .endpoints
            .or_connect_to_loopback()
            .or_principal(&common.station_id),
        driver,
        mode: ControlMode::Ptgc,
        laps: None,
        time_limit: NO_TIME_LIMIT,
        status: false,
        record: None,
        foxglove: None,
        priority: common.priority,
        echo,
        run_start: None,
        handover: None,
    })
}

fn options(args: DriveArgs) -> anyhow::Result<SessionOptions> {
    check_window_flags(&args.common, args.headless)?;
    let driver = if args.headless {
        Driver::Simulated {
            participant: participant(
                &args.common,
                args.common.operator.as_deref().unwrap_or("P1"),
            )?,
            seed: args.seed,
            window: None,
        }
    } else {
        person(
            &args.common,
            args.input_replay.as_deref(),
            args.record_input.clone(),
            args.claim,
            WindowLink::default(),
        )?
    };
    let laps = match (args.laps, args.headless) {
        (Some(0), _) => bail!("--laps is 0; allowed: at least 1"),
        (Some(laps), _) => Some(laps),
        (None, true) => Some(1),
        (None, false) => None,
    };
    let time_limit = match (args.time_limit, args.headless) {
        (Some(t), _) => seconds("--time-limit", t)?,
        (None, true) => Duration::from_secs(600),
        (None, false) => NO_TIME_LIMIT,
    };
    let handover = match (&args.offer_to, args.await_offer) {
        (Some(to), _) => Some(Handover::Offer {
            to: Id::new(to).context("--offer-to")?,
            after: seconds("--offer-after", args.offer_after)?,
            timeout: offer_timeout(args.offer_timeout)?,
        }),
        (None, true) => Some(Handover::Await),
        (None, false) => None,
    };
    Ok(SessionOptions {
        handover,
        mode: args.mode,
        laps,
        time_limit,
        status: args.headless && !args.quiet,
        record: args.record,
        foxglove: args.foxglove,
        ..session_options(args.common, driver)?
    })
}

/// `--offer-timeout`, within what the protocol allows.
fn offer_timeout(t: f64) -> anyhow::Result<Duration> {
    let (min, max) = (protocol::MIN_OFFER_TIMEOUT, protocol::MAX_OFFER_TIMEOUT);
    if !(t.is_finite() && (min.as_secs_f64()..=max.as_secs_f64()).contains(&t)) {
        bail!(
            "--offer-timeout is {t}; allowed: {} ..= {} s",
            min.as_secs_f64(),
            max.as_secs_f64()
        )
    }
    Ok(Duration::from_secs_f64(t))
}

/// `--answer-help`, `--first-free`: waits for a vehicle of the fleet to
/// `pick` and drives it; where another station took it first, waits for
/// the next, until the time limit.
fn from_fleet(args: DriveArgs, pick: Pick, stop: &Arc<AtomicBool>) -> anyhow::Result<Outcome> {
    let base = options(args)?;
    let start = std::time::Instant::now();
    loop {
        let left = base.time_limit.saturating_sub(start.elapsed());
        let found = crate::fleet::wait_for_vehicle(&base.endpoints, pick, left, stop)?;
        let Some(vehicle_id) = found else {
            if stop.load(Ordering::Relaxed) {
                return Ok(Outcome::Incomplete);
            }
            bail!(
                "no vehicle {} within {:.0} s",
                match pick {
                    Pick::Help => "asked for help",
                    Pick::Free => "was free",
                },
                base.time_limit.as_secs_f64()
            );
        };
        let options = SessionOptions {
            vehicle_id: vehicle_id.clone(),
            ..base.clone()
        };
        match session::run(&options, stop) {
            Ok(summary) => {
                print_summary(&options, &summary);
                return Ok(Outcome::Completed);
            }
            Err(session::StationError::Control { reason, .. })
                if reason.starts_with("claim refused") && start.elapsed() < base.time_limit =>
            {
                tracing::info!("{vehicle_id}: {reason}; another station took it");
            }
            Err(e) => return Err(e.into()),
        }
    }
}

/// A time limit from seconds given by `flag`.
fn seconds(flag: &str, t: f64) -> anyhow::Result<Duration> {
    if !(t.is_finite() && t > 0.0 && t < NO_TIME_LIMIT.as_secs_f64()) {
        bail!("{flag} is {t}; allowed: more than 0 s, less than a year")
    }
    Ok(Duration::from_secs_f64(t))
}

fn study_options(args: StudyArgs, window: Option<WindowLink>) -> anyhow::Result<StudyOptions> {
    check_window_flags(&args.common, args.headless)?;
    let training = study::training_tasks(&args.predictor).len();
    if args.training_runs > training {
        bail!(
            "--training-runs is {}; allowed: 0 ..= {training}",
            args.training_runs
        );
    }
    let driver = match (&args.common.operator, window) {
        // A simulated participant stands in, at the window or headless.
        (Some(name), window) => Driver::Simulated {
            participant: participant(&args.common, name)?,
            seed: args.seed,
            window,
        },
        (None, Some(window)) => person(&args.common, None, None, false, window)?,
        (None, None) => bail!("--headless needs --operator (a simulated participant)"),
    };
    let run_time_limit = seconds("--run-time-limit", args.run_time_limit)?;
    Ok(StudyOptions {
        participant: args.participant,
        out: args.out,
        seed: args.seed,
        radio: args.radio,
        predictor: args.predictor,
        training_runs: args.training_runs,
        relay: args.relay_control,
        relay_link: args.relay_link,
        run_time_limit,
        session: session_options(args.common, driver)?,
    })
}

fn print_handover(s: &SessionSummary) {
    let h = &s.handover;
    if let Some((after, speed)) = h.offered {
        println!("  control offered after {after:.1} s of driving, at {speed:.1} m/s");
    }
    if let Some(after) = h.handed_over_after_s {
        println!("  control handed over {after:.2} s after the offer");
    }
    if h.lapsed {
        println!("  the offer lapsed untaken; this station kept control");
    }
    if let Some(after) = h.accepted_after_s {
        println!("  offered control accepted after awaiting it {after:.1} s");
    }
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
    print_laps(s);
    print_handover(s);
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
        println!("  the vehicle's video at the end: {rate}");
    }
    let g = &s.safeguards;
    println!(
        "  safety envelope: clamps by steer rate {}, lateral jerk {}, lateral acceleration {}, longitudinal acceleration {}, longitudinal jerk {}; plans refused for a preview jump {}, a heading jump {}, a sharp curve {}; emergency brakes {}",
        g.steer_rate,
        g.lateral_jerk,
        g.lateral_accel,
        g.longitudinal_accel,
        g.longitudinal_jerk,
        g.preview_jumps,
        g.heading_jumps,
        g.sharp_plans,
        g.emergency_brakes
    );
    print_link_and_recording(s);
}

/// Each lap's metrics, and how far the unfinished one got.
fn print_laps(s: &SessionSummary) {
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
}

/// The link's losses, control and the vehicle's restarts, and what was
/// recorded.
fn print_link_and_recording(s: &SessionSummary) {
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
