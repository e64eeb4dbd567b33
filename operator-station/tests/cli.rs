//! The binary's flags: bad input gets a clear error naming what was wrong.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_operator-station"))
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
    let (ok, err) = run(&[]);
    assert!(!ok && err.contains("--headless"), "{err}");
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
}
