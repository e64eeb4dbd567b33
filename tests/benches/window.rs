//! The station window's figures: frame time with 800 × 600 video on
//! software Vulkan, input to command on the wire, and video frame arrival
//! to on screen. The window (`operator-station`, not headless) runs under
//! Xvfb for 30 s against a vehicle with its camera on loopback, driven by a
//! recorded gamepad sequence that moves the stick and the trigger every
//! 0.37 s; its figures come from the sidecar of its last screenshot.
//!
//! `cargo build --workspace && cargo bench --workspace --profile dev --bench window`
//! (the profile the demo runs; dependencies are optimised in it).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "a bench binary: a panic is the failure report"
)]

use std::fmt::Write as _;

use ptgc_tests::{Xvfb, free_port, vehicle_with_camera, window_command};
use serde_json::Value;

const SECONDS: f64 = 30.0;

/// A pad that keeps changing: the stick and the trigger step every 0.37 s.
fn events() -> String {
    let mut text = String::from("{\"t\":0.0,\"kind\":\"connected\",\"device\":\"Bench Pad\"}\n");
    let mut t = 0.1;
    let mut i = 0;
    while t < SECONDS {
        let stick = [0.1, 0.15, 0.12, 0.09][i % 4];
        let trigger = [0.3, 0.35, 0.25, 0.3][i % 4];
        writeln!(
            text,
            "{{\"t\":{t:.2},\"kind\":\"axis\",\"axis\":\"LeftStickX\",\"code\":0,\"value\":{stick}}}"
        )
        .unwrap();
        writeln!(
            text,
            "{{\"t\":{:.2},\"kind\":\"button\",\"button\":\"RightTrigger2\",\"code\":9,\"value\":{trigger}}}",
            t + 0.17
        )
        .unwrap();
        t += 0.37;
        i += 1;
    }
    text
}

fn main() {
    let x = Xvfb::start();
    let port = free_port();
    let vehicle = vehicle_with_camera(port);
    let dir = tempfile::tempdir().unwrap();
    let replay = dir.path().join("pad.jsonl");
    std::fs::write(&replay, events()).unwrap();
    let shot = dir.path().join("window.png");
    let output = window_command(&x, port, dir.path(), &replay)
        .arg("--screenshot")
        .arg(&shot)
        .args(["--seconds", &SECONDS.to_string()])
        .output()
        .unwrap();
    let summary = vehicle.stop();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let mut sidecar = shot.into_os_string();
    sidecar.push(".json");
    let drawn: Value = serde_json::from_slice(&std::fs::read(sidecar).unwrap()).unwrap();
    let report = &drawn["report"];
    println!(
        "window bench: {SECONDS} s, 1280 × 800 window, 800 × 600 video, {} frames drawn; vehicle sent {} video frames",
        report["frames"], summary.frames
    );
    println!("| figure | count | p50 ms | p95 ms | max ms | target |");
    println!("|---|---|---|---|---|---|");
    for (key, name, target) in [
        (
            "frame_cpu_ms",
            "UI frame CPU time (UI, tessellation, render)",
            "p95 ≤ 16",
        ),
        ("frame_interval_ms", "time between frames", "–"),
        (
            "video_to_screen_ms",
            "video sample arrival → the UI frame that takes it",
            "p95 ≤ 20",
        ),
        (
            "input_to_command_ms",
            "input event → command on the wire",
            "p95 ≤ 50",
        ),
    ] {
        let p = &report[key];
        println!(
            "| {name} | {} | {:.1} | {:.1} | {:.1} | {target} |",
            p["count"],
            p["p50"].as_f64().unwrap(),
            p["p95"].as_f64().unwrap(),
            p["max"].as_f64().unwrap()
        );
    }
}
