//! The slow-link figures: each scenario of `tests/bandwidth.rs`, longer
//! (`PTGC_BENCH_SECONDS`, default 300 s of driving each), through the real
//! vehicle, relay and headless station in PTGC with the simulated operator.
//! The loop delay is what the vehicle measured in each state; the video is
//! what reached the station.
//!
//! `cargo build --workspace && cargo bench --workspace --profile dev --bench bandwidth`

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "a bench binary: a panic is the failure report"
)]

use ptgc_tests::bandwidth::{Outcome, Scenario, run};

fn row(name: &str, o: &Outcome) {
    println!(
        "| {name} | {:.0} | {:.0} | {:.0} | {:.1} | {} | {} |",
        o.delay_p50(10.0),
        o.delay_p95(10.0),
        o.video_kbit_s(10.0, o.seconds),
        o.fps(10.0, o.seconds),
        if o.minimal_risk_stop() { "yes" } else { "no" },
        o.vehicle.video.lost_parts
    );
}

fn main() {
    let seconds: u64 = std::env::var("PTGC_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    let trace = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../netem/traces/cellular-example.down"
    );
    let steps = |s: u64| {
        format!(
            "preset = \"radio\"\nrate_steps = [{{ at_s = 0.0, kbit = 4000 }}, {{ at_s = {a}.0, kbit = 800 }}, {{ at_s = {b}.0, kbit = 4000 }}]",
            a = s / 3,
            b = 2 * s / 3
        )
    };
    let scenarios = [
        Scenario::new(
            "radio, no rate limit, no video",
            "preset = \"radio\"",
            seconds,
        )
        .without_camera(),
        Scenario::new("radio, no rate limit", "preset = \"radio\"", seconds),
        Scenario::new(
            "radio, 1 Mbit/s",
            "preset = \"radio\"\nrate_kbit = 1000",
            seconds,
        ),
        Scenario::new(
            "radio, 10 Mbit/s",
            "preset = \"radio\"\nrate_kbit = 10000",
            seconds,
        ),
        Scenario::new(
            "200 ms each way, 1 Mbit/s, no video",
            "preset = \"rtt-400\"\nrate_kbit = 1000",
            seconds,
        )
        .without_camera(),
        Scenario::new(
            "200 ms each way, 1 Mbit/s",
            "preset = \"rtt-400\"\nrate_kbit = 1000",
            seconds,
        ),
        Scenario::new("radio, 4 → 0.8 → 4 Mbit/s", &steps(seconds), seconds),
        Scenario::new(
            "radio, cellular trace",
            &format!("preset = \"radio\"\nrate_trace = \"{trace}\""),
            seconds,
        ),
    ];
    let outcomes: Vec<Outcome> = scenarios.iter().map(run).collect();
    println!(
        "\n| link | loop p50 ms | loop p95 ms | video kbit/s | fps | minimal-risk stop | parts lost |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (scenario, outcome) in scenarios.iter().zip(&outcomes) {
        row(&scenario.name, outcome);
    }
    let step = &outcomes[6];
    let (down, up) = ((seconds / 3) as f64, (2 * seconds / 3) as f64);
    let before = step.delay_p95_between(10.0, down);
    println!(
        "\nstep: p95 before {before:.0} ms; the loop's median back within 50 ms of it {:.1} s after the step down; \
         10 s after the step up the target {:.0} kbit/s and {:.0} kbit/s arriving (capacity 4000)",
        step.drained_between(down, up, before + 50.0),
        step.target_kbit_s_at(up + 10.0),
        step.video_kbit_s(up + 8.0, up + 10.0)
    );
}
