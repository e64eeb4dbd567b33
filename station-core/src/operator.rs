//! The simulated operator: a human-like driver that sees only what the
//! station shows — the newest (delayed) vehicle state, rendered against the
//! road as the camera frame shows it — and answers with steering, throttle
//! and brake.
//!
//! # Steering: the two-point visual model
//!
//! After Salvucci & Gray (2004), "A two-point visual control model of
//! steering": the driver looks at a *near point* (the lane's centre a fixed
//! distance ahead; it keeps the car centred) and a *far point* (the lane's
//! centre a time headway ahead; it anticipates the road's curvature) and
//! changes the steering by
//!
//! Δδ = k_far·Δθ_far + k_near·Δθ_near + k_I·θ_near·Δt
//!
//! where θ are the visual angles of the two points from the car's heading,
//! seen from the driver's eye. On top of the model:
//!
//! - **reaction time** τ_r: the angles acted on at t are those seen at t − τ_r
//!   (interpolated between the views shown);
//! - **neuromuscular lag**: the hands follow the intended steering through a
//!   first-order lag;
//! - **motor noise**: a Wiener increment of σ·√Δt on every steering change.
//!
//! # Speed
//!
//! The operator wants their cruising speed, limited in turns to the speed
//! that gives their preferred lateral acceleration on the tightest lane
//! curvature within the next 3 s. Like people under delay, they slow down
//! when control gets hard: a *difficulty* — the lane error they see,
//! smoothed, rising within about a second and fading over several — above
//! their tolerance divides the speed by 1 + caution·excess/tolerance.
//! Pedals follow the speed error they see (also τ_r late).
//!
//! # Delay
//!
//! The operator never reads the loop delay the station shows, nor which
//! framework drives. It learns how late the car answers from what it sees
//! (crossover model: people retune to the loop they experience; McRuer &
//! Jex 1967): two banks of internal models over candidate lags
//! ([`crate::lag`], after Miller & Elkind 1967), one for steering (the
//! heading seen against its own steering, through the bicycle at the speed
//! seen) and one for the pedals (the speed seen against its own throttle
//! and brake), give a perceived lag τ_s and τ_p. Under DC both come out
//! near the loop delay; under PTGC steering answers sooner, the pedals
//! (passed through) do not. A participant learns them in a training drive
//! before its scored runs ([`SimulatedOperator::keep_training`]). Each
//! adaptation below is keyed on the lag of the loop it belongs to — the
//! internal model, the steering gain and the far point on τ_s; the speed
//! and the pedal gain on τ_p —, each of which people under delay are
//! known to show:
//!
//! - **An internal model of the car** (a Smith predictor: Miall, Weir,
//!   Wolpert & Stein 1993, "Is the cerebellum a Smith predictor?"; Voss &
//!   Stepp 2016, "A negative group delay model for feedback-delayed manual
//!   tracking performance", where prediction time grows with the feedback
//!   delay). The operator steers for where the car *will be* when the
//!   command now sent acts, not where it is seen: from the pose on the
//!   screen it runs a kinematic bicycle over β·τ_s with the shown speed and
//!   its own steering of the last τ_s (the commands the shown state does
//!   not yet reflect). The forward model is imperfect: it takes the car's
//!   yaw response as 1 + ε of the true one, so its error grows about as
//!   ε·τ_s² — small at 200 ms, large at 1 s. Its estimate also wanders:
//!   the predicted heading carries a slowly varying error (an
//!   Ornstein–Uhlenbeck process, 0.3 s time constant) whose size grows with
//!   the horizon, σ_m·β·τ_s — the remnant of McRuer's operator, which grows
//!   with the delay it must bridge, and the "repetitive correction" the
//!   paper names as the cause of the steering effort under delay.
//! - **Gain regression** (McRuer & Krendel 1974, *Mathematical Models of
//!   Human Pilot Behavior*, AGARDograph 188: the crossover frequency falls
//!   about as 1/delay to keep the phase margin): the steering gains are
//!   divided by 1 + α·τ_s, the pedal gain by 1 + α·τ_p.
//! - **A longer preview** (Vozar & Tilbury, "Driver modeling for
//!   teleoperation with time delay": the ratio of lead to proportional gain
//!   rises with latency): the far point's headway grows to T_far + γ·τ_s.
//! - **Speed choice that keeps the car controllable** (Davis, Smyth &
//!   McDowell 2010, IEEE T-RO 26(3); Li, Tang, Zheng, Jayakumar & Ersal
//!   2022, Human Factors 64(3), who extend the two-point model with speed
//!   control for teleoperation): the wanted speed is divided by 1 + κ·τ_p.
//!
//! α, β, ε, σ_m, γ and κ are per participant; `ptgc-lab calibrate` fits the
//! cohort's to the paper's DC results (its Table VI), never to PTGC's.
//!
//! The operator drives the first road of a network in one lane; forks are
//! not chosen.

use std::collections::VecDeque;

use nalgebra::{Point2, Vector2};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use road::{Centerline, wrap_angle};

use crate::cohort::Participant;
use crate::lag::{LagBank, LagConfig, MAX_INPUTS};
use crate::recovery::Recovery;

/// The driver's eye ahead of the rear axle, m.
const EYE_FORWARD: f64 = 1.3;
/// The far point is at least this far ahead, m.
const FAR_MIN_DISTANCE: f64 = 8.0;
/// How far ahead, in seconds of travel, the operator looks for turns.
const TURN_PREVIEW_S: f64 = 3.0;
/// ... and at least this many metres.
const TURN_PREVIEW_MIN_M: f64 = 20.0;
/// The difficulty rises with this time constant, s.
const DIFFICULTY_RISE_S: f64 = 1.0;
/// The difficulty fades with this time constant, s.
const DIFFICULTY_FADE_S: f64 = 6.0;
/// No operator drives slower than this on purpose, m/s.
const MIN_SPEED: f64 = 5.5;
/// How long percepts are remembered, s (more than any reaction time).
const MEMORY_S: f64 = 1.0;
/// Step of the internal model's integration, s.
const MODEL_STEP_S: f64 = 0.05;
/// The internal model predicts at most this far ahead, s.
const MODEL_HORIZON_MAX_S: f64 = 3.0;
/// Time constant of the internal model's wandering heading error, s.
const MODEL_DRIFT_TAU_S: f64 = 0.3;

/// What the operator knows of the car, as a driver learns it in training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownCar {
    /// Largest road-wheel angle, rad (full steering input).
    pub max_steer: f64,
    /// Distance between the axles, m.
    pub wheelbase: f64,
}

/// What the station shows of the vehicle: its pose and speed as last
/// received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Position of the rear axle, m, world frame.
    pub position: Point2<f64>,
    /// Heading, rad.
    pub yaw: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// The HUD says the car's emergency brake holds.
    pub braking: bool,
    /// The HUD's count of emergency brakes.
    pub brakes: u64,
}

/// What the operator's hands and feet do.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriverInput {
    /// Normalised steering, −1 ..= 1, positive left.
    pub steering: f64,
    /// Throttle, 0 ..= 1.
    pub throttle: f64,
    /// Brake, 0 ..= 1.
    pub brake: f64,
    /// Reverse gear.
    pub reverse: bool,
}

/// What the operator takes in from one look at the screen.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Percept {
    /// When it was seen, s.
    time: f64,
    /// Visual angle of the near point from the car's heading, rad.
    near_angle: f64,
    /// Visual angle of the far point from the car's heading, rad.
    far_angle: f64,
    /// Offset from the lane's centre, m (positive: left of it).
    lane_error: f64,
    speed: f64,
    /// The speed the road ahead allows at the preferred lateral acceleration.
    turn_speed: f64,
}

impl Percept {
    fn lerp(&self, other: &Percept, f: f64) -> Percept {
        let mix = |a: f64, b: f64| a + (b - a) * f;
        Percept {
            time: mix(self.time, other.time),
            near_angle: self.near_angle + wrap_angle(other.near_angle - self.near_angle) * f,
            far_angle: self.far_angle + wrap_angle(other.far_angle - self.far_angle) * f,
            lane_error: mix(self.lane_error, other.lane_error),
            speed: mix(self.speed, other.speed),
            turn_speed: mix(self.turn_speed, other.turn_speed),
        }
    }
}

/// A simulated operator driving one lane of one road.
#[derive(Debug)]
pub struct SimulatedOperator {
    participant: Participant,
    line: Centerline,
    lane_offset: f64,
    car: KnownCar,
    rng: StdRng,
    /// The road-wheel angles the hands gave, newest last: (time, rad).
    steered: VecDeque<(f64, f64)>,
    /// The internal model's heading error in units of its σ (an
    /// Ornstein–Uhlenbeck process of unit variance).
    drift: f64,
    memory: VecDeque<Percept>,
    acted_on: Option<Percept>,
    intended: f64,
    steer: f64,
    difficulty: f64,
    last_time: Option<f64>,
    lags: LearnedLags,
    recovery: Recovery,
}

/// What an operator has learned of how late the car answers it: the
/// internal models of its steering and of its pedals.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedLags {
    steering: LagBank,
    pedals: LagBank,
}

impl LearnedLags {
    /// Nothing learned yet.
    fn new() -> Self {
        Self {
            steering: LagBank::new(LagConfig::default(), 1),
            pedals: LagBank::new(LagConfig::default(), 3),
        }
    }

    /// The perceived steering lag τ_s, s (0 before any evidence: a driver
    /// new to the car expects it to answer at once).
    pub fn steering(&self) -> f64 {
        self.steering.estimate().unwrap_or(0.0)
    }

    /// The perceived pedal lag τ_p, s (0 before any evidence).
    pub fn pedals(&self) -> f64 {
        self.pedals.estimate().unwrap_or(0.0)
    }
}

impl SimulatedOperator {
    /// `participant` driving the lane `lane_offset` left of `line` in
    /// `car`; `seed` fixes the motor noise.
    pub fn new(
        participant: Participant,
        line: Centerline,
        lane_offset: f64,
        car: KnownCar,
        seed: u64,
    ) -> Self {
        Self {
            participant,
            line,
            lane_offset,
            car,
            rng: StdRng::seed_from_u64(seed),
            steered: VecDeque::new(),
            drift: 0.0,
            memory: VecDeque::new(),
            acted_on: None,
            intended: 0.0,
            steer: 0.0,
            difficulty: 0.0,
            last_time: None,
            lags: LearnedLags::new(),
            recovery: Recovery::new(&car),
        }
    }

    /// Takes what `trained` learned in a training drive: the lags (this
    /// operator goes on learning them), nothing else.
    pub fn keep_training(&mut self, trained: &SimulatedOperator) {
        self.lags = LearnedLags {
            steering: trained.lags.steering.carried(),
            pedals: trained.lags.pedals.carried(),
        };
    }

    /// What it has learned of the car's lags so far.
    pub fn lags(&self) -> &LearnedLags {
        &self.lags
    }

    /// The participant.
    pub fn participant(&self) -> &Participant {
        &self.participant
    }

    /// How many times it backed up from an emergency stop.
    pub fn backups(&self) -> u64 {
        self.recovery.backups()
    }

    /// The smoothed lane error that slows the operator down, m.
    pub fn difficulty(&self) -> f64 {
        self.difficulty
    }

    /// One step at `now` (s, the station's clock, increasing) with `view`
    /// on the screen (`None` before anything was shown).
    pub fn step(&mut self, now: f64, view: Option<&View>) -> DriverInput {
        let dt = self.last_time.map_or(0.0, |t| (now - t).max(0.0));
        self.last_time = Some(now);
        let decay = (-dt / MODEL_DRIFT_TAU_S).exp();
        let kick: f64 = StandardNormal.sample(&mut self.rng);
        self.drift = self.drift * decay + (1.0 - decay * decay).sqrt() * kick;
        if let Some(view) = view {
            let percept = self.look(now, view);
            self.memory.push_back(percept);
        }
        while self.memory.len() > 2 && self.memory[1].time < now - MEMORY_S {
            self.memory.pop_front();
        }
        let Some(seen) = self.recall(now - self.participant.reaction_time) else {
            // Nothing seen long enough ago to act on: wait, foot on the brake.
            return DriverInput {
                steering: 0.0,
                throttle: 0.0,
                brake: 1.0,
                reverse: false,
            };
        };
        self.steer_towards(&seen, dt);
        self.steered.push_back((now, self.steer));
        while self
            .steered
            .front()
            .is_some_and(|(t, _)| *t < now - MODEL_HORIZON_MAX_S - MEMORY_S)
        {
            self.steered.pop_front();
        }
        self.update_difficulty(&seen, dt);
        let (throttle, brake) = self.pedals(&seen);
        let driving = DriverInput {
            steering: (self.steer / self.car.max_steer).clamp(-1.0, 1.0),
            throttle,
            brake,
            reverse: false,
        };
        let input = self.recovery.step(now, view, driving);
        if self.recovery.driving() {
            // Backing up is not the car the internal models learn.
            self.learn_lags(now, &input, view);
        }
        input
    }

    /// The internal models learn from what the hands and feet did now and
    /// what the screen shows.
    fn learn_lags(&mut self, now: f64, input: &DriverInput, view: Option<&View>) {
        let mut steering = [0.0; MAX_INPUTS];
        steering[0] = self.steer.tan() / self.car.wheelbase;
        let speed = view.map_or(0.0, |v| v.speed.max(0.0));
        self.lags.steering.observe(
            now,
            steering,
            view.map(|v| v.yaw),
            speed,
            std::f64::consts::TAU,
        );
        let mut pedals = [0.0; MAX_INPUTS];
        pedals[..3].copy_from_slice(&[input.throttle, input.brake, 1.0]);
        self.lags
            .pedals
            .observe(now, pedals, view.map(|v| v.speed), 1.0, f64::INFINITY);
    }

    /// Where the internal model puts the car β·τ_s after the pose on the
    /// screen: a kinematic bicycle at the shown speed, steered as the hands
    /// steered from `now − τ_s` on (what the shown state does not reflect
    /// yet), with the yaw response off by ε.
    fn predicted_pose(&self, now: f64, view: &View) -> (Point2<f64>, f64) {
        let lag = self.lags.steering();
        let horizon = (self.participant.prediction * lag).min(MODEL_HORIZON_MAX_S);
        let heading_error = self.participant.model_noise * horizon * self.drift;
        let yaw_gain =
            (1.0 + self.participant.model_error) * view.speed.max(0.0) / self.car.wheelbase;
        let (mut position, mut yaw) = (view.position, view.yaw + heading_error);
        let mut t = 0.0;
        while t < horizon {
            let step = MODEL_STEP_S.min(horizon - t);
            let steer = self.steered_at(now - lag + t);
            position += Vector2::new(yaw.cos(), yaw.sin()) * view.speed.max(0.0) * step;
            yaw += yaw_gain * steer.tan() * step;
            t += step;
        }
        (position, yaw)
    }

    /// The road-wheel angle the hands held at `time` (the oldest remembered
    /// before it, the current one after the newest).
    fn steered_at(&self, time: f64) -> f64 {
        let after = self.steered.partition_point(|(t, _)| *t <= time);
        match after.checked_sub(1) {
            Some(i) => self.steered[i].1,
            None => self.steered.front().map_or(self.steer, |(_, s)| *s),
        }
    }

    fn look(&self, now: f64, view: &View) -> Percept {
        let (position, yaw) = self.predicted_pose(now, view);
        let forward = Vector2::new(yaw.cos(), yaw.sin());
        let eye = position + forward * EYE_FORWARD;
        let s = self.line.project(&eye).s;
        let angle_to = |distance: f64| {
            let p = self.line.point_at(s + distance, self.lane_offset);
            let d = p - eye;
            wrap_angle(d.y.atan2(d.x) - yaw)
        };
        let speed = view.speed.max(0.0);
        let far_time =
            self.participant.far_time + self.participant.far_time_per_delay * self.lags.steering();
        let far_distance = (far_time * speed).max(FAR_MIN_DISTANCE);
        let preview = (TURN_PREVIEW_S * speed).max(TURN_PREVIEW_MIN_M);
        let tightest = (0..=10)
            .map(|i| {
                let k = self.line.curvature_at(s + preview * f64::from(i) / 10.0);
                // The lane's own curvature, not the reference line's.
                (k / (1.0 - k * self.lane_offset)).abs()
            })
            .fold(0.0, f64::max);
        let turn_speed = if tightest > 0.0 {
            (self.participant.lateral_accel / tightest).sqrt()
        } else {
            f64::INFINITY
        };
        let rear = self.line.project(&view.position);
        Percept {
            time: now,
            near_angle: angle_to(self.participant.near_distance),
            far_angle: angle_to(far_distance),
            lane_error: rear.offset - self.lane_offset,
            speed,
            turn_speed: turn_speed.min(1e3),
        }
    }

    /// What was on the screen at `time`, interpolated between looks.
    fn recall(&self, time: f64) -> Option<Percept> {
        let after = self.memory.partition_point(|p| p.time <= time);
        let before = self.memory.get(after.checked_sub(1)?)?;
        Some(match self.memory.get(after) {
            Some(next) if next.time > before.time => {
                before.lerp(next, (time - before.time) / (next.time - before.time))
            }
            _ => *before,
        })
    }

    fn steer_towards(&mut self, seen: &Percept, dt: f64) {
        let p = &self.participant;
        if let Some(last) = &self.acted_on {
            let noise: f64 = StandardNormal.sample(&mut self.rng);
            let gain = 1.0 / self.gain_divisor(self.lags.steering());
            self.intended += gain
                * (p.k_far * wrap_angle(seen.far_angle - last.far_angle)
                    + p.k_near * wrap_angle(seen.near_angle - last.near_angle)
                    + p.k_integral * seen.near_angle * dt)
                + p.motor_noise * dt.sqrt() * noise;
            self.intended = self.intended.clamp(-self.car.max_steer, self.car.max_steer);
        }
        self.acted_on = Some(*seen);
        let follow = 1.0 - (-dt / p.neuromuscular_lag).exp();
        self.steer += (self.intended - self.steer) * follow;
    }

    fn update_difficulty(&mut self, seen: &Percept, dt: f64) {
        let error = seen.lane_error.abs();
        let tau = if error > self.difficulty {
            DIFFICULTY_RISE_S
        } else {
            DIFFICULTY_FADE_S
        };
        self.difficulty += (error - self.difficulty) * (1.0 - (-dt / tau).exp());
    }

    /// The divisor of a loop's gains for its perceived `lag`.
    fn gain_divisor(&self, lag: f64) -> f64 {
        1.0 + self.participant.delay_adaptation * lag
    }

    /// How far the difficulty is above the tolerance, in tolerances.
    fn excess_difficulty(&self) -> f64 {
        let tolerance = self.participant.error_tolerance;
        (self.difficulty - tolerance).max(0.0) / tolerance
    }

    /// The speed the operator wants now, for what was seen in `seen`, with
    /// the pedals' perceived lag `pedal_lag`.
    fn wanted_speed(&self, seen: &Percept, pedal_lag: f64) -> f64 {
        let p = &self.participant;
        let care =
            (1.0 + p.speed_adaptation * pedal_lag) * (1.0 + p.caution * self.excess_difficulty());
        (p.cruise_speed.min(seen.turn_speed) / care).max(MIN_SPEED)
    }

    fn pedals(&self, seen: &Percept) -> (f64, f64) {
        let error = self.wanted_speed(seen, self.lags.pedals()) - seen.speed;
        let gain = self.participant.pedal_gain / self.gain_divisor(self.lags.pedals());
        let throttle = if error > -0.3 {
            (gain * error + 0.12).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let brake = if error < -1.0 {
            (-0.5 * gain * error).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (throttle, brake)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cohort::Cohort;
    use road::{RoadNetwork, Segment};

    fn straight_operator() -> (SimulatedOperator, f64) {
        let network = RoadNetwork::single_road(vec![Segment::Straight(500.0)], vec![]);
        let line = Centerline::new(&network.roads[0]);
        let lane = network.roads[0].cross_section.forward_lane_center(0);
        let mut participant = Cohort::default_cohort().participants[0].clone();
        participant.motor_noise = 0.0;
        (
            SimulatedOperator::new(
                participant,
                line,
                lane,
                KnownCar {
                    max_steer: 0.6,
                    wheelbase: 2.9,
                },
                1,
            ),
            lane,
        )
    }

    #[test]
    fn it_waits_its_reaction_time_then_steers_towards_the_lane() {
        let (mut operator, lane) = straight_operator();
        // Parked 1 m to the right of the lane, heading along the road.
        let view = View {
            position: Point2::new(50.0, lane - 1.0),
            yaw: 0.0,
            speed: 8.0,
            braking: false,
            brakes: 0,
        };
        let reaction = operator.participant().reaction_time;
        let first = operator.step(0.0, Some(&view));
        assert_eq!(first.brake, 1.0, "nothing seen long enough ago");
        let mut t = 0.0;
        let mut input = first;
        while t < reaction + 1.0 {
            t += 0.05;
            input = operator.step(t, Some(&view));
        }
        // The near point is to the left: the integral term steers left.
        assert!(input.steering > 0.0, "{input:?}");
        assert_eq!(input.brake, 0.0);
    }

    #[test]
    fn it_slows_for_turns_ahead_and_when_driving_gets_hard() {
        let (operator, _) = straight_operator();
        let p = operator.participant().clone();
        let seen = |turn_speed: f64| Percept {
            time: 0.0,
            near_angle: 0.0,
            far_angle: 0.0,
            lane_error: 0.0,
            speed: 0.0,
            turn_speed,
        };
        assert_eq!(operator.wanted_speed(&seen(1e3), 0.0), p.cruise_speed);
        assert_eq!(operator.wanted_speed(&seen(9.0), 0.0), 9.0);
        let delayed = operator.wanted_speed(&seen(1e3), 1.0);
        let expected = p.cruise_speed / (1.0 + p.speed_adaptation);
        assert!((delayed - expected).abs() < 1e-9, "{delayed}");
        let mut hard = operator;
        hard.difficulty = 3.0 * p.error_tolerance;
        let slower = hard.wanted_speed(&seen(1e3), 0.0);
        let expected = (p.cruise_speed / (1.0 + 2.0 * p.caution)).max(MIN_SPEED);
        assert!((slower - expected).abs() < 1e-9, "{slower}");
    }
}
