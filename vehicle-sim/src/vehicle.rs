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
    /// The gear engaged is reverse.
    pub reverse: bool,
}

/// The gearbox shifts between drive and reverse only below this speed, m/s.
const SHIFT_BELOW: f64 = 0.2;

impl Actuators {
    /// Moves the actuators towards `controls` over `dt` with the car at
    /// `speed`: first-order lag, then the steering-rate and range limits;
    /// the gear asked for is engaged at rest, and until then the throttle
    /// does nothing.
    pub fn update(&mut self, params: &VehicleParams, controls: Controls, speed: f64, dt: f64) {
        let mut controls = controls.sanitized();
        if controls.reverse != self.reverse {
            if speed.abs() < SHIFT_BELOW {
                self.reverse = controls.reverse;
            } else {
                controls.throttle = 0.0;
            }
        }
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

    /// Driving force at the wheels at `speed`, N (negative in reverse).
    pub fn drive_force(&self, params: &VehicleParams, speed: f64) -> f64 {
        let power_limited = params.max_power / speed.abs().max(1.0);
        let force = self.throttle * params.max_drive_force.min(power_limited);
        if self.reverse { -force } else { force }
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
        actuators.update(&params, full_left, 0.0, 0.01);
        assert!(actuators.steer <= params.max_steer_rate * 0.01 + 1e-12);
        for _ in 0..300 {
            actuators.update(&params, full_left, 0.0, 0.01);
        }
        assert!((actuators.steer - params.max_steer).abs() < 1e-3);
    }

    #[test]
    fn reverse_engages_only_at_rest_and_drives_backwards() {
        let params = VehicleParams::default();
        let back = Controls {
            throttle: 1.0,
            reverse: true,
            ..Controls::default()
        };
        let mut actuators = Actuators::default();
        for _ in 0..100 {
            actuators.update(&params, back, 3.0, 0.01);
        }
        assert!(!actuators.reverse, "shifted while rolling forwards");
        assert!(
            actuators.throttle.abs() < 1e-12,
            "throttle before the shift"
        );
        for _ in 0..100 {
            actuators.update(&params, back, 0.0, 0.01);
        }
        assert!(actuators.reverse);
        assert!(actuators.drive_force(&params, 0.0) < -0.5 * params.max_drive_force);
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
