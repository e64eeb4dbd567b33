//! The obstacle scenario in DC and in PTGC at 1000 ms: the simulated
//! operator, who does not see it, drives at a car parked in its lane at
//! 15 m/s, and the vehicle's collision check stops the car short of it.

#![allow(clippy::expect_used, reason = "tests")]

use protocol::ControlMode;
use ptgc_lab::PredictorSpec;
use ptgc_lab::batch::LapDelay;
use ptgc_lab::obstacle::{Scenario, run};
use road::ObjectKind;
use station_core::cohort::Cohort;

fn drive(mode: ControlMode, predictor: PredictorSpec) -> ptgc_lab::obstacle::Outcome {
    let participant = Cohort::default_cohort().participants[0].clone();
    let scenario = Scenario {
        kind: ObjectKind::ParkedCar,
        speed: 15.0,
        mode,
        delay: LapDelay::ms(1000),
        predictor,
        participant,
        seed: 1,
    };
    run(&scenario).expect("the scenario runs")
}

/// The car drove at the parked car (at 13–14 m/s here; the operator slows
/// for the lag it perceives before it gets there), the emergency brake
/// stopped it short, and nothing was hit over the whole drive, the
/// operator pressing on after each stop.
fn assert_stopped_short(name: &str, o: &ptgc_lab::obstacle::Outcome) {
    eprintln!("{name}: {o:?}");
    assert!(o.top_speed > 12.0, "{name}: drove at it fast: {o:?}");
    assert!(
        o.braked_at.is_some_and(|v| v > 4.0),
        "{name}: braked while moving: {o:?}"
    );
    assert!(
        o.stopped_short_by.is_some_and(|gap| gap > 0.0),
        "{name}: {o:?}"
    );
    assert_eq!(o.collisions, 0, "{name}: {o:?}");
}

#[test]
fn dc_at_1000_ms_stops_short_of_a_car_parked_in_the_lane() {
    assert_stopped_short("DC", &drive(ControlMode::Dc, PredictorSpec::Ctra));
}

#[test]
fn ptgc_at_1000_ms_stops_short_of_a_car_parked_in_the_lane() {
    let mc = PredictorSpec::load(predictor::Choice::Learned(predictor::Kind::Mc), None)
        .expect("the shipped MC loads");
    assert_stopped_short("PTGC(MC)", &drive(ControlMode::Ptgc, mc));
}
