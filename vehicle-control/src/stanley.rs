//! The Stanley tracker at the preview point w_td (paper §IV, eq. 11–15).
//!
//! The predicted trajectory starts at the anchor s(t − t_d); its first t_d
//! is history the car has already lived through, so the tracker cuts it and
//! takes the split point w_td (the trajectory at time t_d) as the preview
//! point. The current state s(t) is given in the same anchor frame.
//!
//! Reference point: the front axle, as in the paper ("the direction of the
//! front wheel is aligned with the tangential direction of its preview
//! point"). Trajectories are of the vehicle frame's origin (the rear axle),
//! so the tracker follows the path the front axle takes when the car drives
//! the trajectory: the front point of w_td is w_td + L·(cos θ, sin θ), and
//! that path's tangent there is θ_p = θ(t_d) + atan(L·κ), κ the trajectory's
//! curvature at t_d (which gives the steady-state steering of a curve).
//!
//! Signs: the vehicle frame is x forward, y left; e > 0 when the path lies
//! to the left of the car's front axle, θ_e = θ_p − θ_v > 0 when the path
//! heads further left than the car; positive δ steers left (the simulated
//! car's yaw rate is then positive).
//!
//! The law is Stanley's as Hoffmann, Tomlin, Montemerlo & Thrun wrote it
//! ("Autonomous automobile trajectory tracking for off-road driving", ACC
//! 2007) rather than eq. 15's arcsin, whose slope is infinite as k·e/v → 1
//! so that one large error drives the wheels to the stop:
//!
//! δ = θ_e + arctan(k·e / (k_soft + v)) + k_yaw·(r_traj − r) ,
//!
//! k_soft a softening speed (the law stays finite at a standstill), r_traj
//! = v·κ the path's yaw rate at the preview point and r the car's, the
//! yaw-rate damping that replaces the tyres' (which fades with speed).
//! The angle asked for then passes a first-order low-pass (the "steering
//! damping" of the same paper, as Autoware filters its output) and is
//! clamped to the car's steering range. Small errors decay as in eq. 19,
//! e ∝ e^{−k·v/(v + k_soft)·t}.

use std::time::Duration;

use nalgebra::{Point2, Vector2};
use protocol::{Trajectory, TrajectoryPoint};

use crate::PlanarState;
use crate::history::CommandInput;
use crate::vehicle::{Controls, VehicleParams};
use road::wrap_angle;

/// How throttle and brake are decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Longitudinal {
    /// The operator's (delayed) throttle and brake, as in the paper.
    PassThrough,
    /// A P controller on the trajectory's speed at w_td: throttle
    /// `gain·(v_ref − v)` when positive, brake `−gain·(v_ref − v)` otherwise
    /// (per m/s, clamped to 0 ..= 1; it leaves a small steady-state error
    /// against drag).
    FollowSpeed {
        /// Pedal per m/s of speed error.
        gain: f64,
    },
}

/// The tracker's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StanleyConfig {
    /// k of eq. 14, 1/s: the lateral error decays about as e^{−k t} (eq. 19).
    pub gain: f64,
    /// k_soft, m/s: the cross-track term is arctan(k·e / (k_soft + v)).
    pub softening: f64,
    /// k_yaw, s: road-wheel angle per rad/s of the path's yaw rate over the
    /// car's.
    pub yaw_damping: f64,
    /// Time constant of the low-pass on the angle asked for, s (0: none).
    pub steer_filter: f64,
    /// Largest road-wheel angle, rad (normalised steering 1).
    pub max_steer: f64,
    /// Distance from the rear axle to the front axle, m.
    pub wheelbase: f64,
    /// Throttle and brake.
    pub longitudinal: Longitudinal,
}

impl StanleyConfig {
    /// Defaults for `params`' car: k = 0.25 1/s, k_soft = 1 m/s, k_yaw =
    /// 1.2 s, no low-pass (chosen by `ptgc-lab tune-tracker` on generated
    /// loops with operators drawn from the cohort's ranges, never on the
    /// test road or with the cohort: `lab/results/tracker/`), operator's
    /// pedals passed through.
    pub fn for_vehicle(params: &VehicleParams) -> Self {
        Self {
            gain: 0.25,
            softening: 1.0,
            yaw_damping: 1.2,
            steer_filter: 0.0,
            max_steer: params.max_steer,
            wheelbase: params.wheelbase,
            longitudinal: Longitudinal::PassThrough,
        }
    }
}

/// Why the tracker cannot be built or cannot track.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StanleyError {
    /// A parameter is out of range.
    #[error(
        "bad tracker parameters: needs gain > 0, softening > 0, yaw_damping >= 0, steer_filter >= 0, 0 < max_steer < π/2, wheelbase > 0, finite pedal gain"
    )]
    Config,
    /// The trajectory has no points.
    #[error("the trajectory is empty")]
    EmptyTrajectory,
    /// The trajectory's points are not finite or not in increasing time.
    #[error("the trajectory's points are not finite and increasing in time")]
    BadTrajectory,
    /// The loop delay is beyond the trajectory's horizon: nothing to follow.
    #[error("loop delay {delay:?} is beyond the trajectory's horizon of {horizon_s} s")]
    BeyondHorizon {
        /// The loop delay.
        delay: Duration,
        /// The trajectory's last time, s.
        horizon_s: f64,
    },
}

/// What the tracker decided, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracking {
    /// For the car.
    pub controls: Controls,
    /// Road-wheel angle asked for, rad (before normalisation).
    pub steer: f64,
    /// The preview point w_td (rear axle), anchor frame.
    pub preview: Point2<f64>,
    /// e, m: the front-axle path's offset from the car's front axle,
    /// positive to the left.
    pub lateral_error: f64,
    /// θ_e = θ_p − θ_v, rad.
    pub heading_error: f64,
    /// The part of `steer` that answers the heading error, rad (before the
    /// steering range's clamp).
    pub heading_term: f64,
    /// The part of `steer` that answers the lateral error, rad (before the
    /// steering range's clamp).
    pub crosstrack_term: f64,
}

/// The Stanley tracker, with its steering filter's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Stanley {
    config: StanleyConfig,
    /// The filtered road-wheel angle last asked for, rad.
    filtered: Option<f64>,
}

impl Stanley {
    /// A tracker with `config`, checked.
    pub fn new(config: StanleyConfig) -> Result<Self, StanleyError> {
        let pedal_ok = match config.longitudinal {
            Longitudinal::PassThrough => true,
            Longitudinal::FollowSpeed { gain } => gain.is_finite() && gain >= 0.0,
        };
        let nonnegative = |v: f64| v.is_finite() && v >= 0.0;
        let ok = config.gain > 0.0
            && config.gain.is_finite()
            && config.softening > 0.0
            && config.softening.is_finite()
            && nonnegative(config.yaw_damping)
            && nonnegative(config.steer_filter)
            && config.max_steer > 0.0
            && config.max_steer < std::f64::consts::FRAC_PI_2
            && config.wheelbase > 0.0
            && config.wheelbase.is_finite()
            && pedal_ok;
        if ok {
            Ok(Self {
                config,
                filtered: None,
            })
        } else {
            Err(StanleyError::Config)
        }
    }

    /// The configuration.
    pub fn config(&self) -> &StanleyConfig {
        &self.config
    }

    /// Forgets the steering filter's state (a new plan after none).
    pub fn reset(&mut self) {
        self.filtered = None;
    }

    /// Controls that follow `trajectory` (anchored at s(t − t_d), anchor
    /// frame) from the preview point at `delay` = t_d, for the car in state
    /// `vehicle` (s(t), anchor frame) turning at `yaw_rate` (rad/s), `dt`
    /// seconds after the last call. `operator` gives the pedals for
    /// [`Longitudinal::PassThrough`] (its steering is not used).
    pub fn track(
        &mut self,
        trajectory: &Trajectory,
        delay: Duration,
        vehicle: &PlanarState,
        yaw_rate: f64,
        operator: &CommandInput,
        dt: f64,
    ) -> Result<Tracking, StanleyError> {
        let c = &self.config;
        let (preview, curvature) = sample(&trajectory.points, delay)?;
        let tangent = Vector2::new(preview.yaw.cos(), preview.yaw.sin());
        let path_front = Point2::new(preview.x, preview.y) + tangent * c.wheelbase;
        let theta_p = preview.yaw + (c.wheelbase * curvature).atan();
        let car_front = Point2::new(vehicle.x, vehicle.y)
            + Vector2::new(vehicle.yaw.cos(), vehicle.yaw.sin()) * c.wheelbase;
        let normal = Vector2::new(-theta_p.sin(), theta_p.cos());
        let lateral_error = (path_front - car_front).dot(&normal);
        let heading_error = wrap_angle(theta_p - vehicle.yaw);
        let speed = vehicle.speed.max(0.0);
        let crosstrack_term = (c.gain * lateral_error / (c.softening + speed)).atan();
        let yaw_rate = if yaw_rate.is_finite() { yaw_rate } else { 0.0 };
        let damping = c.yaw_damping * (preview.speed.max(0.0) * curvature - yaw_rate);
        let law = heading_error + crosstrack_term + damping;
        let filtered = match self.filtered {
            Some(last) if c.steer_filter > 0.0 => {
                last + (law - last) * (1.0 - (-dt.max(0.0) / c.steer_filter).exp())
            }
            _ => law,
        }
        .clamp(-c.max_steer, c.max_steer);
        self.filtered = Some(filtered);
        let steer = filtered;
        let (throttle, brake) = match c.longitudinal {
            Longitudinal::PassThrough => (operator.throttle, operator.brake),
            Longitudinal::FollowSpeed { gain } => {
                let u = gain * (preview.speed - vehicle.speed);
                (u.clamp(0.0, 1.0), (-u).clamp(0.0, 1.0))
            }
        };
        Ok(Tracking {
            controls: Controls {
                steering: steer / c.max_steer,
                throttle,
                brake,
                reverse: false,
            }
            .sanitized(),
            steer,
            preview: Point2::new(preview.x, preview.y),
            lateral_error,
            heading_error,
            heading_term: heading_error,
            crosstrack_term,
        })
    }
}

/// The trajectory at time `delay` (interpolated; yaw the short way round)
/// and its curvature there, from the segment that starts at or before it.
pub(crate) fn sample(
    points: &[TrajectoryPoint],
    delay: Duration,
) -> Result<(TrajectoryPoint, f64), StanleyError> {
    let first = points.first().ok_or(StanleyError::EmptyTrajectory)?;
    let finite = |p: &TrajectoryPoint| {
        p.t.is_finite() && p.x.is_finite() && p.y.is_finite() && p.yaw.is_finite()
    };
    if !points.iter().all(finite) || points.windows(2).any(|w| w[1].t <= w[0].t) {
        return Err(StanleyError::BadTrajectory);
    }
    let t = first.t + delay.as_secs_f64();
    let last = points[points.len() - 1];
    if t > last.t + 1e-9 {
        return Err(StanleyError::BeyondHorizon {
            delay,
            horizon_s: last.t - first.t,
        });
    }
    if points.len() == 1 {
        return Ok((*first, 0.0));
    }
    // The segment [i, i + 1] holding t; the last one for t at the end.
    let i = points
        .partition_point(|p| p.t <= t)
        .saturating_sub(1)
        .min(points.len() - 2);
    let (a, b) = (points[i], points[i + 1]);
    let f = ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0);
    let turn = wrap_angle(b.yaw - a.yaw);
    let point = TrajectoryPoint {
        t,
        x: a.x + (b.x - a.x) * f,
        y: a.y + (b.y - a.y) * f,
        yaw: wrap_angle(a.yaw + turn * f),
        speed: a.speed + (b.speed - a.speed) * f,
    };
    let length = (b.x - a.x).hypot(b.y - a.y);
    let curvature = if length > 1e-6 { turn / length } else { 0.0 };
    Ok((point, curvature))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::predictor::ctra;

    fn straight(speed: f64) -> Trajectory {
        Trajectory {
            probability: 1.0,
            points: (0..=20)
                .map(|k| {
                    let t = 0.1 * f64::from(k);
                    TrajectoryPoint {
                        t,
                        x: speed * t,
                        y: 0.0,
                        yaw: 0.0,
                        speed,
                    }
                })
                .collect(),
        }
    }

    fn tracker() -> Stanley {
        Stanley::new(StanleyConfig::for_vehicle(&VehicleParams::default())).unwrap()
    }

    const PEDALS: CommandInput = CommandInput {
        steering: -0.7,
        throttle: 0.3,
        brake: 0.1,
        reverse: false,
    };

    #[test]
    fn the_preview_point_is_the_trajectory_at_the_delay() {
        let out = tracker()
            .track(
                &straight(8.0),
                Duration::from_millis(450),
                &PlanarState {
                    x: 3.6,
                    y: 0.0,
                    yaw: 0.0,
                    speed: 8.0,
                },
                0.0,
                &PEDALS,
                0.005,
            )
            .unwrap();
        assert!((out.preview.x - 3.6).abs() < 1e-12 && out.preview.y == 0.0);
        assert!(out.steer.abs() < 1e-12 && out.lateral_error.abs() < 1e-12);
        // Pass-through pedals; the operator's steering is not used.
        assert_eq!((out.controls.throttle, out.controls.brake), (0.3, 0.1));
    }

    /// The shipped tracker on an 8 m/s straight from 250 ms, for `car`
    /// turning at no rate.
    fn on_straight(car: &PlanarState) -> Tracking {
        tracker()
            .track(
                &straight(8.0),
                Duration::from_millis(250),
                car,
                0.0,
                &PEDALS,
                0.005,
            )
            .unwrap()
    }

    #[test]
    fn a_path_to_the_left_steers_left_by_hoffmanns_law() {
        let k = tracker().config().gain;
        let car = PlanarState {
            x: 2.0,
            y: -0.5,
            yaw: 0.0,
            speed: 8.0,
        };
        let out = on_straight(&car);
        assert!((out.lateral_error - 0.5).abs() < 1e-12);
        assert!((out.steer - (k * 0.5 / 9.0).atan()).abs() < 1e-12);
        assert!(out.controls.steering > 0.0);
        // Heading: car pointing 0.1 rad right of the path, on it.
        let car = PlanarState {
            x: 2.0,
            y: 0.0,
            yaw: -0.1,
            speed: 8.0,
        };
        let out = on_straight(&car);
        assert!((out.heading_error - 0.1).abs() < 1e-12);
        // Its front axle is right of the path too.
        let e = 2.9 * 0.1f64.sin();
        assert!((out.lateral_error - e).abs() < 1e-12);
        assert!((out.steer - (0.1 + (k * e / 9.0).atan())).abs() < 1e-12);
    }

    #[test]
    fn on_a_circle_it_steers_the_kinematic_angle() {
        let start = PlanarState {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            speed: 8.0,
        };
        let radius = 17.0;
        let points = (0..=20)
            .map(|k| {
                let t = 0.1 * f64::from(k);
                let s = ctra(&start, 8.0 / radius, 0.0, t);
                TrajectoryPoint {
                    t,
                    x: s.x,
                    y: s.y,
                    yaw: s.yaw,
                    speed: 8.0,
                }
            })
            .collect();
        let trajectory = Trajectory {
            probability: 1.0,
            points,
        };
        let delay = Duration::from_millis(500);
        let car = ctra(&start, 8.0 / radius, 0.0, 0.5);
        // The car turns as the circle does: nothing for the yaw-rate damping.
        let out = tracker()
            .track(&trajectory, delay, &car, 8.0 / radius, &PEDALS, 0.005)
            .unwrap();
        // The chord curvature of a 0.8 m segment of R = 17 m is 1/R to 1e-4.
        let kinematic = (2.9 / radius).atan();
        assert!(
            (out.steer - kinematic).abs() < 1e-4,
            "{} vs {kinematic}",
            out.steer
        );
        assert!(out.lateral_error.abs() < 1e-3, "{}", out.lateral_error);
    }

    #[test]
    fn yaw_rate_beyond_the_paths_is_damped() {
        let config = StanleyConfig {
            yaw_damping: 0.2,
            ..StanleyConfig::for_vehicle(&VehicleParams::default())
        };
        let on_path = PlanarState {
            x: 2.0,
            y: 0.0,
            yaw: 0.0,
            speed: 8.0,
        };
        // On a straight path, turning left at 0.1 rad/s: steer right by k_yaw·r.
        let out = Stanley::new(config)
            .unwrap()
            .track(
                &straight(8.0),
                Duration::from_millis(250),
                &on_path,
                0.1,
                &PEDALS,
                0.005,
            )
            .unwrap();
        assert!((out.steer + 0.2 * 0.1).abs() < 1e-12, "{}", out.steer);
    }

    #[test]
    fn the_low_pass_follows_a_step_with_its_time_constant_and_resets() {
        let config = StanleyConfig {
            steer_filter: 0.1,
            ..StanleyConfig::for_vehicle(&VehicleParams::default())
        };
        let mut stanley = Stanley::new(config).unwrap();
        let heading = |yaw| PlanarState {
            x: 2.0,
            y: 0.0,
            yaw,
            speed: 8.0,
        };
        let delay = Duration::from_millis(250);
        let track = |stanley: &mut Stanley, yaw, dt| {
            stanley
                .track(&straight(8.0), delay, &heading(yaw), 0.0, &PEDALS, dt)
                .unwrap()
                .steer
        };
        // The first call has nothing to filter: on the path, 0.
        assert_eq!(track(&mut stanley, 0.0, 0.005), 0.0);
        // Then the car points 0.1 rad right: the law asks for about 0.1 rad
        // more (θ_e plus the cross-track term of the front axle's offset).
        let law = Stanley::new(StanleyConfig::for_vehicle(&VehicleParams::default()))
            .unwrap()
            .track(&straight(8.0), delay, &heading(-0.1), 0.0, &PEDALS, 0.005)
            .unwrap()
            .steer;
        let after_tau = track(&mut stanley, -0.1, 0.1);
        assert!(
            (after_tau - law * (1.0 - (-1.0f64).exp())).abs() < 1e-12,
            "{after_tau} of {law}"
        );
        stanley.reset();
        assert!((track(&mut stanley, -0.1, 0.005) - law).abs() < 1e-12);
    }

    #[test]
    fn huge_errors_and_standstill_saturate_without_nan() {
        let max = VehicleParams::default().max_steer;
        let far_right = PlanarState {
            x: 0.0,
            y: -50.0,
            yaw: 0.0,
            speed: 0.0,
        };
        let out = tracker()
            .track(
                &straight(0.0),
                Duration::ZERO,
                &far_right,
                0.0,
                &PEDALS,
                0.005,
            )
            .unwrap();
        assert_eq!(out.steer, max);
        assert_eq!(out.controls.steering, 1.0);
        let far_left = PlanarState {
            y: 50.0,
            ..far_right
        };
        let out = tracker()
            .track(
                &straight(0.0),
                Duration::ZERO,
                &far_left,
                0.0,
                &PEDALS,
                0.005,
            )
            .unwrap();
        assert_eq!(out.controls.steering, -1.0);
    }

    #[test]
    fn it_follows_the_predicted_speed_when_asked() {
        let config = StanleyConfig {
            longitudinal: Longitudinal::FollowSpeed { gain: 0.5 },
            ..StanleyConfig::for_vehicle(&VehicleParams::default())
        };
        let mut stanley = Stanley::new(config).unwrap();
        let slow = PlanarState {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            speed: 7.0,
        };
        let out = stanley
            .track(&straight(8.0), Duration::ZERO, &slow, 0.0, &PEDALS, 0.005)
            .unwrap();
        assert_eq!((out.controls.throttle, out.controls.brake), (0.5, 0.0));
        let fast = PlanarState { speed: 9.0, ..slow };
        let out = stanley
            .track(&straight(8.0), Duration::ZERO, &fast, 0.0, &PEDALS, 0.005)
            .unwrap();
        assert_eq!((out.controls.throttle, out.controls.brake), (0.0, 0.5));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let car = PlanarState {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            speed: 5.0,
        };
        let empty = Trajectory {
            probability: 1.0,
            points: vec![],
        };
        assert_eq!(
            tracker().track(&empty, Duration::ZERO, &car, 0.0, &PEDALS, 0.005),
            Err(StanleyError::EmptyTrajectory)
        );
        assert!(matches!(
            tracker().track(
                &straight(5.0),
                Duration::from_millis(2100),
                &car,
                0.0,
                &PEDALS,
                0.005
            ),
            Err(StanleyError::BeyondHorizon { .. })
        ));
        let mut backwards = straight(5.0);
        backwards.points.swap(3, 4);
        assert_eq!(
            tracker().track(&backwards, Duration::ZERO, &car, 0.0, &PEDALS, 0.005),
            Err(StanleyError::BadTrajectory)
        );
        let config = StanleyConfig {
            gain: 0.0,
            ..StanleyConfig::for_vehicle(&VehicleParams::default())
        };
        assert_eq!(Stanley::new(config), Err(StanleyError::Config));
    }
}
