//! PTGC's tracker and the operator's perceived lag, lock-stepped.
//!
//! - The tracker's steering effort on a fixed recorded command sequence
//!   (`data/p1-dc-600ms.commands`: P1 driving the test road in DC at
//!   600 ms, the first 45 s of commands as the vehicle received them, from
//!   `ptgc-lab record-commands --seconds 45`) replayed open-loop through PTGC(CTRA) with the
//!   shipped tracker: it must not rise above its measured value by more
//!   than a margin. Nobody answers the car, so only the tracker's own
//!   effort is in it.
//! - The operator's lag estimate in DC, where the lag is known: the loop
//!   delay plus the car's own response.

#![allow(clippy::unwrap_used, clippy::expect_used, reason = "tests")]

use std::path::Path;
use std::time::Duration;

use protocol::ControlMode;
use ptgc_lab::diagnose::{Effort, read_arrivals, replay};
use ptgc_lab::{RunConfig, run};
use station_core::cohort::Cohort;

/// The replay's road-wheel SE measured with the shipped tracker (k 0.25,
/// k_yaw 1.2 s) and the vehicle's safety envelope, degrees (DC's replay of
/// the same commands: 4.063°). Before the envelope it was 3.838° (DC's
/// 4.079°); the open-loop replay, where nobody answers the car, moved
/// between 2.0° and 4.7° as the envelope's parts (the collision check, the
/// lateral acceleration, the steering rate, the acceleration limits) were
/// switched one by one, so this figure guards the tracker against itself,
/// not the envelope's choices.
const MEASURED_SE_DEG: f64 = 4.670;
/// How far above it a change may take it before this test fails.
const MARGIN: f64 = 0.10;

fn p1(mode: ControlMode, ms: u64) -> RunConfig {
    let participant = Cohort::default_cohort().participants[0].clone();
    RunConfig::paper(mode, Duration::from_millis(ms), participant)
}

#[test]
fn the_trackers_steering_effort_on_a_recorded_sequence_does_not_rise() {
    let arrivals = read_arrivals(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/p1-dc-600ms.commands"),
    )
    .unwrap();
    assert!(arrivals.len() > 500, "{}", arrivals.len());
    let (_, dc) = replay(&p1(ControlMode::Dc, 600), &arrivals).unwrap();
    let (_, ptgc) = replay(&p1(ControlMode::Ptgc, 600), &arrivals).unwrap();
    let dc = Effort::of(&dc.road_wheel, dc.physics_hz);
    let ptgc = Effort::of(&ptgc.road_wheel, ptgc.physics_hz);
    println!("replayed open-loop: road-wheel SE in DC {dc:?}, in PTGC(CTRA) {ptgc:?}");
    assert!(
        ptgc.total <= MEASURED_SE_DEG * (1.0 + MARGIN),
        "PTGC(CTRA)'s SE {:.3}° is above the measured {MEASURED_SE_DEG}° + {:.0} %",
        ptgc.total,
        100.0 * MARGIN
    );
}

#[test]
fn in_dc_the_operator_perceives_the_loop_delay_and_the_cars_response() {
    for ms in [400, 800] {
        let result = run(&RunConfig {
            time_limit: 60.0,
            ..p1(ControlMode::Dc, ms)
        })
        .unwrap();
        let (steering, pedals) = result.perceived_lag;
        let t_d = ms as f64 / 1e3;
        println!("DC at {ms} ms: perceived steering {steering:.3} s, pedals {pedals:.3} s");
        // The car's steering actuator (80 ms) and its tyres add to the
        // loop delay; its pedals and drive train add more.
        assert!(
            steering > t_d - 0.05 && steering < t_d + 0.25,
            "{ms} ms: steering {steering}"
        );
        assert!(
            pedals > t_d - 0.1 && pedals < t_d + 0.35,
            "{ms} ms: pedals {pedals}"
        );
    }
}
