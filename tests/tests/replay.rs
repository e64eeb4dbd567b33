//! A recorded networked session driven again (`ptgc-lab replay`), and a
//! vehicle killed with SIGKILL mid-session: its recording still replays as
//! far as it is whole, and `ptgc-lab recover` rewrites it as a whole,
//! indexed MCAP that the mcap crate and Foxglove's Python reader open.
//! The sessions are recorded here, on the small loop, vehicle and station
//! as the user runs them (the binaries).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use ptgc_tests::{binary, free_port, python, small_loop, wait_for_listener};
use recording::read::{End, Readout};

fn vehicle(port: u16, record: &Path) -> Child {
    let child = Command::new(binary("vehicle-agent"))
        .args(["run", "--no-camera", "--predictor", "mc", "--listen"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--road")
        .arg(small_loop())
        .arg("--record")
        .arg(record)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_listener(port);
    child
}

fn station(port: u16, time_limit: u32) -> Child {
    Command::new(binary("operator-station"))
        .args(["--headless", "--quiet", "--laps", "1", "--time-limit"])
        .arg(time_limit.to_string())
        .arg("--connect")
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--road")
        .arg(small_loop())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn lab(args: &[&str]) -> Output {
    let output = Command::new(binary("ptgc-lab"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "ptgc-lab {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

/// The number after `label` in `line` (`TCT -0.16 %` → -0.16).
fn number_after(line: &str, label: &str) -> f64 {
    let rest = &line[line
        .find(label)
        .unwrap_or_else(|| panic!("{label} in {line}"))
        + label.len()..];
    rest.trim_start()
        .split(|c: char| c.is_whitespace() || c == ',')
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn a_recorded_session_replays_to_its_lap_and_a_what_if_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("vehicle.mcap");
    let port = free_port();
    let mut agent = vehicle(port, &record);
    let output = station(port, 120).wait_with_output().unwrap();
    assert!(output.status.success(), "the station's lap");
    assert!(ptgc_tests::sigterm(&agent));
    assert!(agent.wait().unwrap().success());

    let out = dir.path().join("report");
    let output = lab(&[
        "replay",
        record.to_str().unwrap(),
        "--predictor",
        "ctra",
        "--out",
        out.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(text.contains("the file is whole"), "{text}");
    let recorded = text.lines().find(|l| l.starts_with("recorded     lap 1:"));
    assert!(recorded.is_some_and(|l| l.contains("(valid)")), "{text}");
    // The replay of the recorded settings: the same lap.
    let lap = text
        .lines()
        .find(|l| l.starts_with("PTGC(MC)     lap 1:"))
        .unwrap_or_else(|| panic!("no replayed lap: {text}"));
    let against = &lap[lap.find("against the recorded lap:").unwrap()..];
    let tct = number_after(against, "TCT");
    let d2c = number_after(against, "D2C");
    // The targets: the replay runs the vehicle's steps at their
    // recorded times and its plans when the vehicle took them.
    assert!(tct.abs() < 1.0, "TCT {tct} % off: {text}");
    assert!(d2c.abs() < 5.0, "D2C {d2c} % off: {text}");
    let path = text
        .lines()
        .find(|l| l.starts_with("PTGC(MC)     path against the recorded:"))
        .unwrap();
    let rms = number_after(path, "RMS");
    assert!(rms < 0.5, "path RMS {rms} m: {text}");
    eprintln!("replay: TCT {tct:+.2} %, D2C {d2c:+.1} %, path RMS {rms:.3} m");
    // The what-if: CTRA on the same commands, another path.
    let what_if = text
        .lines()
        .find(|l| l.starts_with("PTGC(CTRA) (what-if) path against the recorded:"))
        .unwrap_or_else(|| panic!("no what-if: {text}"));
    assert!(number_after(what_if, "RMS") > rms, "{text}");
    for file in ["replay.md", "paths.png", "paths.svg"] {
        assert!(out.join(file).exists(), "{file}");
    }
}

#[test]
fn a_vehicle_killed_mid_session_leaves_a_recording_that_replays_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("killed.mcap");
    let port = free_port();
    let mut agent = vehicle(port, &record);
    let mut driving = station(port, 25);
    // Let it drive for a while, then kill the vehicle outright.
    std::thread::sleep(Duration::from_secs(12));
    agent.kill().unwrap();
    let killed_at = recording::wall_nanos();
    agent.wait().unwrap();
    let started = Instant::now();
    while driving.try_wait().unwrap().is_none() && started.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(200));
    }
    let _ = driving.kill();

    let bytes = std::fs::read(&record).unwrap();
    assert!(
        mcap::Summary::read(&bytes).ok().flatten().is_none(),
        "a killed writer leaves no summary"
    );
    let readout = Readout::of(&record).unwrap();
    let End::Truncated {
        messages_before,
        last_log_time,
        ..
    } = readout.end
    else {
        panic!("the killed vehicle's file reads as whole");
    };
    // A chunk is closed at least once a second: little more is lost.
    let lost_s = (killed_at.saturating_sub(last_log_time)) as f64 * 1e-9;
    assert!(lost_s < 2.5, "the last {lost_s:.1} s were lost");
    assert!(messages_before > 1000, "{messages_before} messages");

    let output = lab(&["replay", record.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        text.contains(&format!(
            "the file is cut short after {messages_before} messages"
        )),
        "{text}"
    );
    assert!(text.contains("PTGC(MC)     unfinished lap"), "{text}");

    let recovered = dir.path().join("recovered.mcap");
    let output = lab(&[
        "recover",
        record.to_str().unwrap(),
        "--out",
        recovered.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        text.contains(&format!("{messages_before} messages")),
        "{text}"
    );
    let bytes = std::fs::read(&recovered).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("indexed");
    assert_eq!(summary.stats.unwrap().message_count, messages_before as u64);
    // Foxglove's Python reader opens it indexed and decodes every message.
    let output = Command::new(python())
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/python/read_mcap.py"))
        .arg(&recovered)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "read_mcap.py: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let read: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(read["summary_message_count"], messages_before as u64);
    let counted: u64 = read["channels"]
        .as_object()
        .unwrap()
        .values()
        .map(|c| c["count"].as_u64().unwrap())
        .sum();
    assert_eq!(counted, messages_before as u64);
}
