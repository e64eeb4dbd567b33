use super::*;

const DT: f64 = 0.01;

fn envelope(start: Controls) -> Envelope {
    Envelope::new(
        EnvelopeConfig::for_vehicle(&VehicleParams::default()),
        start,
    )
}

/// With Autoware's longitudinal jerk limit on.
fn with_longitudinal_jerk(start: Controls) -> Envelope {
    let config = EnvelopeConfig {
        longitudinal_jerk: Some(EnvelopeConfig::AUTOWARE_LONGITUDINAL_JERK),
        ..EnvelopeConfig::for_vehicle(&VehicleParams::default())
    };
    Envelope::new(config, start)
}

fn steering(steering: f64) -> Controls {
    Controls {
        steering,
        ..Controls::default()
    }
}

fn throttle(throttle: f64) -> Controls {
    Controls {
        throttle,
        ..Controls::default()
    }
}

/// Which limits acted, by name.
fn acted(clamped: Clamped) -> Vec<&'static str> {
    Limit::ALL
        .iter()
        .filter(|l| clamped.by(**l))
        .map(|l| l.name())
        .collect()
}

fn road_wheel(e: &Envelope, controls: &Controls) -> f64 {
    controls.steering * e.config().max_steer
}

#[test]
fn defaults_are_autoware_s_within_the_car_s_actuator() {
    let c = EnvelopeConfig::for_vehicle(&VehicleParams::default());
    assert_eq!(c.lateral_accel, [5.0, 5.0, 5.0, 4.0]);
    assert_eq!(
        c.lateral_jerk, None,
        "off until the operator is recalibrated"
    );
    assert_eq!(EnvelopeConfig::AUTOWARE_LATERAL_JERK, [7.0, 7.0, 7.0, 6.0]);
    assert_eq!((c.longitudinal_accel, c.longitudinal_jerk), (5.0, None));
    assert_eq!(EnvelopeConfig::AUTOWARE_LONGITUDINAL_JERK, 5.0);
    // 1 rad/s is slower than the car's 60°/s.
    assert_eq!(c.steer_rate, [1.0, 1.0, 1.0, 0.8]);
    assert!(
        (c.lateral_accel_at(25.0) - 4.5).abs() < 1e-12,
        "interpolated"
    );
    assert_eq!(c.lateral_accel_at(40.0), 4.0, "held beyond 30 m/s");
}

#[test]
fn a_steering_step_at_a_crawl_is_held_to_the_steering_rate() {
    let mut e = envelope(Controls::default());
    let (out, clamped) = e.apply(steering(1.0), 0.2, DT);
    assert_eq!(acted(clamped), ["steer rate"]);
    assert!(
        (road_wheel(&e, &out) - 0.01).abs() < 1e-9,
        "1 rad/s over 10 ms"
    );
}

#[test]
fn a_steering_step_at_speed_is_held_to_the_lateral_jerk_where_it_is_on() {
    let params = VehicleParams::default();
    let config = EnvelopeConfig {
        lateral_jerk: Some(EnvelopeConfig::AUTOWARE_LATERAL_JERK),
        ..EnvelopeConfig::for_vehicle(&params)
    };
    let mut e = Envelope::new(config, Controls::default());
    let v = 13.0;
    let asked = 0.005 / e.config().max_steer;
    let (out, clamped) = e.apply(steering(asked), v, DT);
    assert_eq!(acted(clamped), ["lateral jerk"]);
    let lateral = v * v * road_wheel(&e, &out).tan() / 2.9;
    assert!(
        (lateral - 7.0 * DT).abs() < 1e-9,
        "7 m/s³ over 10 ms: {lateral}"
    );
    // Off (the default): the same step passes.
    let mut e = envelope(Controls::default());
    let (_, clamped) = e.apply(steering(asked), v, DT);
    assert!(!clamped.any());
}

#[test]
fn steering_beyond_the_lateral_acceleration_at_speed_is_cut_to_it() {
    // The unfinished lap's tracker asked for 32° at 13 m/s.
    let asked = steering(32f64.to_radians() / 35f64.to_radians());
    let mut e = envelope(asked);
    let (out, clamped) = e.apply(asked, 13.0, DT);
    assert_eq!(acted(clamped), ["lateral acceleration"]);
    let bound = (5.0 * 2.9 / 169.0f64).atan();
    assert!((road_wheel(&e, &out) - bound).abs() < 1e-9);
    assert!((bound.to_degrees() - 4.9).abs() < 0.05, "4.9° at 13 m/s");
}

#[test]
fn the_lateral_acceleration_bound_holds_when_the_speed_rises_under_a_held_angle() {
    let held = steering(0.3);
    let mut e = envelope(held);
    for v in [5.0, 10.0, 15.0, 20.0] {
        let (out, _) = e.apply(held, v, DT);
        let lateral = v * v * road_wheel(&e, &out).tan() / 2.9;
        assert!(lateral <= 5.0 + 1e-9, "{lateral} m/s² at {v} m/s");
    }
}

#[test]
fn an_acceleration_beyond_the_limit_is_cut_to_it() {
    // A car whose engine could give 11 m/s²: the pedal is cut to 5.
    let params = VehicleParams {
        max_drive_force: 20_000.0,
        max_power: 400_000.0,
        ..VehicleParams::default()
    };
    let mut e = Envelope::new(EnvelopeConfig::for_vehicle(&params), throttle(1.0));
    let (out, clamped) = e.apply(throttle(1.0), 5.0, DT);
    assert_eq!(acted(clamped), ["longitudinal acceleration"]);
    assert!((out.throttle - 5.0 * 1800.0 / 20_000.0).abs() < 1e-9);
}

#[test]
fn a_pedal_step_rises_at_the_longitudinal_jerk() {
    let mut e = with_longitudinal_jerk(Controls::default());
    let (out, clamped) = e.apply(throttle(1.0), 5.0, DT);
    assert_eq!(acted(clamped), ["longitudinal jerk"]);
    assert!((out.throttle * 6_000.0 / 1_800.0 - 5.0 * DT).abs() < 1e-9);
    // Letting a full brake off at speed rises at the same rate.
    let braking = Controls {
        brake: 1.0,
        ..Controls::default()
    };
    let mut e = with_longitudinal_jerk(braking);
    let (out, clamped) = e.apply(Controls::default(), 10.0, DT);
    assert_eq!(acted(clamped), ["longitudinal jerk"]);
    assert!(out.brake > 0.99 && out.throttle == 0.0);
}

#[test]
fn braking_is_never_held_back_and_a_start_from_rest_rises_from_zero() {
    let mut e = with_longitudinal_jerk(throttle(1.0));
    let full = Controls {
        brake: 1.0,
        ..Controls::default()
    };
    let (out, clamped) = e.apply(full, 10.0, DT);
    assert!(!clamped.any());
    assert_eq!(out, full);
    // Held at rest by the full brake, then the throttle: from 0 m/s², not −8.9.
    let (out, _) = e.apply(throttle(1.0), 0.0, DT);
    assert!((out.throttle * 6_000.0 / 1_800.0 - 5.0 * DT).abs() < 1e-9);
}

#[test]
fn every_clamp_is_counted_by_reason() {
    let mut e = with_longitudinal_jerk(Controls::default());
    e.apply(steering(1.0), 0.2, DT);
    e.apply(steering(1.0), 0.2, DT);
    e.apply(throttle(1.0), 0.2, DT);
    let counts = e.counts();
    // The third command's steering back to 0 is a step down the rate too.
    assert_eq!(counts.of(Limit::SteerRate), 3);
    assert_eq!(counts.of(Limit::LongitudinalJerk), 1);
    assert_eq!(counts.of(Limit::LateralAccel), 0);
}

#[test]
fn nan_commands_and_speeds_are_made_safe() {
    let mut e = envelope(Controls::default());
    let (out, _) = e.apply(
        Controls {
            steering: f64::NAN,
            throttle: f64::NAN,
            brake: f64::NAN,
            reverse: false,
        },
        f64::NAN,
        f64::NAN,
    );
    assert!(out.steering.is_finite() && out.throttle == 0.0 && out.brake == 1.0);
}
