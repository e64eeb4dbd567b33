//! What the simulated operator does when the car's emergency brake holds it
//! at rest: it backs up and drives on.
//!
//! The operator steers by the lane and does not model the objects beside
//! it, so a car that ran wide can be stopped by its emergency brake short
//! of a pole, and from there no steering forwards clears it: the car
//! cannot turn in place. A driver who sees that on the screen (the HUD
//! says "AEB: object 0.6 m ahead on the path") shifts into reverse, backs
//! up straight — turned wheels would swing the nose or the side into what
//! stopped the car — and drives on; teleoperation stacks carry the gear in the
//! command for that (TUM's `tod_msgs` `eGearPosition`, whose shared
//! control checks the objects behind the car in reverse; Autoware's
//! `gear_cmd`).
//!
//! The manoeuvre, with the figures it takes:
//! - it starts only where the car is stuck: seen at rest with the brake
//!   holding, then the brake pressed again (the HUD's count of emergency
//!   brakes goes up) with the car still within 1 m of where it stopped —
//!   the brake let go, the car set off and the next scan stopped it again.
//!   A brake that lets the car drive on once it has held is driven through;
//! - it starts a perception–reaction time after that second press is on
//!   the screen, 1.5 s (Green 2000, "How long does it take to stop?",
//!   Transportation Human Factors 2(3): about 1.5 s for an unexpected
//!   event);
//! - the car backs up at walking pace, 1 m/s, for one turning radius at
//!   full lock (L / tan δ_max, 4.9 m for the default car): room to turn
//!   away from the object when it drives on;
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

/// How long after the second press is seen the operator backs up, s (a
/// perception–reaction time; Green 2000).
const DECIDE_S: f64 = 1.5;
/// A car within this of where it stopped has not got away, m.
const STUCK_WITHIN_M: f64 = 1.0;
/// Backing speed, m/s (walking pace).
const BACK_SPEED: f64 = 1.0;
/// The longest back-up, s.
const BACK_FOR_MAX_S: f64 = 15.0;
/// The car shown slower than this is at rest, m/s.
const AT_REST: f64 = 0.1;

/// Where the car was seen stopped by its emergency brake.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Stop {
    at: Point2<f64>,
    /// The count of emergency brakes then.
    brakes: u64,
    /// When the brake was seen pressed again there.
    pressed_again: Option<f64>,
}

/// Where the operator is in the manoeuvre.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Driving on, with where the car last stood braked.
    Driving { stop: Option<Stop> },
    /// Backing up from `from`, since `since`; `rolled_back`: the car has
    /// been seen rolling backwards since (so a brake now is for something
    /// behind, not the stop's own).
    Backing {
        from: Point2<f64>,
        since: f64,
        rolled_back: bool,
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
            phase: Phase::Driving { stop: None },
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
        self.phase = self.next_phase(now, view);
        match self.phase {
            Phase::Driving { .. } => driving,
            Phase::Backing { .. } => {
                let error = BACK_SPEED + view.speed.min(0.0);
                DriverInput {
                    // Straight back: turned wheels swing the nose or the
                    // side into what stopped the car.
                    steering: 0.0,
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

    fn next_phase(&mut self, now: f64, view: &View) -> Phase {
        let at_rest = view.speed.abs() < AT_REST;
        match self.phase {
            Phase::Driving { stop } => {
                let stop = match stop {
                    Some(stop) if (view.position - stop.at).norm() > STUCK_WITHIN_M => None,
                    Some(mut stop) => {
                        if stop.pressed_again.is_none() && view.brakes > stop.brakes {
                            stop.pressed_again = Some(now);
                        }
                        Some(stop)
                    }
                    None => (view.braking && at_rest).then_some(Stop {
                        at: view.position,
                        brakes: view.brakes,
                        pressed_again: None,
                    }),
                };
                match stop.and_then(|s| s.pressed_again) {
                    Some(seen) if now - seen >= DECIDE_S => {
                        self.backups += 1;
                        Phase::Backing {
                            from: view.position,
                            since: now,
                            rolled_back: false,
                        }
                    }
                    _ => Phase::Driving { stop },
                }
            }
            Phase::Backing {
                from,
                since,
                rolled_back,
            } => {
                let backed = (view.position - from).norm();
                if view.speed > AT_REST && !view.braking {
                    // Rolling forwards on its own: the brake let go and the
                    // way ahead was clear (the screen is late).
                    Phase::Driving { stop: None }
                } else if backed >= self.distance
                    || (rolled_back && view.braking)
                    || now - since >= BACK_FOR_MAX_S
                {
                    Phase::Stopping
                } else {
                    Phase::Backing {
                        from,
                        since,
                        rolled_back: rolled_back || view.speed < -AT_REST,
                    }
                }
            }
            Phase::Stopping if at_rest => Phase::Driving { stop: None },
            Phase::Stopping => Phase::Stopping,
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

    fn view(x: f64, speed: f64, braking: bool, brakes: u64) -> View {
        View {
            position: Point2::new(x, 0.0),
            yaw: 0.0,
            speed,
            braking,
            brakes,
        }
    }

    const FORWARD: DriverInput = DriverInput {
        steering: 0.8,
        throttle: 0.5,
        brake: 0.0,
        reverse: false,
    };

    /// An operator whose car was stopped at x = 0 and pressed again there,
    /// seen at `pressed_again`.
    fn stuck(pressed_again: f64) -> Recovery {
        let mut recovery = Recovery::new(&CAR);
        assert_eq!(
            recovery.step(0.0, Some(&view(0.0, 3.0, true, 1)), FORWARD),
            FORWARD
        );
        assert_eq!(
            recovery.step(0.5, Some(&view(0.0, 0.0, true, 1)), FORWARD),
            FORWARD
        );
        assert_eq!(
            recovery.step(3.5, Some(&view(0.05, 0.2, false, 1)), FORWARD),
            FORWARD
        );
        let again = view(0.1, 0.0, true, 2);
        assert_eq!(recovery.step(pressed_again, Some(&again), FORWARD), FORWARD);
        recovery
    }

    #[test]
    fn stuck_it_backs_up_straight_a_turning_radius_then_drives_on() {
        let mut recovery = stuck(3.6);
        let radius = 2.9 / 0.6_f64.tan();
        assert!((recovery.distance - radius).abs() < 1e-12);
        // A reaction time after the second press.
        assert_eq!(
            recovery.step(5.0, Some(&view(0.1, 0.0, true, 2)), FORWARD),
            FORWARD
        );
        let back = recovery.step(5.2, Some(&view(0.1, 0.0, true, 2)), FORWARD);
        assert!(
            back.reverse && back.throttle > 0.0 && back.brake == 0.0,
            "{back:?}"
        );
        assert_eq!(back.steering, 0.0, "straight back");
        assert_eq!(recovery.backups(), 1);
        // Backing at walking pace: no more throttle than it needs.
        let cruising = recovery.step(6.0, Some(&view(-1.0, -1.0, false, 2)), FORWARD);
        assert!(cruising.reverse && cruising.throttle < back.throttle);
        // A turning radius behind: brake, shift into drive, and on.
        let stop = recovery.step(
            11.0,
            Some(&view(0.1 - radius - 0.1, -1.0, false, 2)),
            FORWARD,
        );
        assert!(
            !stop.reverse && stop.brake == 1.0 && stop.throttle == 0.0,
            "{stop:?}"
        );
        assert!(!recovery.driving());
        let on = recovery.step(12.0, Some(&view(-radius - 0.3, 0.0, false, 2)), FORWARD);
        assert_eq!(on, FORWARD);
        assert!(recovery.driving());
    }

    #[test]
    fn a_brake_that_lets_the_car_drive_on_is_driven_through() {
        let mut recovery = Recovery::new(&CAR);
        recovery.step(0.0, Some(&view(0.0, 0.0, true, 1)), FORWARD);
        recovery.step(3.0, Some(&view(0.0, 0.0, true, 1)), FORWARD);
        recovery.step(4.0, Some(&view(2.0, 3.0, false, 1)), FORWARD);
        // Pressed again further on, while moving: a new stop, not stuck.
        recovery.step(6.0, Some(&view(10.0, 0.0, true, 2)), FORWARD);
        assert_eq!(
            recovery.step(9.0, Some(&view(10.0, 0.0, true, 2)), FORWARD),
            FORWARD
        );
        assert_eq!(recovery.backups(), 0);
    }

    #[test]
    fn something_behind_ends_the_back_up() {
        let mut recovery = stuck(3.6);
        // Still the brake of the stop forwards, pressed again there, then
        // rolling back, then held again behind.
        assert!(
            recovery
                .step(5.2, Some(&view(0.1, 0.0, true, 2)), FORWARD)
                .reverse
        );
        assert!(
            recovery
                .step(6.0, Some(&view(0.1, 0.0, false, 2)), FORWARD)
                .reverse
        );
        assert!(
            recovery
                .step(7.0, Some(&view(0.1, 0.0, true, 3)), FORWARD)
                .reverse
        );
        assert!(
            recovery
                .step(8.0, Some(&view(-0.5, -0.8, false, 3)), FORWARD)
                .reverse
        );
        let stop = recovery.step(8.5, Some(&view(-0.6, 0.0, true, 4)), FORWARD);
        assert_eq!(stop.brake, 1.0);
        assert!(!stop.reverse);
    }

    #[test]
    fn a_car_seen_rolling_forwards_calls_the_back_up_off() {
        let mut recovery = stuck(3.6);
        assert!(
            recovery
                .step(5.2, Some(&view(0.1, 0.0, true, 2)), FORWARD)
                .reverse
        );
        assert_eq!(
            recovery.step(5.5, Some(&view(0.5, 1.5, false, 2)), FORWARD),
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
