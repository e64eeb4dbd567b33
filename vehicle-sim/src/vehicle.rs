//! The simulated car's actuators (lag, rate and range limits) and the
//! forces that rapier's ray-cast vehicle does not model (engine power, drag,
//! rolling resistance).

use vehicle_control::vehicle::{Controls, VehicleParams};

/// The actuators between the controls and the wheels.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Actuators {
    /// Road-wheel angle, rad.
    pub steer: f64,
    /// Throttle, 0 ..= 1.
    pub throttle: f64,
    /// Brake, 0 ..= 1.
    pub brake: f64,
}

impl Actuators {
    /// Moves the actuators towards `controls` over `dt`: first-order lag,
    /// then the steering-rate and range limits.
    pub fn update(&mut self, params: &VehicleParams, controls: Controls, dt: f64) {
        let controls = controls.sanitized();
        let target_steer = controls.steering * params.max_steer;
        let alpha_steer = dt / (params.steer_lag + dt);
        let wanted = self.steer + alpha_steer * (target_steer - self.steer);
        let max_change = params.max_steer_rate * dt;
        self.steer = (self.steer + (wanted - self.steer).clamp(-max_change, max_change))
            .clamp(-params.max_steer, params.max_steer);
        let alpha_pedal = dt / (params.pedal_lag + dt);
        self.throttle += alpha_pedal * (controls.throttle - self.throttle);
        self.brake += alpha_pedal * (controls.brake - self.brake);
    }

    /// Driving force at the wheels at `speed`, N.
    pub fn drive_force(&self, params: &VehicleParams, speed: f64) -> f64 {
        let power_limited = params.max_power / speed.abs().max(1.0);
        self.throttle * params.max_drive_force.min(power_limited)
    }
}

/// Air drag and rolling resistance opposing `speed`, N (positive: backwards).
pub fn resistance(params: &VehicleParams, speed: f64) -> f64 {
    const AIR_DENSITY: f64 = 1.2;
    const G: f64 = 9.81;
    let drag = 0.5 * AIR_DENSITY * params.drag_area * speed * speed.abs();
    let rolling = params.rolling_resistance * params.mass * G * speed.signum();
    if speed.abs() < 0.05 {
        drag
    } else {
        drag + rolling
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steering_is_rate_limited_and_lagged() {
        let params = VehicleParams::default();
        let mut actuators = Actuators::default();
        let full_left = Controls {
            steering: 1.0,
            ..Controls::default()
        };
        actuators.update(&params, full_left, 0.01);
        assert!(actuators.steer <= params.max_steer_rate * 0.01 + 1e-12);
        for _ in 0..300 {
            actuators.update(&params, full_left, 0.01);
        }
        assert!((actuators.steer - params.max_steer).abs() < 1e-3);
    }

    #[test]
    fn engine_power_caps_the_force_at_speed() {
        let params = VehicleParams::default();
        let actuators = Actuators {
            throttle: 1.0,
            ..Actuators::default()
        };
        assert_eq!(actuators.drive_force(&params, 5.0), params.max_drive_force);
        assert!((actuators.drive_force(&params, 40.0) - params.max_power / 40.0).abs() < 1e-9);
    }
}
