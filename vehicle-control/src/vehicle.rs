//! The vehicle as the control core sees it: its parameters, the controls it
//! takes, and its state. A simulator or a real vehicle's interface fills
//! these in at its own boundary.

use serde::{Deserialize, Serialize};

use crate::PlanarState;

/// A mid-size car, front-wheel drive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Distance between the axles, m.
    pub wheelbase: f64,
    /// Distance between the left and right wheels, m.
    pub track: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Body length, width, height, m.
    pub body_size: [f64; 3],
    /// How far the body's centre is ahead of the rear axle, m.
    pub body_center_ahead_of_rear_axle: f64,
    /// Wheel radius, m.
    pub wheel_radius: f64,
    /// Largest road-wheel angle, rad.
    pub max_steer: f64,
    /// Fastest road-wheel angle change, rad/s.
    pub max_steer_rate: f64,
    /// Time constant of the steering actuator, s.
    pub steer_lag: f64,
    /// Time constant of the throttle and brake actuators, s.
    pub pedal_lag: f64,
    /// Largest driving force at the wheels, N.
    pub max_drive_force: f64,
    /// Engine power at the wheels, W (caps the force at speed).
    pub max_power: f64,
    /// Largest braking force, all wheels together, N.
    pub max_brake_force: f64,
    /// Tyre–road friction coefficient.
    pub tyre_friction: f64,
    /// Drag area c_d·A, m².
    pub drag_area: f64,
    /// Rolling resistance coefficient.
    pub rolling_resistance: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            wheelbase: 2.9,
            track: 1.6,
            mass: 1800.0,
            body_size: [4.8, 1.85, 1.45],
            body_center_ahead_of_rear_axle: 1.45,
            wheel_radius: 0.33,
            max_steer: 35f64.to_radians(),
            max_steer_rate: 60f64.to_radians(),
            steer_lag: 0.08,
            pedal_lag: 0.12,
            max_drive_force: 6_000.0,
            max_power: 110_000.0,
            max_brake_force: 16_000.0,
            tyre_friction: 1.0,
            drag_area: 0.7,
            rolling_resistance: 0.012,
        }
    }
}

/// Below this speed the car is at rest, m/s: where the gate grants a reset,
/// the emergency brake lets go and the gear may change.
pub const AT_REST: f64 = 0.1;

/// What the driver (or the tracker) asks of the car.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Controls {
    /// Normalised steering, -1 (full right) ..= 1 (full left).
    pub steering: f64,
    /// Throttle, 0 ..= 1.
    pub throttle: f64,
    /// Brake, 0 ..= 1.
    pub brake: f64,
    /// Reverse gear: the throttle drives the car backwards. The car shifts
    /// only at rest; until then the throttle does nothing.
    pub reverse: bool,
}

impl Controls {
    /// The same controls with every value clamped into its range and NaN
    /// treated as zero (brake: full), so bad input can never reach the physics.
    pub fn sanitized(self) -> Self {
        let clamp =
            |v: f64, lo: f64, hi: f64, nan: f64| if v.is_nan() { nan } else { v.clamp(lo, hi) };
        Self {
            steering: clamp(self.steering, -1.0, 1.0, 0.0),
            throttle: clamp(self.throttle, 0.0, 1.0, 0.0),
            brake: clamp(self.brake, 0.0, 1.0, 1.0),
            reverse: self.reverse,
        }
    }
}

/// The car as the core needs it at a control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarState {
    /// Pose and speed in the world frame.
    pub world: PlanarState,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Longitudinal acceleration, m/s².
    pub accel: f64,
    /// Road-wheel steering angle, rad.
    pub steer: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_controls_are_made_safe() {
        let controls = Controls {
            steering: f64::NAN,
            throttle: 7.0,
            brake: f64::NAN,
            reverse: false,
        }
        .sanitized();
        assert_eq!(
            controls,
            Controls {
                steering: 0.0,
                throttle: 1.0,
                brake: 1.0,
                reverse: false,
            }
        );
    }
}
