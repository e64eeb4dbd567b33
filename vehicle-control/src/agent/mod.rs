//! The vehicle's control core: DC or PTGC (switchable at run time) behind
//! the safety gate, sans-IO. The networked agent and the lock-step runner
//! drive the same core:
//!
//! - [`AgentCore::record_state`] at every control step, with the car's state;
//! - [`AgentCore::on_command`] for every command received: the lease is
//!   checked, the aligner measures t_d and pairs it with s(t − t_d); the
//!   accepted command asks for a plan from there ([`PlanRequest`]);
//! - [`AgentCore::take_plan`] with what the caller's predictor made of that
//!   request: at once in the lock-step lab, from a planning thread in the
//!   networked agent (so inference never delays a control step); a plan
//!   that jumps from the followed one is refused for a while
//!   ([`crate::plan_check`]);
//! - [`AgentCore::on_request`] for control requests (claim, release, mode,
//!   e-stop, an offer of control and its acceptance — the lease passes with
//!   the receiver's first command —, a request for help);
//! - [`AgentCore::on_scan`] with every LiDAR scan: the car's footprint
//!   swept along the path it is about to drive (the followed plan in PTGC,
//!   the steering's arc in DC) against the points above the ground, and the
//!   emergency brake where the first hit is nearer than the stopping
//!   distance ([`crate::collision`]);
//! - [`AgentCore::control`] at every control step: DC applies the newest
//!   command, PTGC tracks the newest plan from its preview point at
//!   t_d = now − anchor (eq. 11–15); the gate decides and the command
//!   envelope limits either ([`crate::envelope`]);
//! - [`AgentCore::vehicle_state`], [`AgentCore::guidance`] and
//!   [`AgentCore::announcement`] give what the vehicle publishes.

use std::time::Duration;

use protocol::{
    Announce, Command, ControlAction, ControlMode, ControlReply, ControlRequest, FieldError,
    Guidance, Id, LeaseToken, Pose2, ReplyStatus, Safeguards, SafetyState, Trajectory,
    TrajectoryPoint, VehicleStamp, VehicleState,
};
use rand::rngs::StdRng;
use rand::{Rng as _, SeedableRng as _};

use nalgebra::{Point2, Point3};

use crate::PlanarState;
use crate::aligner::{
    AlignedCommand, Aligner, AlignerConfig, HistoryError, Rejection, RejectionCounts,
};
use crate::bev::Bev;
use crate::collision::{self, CollisionConfig, Direction, EmergencyBrake, PathPose};
use crate::envelope::{Clamped, Limit};
use crate::gate::{GateConfig, LeaseChange, Motion, SafetyGate};
use crate::history::StateSample;
use crate::history::{CommandInput, PredictorInput};
use crate::plan_check::{self, PlanLimits, PlanRejection, RefusalCounts};
use crate::predictor::{Horizon, PredictError, Predictor};
use crate::stanley::{Stanley, StanleyConfig, StanleyError, Tracking, sample};
use crate::vehicle::{AT_REST, CarState, Controls, VehicleParams};

/// What is new at every start of the vehicle's software. The caller draws
/// both from the operating system's randomness (the lock-step lab uses
/// fixed ones); nothing here reads it.
#[derive(Clone, PartialEq, Eq)]
pub struct Boot {
    /// Published in every state: a station that sees another one knows the
    /// vehicle restarted (a new clock, a new session). Not 0.
    pub id: u64,
    /// Seeds the lease tokens (ChaCha, [`rand::rngs::StdRng`]).
    pub lease_seed: [u8; 32],
}

impl std::fmt::Debug for Boot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Boot")
            .field("id", &self.id)
            .finish_non_exhaustive()
    }
}

/// How the core is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentConfig {
    /// The vehicle's identifier, in every state published.
    pub vehicle_id: Id,
    /// The framework at start.
    pub mode: ControlMode,
    /// Delay measurement, rejection limits and the predictor's history.
    pub aligner: AlignerConfig,
    /// Lease, watchdog and limits.
    pub gate: GateConfig,
    /// The tracker.
    pub stanley: StanleyConfig,
    /// Whether a new plan keeps the previous plan's frame; `None`: every
    /// plan starts from the car's recorded state at its anchor.
    pub stitching: Option<Stitching>,
    /// The predictor's horizon (default 2 s at 0.1 s).
    pub horizon: Horizon,
    /// The collision check and the emergency brake.
    pub collision: CollisionConfig,
    /// The plan validator's limits; `None`: every valid plan is followed.
    pub plan_limits: Option<PlanLimits>,
}

/// Plans stitched to the previous one, as Apollo's planner does
/// (`modules/planning/common/trajectory_stitcher.cc`): a new plan starts
/// from where the previous plan had the car at the new plan's anchor
/// instant, rather than from where the car was, so the reference does not
/// jump by the tracking error at every plan (20 Hz); the controller closes
/// that error. Only where the car was further from the previous plan than
/// these limits (in the previous plan's frame there) is the plan anchored
/// at the car's state again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stitching {
    /// Largest sideways offset kept, m (Apollo: 0.5 m).
    pub lateral_m: f64,
    /// Largest offset along the path kept, m (Apollo: 2.5 m).
    pub longitudinal_m: f64,
}

impl Default for Stitching {
    /// Apollo's limits: 0.5 m sideways, 2.5 m along.
    fn default() -> Self {
        Self {
            lateral_m: 0.5,
            longitudinal_m: 2.5,
        }
    }
}

impl AgentConfig {
    /// Whether plans are stitched by default.
    pub const STITCHING: Option<Stitching> = None;

    /// Defaults for `params`' car, starting in PTGC.
    pub fn for_vehicle(vehicle_id: Id, params: &VehicleParams) -> Self {
        Self {
            vehicle_id,
            mode: ControlMode::Ptgc,
            aligner: AlignerConfig::default(),
            gate: GateConfig::for_vehicle(params),
            stanley: StanleyConfig::for_vehicle(params),
            stitching: Self::STITCHING,
            horizon: Horizon::default(),
            collision: CollisionConfig::for_vehicle(params),
            plan_limits: Some(PlanLimits::default()),
        }
    }
}

/// The safety envelope's settings, as the vehicle's recording keeps them.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct SafetySettings<'a> {
    /// The command envelope.
    pub envelope: &'a crate::envelope::EnvelopeConfig,
    /// The plan validator (absent: off).
    pub plan_limits: Option<&'a PlanLimits>,
    /// The collision check and the emergency brake.
    pub collision: &'a CollisionConfig,
}

impl AgentConfig {
    /// The safety envelope's settings.
    pub fn safety_settings(&self) -> SafetySettings<'_> {
        SafetySettings {
            envelope: &self.gate.envelope,
            plan_limits: self.plan_limits.as_ref(),
            collision: &self.collision,
        }
    }
}

/// Why a received command does not drive the car.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    /// Its station does not hold the control lease.
    #[error("station {station} does not hold the control lease (held by {})", holder.as_ref().map_or("nobody".to_owned(), Id::to_string))]
    NotInControl {
        /// The sender.
        station: Id,
        /// Who holds the lease.
        holder: Option<Id>,
    },
    /// The aligner rejected it.
    #[error(transparent)]
    Rejected(#[from] Rejection),
}

/// Why a command gave no plan: the command still counts (DC applies it),
/// the previous plan stays.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The predictor failed.
    #[error(transparent)]
    Predictor(#[from] PredictError),
    /// The predictor's trajectories break the protocol's rules for guidance
    /// (not finite, not ordered in time, probabilities that do not sum to one).
    #[error("invalid prediction: {0}")]
    Invalid(#[from] FieldError),
    /// The plan validator kept the followed plan.
    #[error("plan refused: {0}")]
    Refused(#[from] PlanRejection),
}

/// A plan: the predictor's trajectories from an anchor, in its frame, and
/// the delay measured with the command that asked for it.
#[derive(Debug, Clone, PartialEq)]
struct Plan {
    anchor: StateSample,
    delay: Duration,
    trajectories: Vec<Trajectory>,
    chosen: usize,
}

/// What an accepted command asks the predictor: its input (the history up
/// to the anchor s(t − t_d)) and horizon. Give the prediction back with
/// [`AgentCore::take_plan`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRequest {
    input: PredictorInput,
    horizon: Horizon,
    delay: Duration,
    /// The core's plan generation when asked: a plan asked for under an
    /// earlier lease never drives the car.
    generation: u64,
}

impl PlanRequest {
    /// The anchor's stamp.
    pub fn anchor(&self) -> VehicleStamp {
        self.input.anchor.stamp
    }

    /// What `predictor` predicts for this request from `bev`.
    pub fn predict(
        &self,
        predictor: &mut dyn Predictor,
        bev: Option<&Bev>,
    ) -> Result<Vec<Trajectory>, PredictError> {
        predictor.predict(&self.input, bev, &self.horizon)
    }
}

/// A command the core accepted: it drives the car from the next
/// [`AgentCore::control`] on, and asks for a plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Accepted {
    /// The command, aligned.
    pub command: AlignedCommand,
    /// Its plan, to predict and give back.
    pub plan: PlanRequest,
}

/// What one control step decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The controls for the car.
    pub controls: Controls,
    /// The gate's state.
    pub safety: SafetyState,
    /// The framework in use.
    pub mode: ControlMode,
    /// In PTGC with a plan, what the tracker decided and why (before the
    /// gate and the envelope).
    pub tracking: Option<Tracking>,
    /// Which of the envelope's limits acted.
    pub clamped: Clamped,
    /// Whether the emergency brake held.
    pub emergency_brake: bool,
}

/// The core.
pub struct AgentCore {
    config: AgentConfig,
    aligner: Aligner,
    gate: SafetyGate,
    stanley: Stanley,
    boot_id: u64,
    tokens: StdRng,
    latest: Option<AlignedCommand>,
    plan: Option<Plan>,
    plan_published: bool,
    /// Counts the times the plan was forgotten (a new lease, nobody in
    /// control); a plan asked for before is stale.
    plan_generation: u64,
    not_in_control: u64,
    plan_failures: u64,
    stitched: u64,
    /// Plans the validator refused, by reason.
    plans_refused: RefusalCounts,
    /// Since when every new plan was refused.
    refusing_since: Option<VehicleStamp>,
    aeb: EmergencyBrake,
    state_seq: u64,
    guidance_seq: u64,
    /// A reset to the start was granted and not yet taken by the caller.
    reset_pending: bool,
}

impl std::fmt::Debug for AgentCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AgentCore")
            .field("config", &self.config)
            .field("gate", &self.gate)
            .field("latest", &self.latest)
            .finish_non_exhaustive()
    }
}

impl AgentCore {
    /// A core with nobody in control, for the software start `boot`.
    pub fn new(config: AgentConfig, boot: Boot) -> Result<Self, StanleyError> {
        Ok(Self {
            aeb: EmergencyBrake::new(config.collision),
            boot_id: boot.id,
            tokens: StdRng::from_seed(boot.lease_seed),
            aligner: Aligner::new(config.aligner),
            gate: SafetyGate::new(config.gate, config.mode),
            stanley: Stanley::new(config.stanley)?,
            config,
            latest: None,
            plan: None,
            plan_published: true,
            plan_generation: 0,
            not_in_control: 0,
            plan_failures: 0,
            stitched: 0,
            plans_refused: RefusalCounts::default(),
            refusing_since: None,
            state_seq: 0,
            guidance_seq: 0,
            reset_pending: false,
        })
    }

    /// Whether a reset to the start was granted since the last call: the
    /// caller then puts the car back before the next step.
    pub fn take_reset(&mut self) -> bool {
        std::mem::take(&mut self.reset_pending)
    }

    /// The framework in use.
    pub fn mode(&self) -> ControlMode {
        self.gate.mode()
    }

    /// The gate's state at `now`.
    pub fn safety(&self, now: VehicleStamp) -> SafetyState {
        self.gate.state(now)
    }

    /// Whether `station`'s video reports may steer the video's rate at
    /// `now`: anyone's while nobody holds control, else only the holder's
    /// with its lease's token.
    pub fn takes_reports_from(
        &self,
        station: &Id,
        token: Option<LeaseToken>,
        now: VehicleStamp,
    ) -> bool {
        self.gate.may_steer_feedback(station, token, now)
    }

    /// The newest command that drives the car.
    pub fn latest_command(&self) -> Option<&AlignedCommand> {
        self.latest.as_ref()
    }

    /// Commands the aligner rejected, by kind.
    pub fn rejections(&self) -> &RejectionCounts {
        self.aligner.rejections()
    }

    /// Commands ignored because their station did not hold the lease.
    pub fn not_in_control(&self) -> u64 {
        self.not_in_control
    }

    /// Plans the predictor could not make, or made invalid.
    pub fn plan_failures(&self) -> u64 {
        self.plan_failures
    }

    /// Plans stitched to the plan before them ([`Stitching`]).
    pub fn plans_stitched(&self) -> u64 {
        self.stitched
    }

    /// Plans the validator refused, by reason.
    pub fn plans_refused(&self) -> &RefusalCounts {
        &self.plans_refused
    }

    /// The emergency brake.
    pub fn emergency_brake(&self) -> &EmergencyBrake {
        &self.aeb
    }

    /// Commands each of the envelope's limits acted on.
    pub fn clamps(&self, limit: Limit) -> u64 {
        self.gate.envelope().counts().of(limit)
    }

    /// The car's recorded state at `stamp` (interpolated), if the history
    /// covers it: where a plan's anchor was, for example.
    pub fn state_at(&self, stamp: VehicleStamp) -> Option<PlanarState> {
        self.aligner.state_at(stamp)
    }

    /// The speed of the newest state recorded (0 before the first), m/s.
    fn newest_speed(&self) -> f64 {
        self.aligner.newest_state().map_or(0.0, |s| s.world.speed)
    }

    /// Records the car's state at `now` (every control step).
    pub fn record_state(&mut self, now: VehicleStamp, car: &CarState) -> Result<(), HistoryError> {
        self.aligner.record_state(StateSample {
            stamp: now,
            world: car.world,
        })
    }

    /// Takes a command received at `now`. An accepted command drives the
    /// car from the next [`Self::control`] on and asks for its plan.
    pub fn on_command(
        &mut self,
        command: &Command,
        now: VehicleStamp,
    ) -> Result<Accepted, CommandError> {
        if self.gate.take_over(command, now) {
            // Handed over: the new holder's commands count afresh; the car
            // follows the plan it has until the new holder's first one.
            self.aligner.start_lease(&command.station_id);
        }
        if !self.gate.admits(command, now) {
            // Anyone may stop the car; nothing else counts.
            self.gate.on_command(command, now);
            self.not_in_control += 1;
            return Err(CommandError::NotInControl {
                station: command.station_id.clone(),
                holder: self.gate.controller(now).cloned(),
            });
        }
        let aligned = self
            .aligner
            .on_command(command, now)
            .inspect_err(|rejection| {
                self.gate.note_holder_refusal(now, &rejection.to_string());
            })?;
        self.gate.on_command(command, now);
        let speed = self.newest_speed();
        self.aeb.on_holder_command(now, speed);
        let plan = PlanRequest {
            input: self.aligner.predictor_input(&aligned),
            horizon: self.config.horizon,
            delay: aligned.delay,
            generation: self.plan_generation,
        };
        self.latest = Some(aligned.clone());
        Ok(Accepted {
            command: aligned,
            plan,
        })
    }

    /// Takes what the predictor made of `request` at `now`. PTGC tracks it
    /// from the next [`Self::control`] on, unless it is stale: asked for
    /// under an earlier lease, or anchored before the plan it would replace
    /// (then it is dropped, and that is no failure). A failed or invalid
    /// prediction leaves the previous plan and is counted; so does one the
    /// validator refuses ([`PlanError::Refused`]).
    pub fn take_plan(
        &mut self,
        request: PlanRequest,
        predicted: Result<Vec<Trajectory>, PredictError>,
        now: VehicleStamp,
    ) -> Result<(), PlanError> {
        let stale = request.generation != self.plan_generation
            || self
                .plan
                .as_ref()
                .is_some_and(|plan| plan.anchor.stamp > request.anchor());
        if stale {
            return Ok(());
        }
        let checked = predicted
            .map_err(PlanError::from)
            .and_then(|trajectories| Self::checked(&request, trajectories));
        let mut plan = checked.inspect_err(|_| self.plan_failures += 1)?;
        let stitched = self.stitched_anchor(&plan);
        if let Some(pose) = stitched {
            plan.anchor.world = pose;
        }
        self.validated(&plan, now)?;
        if stitched.is_some() {
            self.stitched += 1;
        }
        self.plan = Some(plan);
        self.plan_published = false;
        Ok(())
    }

    /// Whether `plan` may replace the followed one at `now`
    /// ([`plan_check`]): refused for at most the limits' hold in a row. In
    /// DC every plan is taken: the car follows none (the station shows it).
    fn validated(&mut self, plan: &Plan, now: VehicleStamp) -> Result<(), PlanRejection> {
        let Some(limits) = self.config.plan_limits else {
            return Ok(());
        };
        if self.gate.mode() != ControlMode::Ptgc {
            self.refusing_since = None;
            return Ok(());
        }
        let speed = self.newest_speed();
        let age = self.plan_age(plan, now);
        let verdict = match preview_of(plan, age) {
            Some(new) => plan_check::check(
                &limits,
                &new,
                self.preview(now).as_ref(),
                ahead_of_preview(plan, age),
                speed,
                self.gate.envelope().config().lateral_accel_at(speed),
            ),
            None => Ok(()),
        };
        let Err(rejection) = verdict else {
            self.refusing_since = None;
            return Ok(());
        };
        let since = *self.refusing_since.get_or_insert(now);
        let held = now.checked_since(since).unwrap_or_default();
        if held >= Duration::from_secs_f64(limits.hold_s.max(0.0)) {
            // Asked for long enough: the operator meant it.
            self.refusing_since = None;
            return Ok(());
        }
        self.plans_refused.add(&rejection);
        Err(rejection)
    }

    /// Where the current plan had the car at `next`'s anchor instant, if
    /// `next` is to be stitched to it: stitching is on, and the car was
    /// within its limits of that pose.
    fn stitched_anchor(&self, next: &Plan) -> Option<PlanarState> {
        let limits = self.config.stitching?;
        let plan = self.plan.as_ref()?;
        let since = next.anchor.stamp.checked_since(plan.anchor.stamp)?;
        let (point, _) = sample(&plan.trajectories[plan.chosen].points, since).ok()?;
        let planned = PlanarState {
            x: point.x,
            y: point.y,
            yaw: point.yaw,
            speed: next.anchor.world.speed,
        }
        .from_frame_of(&plan.anchor.world);
        let off = next.anchor.world.in_frame_of(&planned);
        (off.y.abs() <= limits.lateral_m && off.x.abs() <= limits.longitudinal_m).then_some(planned)
    }

    /// The plan `trajectories` make, if they keep the protocol's rules for
    /// guidance: finite, ordered in time, probabilities that sum to one.
    fn checked(request: &PlanRequest, trajectories: Vec<Trajectory>) -> Result<Plan, PlanError> {
        let chosen = trajectories
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.probability.total_cmp(&b.1.probability))
            .map_or(0, |(i, _)| i);
        let candidate = Guidance {
            seq: 0,
            anchor: request.anchor(),
            trajectories,
            chosen,
            preview_point: protocol::Point2 { x: 0.0, y: 0.0 },
            delay: request.delay,
        };
        candidate.validate()?;
        Ok(Plan {
            anchor: request.input.anchor,
            delay: request.delay,
            trajectories: candidate.trajectories,
            chosen,
        })
    }

    /// Answers a control request received at `now`. A granted
    /// [`ControlAction::ResetToStart`] forgets the state history and the
    /// plan (the car is about to be somewhere else) and is the caller's to
    /// carry out ([`AgentCore::take_reset`]).
    pub fn on_request(&mut self, request: &ControlRequest, now: VehicleStamp) -> ControlReply {
        let fresh = self.fresh_token();
        let speed = self.newest_speed();
        let (reply, change) = self.gate.on_request(request, now, fresh, speed);
        if request.action == ControlAction::ResetToStart && reply.status == ReplyStatus::Accepted {
            // Commands that echo a state from before the reset are refused
            // as outside the history until the station shows a new one.
            self.aligner.clear_history();
            self.forget_plan();
            self.reset_pending = true;
        }
        if let LeaseChange::Granted(station) = change {
            // A new lease: its commands count afresh, from no plan.
            self.aligner.start_lease(&station);
            self.forget_plan();
        }
        if self.gate.controller(now).is_none() {
            // Nobody drives: forget the last driver's command and plan.
            self.forget_plan();
        }
        reply
    }

    /// Forgets the newest command and plan, and every plan asked for so far.
    fn forget_plan(&mut self) {
        self.latest = None;
        self.plan = None;
        self.refusing_since = None;
        self.stanley.reset();
        self.plan_generation += 1;
    }

    /// A token for a new lease: random, never 0.
    fn fresh_token(&mut self) -> LeaseToken {
        loop {
            if let Some(token) = LeaseToken::new(self.tokens.next_u64()) {
                return token;
            }
        }
    }

    /// One control step of `dt` seconds at `now` for the car in `car`.
    pub fn control(&mut self, now: VehicleStamp, car: &CarState, dt: f64) -> Step {
        let mode = self.gate.mode();
        let (wanted, tracking) = match (&self.latest, mode) {
            (None, _) => (STOP, None),
            (Some(latest), ControlMode::Dc) => (controls(&latest.input), None),
            (Some(latest), ControlMode::Ptgc)
                if latest.input.reverse
                    || car.world.speed < -AT_REST
                    || (car.world.speed.abs() < HAND_BACK_BELOW_MPS
                        && self.plan_ahead(now, car).is_some_and(|a| a.is_empty())) =>
            {
                // In reverse (the plans only go forwards), or with nothing
                // of the plan ahead of a car at walking pace (held by the
                // emergency brake short of an object, say): the operator's
                // own command, or it could never back up or turn away.
                (controls(&latest.input), None)
            }
            (Some(latest), ControlMode::Ptgc) => {
                let pedals = latest.input;
                let tracking = self.track(now, car, &pedals, dt);
                (tracking.map_or(STOP, |t| t.controls), tracking)
            }
        };
        if tracking.is_none() {
            // The tracker's filter starts afresh when it next steers.
            self.stanley.reset();
        }
        let motion = Motion {
            speed: car.world.speed,
            accel: car.accel,
        };
        let braking = self.aeb.braking().is_some();
        let out = self.gate.apply(now, wanted, motion, dt, braking);
        Step {
            controls: out.controls,
            safety: out.state,
            mode,
            tracking,
            clamped: out.clamped,
            emergency_brake: braking,
        }
    }

    /// Checks the LiDAR scan `points` (vehicle frame, taken at `now` of the
    /// car in `car`) against the path the car is about to drive; presses
    /// the emergency brake where the first hit is nearer than the stopping
    /// distance. Returns the first hit's distance ahead on the path, m.
    pub fn on_scan(
        &mut self,
        now: VehicleStamp,
        car: &CarState,
        points: impl IntoIterator<Item = Point3<f32>>,
    ) -> Option<f64> {
        let direction = self.direction(car);
        let paths = self.paths_ahead(now, car, direction);
        self.aeb
            .check(now, car.world.speed, direction, &paths, points)
    }

    /// Which way the car is about to drive: backwards while it rolls
    /// backwards, or at rest in reverse gear (the gear of the command
    /// applied last); forwards otherwise.
    fn direction(&self, car: &CarState) -> Direction {
        let speed = car.world.speed;
        let reverse = self.gate.envelope().previous().reverse;
        if speed < -AT_REST || (speed.abs() < AT_REST && reverse) {
            Direction::Reverse
        } else {
            Direction::Forward
        }
    }

    /// The paths the car is about to drive, in its vehicle frame, each at
    /// most as long as its stopping distance: the arc of the steering
    /// applied and, forwards in PTGC, the followed plan from its preview
    /// point on, as far as it goes (as Autoware's
    /// AEB checks both the path of the car's own motion and the
    /// controller's predicted one: a plan can lag the car, and the car its
    /// plan). In reverse the arc is given mirrored
    /// ([`collision::Footprint::mirrored`]): the arc of the same curvature.
    fn paths_ahead(
        &self,
        now: VehicleStamp,
        car: &CarState,
        direction: Direction,
    ) -> Vec<Vec<PathPose>> {
        let step = self.config.collision.step_m;
        let length = self.aeb.path_length(car.world.speed);
        let envelope = self.gate.envelope();
        let steer = envelope.previous().steering * envelope.config().max_steer;
        let curvature = steer.tan() / envelope.config().wheelbase;
        let mut paths = vec![collision::arc(curvature, length, step)];
        if direction == Direction::Forward
            && self.gate.mode() == ControlMode::Ptgc
            && let Some(ahead) = self.plan_ahead(now, car)
        {
            paths.push(collision::along(&ahead, length, step));
        }
        paths
    }

    /// The followed plan from its preview point on, in the car's vehicle
    /// frame, from its first point ahead of the rear axle (a plan made
    /// while the car stood still, for one, is all behind it once it
    /// moves); `None` with no plan.
    fn plan_ahead(&self, now: VehicleStamp, car: &CarState) -> Option<Vec<Point2<f64>>> {
        let plan = self.plan.as_ref()?;
        let car_in_anchor = car.world.in_frame_of(&plan.anchor.world);
        Some(
            ahead_of_preview(plan, self.plan_age(plan, now))
                .iter()
                .map(|p| {
                    let at = planar(p).in_frame_of(&car_in_anchor);
                    Point2::new(at.x, at.y)
                })
                .skip_while(|p| p.x <= 0.0)
                .collect(),
        )
    }

    /// PTGC: the plan from its preview point at t_d = now − anchor; past
    /// the horizon (only in a minimal-risk stop) its last point. `None`
    /// (stop) with no plan yet — none has come back, or every one failed —,
    /// or should a validated plan within its horizon not track: stop
    /// rather than guess.
    fn track(
        &mut self,
        now: VehicleStamp,
        car: &CarState,
        pedals: &CommandInput,
        dt: f64,
    ) -> Option<Tracking> {
        let plan = self.plan.as_ref()?;
        let current = car.world.in_frame_of(&plan.anchor.world);
        let trajectory = &plan.trajectories[plan.chosen];
        let age = self.plan_age(plan, now);
        self.stanley
            .track(trajectory, age, &current, car.yaw_rate, pedals, dt)
            .ok()
    }

    /// t_d of `plan` at `now`: how long ago its anchor was, within the
    /// horizon.
    fn plan_age(&self, plan: &Plan, now: VehicleStamp) -> Duration {
        now.checked_since(plan.anchor.stamp)
            .unwrap_or(Duration::ZERO)
            .min(self.config.horizon.duration())
    }

    /// Where the newest plan's preview point is at `now`, in the world
    /// frame (its speed the plan's there): what the tracker steers for.
    pub fn preview(&self, now: VehicleStamp) -> Option<PlanarState> {
        let plan = self.plan.as_ref()?;
        preview_of(plan, self.plan_age(plan, now))
    }

    /// The state to publish at `now` for the car in `car`.
    pub fn vehicle_state(&mut self, now: VehicleStamp, car: &CarState) -> VehicleState {
        self.state_seq += 1;
        let (holder_refusals, holder_refusal) = self.gate.holder_refusals(now);
        VehicleState {
            vehicle_id: self.config.vehicle_id.clone(),
            seq: self.state_seq,
            stamp: now,
            world_from_vehicle: Pose2 {
                x: car.world.x,
                y: car.world.y,
                yaw: car.world.yaw,
            },
            speed: car.world.speed.clamp(-100.0, 100.0),
            yaw_rate: car.yaw_rate.clamp(-10.0, 10.0),
            accel: car.accel.clamp(-100.0, 100.0),
            steering_angle: car.steer.clamp(-1.5, 1.5),
            mode: self.gate.mode(),
            safety: self.gate.state(now),
            measured_delay: self.latest.as_ref().map(|c| c.delay),
            controller_id: self.gate.controller(now).cloned(),
            boot_id: self.boot_id,
            holder_refusals,
            holder_refusal: holder_refusal.to_owned(),
            offered_to: self.gate.offered_to(now).cloned(),
            assistance: self.gate.assistance(now),
            safeguards: self.safeguards(),
        }
    }

    /// What the envelope, the validator and the emergency brake did.
    fn safeguards(&self) -> Safeguards {
        let [preview_jumps, heading_jumps, sharp_plans] = self.plans_refused.0;
        Safeguards {
            steer_rate: self.clamps(Limit::SteerRate),
            lateral_jerk: self.clamps(Limit::LateralJerk),
            lateral_accel: self.clamps(Limit::LateralAccel),
            longitudinal_accel: self.clamps(Limit::LongitudinalAccel),
            longitudinal_jerk: self.clamps(Limit::LongitudinalJerk),
            preview_jumps,
            heading_jumps,
            sharp_plans,
            emergency_brakes: self.aeb.events(),
            braking: self.aeb.braking().map(|b| b.reason()).unwrap_or_default(),
        }
    }

    /// What the fleet's list is to show of the vehicle at `now`, the car
    /// at `speed` (m/s), a vehicle of `model`; the caller numbers the
    /// announcements it sends.
    pub fn announcement(&self, now: VehicleStamp, speed: f64, model: &str) -> Announce {
        Announce {
            vehicle_id: self.config.vehicle_id.clone(),
            model: model.to_owned(),
            boot_id: self.boot_id,
            seq: 0,
            stamp: now,
            controller_id: self.gate.controller(now).cloned(),
            offered_to: self.gate.offered_to(now).cloned(),
            mode: self.gate.mode(),
            safety: self.gate.state(now),
            speed: speed.clamp(-100.0, 100.0),
            assistance: self.gate.assistance(now),
        }
    }

    /// The newest plan, once: `None` when it has been published already.
    pub fn guidance(&mut self) -> Option<Guidance> {
        if self.plan_published {
            return None;
        }
        let plan = self.plan.as_ref()?;
        let delay = plan.delay;
        self.plan_published = true;
        self.guidance_seq += 1;
        let (preview, _) = sample(
            &plan.trajectories[plan.chosen].points,
            delay.min(self.config.horizon.duration()),
        )
        .ok()?;
        Some(Guidance {
            seq: self.guidance_seq,
            anchor: plan.anchor.stamp,
            trajectories: plan.trajectories.clone(),
            chosen: plan.chosen,
            preview_point: protocol::Point2 {
                x: preview.x,
                y: preview.y,
            },
            delay,
        })
    }
}

/// `plan`'s preview point `age` after its anchor, in the world frame.
fn preview_of(plan: &Plan, age: Duration) -> Option<PlanarState> {
    let (point, _) = sample(&plan.trajectories[plan.chosen].points, age).ok()?;
    Some(planar(&point).from_frame_of(&plan.anchor.world))
}

/// The points of `plan`'s followed trajectory from its preview point `age`
/// after its anchor on (anchor frame).
fn ahead_of_preview(plan: &Plan, age: Duration) -> &[TrajectoryPoint] {
    let points = &plan.trajectories[plan.chosen].points;
    let start = points.first().map_or(0.0, |p| p.t) + age.as_secs_f64();
    &points[points.partition_point(|p| p.t < start)..]
}

/// A trajectory's point as a planar state, in the trajectory's frame.
fn planar(point: &TrajectoryPoint) -> PlanarState {
    PlanarState {
        x: point.x,
        y: point.y,
        yaw: point.yaw,
        speed: point.speed,
    }
}

/// Below this speed, with nothing of the followed plan ahead of the car,
/// PTGC steers by the operator's newest command, m/s: the speed below
/// which a learned predictor hands over to CTRA, and CTRA's plan of a car
/// at rest goes nowhere.
const HAND_BACK_BELOW_MPS: f64 = crate::predictor::LEARNED_MIN_SPEED;

/// Stopped: no steering, full brake.
const STOP: Controls = Controls {
    steering: 0.0,
    throttle: 0.0,
    brake: 1.0,
    reverse: false,
};

fn controls(input: &CommandInput) -> Controls {
    Controls {
        steering: input.steering,
        throttle: input.throttle,
        brake: input.brake,
        reverse: input.reverse,
    }
}

#[cfg(test)]
mod tests;
