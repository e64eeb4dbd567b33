//! The keyboard as a fallback: keys are on or off, so the steering and the
//! pedals move toward where the keys point at a limited rate, as a wheel
//! and pedals would under a person's hands and feet, and come back when the
//! keys are let go. Arrow keys or WASD drive; Space is the emergency stop.

use station_core::operator::DriverInput;

/// Steering travel per second while a steering key is held (full lock in
/// about 0.9 s).
const STEER_RATE: f64 = 1.1;
/// Steering travel per second back to the centre when no key is held.
const CENTRE_RATE: f64 = 2.5;
/// Throttle travel per second while the throttle key is held.
const THROTTLE_RATE: f64 = 1.2;
/// Brake travel per second while the brake key is held.
const BRAKE_RATE: f64 = 3.0;
/// Pedal travel per second back to zero when the key is let go.
const RELEASE_RATE: f64 = 4.0;

/// The keys held now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Keys {
    /// Steer left.
    pub left: bool,
    /// Steer right.
    pub right: bool,
    /// Throttle.
    pub up: bool,
    /// Brake.
    pub down: bool,
    /// The emergency stop.
    pub e_stop: bool,
    /// The gear key: each press toggles reverse.
    pub reverse: bool,
}

impl Keys {
    /// Whether a driving key is held.
    pub fn driving(self) -> bool {
        self.left || self.right || self.up || self.down
    }
}

/// The keyboard's smoothed input.
#[derive(Debug, Clone, Copy, Default)]
pub struct Keyboard {
    input: DriverInput,
}

fn toward(value: f64, target: f64, step: f64) -> f64 {
    if value < target {
        (value + step).min(target)
    } else {
        (value - step).max(target)
    }
}

impl Keyboard {
    /// The input after `dt` seconds with `keys` held.
    pub fn step(&mut self, dt: f64, keys: Keys) -> DriverInput {
        let steer_target = f64::from(i8::from(keys.left) - i8::from(keys.right));
        let steer_rate = if steer_target == 0.0 {
            CENTRE_RATE
        } else if steer_target * self.input.steering < 0.0 {
            // Steering through the centre to the other side: back at the
            // centring rate, then on at the steering rate.
            CENTRE_RATE.max(STEER_RATE)
        } else {
            STEER_RATE
        };
        let s = &mut self.input;
        s.steering = toward(s.steering, steer_target, steer_rate * dt);
        s.throttle = if keys.up && !keys.down {
            toward(s.throttle, 1.0, THROTTLE_RATE * dt)
        } else {
            toward(s.throttle, 0.0, RELEASE_RATE * dt)
        };
        s.brake = if keys.down {
            toward(s.brake, 1.0, BRAKE_RATE * dt)
        } else {
            toward(s.brake, 0.0, RELEASE_RATE * dt)
        };
        *s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hold(keyboard: &mut Keyboard, keys: Keys, seconds: f64) -> DriverInput {
        let mut input = DriverInput::default();
        for _ in 0..(seconds / 0.05).round() as usize {
            input = keyboard.step(0.05, keys);
        }
        input
    }

    #[test]
    fn held_keys_ramp_and_released_keys_return() {
        let mut keyboard = Keyboard::default();
        let left = Keys {
            left: true,
            up: true,
            ..Keys::default()
        };
        let early = hold(&mut keyboard, left, 0.25);
        assert!(early.steering > 0.2 && early.steering < 0.35, "{early:?}");
        assert!(early.throttle > 0.25 && early.throttle < 0.35, "{early:?}");
        let full = hold(&mut keyboard, left, 1.0);
        assert_eq!((full.steering, full.throttle), (1.0, 1.0));

        let released = hold(&mut keyboard, Keys::default(), 0.5);
        assert_eq!(released, DriverInput::default());

        let braking = hold(
            &mut keyboard,
            Keys {
                up: true,
                down: true,
                ..Keys::default()
            },
            0.4,
        );
        assert_eq!((braking.throttle, braking.brake), (0.0, 1.0), "brake wins");
    }

    #[test]
    fn steering_across_the_centre_is_not_slowed() {
        let mut keyboard = Keyboard::default();
        hold(
            &mut keyboard,
            Keys {
                left: true,
                ..Keys::default()
            },
            1.0,
        );
        let right = hold(
            &mut keyboard,
            Keys {
                right: true,
                ..Keys::default()
            },
            0.4,
        );
        assert!(right.steering <= 0.0, "{right:?}");
    }
}
