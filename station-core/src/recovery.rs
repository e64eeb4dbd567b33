//! What the simulated operator does when the car's emergency brake holds it
//! at rest: it backs up and drives on.
//!
//! The operator steers by the lane and does not model the objects beside
//! it, so a car that ran wide can be stopped by its emergency brake short
//! of a pole, and from there no steering forwards clears it: the car
//! cannot turn in place. A driver who sees that on the screen (the HUD
//! says "AEB: object 0.6 m ahead on the path") shifts into reverse, backs
//! up with the wheels turned the other way, so the nose swings towards
//! the lane, and drives on; teleoperation stacks carry the gear in the
//! command for that (TUM's `tod_msgs` `eGearPosition`, whose shared
//! control checks the objects behind the car in reverse; Autoware's
//! `gear_cmd`).
//!
//! The manoeuvre, with the figures it takes:
//! - it starts once the car has been seen held at rest for a
//!   perception–reaction time, 1.5 s (Green 2000, "How long does it take to
//!   stop?", Transportation Human Factors 2(3): about 1.5 s for an
//!   unexpected event);
//! - the car backs up at walking pace, 1 m/s, for one turning radius at
//!   full lock (L / tan δ_max, 4.9 m for the default car), enough for the
//!   nose to swing clear;
//! - it ends sooner where the brake holds the car again (something
//!   behind) or after 15 s; then the operator brakes to rest, shifts into
//!   drive and drives on;
//! - it is called off where the screen shows the car rolling forwards
//!   with the brake released: the way ahead was clear after all (the
//!   screen is a loop delay late).
//!
//! Sans-IO like the operator: `now` and what the screen shows come in.

use nalgebra::Point2;

use crate::operator::{DriverInput, KnownCar, View};

/// How long the car must be seen held at rest before the operator backs
/// up, s (a perception–reaction time; Green 2000).
const DECIDE_S: f64 = 1.5;
/// Backing speed, m/s (walking pace).
const BACK_SPEED: f64 = 1.0;
/// The longest back-up, s.
const BACK_FOR_MAX_S: f64 = 15.0;
/// The car shown slower than this is at rest, m/s.
const AT_REST: f64 = 0.1;

/// Where the operator is in the manoeuvre.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Driving on: since when the car has been seen held at rest, if it is.
    Driving { held_since: Option<f64> },
    /// Backing up from `from`, since `since`; `released`: the brake of the
    /// stop has been seen released since.
    Backing {
        from: Point2<f64>,
        since: f64,
        released: bool,
    },
    /// Braking to rest before shifting into drive.
    Stopping,
}

/// The back-up manoeuvre of one operator.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovery {
    phase: Phase,
    distance: f64,
    backups: u64,
}

impl Recovery {
    /// An operator driving, in `car` (whose turning radius sets how far it
    /// backs up).
    pub fn new(car: &KnownCar) -> Self {
        Self {
            phase: Phase::Driving { held_since: None },
            distance: car.wheelbase / car.max_steer.tan().max(1e-3),
            backups: 0,
        }
    }

    /// Whether the operator is driving on (not backing up or stopping to
    /// shift).
    pub fn driving(&self) -> bool {
        matches!(self.phase, Phase::Driving { .. })
    }

    /// How many times it backed up.
    pub fn backups(&self) -> u64 {
        self.backups
    }

    /// The hands' and feet's `driving` input at `now` with `view` on the
    /// screen, or what the manoeuvre makes of it.
    pub fn step(&mut self, now: f64, view: Option<&View>, driving: DriverInput) -> DriverInput {
        let Some(view) = view else {
            return driving;
        };
        let at_rest = view.speed.abs() < AT_REST;
        match self.phase {
            Phase::Driving { held_since } => {
                let held_since = (view.braking && at_rest).then(|| held_since.unwrap_or(now));
                self.phase = match held_since {
                    Some(since) if now - since >= DECIDE_S => {
                        self.backups += 1;
                        Phase::Backing {
                            from: view.position,
                            since: now,
                            released: false,
                        }
                    }
                    _ => Phase::Driving { held_since },
                };
            }
            Phase::Backing {
                from,
                since,
                released,
            } => {
                let backed = (view.position - from).norm();
                let held_again = released && view.braking;
                self.phase = if view.speed > AT_REST && !view.braking {
                    // Rolling forwards on its own: the brake let go and the
                    // way ahead was clear (the screen is late).
                    Phase::Driving { held_since: None }
                } else if backed >= self.distance || held_again || now - since >= BACK_FOR_MAX_S {
                    Phase::Stopping
                } else {
                    Phase::Backing {
                        from,
                        since,
                        released: released || !view.braking,
                    }
                };
            }
            Phase::Stopping => {
                if at_rest && !view.braking {
                    self.phase = Phase::Driving { held_since: None };
                }
            }
        }
        match self.phase {
            Phase::Driving { .. } => driving,
            Phase::Backing { .. } => {
                let error = BACK_SPEED + view.speed.min(0.0);
                DriverInput {
                    // Wheels the other way: backing, the nose swings to
                    // where the operator wanted to steer.
                    steering: -driving.steering,
                    throttle: (0.3 * error + 0.1).clamp(0.0, 0.4),
                    brake: 0.0,
                    reverse: true,
                }
            }
            Phase::Stopping => DriverInput {
                steering: driving.steering,
                throttle: 0.0,
                brake: 1.0,
                reverse: false,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAR: KnownCar = KnownCar {
        max_steer: 0.6,
        wheelbase: 2.9,
    };

    fn view(x: f64, speed: f64, braking: bool) -> View {
        View {
            position: Point2::new(x, 0.0),
            yaw: 0.0,
            speed,
            braking,
        }
    }

    const FORWARD: DriverInput = DriverInput {
        steering: 0.8,
        throttle: 0.5,
        brake: 0.0,
        reverse: false,
    };

    #[test]
    fn held_at_rest_it_backs_up_a_turning_radius_with_the_wheels_the_other_way_then_drives_on() {
        let mut recovery = Recovery::new(&CAR);
        let radius = 2.9 / 0.6_f64.tan();
        assert!((recovery.distance - radius).abs() < 1e-12);
        // Braking while still rolling, then at rest: it waits 1.5 s.
        assert_eq!(
            recovery.step(0.0, Some(&view(0.0, 3.0, true)), FORWARD),
            FORWARD
        );
        assert_eq!(
            recovery.step(0.5, Some(&view(0.0, 0.0, true)), FORWARD),
            FORWARD
        );
        assert_eq!(
            recovery.step(1.9, Some(&view(0.0, 0.0, true)), FORWARD),
            FORWARD
        );
        let back = recovery.step(2.0, Some(&view(0.0, 0.0, true)), FORWARD);
        assert!(
            back.reverse && back.throttle > 0.0 && back.brake == 0.0,
            "{back:?}"
        );
        assert_eq!(back.steering, -FORWARD.steering);
        assert_eq!(recovery.backups(), 1);
        // Backing at walking pace: no more throttle than it needs.
        let cruising = recovery.step(3.0, Some(&view(-1.0, -1.0, false)), FORWARD);
        assert!(cruising.reverse && cruising.throttle < back.throttle);
        // A turning radius behind: brake, shift into drive, and on.
        let stop = recovery.step(8.0, Some(&view(-radius - 0.1, -1.0, false)), FORWARD);
        assert!(
            !stop.reverse && stop.brake == 1.0 && stop.throttle == 0.0,
            "{stop:?}"
        );
        assert!(!recovery.driving());
        let on = recovery.step(9.0, Some(&view(-radius - 0.3, 0.0, false)), FORWARD);
        assert_eq!(on, FORWARD);
        assert!(recovery.driving());
    }

    #[test]
    fn a_brake_that_releases_before_the_decision_is_driven_through() {
        let mut recovery = Recovery::new(&CAR);
        recovery.step(0.0, Some(&view(0.0, 0.0, true)), FORWARD);
        recovery.step(1.0, Some(&view(0.0, 0.0, false)), FORWARD);
        assert_eq!(
            recovery.step(2.0, Some(&view(0.0, 0.0, true)), FORWARD),
            FORWARD
        );
        assert_eq!(recovery.backups(), 0);
    }

    #[test]
    fn something_behind_ends_the_back_up() {
        let mut recovery = Recovery::new(&CAR);
        recovery.step(0.0, Some(&view(0.0, 0.0, true)), FORWARD);
        recovery.step(1.5, Some(&view(0.0, 0.0, true)), FORWARD);
        // Still the brake of the stop forwards, then released, then held
        // again behind.
        assert!(
            recovery
                .step(2.0, Some(&view(0.0, 0.0, true)), FORWARD)
                .reverse
        );
        assert!(
            recovery
                .step(4.0, Some(&view(0.0, 0.0, true)), FORWARD)
                .reverse
        );
        assert!(
            recovery
                .step(5.0, Some(&view(-0.5, -0.8, false)), FORWARD)
                .reverse
        );
        let stop = recovery.step(5.5, Some(&view(-0.6, 0.0, true)), FORWARD);
        assert_eq!(stop.brake, 1.0);
        assert!(!stop.reverse);
    }

    #[test]
    fn a_car_seen_rolling_forwards_calls_the_back_up_off() {
        let mut recovery = Recovery::new(&CAR);
        recovery.step(0.0, Some(&view(0.0, 0.0, true)), FORWARD);
        assert!(
            recovery
                .step(1.5, Some(&view(0.0, 0.0, true)), FORWARD)
                .reverse
        );
        assert_eq!(
            recovery.step(2.0, Some(&view(0.5, 1.5, false)), FORWARD),
            FORWARD
        );
        assert!(recovery.driving());
    }

    #[test]
    fn nothing_on_the_screen_is_the_hands_own_input() {
        let mut recovery = Recovery::new(&CAR);
        assert_eq!(recovery.step(0.0, None, FORWARD), FORWARD);
    }
}
