//! `operator-station study` end to end, as a lab runs it: the vehicle with
//! its camera on the short loop, netem's relay with its HTTP control in
//! front of it, and the station's window under Xvfb with a simulated
//! participant standing in for the person; the station is killed with
//! SIGKILL mid-session and started again with the same command, and
//! `ptgc-lab report` analyses the `runs.csv` it leaves.
//!
//! In CI each run is cut at a few seconds (`--run-time-limit`), so the
//! whole design — the training and 33 scored runs, each with the relay's
//! delay, the framework and the car put back at the start — goes by in
//! minutes and every run is recorded unfinished (invalid); the test with
//! whole laps (about 25 minutes) is `--ignored`.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use netem::{ControlServer, LinkConfig, Proto, RawProfile, Relay, RelayConfig};
use ptgc_tests::{Vehicle, Xvfb, binary, free_port, small_loop, wait_for_listener};
use station_core::runs::read_runs;
use station_core::study::{Design, REPETITIONS, paper_tasks};
use vehicle_agent::node::NodeOptions;

/// The relay with its control on loopback, `rtt-0` until the study sets it.
fn relay(upstream: u16) -> (Relay, ControlServer) {
    let profile = RawProfile::parse("preset = \"rtt-0\"")
        .unwrap()
        .validate("test")
        .unwrap();
    let relay = Relay::start(RelayConfig {
        links: vec![LinkConfig {
            name: "radio".into(),
            proto: Proto::Tcp,
            listen: "127.0.0.1:0".parse().unwrap(),
            upstream: format!("127.0.0.1:{upstream}").parse().unwrap(),
            forward: profile.clone(),
            reverse: profile,
            seed: 7,
        }],
        ..Default::default()
    })
    .unwrap();
    let control =
        ControlServer::start("127.0.0.1:0".parse().unwrap(), relay.handle().clone()).unwrap();
    (relay, control)
}

/// The station's study at the window on `x`, P1 standing in; its terminal
/// (the experimenter's view) to `stdout`, its log to `log`.
fn station(
    x: &Xvfb,
    runtime: &Path,
    (relay, control): (&Relay, &ControlServer),
    out: &Path,
    run_limit: Option<u64>,
    (stdout, log): (Stdio, &Path),
) -> Child {
    let connect: SocketAddr = relay.handle().listen_addr("radio").unwrap();
    let mut command = Command::new(binary("operator-station"));
    command
        .env("DISPLAY", &x.display)
        .env("XDG_RUNTIME_DIR", runtime)
        .env_remove("WAYLAND_DISPLAY")
        .args(["study", "--participant", "P1", "--operator", "P1"])
        .arg("--out")
        .arg(out)
        .args(["--relay-control", &control.addr().to_string()])
        .args(["--predictor", "ctra", "--training-runs", "1"])
        .args(["--connect", &format!("tcp/{connect}")])
        .arg("--road")
        .arg(small_loop())
        .stdout(stdout)
        .stderr(std::fs::File::create(log).unwrap());
    if let Some(seconds) = run_limit {
        command.args(["--run-time-limit", &seconds.to_string()]);
    }
    command.spawn().unwrap()
}

/// Rows in `out/runs.csv` (0 before the first).
fn rows(out: &Path) -> usize {
    let path = out.join("runs.csv");
    if path.exists() {
        read_runs(&path).unwrap().len()
    } else {
        0
    }
}

/// The participant and task in the recording's `ptgc.study` metadata.
fn study_metadata(path: &Path) -> std::collections::BTreeMap<String, String> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let index = summary
        .metadata_indexes
        .iter()
        .find(|i| i.name == "ptgc.study")
        .expect("the study's metadata");
    mcap::read::metadata(&bytes, index).unwrap().metadata
}

fn whole_session(run_limit: Option<u64>, kill_after_rows: usize, limit: Duration) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("P1");
    let runtime = tempfile::tempdir().unwrap();
    let x = Xvfb::start();
    let port = free_port();
    let vehicle = Vehicle::with(NodeOptions {
        camera: true,
        duration: None,
        ..Vehicle::options("car1", port)
    });
    wait_for_listener(port);
    let (relay, control) = relay(port);
    let start = Instant::now();

    // Killed mid-session, once some scored runs are in.
    let log = dir.path().join("station.log");
    let mut first = station(
        &x,
        runtime.path(),
        (&relay, &control),
        &out,
        run_limit,
        (Stdio::null(), &log),
    );
    while rows(&out) < kill_after_rows {
        assert!(
            first.try_wait().unwrap().is_none(),
            "the station ended early: {}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
        assert!(start.elapsed() < limit, "no progress");
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_secs(2));
    first.kill().unwrap();
    first.wait().unwrap();
    let before = rows(&out);

    // The same command resumes.
    let second = station(
        &x,
        runtime.path(),
        (&relay, &control),
        &out,
        run_limit,
        (Stdio::piped(), &log),
    );
    let output = second.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{said}{}",
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    println!("{said}");
    println!(
        "whole session in {:.0} s, killed after {before} scored runs",
        start.elapsed().as_secs_f64()
    );
    assert!(
        said.contains(&format!("resuming: training 1/1, {before}/33")),
        "{said}"
    );
    assert!(said.contains("the design is complete"), "{said}");

    // 33 scored rows, none twice (read_runs refuses a repeated run), and
    // exactly the design's.
    let rows = read_runs(&out.join("runs.csv")).unwrap();
    assert_eq!(rows.len(), 33);
    let design = Design::new("P1", 1, &paper_tasks("ctra", false), REPETITIONS).unwrap();
    assert!(design.remaining(&rows).unwrap().is_empty());
    assert!(rows.iter().all(|r| (1..=3).contains(&r.repetition)));

    // A recording per run: the one cut by the kill kept beside its rerun.
    let recordings: Vec<_> = std::fs::read_dir(out.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(recordings.len() >= 35, "{recordings:?}");
    assert!(
        recordings
            .iter()
            .any(|p| p.to_string_lossy().ends_with("-2.mcap")),
        "{recordings:?}"
    );
    let first_run = design.runs.first().unwrap();
    let name = format!(
        "run01-{}-{}-rep{}.mcap",
        if first_run.task.predictor.is_some() {
            "ptgc"
        } else {
            "dc"
        },
        first_run.task.delay.to_string().replace(' ', ""),
        first_run.repetition
    );
    let metadata = study_metadata(&out.join("recordings").join(&name));
    assert_eq!(metadata["participant"], "P1");
    assert_eq!(metadata["order"], "1");
    assert_eq!(metadata["repetition"], first_run.repetition.to_string());

    // The experimenter's log holds the hidden conditions.
    let log = std::fs::read_to_string(out.join("experimenter.log")).unwrap();
    assert!(log.contains("PTGC (ctra) at 1000 ms repetition"), "{log}");

    // And the lab's report reads it.
    let report = dir.path().join("report");
    let analysed = Command::new(binary("ptgc-lab"))
        .arg("report")
        .arg(out.join("runs.csv"))
        .arg("--out")
        .arg(&report)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&analysed.stdout);
    assert!(
        analysed.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&analysed.stderr)
    );
    assert!(text.contains("33 runs of 1 participant(s) (P1)"), "{text}");
    assert!(report.join("report.md").exists());
    drop((control, relay));
    vehicle.stop();
}

#[test]
fn a_whole_study_session_at_the_window_killed_and_resumed_records_each_of_the_33_runs_once() {
    whole_session(Some(4), 6, Duration::from_secs(900));
}

#[test]
#[ignore = "whole laps: about 25 minutes"]
fn a_whole_study_session_of_whole_laps_killed_and_resumed() {
    whole_session(None, 12, Duration::from_secs(3000));
}
