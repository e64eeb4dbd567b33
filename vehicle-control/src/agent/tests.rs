//! The core's rules end to end: leases, plans, stitching, DC and PTGC, a
//! handover, each as a station (or a forger) would meet them.

use super::*;
use crate::predictor::Ctra;
use protocol::{Echo, StationStamp};

fn at(ms: u64) -> VehicleStamp {
    VehicleStamp::from_nanos(ms * 1_000_000)
}

fn car(x: f64) -> CarState {
    CarState {
        world: PlanarState {
            x,
            y: 0.0,
            yaw: 0.0,
            speed: 5.0,
        },
        yaw_rate: 0.0,
        accel: 0.0,
        steer: 0.0,
    }
}

fn command(
    (station, lease): (&str, Option<LeaseToken>),
    seq: u64,
    echo_ms: u64,
    steering: f64,
    e_stop: bool,
) -> Command {
    Command {
        station_id: Id::new(station).unwrap(),
        seq,
        station_stamp: StationStamp::from_nanos(9_000_000_000 + seq),
        steering,
        throttle: 0.2,
        brake: 0.0,
        echo: Some(Echo {
            vehicle_stamp: at(echo_ms),
            held: Duration::ZERO,
        }),
        e_stop,
        deadman: true,
        lease,
        reverse: false,
    }
}

fn request((station, lease): (&str, Option<LeaseToken>), action: ControlAction) -> ControlRequest {
    ControlRequest {
        station_id: Id::new(station).unwrap(),
        request_id: 1,
        action,
        lease,
    }
}

/// A core with `station` in control and a second of states at 20 Hz,
/// the car at 5 m/s along x; the station and its lease token.
fn core_with(station: &str) -> (AgentCore, (&str, Option<LeaseToken>)) {
    let params = VehicleParams::default();
    let boot = Boot {
        id: 7,
        lease_seed: [3; 32],
    };
    let mut core = AgentCore::new(
        AgentConfig::for_vehicle(Id::new("car").unwrap(), &params),
        boot,
    )
    .unwrap();
    for k in 0..=20 {
        core.record_state(at(k * 50), &car(0.25 * k as f64))
            .unwrap();
    }
    let reply = core.on_request(&request((station, None), ControlAction::Claim), at(1000));
    assert_eq!(reply.status, ReplyStatus::Accepted);
    assert!(reply.lease.is_some());
    (core, (station, reply.lease))
}

fn plan_with_ctra(core: &mut AgentCore, request: PlanRequest) -> Result<(), PlanError> {
    let predicted = request.predict(&mut Ctra::default(), None);
    core.take_plan(request, predicted, at(1000))
}

#[test]
fn a_reset_at_rest_forgets_the_history_so_old_echoes_are_refused() {
    let (mut core, holder) = core_with("holder");
    let reply = core.on_request(&request(holder, ControlAction::ResetToStart), at(1010));
    assert_eq!(reply.status, ReplyStatus::Rejected, "moving at 5 m/s");
    assert!(!core.take_reset());
    let mut stopped = car(5.0);
    stopped.world.speed = 0.0;
    core.record_state(at(1050), &stopped).unwrap();
    let reply = core.on_request(&request(holder, ControlAction::ResetToStart), at(1060));
    assert_eq!(reply.status, ReplyStatus::Accepted, "{}", reply.reason);
    assert!(core.take_reset(), "the caller puts the car back");
    assert!(!core.take_reset(), "once");
    let e = core
        .on_command(&command(holder, 1, 900, 0.0, false), at(1100))
        .unwrap_err();
    assert!(
        matches!(e, CommandError::Rejected(Rejection::UnknownEcho(_))),
        "{e:?}"
    );
    let mut at_start = car(0.0);
    at_start.world.speed = 0.0;
    core.record_state(at(1150), &at_start).unwrap();
    core.record_state(at(1200), &at_start).unwrap();
    core.on_command(&command(holder, 2, 1150, 0.0, false), at(1250))
        .unwrap();
}

#[test]
fn commands_from_a_station_without_the_lease_are_ignored_but_may_stop_the_car() {
    let (mut core, holder) = core_with("holder");
    let e = core
        .on_command(&command(("intruder", None), 1, 600, 1.0, false), at(1000))
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "station intruder does not hold the control lease (held by holder)"
    );
    assert_eq!(core.not_in_control(), 1);
    assert!(core.latest_command().is_none());
    core.on_command(&command(holder, 1, 600, 0.0, false), at(1000))
        .unwrap();
    assert_eq!(core.safety(at(1000)), SafetyState::Nominal);
    let _ = core.on_command(&command(("intruder", None), 2, 600, 0.0, true), at(1000));
    assert_eq!(core.safety(at(1000)), SafetyState::EStop, "latched");
    let step = core.control(at(1000), &car(5.0), 0.05);
    assert_eq!((step.controls.throttle, step.controls.brake), (0.0, 1.0));
}

#[test]
fn a_handover_keeps_the_car_driven_and_the_new_holder_s_commands_count_afresh() {
    let (mut core, a) = core_with("a");
    // In DC, so that the controls are the newest command's.
    core.on_request(
        &request(a, ControlAction::SetMode(ControlMode::Dc)),
        at(1000),
    );
    core.on_command(&command(a, 40, 600, 0.1, false), at(1000))
        .unwrap();
    let offer = ControlAction::OfferControl {
        to: Id::new("b").unwrap(),
        timeout: Duration::from_secs(5),
    };
    assert_eq!(
        core.on_request(&request(a, offer), at(1000)).status,
        ReplyStatus::Accepted
    );
    let accepted = core.on_request(
        &request(("b", None), ControlAction::AcceptControl),
        at(1000),
    );
    let b = ("b", accepted.lease);
    assert!(b.1.is_some() && b.1 != a.1);
    // The announcement shows the offer until it is taken up.
    let shown = core.announcement(at(1000), 5.0, "sim-sedan");
    assert_eq!(shown.offered_to, Some(Id::new("b").unwrap()));
    // b's first command, seq 1 of its own lease, drives at once.
    let taken = core.on_command(&command(b, 1, 650, -0.2, false), at(1000));
    assert!(taken.is_ok(), "{taken:?}");
    assert_eq!(core.safety(at(1000)), SafetyState::Nominal);
    let state = core.vehicle_state(at(1000), &car(5.0));
    assert_eq!(
        (state.controller_id, state.offered_to),
        (Some(Id::new("b").unwrap()), None)
    );
    let refused = core.on_command(&command(a, 41, 650, 0.1, false), at(1000));
    assert!(matches!(refused, Err(CommandError::NotInControl { .. })));
    // b's command drives the car: it steers right, a left.
    let step = core.control(at(1000), &car(5.0), 0.05);
    assert!(step.controls.steering < 0.0, "{step:?}");
}

#[test]
fn a_plan_is_stitched_to_the_one_before_only_within_the_limits() {
    let tight = Stitching {
        lateral_m: 1e-6,
        longitudinal_m: 1e-6,
    };
    for (limits, stitched) in [(Stitching::default(), 1), (tight, 0)] {
        let (mut core, s) = core_with("s");
        core.config.stitching = Some(limits);
        let mut ctra = Ctra::for_vehicle(&VehicleParams::default());
        // Steering left: the plan from 600 ms turns away from the
        // straight line the car drove (0.11 rad, 5.5 cm by 800 ms).
        let first = core
            .on_command(&command(s, 1, 600, 0.5, false), at(1000))
            .unwrap();
        let predicted = first.plan.predict(&mut ctra, None);
        core.take_plan(first.plan, predicted, at(1000)).unwrap();
        let planned = core.preview(at(800)).unwrap();
        assert!(planned.yaw > 0.1 && planned.y > 0.05, "{planned:?}");
        let second = core
            .on_command(&command(s, 2, 800, 0.5, false), at(1000))
            .unwrap();
        let predicted = second.plan.predict(&mut ctra, None);
        core.take_plan(second.plan, predicted, at(1000)).unwrap();
        assert_eq!(core.plans_stitched(), stitched);
        // The new plan starts where the old one had the car, or where
        // the car was.
        let start = core.preview(at(800)).unwrap();
        let expected = if stitched == 1 {
            planned
        } else {
            car(4.0).world
        };
        assert!(
            (start.x - expected.x).abs() < 1e-9
                && (start.y - expected.y).abs() < 1e-9
                && (start.yaw - expected.yaw).abs() < 1e-9,
            "{start:?} vs {expected:?}"
        );
    }
}

#[test]
fn dc_and_ptgc_switch_at_run_time() {
    let (mut core, s) = core_with("s");
    let accepted = core
        .on_command(&command(s, 1, 600, 0.5, false), at(1000))
        .unwrap();
    assert_eq!(accepted.command.delay, Duration::from_millis(400));
    plan_with_ctra(&mut core, accepted.plan).unwrap();
    // PTGC: the car is on the predicted straight line, so no steering.
    let ptgc = core.control(at(1000), &car(5.0), 0.05);
    assert_eq!(ptgc.mode, ControlMode::Ptgc);
    assert!(ptgc.controls.steering.abs() < 1e-6, "{ptgc:?}");
    let guidance = core.guidance().unwrap();
    assert_eq!(guidance.anchor, at(600));
    assert_eq!(guidance.delay, Duration::from_millis(400));
    assert!(
        (guidance.preview_point.x - 2.0).abs() < 1e-6,
        "{guidance:?}"
    );
    assert!(core.guidance().is_none(), "each plan is published once");
    let reply = core.on_request(
        &request(s, ControlAction::SetMode(ControlMode::Dc)),
        at(1000),
    );
    assert_eq!(reply.mode, ControlMode::Dc);
    // DC: the operator's steering, limited by the envelope's 1 rad/s over
    // 50 ms; its pedals.
    let dc = core.control(at(1050), &car(5.25), 0.05);
    assert_eq!(dc.mode, ControlMode::Dc);
    let params = VehicleParams::default();
    let before = ptgc.controls.steering * params.max_steer;
    assert!(
        (dc.controls.steering - (before + 0.05) / params.max_steer).abs() < 1e-9,
        "{dc:?}"
    );
    assert!(dc.clamped.by(Limit::SteerRate));
    assert_eq!(dc.controls.throttle, 0.2);
    let state = core.vehicle_state(at(1050), &car(5.25));
    assert_eq!(state.mode, ControlMode::Dc);
    assert_eq!(state.measured_delay, Some(Duration::from_millis(400)));
    assert_eq!(state.controller_id, Some(Id::new("s").unwrap()));
    state.validate().unwrap();
}

#[test]
fn one_forged_packet_cannot_lock_the_holder_out() {
    let (mut core, holder) = core_with("station1");
    core.on_command(&command(holder, 1, 600, 0.0, false), at(1000))
        .unwrap();
    // The holder's name, the largest seq, no token: refused before any
    // seq is looked at.
    let mut forged = command(("station1", None), 2, 600, 1.0, false);
    forged.seq = u64::MAX;
    let e = core.on_command(&forged, at(1000)).unwrap_err();
    assert!(matches!(e, CommandError::NotInControl { .. }), "{e}");
    core.on_command(&command(holder, 2, 650, 0.0, false), at(1010))
        .unwrap();
    // Nor does a forged mode switch or e-stop release do anything.
    let reply = core.on_request(
        &request(("station1", None), ControlAction::SetMode(ControlMode::Dc)),
        at(1020),
    );
    assert_eq!(reply.status, ReplyStatus::Rejected);
    assert_eq!(core.mode(), ControlMode::Ptgc);
}

#[test]
fn the_holder_learns_from_the_state_why_its_commands_are_refused() {
    let (mut core, holder) = core_with("s");
    // Echoes a state 1.6 s old: stale.
    let e = core
        .on_command(&command(holder, 1, 0, 0.0, false), at(1600))
        .unwrap_err();
    assert!(matches!(e, CommandError::Rejected(_)), "{e}");
    let state = core.vehicle_state(at(1600), &car(5.0));
    assert_eq!(state.holder_refusals, 1);
    assert!(
        state.holder_refusal.contains("stale"),
        "{}",
        state.holder_refusal
    );
    assert_eq!(state.boot_id, 7);
    state.validate().unwrap();
}

#[test]
fn a_plan_that_comes_back_late_drives_only_while_it_is_current() {
    let (mut core, s) = core_with("s");
    let first = core
        .on_command(&command(s, 1, 600, 0.0, false), at(1000))
        .unwrap();
    let second = core
        .on_command(&command(s, 2, 650, 0.0, false), at(1010))
        .unwrap();
    // Until a plan comes back, PTGC brakes.
    let waiting = core.control(at(1010), &car(5.0), 0.005);
    assert_eq!(waiting.controls.brake, 1.0, "{waiting:?}");
    plan_with_ctra(&mut core, second.plan).unwrap();
    assert_eq!(core.guidance().unwrap().anchor, at(650));
    // The older request comes back after the newer one: dropped.
    plan_with_ctra(&mut core, first.plan).unwrap();
    assert!(core.guidance().is_none(), "{core:?}");
    // The plan drives: the tracker's pedals.
    let tracking = core.control(at(1015), &car(5.0), 0.005);
    assert_eq!(
        tracking.tracking.unwrap().controls.brake,
        0.0,
        "{tracking:?}"
    );
    assert!(
        tracking.controls.brake < waiting.controls.brake,
        "{tracking:?}"
    );
    // A failed prediction is counted and leaves the plan.
    let third = core
        .on_command(&command(s, 3, 700, 0.0, false), at(1020))
        .unwrap();
    let e = core
        .take_plan(third.plan, Err(PredictError::EmptyHistory), at(1020))
        .unwrap_err();
    assert_eq!(e.to_string(), "the predictor's history is empty");
    assert_eq!(core.plan_failures(), 1);
    // Asked for under a lease that has ended: never drives the car.
    let fourth = core
        .on_command(&command(s, 4, 750, 0.0, false), at(1030))
        .unwrap();
    core.on_request(&request(s, ControlAction::Release), at(1030));
    plan_with_ctra(&mut core, fourth.plan).unwrap();
    assert!(core.guidance().is_none(), "{core:?}");
    assert_eq!(core.plan_failures(), 1);
}

/// A straight path from the anchor, turned `yaw` (rad) left of the car's
/// heading, at 5 m/s for 2 s.
fn turned(yaw: f64) -> Vec<Trajectory> {
    let points = (0..=20)
        .map(|i| {
            let t = f64::from(i) * 0.1;
            TrajectoryPoint {
                t,
                x: 5.0 * t * yaw.cos(),
                y: 5.0 * t * yaw.sin(),
                yaw,
                speed: 5.0,
            }
        })
        .collect();
    vec![Trajectory {
        probability: 1.0,
        points,
    }]
}

#[test]
fn a_plan_that_jumps_from_the_followed_one_is_refused_until_asked_for_long_enough() {
    let (mut core, s) = core_with("s");
    core.config.plan_limits = Some(PlanLimits {
        hold_s: 0.015,
        ..PlanLimits::default()
    });
    let first = core
        .on_command(&command(s, 1, 600, 0.0, false), at(1000))
        .unwrap();
    plan_with_ctra(&mut core, first.plan).unwrap();
    let followed = core.preview(at(1010)).unwrap();
    // The unfinished lap's jump: the preview's heading 0.61 rad away.
    let second = core
        .on_command(&command(s, 2, 650, 0.0, false), at(1010))
        .unwrap();
    let e = core
        .take_plan(second.plan, Ok(turned(0.61)), at(1010))
        .unwrap_err();
    assert!(
        matches!(e, PlanError::Refused(PlanRejection::PreviewJump { .. })),
        "{e}"
    );
    assert_eq!(
        core.preview(at(1010)),
        Some(followed),
        "the followed plan kept"
    );
    assert_eq!(core.plans_refused().0, [1, 0, 0]);
    assert_eq!(
        core.vehicle_state(at(1010), &car(5.0))
            .safeguards
            .preview_jumps,
        1
    );
    // Asked for again after the hold: the operator means it.
    let third = core
        .on_command(&command(s, 3, 700, 0.0, false), at(1030))
        .unwrap();
    core.take_plan(third.plan, Ok(turned(0.61)), at(1030))
        .unwrap();
    assert!(core.preview(at(1030)).unwrap().yaw > 0.6);
    assert_eq!(core.plans_refused().total(), 1);
    // In DC the car follows no plan: the same jump is taken, not counted.
    let reply = core.on_request(
        &request(s, ControlAction::SetMode(ControlMode::Dc)),
        at(1040),
    );
    assert_eq!(reply.status, ReplyStatus::Accepted);
    let fourth = core
        .on_command(&command(s, 4, 750, 0.0, false), at(1050))
        .unwrap();
    core.take_plan(fourth.plan, Ok(turned(0.0)), at(1050))
        .unwrap();
    assert_eq!(core.plans_refused().total(), 1);
}

#[test]
fn an_object_on_the_path_presses_the_emergency_brake_and_the_station_is_told() {
    let (mut core, s) = core_with("s");
    core.on_request(
        &request(s, ControlAction::SetMode(ControlMode::Dc)),
        at(1000),
    );
    core.on_command(&command(s, 1, 600, 0.0, false), at(1000))
        .unwrap();
    let moving = core.control(at(1000), &car(5.0), 0.005);
    assert!(!moving.emergency_brake);
    // The bumper 4.15 m from the wall, within the 5.88 m the car needs at
    // 5 m/s.
    // A wall across the lane 8 m ahead of the rear axle, on the road.
    let road = (0..24).flat_map(|i| (-4..=4).map(move |j| (i as f32 * 0.5, j as f32 * 0.5, 0.0)));
    let wall = (-10..=10).map(|i| (8.0, i as f32 * 0.1, 0.8));
    let wall: Vec<_> = road
        .chain(wall)
        .map(|(x, y, z)| Point3::new(x, y, z))
        .collect();
    let hit = core.on_scan(at(1000), &car(5.0), wall.iter().copied());
    assert!(hit.is_some_and(|d| (d - 4.15).abs() <= 0.25), "{hit:?}");
    let braking = core.control(at(1005), &car(5.0), 0.005);
    assert!(braking.emergency_brake);
    assert_eq!(
        (braking.controls.throttle, braking.controls.brake),
        (0.0, 1.0)
    );
    let state = core.vehicle_state(at(1005), &car(5.0));
    assert_eq!(state.safeguards.emergency_brakes, 1);
    assert!(
        state.safeguards.braking.starts_with("AEB: object 4."),
        "{}",
        state.safeguards.braking
    );
    state.validate().unwrap();
}

#[test]
fn a_car_at_walking_pace_past_its_plan_steers_by_the_operator_in_ptgc() {
    let (mut core, s) = core_with("s");
    let first = core
        .on_command(&command(s, 1, 600, -0.4, false), at(1000))
        .unwrap();
    plan_with_ctra(&mut core, first.plan).unwrap();
    // At speed on the plan: the tracker steers.
    let tracked = core.control(at(1000), &car(5.0), 0.01);
    assert!(tracked.tracking.is_some());
    // Stopped 40 m further on, all of the plan behind it: the operator's
    // steering (-0.4), reached at the envelope's rate.
    let mut stopped = car(45.0);
    stopped.world.speed = 0.5;
    let mut step = core.control(at(1010), &stopped, 0.01);
    for k in 2..=100 {
        step = core.control(at(1000 + 10 * k), &stopped, 0.01);
    }
    assert!(step.tracking.is_none());
    assert!((step.controls.steering + 0.4).abs() < 1e-9, "{step:?}");
}

#[test]
fn held_short_of_an_object_the_holder_backs_away_in_reverse_and_the_brake_watches_behind() {
    let (mut core, s) = core_with("s");
    let first = core
        .on_command(&command(s, 1, 600, 0.0, false), at(1000))
        .unwrap();
    plan_with_ctra(&mut core, first.plan).unwrap();
    // The road around the car, a wall 0.5 m ahead of the front bumper and,
    // from `behind` on, one behind it.
    let front = CollisionConfig::for_vehicle(&VehicleParams::default())
        .footprint
        .front_m as f32;
    let scan = |behind: Option<f32>| -> Vec<Point3<f32>> {
        let road =
            (-40..40).flat_map(|i| (-8..=8).map(move |j| (i as f32 * 0.5, j as f32 * 0.5, 0.0)));
        let walls = [Some(front + 0.5), behind].into_iter().flatten();
        let walls = walls.flat_map(|x| (-15..=15).map(move |i| (x, i as f32 * 0.1, 0.8)));
        road.chain(walls)
            .map(|(x, y, z)| Point3::new(x, y, z))
            .collect()
    };
    let mut rest = car(0.0);
    rest.world.speed = 0.0;
    for k in 21..=146 {
        core.record_state(at(k * 50), &rest).unwrap();
    }
    core.on_scan(at(1000), &rest, scan(None));
    assert!(core.control(at(1000), &rest, 0.01).emergency_brake);
    // Forwards, the brake is pressed again by the next scan however long
    // it has held.
    core.on_command(&command(s, 2, 4000, 0.0, false), at(4100))
        .unwrap();
    core.on_scan(at(4150), &rest, scan(None));
    assert!(core.control(at(4150), &rest, 0.01).emergency_brake);
    assert_eq!(core.emergency_brake().events(), 2);
    // In reverse, in PTGC too, the operator's own command backs the car
    // up, and the wall ahead is not on its path.
    let back = Command {
        reverse: true,
        ..command(s, 3, 7100, 0.3, false)
    };
    core.on_command(&back, at(7200)).unwrap();
    let step = core.control(at(7200), &rest, 0.01);
    assert!(step.tracking.is_none());
    assert!(step.controls.reverse);
    core.on_scan(at(7250), &rest, scan(None));
    let backing = core.control(at(7250), &rest, 0.01);
    assert!(!backing.emergency_brake, "nothing behind");
    assert!(backing.controls.throttle > 0.0);
    // Rolling backwards towards a wall 1 m behind the rear bumper: braked,
    // and the station is told it was behind.
    let rear = CollisionConfig::for_vehicle(&VehicleParams::default())
        .footprint
        .rear_m as f32;
    let mut rolling = rest;
    rolling.world.speed = -1.0;
    core.on_scan(at(7300), &rolling, scan(Some(rear - 1.0)));
    assert!(core.control(at(7300), &rolling, 0.01).emergency_brake);
    let state = core.vehicle_state(at(7300), &rolling);
    assert!(
        state.safeguards.braking.contains("m behind on the path"),
        "{}",
        state.safeguards.braking
    );
}
