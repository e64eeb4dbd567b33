//! The binary's flags: bad input gets a clear error naming what was wrong.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    // No display: a window must never open here.
    let output = Command::new(env!("CARGO_BIN_EXE_operator-station"))
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .args(args)
        .output()
        .unwrap();
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn bad_flags_get_errors_that_name_them() {
    let (ok, err) = run(&["--headless", "--claim"]);
    assert!(!ok && err.contains("--claim"), "{err}");
    let (ok, err) = run(&["--headless", "--operator", "P10"]);
    assert!(
        !ok && err.contains("--operator") && err.contains("P1, P2"),
        "{err}"
    );
    let (ok, err) = run(&["--headless", "--laps", "0"]);
    assert!(!ok && err.contains("--laps"), "{err}");
    let (ok, err) = run(&["--headless", "--vehicle-id", "bad id!"]);
    assert!(!ok && err.contains("--vehicle-id"), "{err}");
    let (ok, err) = run(&["--headless", "--cohort", "/nonexistent/cohort.toml"]);
    assert!(!ok && err.contains("/nonexistent/cohort.toml"), "{err}");
    let (ok, err) = run(&["--screenshot", "x.png"]);
    assert!(!ok && err.contains("--seconds"), "{err}");
    let (ok, err) = run(&["--screenshot", "x.png", "--seconds", "0"]);
    assert!(!ok && err.contains("--seconds is 0"), "{err}");
    let (ok, err) = run(&["--screenshot", "x.png", "--seconds", "5", "--seconds", "4"]);
    assert!(!ok && err.contains("increasing"), "{err}");
    let (ok, err) = run(&["--input-map", "/nonexistent/map.toml"]);
    assert!(!ok && err.contains("/nonexistent/map.toml"), "{err}");
    let (ok, err) = run(&["--input-replay", "/nonexistent/events.jsonl"]);
    assert!(!ok && err.contains("/nonexistent/events.jsonl"), "{err}");
}

#[test]
fn without_a_display_the_window_says_so() {
    let (ok, err) = run(&["--connect", "tcp/127.0.0.1:9"]);
    assert!(!ok && err.contains("the window"), "{err}");
}
