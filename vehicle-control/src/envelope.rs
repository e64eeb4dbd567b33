//! The command envelope: every actuator command passes it, whatever asked
//! for it — the operator in DC, the tracker in PTGC, the gate's
//! minimal-risk stop, the emergency brake.
//!
//! A chain of small, named limits, each a pure function of the command, the
//! measured speed, the previous command and its parameters, applied in a
//! fixed order; each says whether it acted, so a clamp is counted by reason
//! (Autoware's `vehicle_cmd_filter.cpp`, `filterAll`, with the activation
//! report of `checkIsActivated`). The defaults are Autoware's
//! (`autoware_vehicle_cmd_gate/config/vehicle_cmd_gate.param.yaml`,
//! nominal filter), interpolated on the measured speed between its reference
//! speeds 0.1 / 0.3 / 20 / 30 m/s and held beyond them:
//!
//! | limit | 0.1 / 0.3 / 20 / 30 m/s | acts on |
//! |---|---|---|
//! | [`Limit::SteerRate`] | min(1 rad/s, the car's actuator) | road-wheel angle per second |
//! | [`Limit::LateralJerk`] | off (Autoware: 7 / 7 / 7 / 6 m/s³) | change of v²·tan δ / L per second |
//! | [`Limit::LateralAccel`] | 5 / 5 / 5 / 4 m/s² | \|δ\| ≤ atan(a·L / v²) |
//! | [`Limit::LongitudinalAccel`] | 5 m/s² | the acceleration the pedals ask for |
//! | [`Limit::LongitudinalJerk`] | off (Autoware: 5 m/s³) | its rise per second |
//!
//! The lateral limits are on the kinematic bicycle's lateral acceleration at
//! the measured speed (Autoware's `calcLatAcc`), so they do not act at a
//! crawl and tighten with speed: at 13 m/s the wheels may turn at most 4.9°
//! (5 m/s²), and with Autoware's lateral jerk change at most 0.12 rad/s
//! (7 m/s³). The lateral acceleration comes last, so no command beyond it
//! reaches the car.
//!
//! The two jerk limits are built and tested but off by default. They are
//! Autoware's comfort limits for an automated driver, and the simulated
//! operator was calibrated without them; measured in lock-step, they change
//! what it does: the lateral jerk's 7 m/s³ slows the corrections of an
//! operator a second behind the car enough that P4's and P6's DC laps at
//! 1000 ms leave the road (`ptgc-lab run --mode dc --delay-ms 1000`: off
//! the road 5.7 s; stuck off it), where without it both stay on the road
//! and are valid; the longitudinal jerk's 5 m/s³ ramps the throttle over
//! 0.7 s, and P1's perceived pedal lag in DC at 400 ms grows from within
//! 0.35 s of the loop delay to 0.89 s (`lab/tests/tracker.rs`). They are to
//! be switched on with the operator's recalibration, not before.
//!
//! Where this differs from Autoware's: the pedals ask for an acceleration
//! through the car's forces ([`VehicleParams`]: drive force capped by power,
//! brake force, mass), and the longitudinal limits act only on a *rising*
//! acceleration — more throttle, or a brake let off. Braking harder is never
//! held back: stopping is always allowed (the gate's rule for the emergency
//! stop), and the emergency brake needs the car's full brake at once. At
//! rest a brake asks for no deceleration, so a start from standstill rises
//! from 0.

use serde::{Deserialize, Serialize};

use crate::vehicle::{AT_REST, Controls, VehicleParams};

/// The speeds the limits are given at, m/s (Autoware's
/// `reference_speed_points`).
pub const REFERENCE_SPEEDS: [f64; 4] = [0.1, 0.3, 20.0, 30.0];

/// One limit of the chain, in the order they are applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Limit {
    /// The road-wheel angle's rate.
    SteerRate,
    /// The lateral jerk at the measured speed.
    LateralJerk,
    /// The lateral acceleration at the measured speed.
    LateralAccel,
    /// The acceleration the pedals ask for.
    LongitudinalAccel,
    /// The rise of that acceleration.
    LongitudinalJerk,
}

impl Limit {
    /// Every limit, in the order they are applied.
    pub const ALL: [Self; 5] = [
        Self::SteerRate,
        Self::LateralJerk,
        Self::LateralAccel,
        Self::LongitudinalAccel,
        Self::LongitudinalJerk,
    ];

    /// Its name in logs, recordings and on the station.
    pub fn name(self) -> &'static str {
        match self {
            Self::SteerRate => "steer rate",
            Self::LateralJerk => "lateral jerk",
            Self::LateralAccel => "lateral acceleration",
            Self::LongitudinalAccel => "longitudinal acceleration",
            Self::LongitudinalJerk => "longitudinal jerk",
        }
    }
}

/// The envelope's limits and the car they are for: vehicle parameters,
/// recorded in the vehicle's recording (`ptgc.vehicle`'s
/// `safety_envelope`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvelopeConfig {
    /// Fastest road-wheel angle change at each of [`REFERENCE_SPEEDS`],
    /// rad/s (Autoware: 1, 1, 1, 0.8; no faster than the car's actuator).
    pub steer_rate: [f64; 4],
    /// Largest lateral jerk at each reference speed, m/s³ (Autoware: 7, 7,
    /// 7, 6, [`Self::AUTOWARE_LATERAL_JERK`]); `None`: not limited (the
    /// default, see the module's docs).
    pub lateral_jerk: Option<[f64; 4]>,
    /// Largest lateral acceleration at each reference speed, m/s²
    /// (Autoware: 5, 5, 5, 4).
    pub lateral_accel: [f64; 4],
    /// Largest acceleration the pedals may ask for, m/s² (Autoware: 5).
    pub longitudinal_accel: f64,
    /// Fastest rise of that acceleration, m/s³ (Autoware: 5,
    /// [`Self::AUTOWARE_LONGITUDINAL_JERK`]); `None`: not limited (the
    /// default, see the module's docs).
    pub longitudinal_jerk: Option<f64>,
    /// The car: distance between the axles, m.
    pub wheelbase: f64,
    /// The car: largest road-wheel angle (normalised steering 1), rad.
    pub max_steer: f64,
    /// The car: mass, kg.
    pub mass: f64,
    /// The car: largest driving force, N.
    pub max_drive_force: f64,
    /// The car: engine power at the wheels, W.
    pub max_power: f64,
    /// The car: largest braking force, N.
    pub max_brake_force: f64,
}

impl EnvelopeConfig {
    /// Autoware's lateral jerk limits, m/s³.
    pub const AUTOWARE_LATERAL_JERK: [f64; 4] = [7.0, 7.0, 7.0, 6.0];
    /// Autoware's longitudinal jerk limit, m/s³.
    pub const AUTOWARE_LONGITUDINAL_JERK: f64 = 5.0;

    /// Autoware's defaults for `params`' car, the jerk limits off.
    pub fn for_vehicle(params: &VehicleParams) -> Self {
        let rate = |autoware: f64| autoware.min(params.max_steer_rate);
        Self {
            steer_rate: [rate(1.0), rate(1.0), rate(1.0), rate(0.8)],
            lateral_jerk: None,
            lateral_accel: [5.0, 5.0, 5.0, 4.0],
            longitudinal_accel: 5.0,
            longitudinal_jerk: None,
            wheelbase: params.wheelbase,
            max_steer: params.max_steer,
            mass: params.mass,
            max_drive_force: params.max_drive_force,
            max_power: params.max_power,
            max_brake_force: params.max_brake_force,
        }
    }

    /// The largest lateral acceleration at `speed`, m/s².
    pub fn lateral_accel_at(&self, speed: f64) -> f64 {
        by_speed(&self.lateral_accel, speed)
    }

    /// The acceleration `controls` ask for at `speed`, m/s²: the drive
    /// force (capped by the power at speed) less the brake's, over the mass.
    fn accel_of(&self, controls: &Controls, speed: f64) -> f64 {
        (controls.throttle * self.drive_force(speed) - controls.brake * self.max_brake_force)
            / self.mass
    }

    fn drive_force(&self, speed: f64) -> f64 {
        self.max_drive_force
            .min(self.max_power / speed.abs().max(1.0))
    }

    /// Pedals that ask for `accel` at `speed`: throttle alone for a
    /// positive one, brake alone for a negative one.
    fn pedals_for(&self, accel: f64, speed: f64) -> (f64, f64) {
        if accel >= 0.0 {
            (
                (accel * self.mass / self.drive_force(speed)).clamp(0.0, 1.0),
                0.0,
            )
        } else {
            (
                0.0,
                (-accel * self.mass / self.max_brake_force).clamp(0.0, 1.0),
            )
        }
    }

    /// The kinematic lateral acceleration of road-wheel angle `steer` at
    /// `speed`, m/s².
    fn lateral_accel_of(&self, steer: f64, speed: f64) -> f64 {
        speed * speed * steer.tan() / self.wheelbase
    }

    /// The road-wheel angle whose lateral acceleration at `speed` is
    /// `accel` (`speed` > 0).
    fn steer_for(&self, accel: f64, speed: f64) -> f64 {
        (accel * self.wheelbase / (speed * speed)).atan()
    }
}

/// `values` at `speed`, linear between [`REFERENCE_SPEEDS`] and held beyond.
fn by_speed(values: &[f64; 4], speed: f64) -> f64 {
    let v = speed.abs();
    if v <= REFERENCE_SPEEDS[0] {
        return values[0];
    }
    for i in 1..REFERENCE_SPEEDS.len() {
        if v <= REFERENCE_SPEEDS[i] {
            let (a, b) = (REFERENCE_SPEEDS[i - 1], REFERENCE_SPEEDS[i]);
            return values[i - 1] + (values[i] - values[i - 1]) * (v - a) / (b - a);
        }
    }
    values[3]
}

/// Which limits acted on one command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Clamped(u8);

impl Clamped {
    /// Whether `limit` acted.
    pub fn by(self, limit: Limit) -> bool {
        self.0 & bit(limit) != 0
    }

    /// Whether any limit acted.
    pub fn any(self) -> bool {
        self.0 != 0
    }

    fn set(&mut self, limit: Limit) {
        self.0 |= bit(limit);
    }
}

fn bit(limit: Limit) -> u8 {
    1 << Limit::ALL.iter().position(|l| *l == limit).unwrap_or(0)
}

/// Commands each limit acted on, since the vehicle's start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClampCounts([u64; 5]);

impl ClampCounts {
    /// How many commands `limit` acted on.
    pub fn of(&self, limit: Limit) -> u64 {
        self.0[Limit::ALL.iter().position(|l| *l == limit).unwrap_or(0)]
    }

    fn add(&mut self, clamped: Clamped) {
        for (i, limit) in Limit::ALL.iter().enumerate() {
            if clamped.by(*limit) {
                self.0[i] += 1;
            }
        }
    }
}

/// The envelope with the command it let through last.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    config: EnvelopeConfig,
    previous: Controls,
    counts: ClampCounts,
}

impl Envelope {
    /// An envelope whose previous command is `start` (the car held at rest).
    pub fn new(config: EnvelopeConfig, start: Controls) -> Self {
        Self {
            config,
            previous: start,
            counts: ClampCounts::default(),
        }
    }

    /// The limits.
    pub fn config(&self) -> &EnvelopeConfig {
        &self.config
    }

    /// The command let through last.
    pub fn previous(&self) -> Controls {
        self.previous
    }

    /// Commands each limit acted on.
    pub fn counts(&self) -> &ClampCounts {
        &self.counts
    }

    /// `wanted` (sanitised) within the limits at `speed` (m/s), `dt`
    /// seconds after the previous command, and which limits acted.
    pub fn apply(&mut self, wanted: Controls, speed: f64, dt: f64) -> (Controls, Clamped) {
        let c = &self.config;
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        let speed = if speed.is_finite() { speed } else { 0.0 };
        let prev = self.previous;
        let mut clamped = Clamped::default();
        let mut acted = |limit: Limit, acted: bool| {
            if acted {
                clamped.set(limit);
            }
        };
        let mut out = wanted.sanitized();
        let prev_steer = prev.steering * c.max_steer;
        let (steer, a) = steer_rate(c, out.steering * c.max_steer, prev_steer, speed, dt);
        acted(Limit::SteerRate, a);
        let (steer, a) = lateral_jerk(c, steer, prev_steer, speed, dt);
        acted(Limit::LateralJerk, a);
        let (steer, a) = lateral_accel(c, steer, speed);
        acted(Limit::LateralAccel, a);
        out.steering = (steer / c.max_steer).clamp(-1.0, 1.0);
        let a = accel_at_most(c, &mut out, c.longitudinal_accel, speed);
        acted(Limit::LongitudinalAccel, a);
        if let Some(jerk) = c.longitudinal_jerk {
            // At rest a brake asks for no deceleration.
            let before = c.accel_of(&prev, speed);
            let before = if speed.abs() < AT_REST {
                before.max(0.0)
            } else {
                before
            };
            let a = accel_at_most(c, &mut out, before + jerk * dt, speed);
            acted(Limit::LongitudinalJerk, a);
        }
        self.previous = out;
        self.counts.add(clamped);
        (out, clamped)
    }
}

/// The pedals of `controls` made to ask for at most `cap` (m/s²) at
/// `speed`: true where they asked for more.
fn accel_at_most(c: &EnvelopeConfig, controls: &mut Controls, cap: f64, speed: f64) -> bool {
    let over = c.accel_of(controls, speed) > cap + 1e-9;
    if over {
        (controls.throttle, controls.brake) = c.pedals_for(cap, speed);
    }
    over
}

/// [`Limit::SteerRate`]: `steer` no further than the rate allows from
/// `prev`.
fn steer_rate(c: &EnvelopeConfig, steer: f64, prev: f64, speed: f64, dt: f64) -> (f64, bool) {
    let step = by_speed(&c.steer_rate, speed) * dt;
    let limited = prev + (steer - prev).clamp(-step, step);
    (limited, (limited - steer).abs() > 1e-12)
}

/// [`Limit::LateralJerk`]: the lateral acceleration of `steer` no further
/// from `prev`'s (both at `speed`) than the jerk allows.
fn lateral_jerk(c: &EnvelopeConfig, steer: f64, prev: f64, speed: f64, dt: f64) -> (f64, bool) {
    let Some(jerk) = &c.lateral_jerk else {
        return (steer, false);
    };
    if speed.abs() < REFERENCE_SPEEDS[0] {
        return (steer, false);
    }
    let before = c.lateral_accel_of(prev, speed);
    let step = by_speed(jerk, speed) * dt;
    let asked = c.lateral_accel_of(steer, speed);
    let allowed = before + (asked - before).clamp(-step, step);
    if (allowed - asked).abs() > 1e-12 {
        (c.steer_for(allowed, speed), true)
    } else {
        (steer, false)
    }
}

/// [`Limit::LateralAccel`]: |δ| ≤ atan(a·L / v²).
fn lateral_accel(c: &EnvelopeConfig, steer: f64, speed: f64) -> (f64, bool) {
    if speed.abs() < REFERENCE_SPEEDS[0] {
        return (steer, false);
    }
    let bound = c.steer_for(c.lateral_accel_at(speed), speed);
    let limited = steer.clamp(-bound, bound);
    (limited, limited != steer)
}

#[cfg(test)]
mod tests;
