//! Closed-loop tests of the tracker on the rapier car, with a known path as
//! the "prediction": from the anchor's nearest point on a lane, the lane at
//! a set speed, in the anchor frame. The aligner holds the state history, so
//! the anchor can be s(t − t_d) as in PTGC.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::time::Duration;

use nalgebra::{Point2, Vector2};
use protocol::{Trajectory, TrajectoryPoint, VehicleStamp};

use road::{Centerline, RoadNetwork, Segment};
use vehicle_control::PlanarState;
use vehicle_control::aligner::{Aligner, AlignerConfig};
use vehicle_control::history::CommandInput;
use vehicle_control::history::StateSample;
use vehicle_control::stanley::{Longitudinal, Stanley, StanleyConfig};
use vehicle_control::vehicle::VehicleParams;
use vehicle_sim::{Sim, SimConfig, SimEvent, VehicleSnapshot};

/// Physics steps per 20 Hz control period at 200 Hz.
const STEPS_PER_CONTROL: usize = 10;

fn network(segments: Vec<Segment>) -> RoadNetwork {
    RoadNetwork::single_road(segments, vec![])
}

fn planar(s: &VehicleSnapshot) -> PlanarState {
    PlanarState {
        x: s.position.x,
        y: s.position.y,
        yaw: s.yaw,
        speed: s.speed,
    }
}

fn stamp(time_s: f64) -> VehicleStamp {
    VehicleStamp::from_nanos((time_s * 1e9).round() as u64)
}

/// The lane `offset` left of `line`, driven at `speed` from the point
/// nearest `anchor` (world), as a 2 s trajectory in the anchor frame.
fn lane_trajectory(line: &Centerline, offset: f64, speed: f64, anchor: &PlanarState) -> Trajectory {
    let mut s = line.project(&Point2::new(anchor.x, anchor.y)).s;
    let points = (0..=20)
        .map(|k| {
            let t = 0.1 * f64::from(k);
            let p = line.point_at(s, offset);
            let (_, heading) = line.pose_at(s);
            let local = PlanarState {
                x: p.x,
                y: p.y,
                yaw: heading,
                speed,
            }
            .in_frame_of(anchor);
            // Arc length of the reference line per metre of lane.
            s += speed * 0.1 / (1.0 - line.curvature_at(s) * offset);
            TrajectoryPoint {
                t,
                x: local.x,
                y: local.y,
                yaw: local.yaw,
                speed,
            }
        })
        .collect();
    Trajectory {
        probability: 1.0,
        points,
    }
}

/// One physics step's record: time, arc length, rear- and front-axle
/// offsets from the lane followed (positive: left of it), speed.
#[derive(Debug, Clone, Copy)]
struct Record {
    time: f64,
    s: f64,
    rear: f64,
    front: f64,
    speed: f64,
}

/// The rapier car, its state history and the tracker, at 20 Hz.
struct Loop {
    sim: Sim,
    line: Centerline,
    aligner: Aligner,
    stanley: Stanley,
    records: Vec<Record>,
}

impl Loop {
    fn new(network: RoadNetwork, start_lane: u32, gain: f64) -> Self {
        let config = SimConfig {
            start_lane,
            start_s: 5.0,
            ..SimConfig::default()
        };
        let sim = Sim::new(network, config).unwrap();
        let line = sim.centerlines()[0].clone();
        // Eq. 19 is the law's without the yaw-rate damping.
        let stanley = Stanley::new(StanleyConfig {
            gain,
            yaw_damping: 0.0,
            longitudinal: Longitudinal::FollowSpeed { gain: 0.5 },
            ..StanleyConfig::for_vehicle(&sim.config().vehicle)
        })
        .unwrap();
        Self {
            sim,
            line,
            aligner: Aligner::new(AlignerConfig::default()),
            stanley,
            records: Vec::new(),
        }
    }

    /// Drives along the lane `offset` left of the first road's reference
    /// line at `speed`, the trajectory anchored at s(t − delay), for
    /// `duration` seconds, recording every physics step.
    fn drive(&mut self, offset: f64, speed: f64, delay: Duration, duration: f64) {
        let wheelbase = self.sim.config().vehicle.wheelbase;
        let end = self.sim.time() + duration;
        while self.sim.time() < end - 1e-9 {
            let now = self.sim.snapshot();
            let now_stamp = stamp(now.time);
            self.aligner
                .record_state(StateSample {
                    stamp: now_stamp,
                    world: planar(&now),
                })
                .unwrap();
            let oldest = self.aligner.states().next().unwrap().stamp;
            let anchor_stamp = VehicleStamp::from_nanos(
                now_stamp
                    .as_nanos()
                    .saturating_sub(delay.as_nanos() as u64)
                    .max(oldest.as_nanos()),
            );
            let anchor = self.aligner.state_at(anchor_stamp).unwrap();
            let trajectory = lane_trajectory(&self.line, offset, speed, &anchor);
            let t_d = now_stamp.checked_since(anchor_stamp).unwrap();
            let pedals = CommandInput {
                steering: 0.0,
                throttle: 0.0,
                brake: 0.0,
                reverse: false,
            };
            let tracking = self
                .stanley
                .track(
                    &trajectory,
                    t_d,
                    &planar(&now).in_frame_of(&anchor),
                    now.yaw_rate,
                    &pedals,
                    STEPS_PER_CONTROL as f64 / f64::from(self.sim.config().physics_hz),
                )
                .unwrap();
            for _ in 0..STEPS_PER_CONTROL {
                self.sim.step(tracking.controls);
                let car = self.sim.snapshot();
                let front = car.position + Vector2::new(car.yaw.cos(), car.yaw.sin()) * wheelbase;
                let rear = self.line.project(&car.position);
                self.records.push(Record {
                    time: car.time,
                    s: rear.s,
                    rear: rear.offset - offset,
                    front: self.line.project(&front).offset - offset,
                    speed: car.speed,
                });
            }
        }
    }

    fn assert_stayed_on_the_road(&mut self) {
        let events = self.sim.take_events();
        assert!(
            !events.iter().any(|e| matches!(
                e,
                SimEvent::LeftRoad { .. }
                    | SimEvent::Collision { .. }
                    | SimEvent::CurbStrike { .. }
            )),
            "{events:?}"
        );
    }
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    (sum / n as f64).sqrt()
}

/// Least-squares decay rate of |e| over the records where 0.05 < |e| < 0.8
/// (past the actuators' first response, above the noise floor).
fn decay_rate(records: &[Record]) -> f64 {
    let pts: Vec<(f64, f64)> = records
        .iter()
        .take_while(|r| r.front.abs() > 0.05)
        .filter(|r| r.front.abs() < 0.8)
        .map(|r| (r.time, r.front.abs().ln()))
        .collect();
    let n = pts.len() as f64;
    let (mt, ml) = pts
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
    let (cov, var) = pts.iter().fold((0.0, 0.0), |(c, v), p| {
        (c + (p.0 - mt) * (p.1 - ml), v + (p.0 - mt) * (p.0 - mt))
    });
    -cov / var
}

#[test]
fn the_lateral_error_decays_exponentially_at_rate_k_on_a_straight() {
    for gain in [1.0, 2.0] {
        let mut run = Loop::new(network(vec![Segment::Straight(500.0)]), 1, gain);
        let lane = run.sim.network().roads[0]
            .cross_section
            .forward_lane_center(1);
        run.drive(lane, 8.0, Duration::ZERO, 8.0);
        let settled = run.records.last().unwrap().front;
        assert!(settled.abs() < 0.02, "settled at {settled} m");
        // The path steps 1 m to the left.
        run.records.clear();
        run.drive(lane + 1.0, 8.0, Duration::ZERO, 6.0);
        run.assert_stayed_on_the_road();
        let e0 = run.records[0].front;
        assert!((e0 + 1.0).abs() < 0.05, "starts 1 m off: {e0}");
        let rate = decay_rate(&run.records);
        let t0 = run.records[0].time;
        let worst = run
            .records
            .iter()
            .map(|r| (r.front - e0 * (-gain * (r.time - t0)).exp()).abs())
            .fold(0.0, f64::max);
        let overshoot = run.records.iter().map(|r| r.front).fold(f64::MIN, f64::max);
        println!(
            "k = {gain}: fitted decay rate {rate:.3} 1/s, worst |e − e0·exp(−kt)| {worst:.3} m, overshoot {overshoot:.3} m"
        );
        assert!((rate - gain).abs() < 0.25 * gain, "k = {gain}: rate {rate}");
        // The actuators' lag (80 ms) and the 20 Hz control period delay the
        // response; eq. 19 ignores both.
        assert!(worst < 0.2, "k = {gain}: worst deviation {worst}");
        assert!(overshoot < 0.05, "k = {gain}: overshoot {overshoot}");
    }
}

#[test]
fn it_holds_a_17_m_arc_at_8_m_s() {
    // Lane 0 is 1.75 m right of the reference line: a left arc of 15.25 m
    // puts its centre on R = 17 m.
    let road = network(vec![
        Segment::Straight(60.0),
        Segment::Arc {
            radius: 15.25,
            angle_deg: 180.0,
        },
        Segment::Straight(60.0),
    ]);
    let mut run = Loop::new(road, 0, 1.5);
    let lane = run.sim.network().roads[0]
        .cross_section
        .forward_lane_center(0);
    run.drive(lane, 8.0, Duration::ZERO, 22.0);
    run.assert_stayed_on_the_road();
    let arc_end = 60.0 + 15.25 * std::f64::consts::PI;
    let on_arc: Vec<&Record> = run
        .records
        .iter()
        .filter(|r| (60.0..arc_end).contains(&r.s))
        .collect();
    assert!(on_arc.len() > 1000, "{} steps on the arc", on_arc.len());
    let worst = on_arc.iter().map(|r| r.rear.abs()).fold(0.0, f64::max);
    let speed = on_arc.iter().map(|r| r.speed).sum::<f64>() / on_arc.len() as f64;
    println!("R = 17 m at {speed:.2} m/s: worst rear-axle lateral error {worst:.3} m");
    assert!((speed - 8.0).abs() < 0.3, "speed {speed}");
    assert!(worst < 0.3, "worst {worst}");
}

/// Straight, left R 30, straight, right R 25, straight, left R 17,
/// straight (lane radii; lane 0, 1.75 m right of the reference line).
fn known_path() -> RoadNetwork {
    let arc = |lane_radius: f64, angle_deg: f64| Segment::Arc {
        radius: lane_radius - 1.75 * angle_deg.signum(),
        angle_deg,
    };
    network(vec![
        Segment::Straight(60.0),
        arc(30.0, 90.0),
        Segment::Straight(30.0),
        arc(25.0, -90.0),
        Segment::Straight(30.0),
        arc(17.0, 90.0),
        Segment::Straight(60.0),
    ])
}

fn known_path_rms(delay: Duration) -> (f64, f64, f64) {
    let speed = 30.0 / 3.6;
    let mut run = Loop::new(known_path(), 0, 1.5);
    let lane = run.sim.network().roads[0]
        .cross_section
        .forward_lane_center(0);
    let length = run.line.length();
    run.drive(lane, speed, delay, 34.0);
    run.assert_stayed_on_the_road();
    // From the end of the first straight's run-up to 20 m before the end.
    let measured: Vec<&Record> = run
        .records
        .iter()
        .filter(|r| r.s > 40.0 && r.s < length - 20.0)
        .collect();
    let last = measured.last().unwrap().s;
    assert!(last > length - 25.0, "got to s = {last} of {length}");
    let mean_speed = measured.iter().map(|r| r.speed).sum::<f64>() / measured.len() as f64;
    let worst = measured.iter().map(|r| r.rear.abs()).fold(0.0, f64::max);
    (rms(measured.iter().map(|r| r.rear)), worst, mean_speed)
}

#[test]
fn it_tracks_a_known_path_at_30_km_h_within_10_cm_rms() {
    for delay_ms in [0, 500] {
        let (rms, worst, speed) = known_path_rms(Duration::from_millis(delay_ms));
        println!(
            "known path at 30 km/h, t_d = {delay_ms} ms: lateral RMS {rms:.4} m, worst {worst:.3} m, mean speed {speed:.2} m/s"
        );
        assert!((speed - 30.0 / 3.6).abs() < 0.3, "speed {speed}");
        assert!(rms <= 0.1, "t_d = {delay_ms} ms: RMS {rms}");
    }
}

/// The whole vehicle side on the rapier car: a scripted operator (the
/// lane follower) sees each state `one_way` late, its commands arrive
/// `one_way` late; the aligner measures t_d and pairs each command with
/// s(t − t_d). PTGC: CTRA (turn rate from the operator's steering) from the
/// anchor, first t_d cut, Stanley; DC: the delayed command drives the car.
/// Returns the rear axle's lateral RMS error, its worst, the mean measured
/// t_d and whether the car stayed on the road.
fn teleoperate(
    ptgc: bool,
    tracker: impl Fn(&VehicleParams) -> StanleyConfig,
    one_way: Duration,
    duration: f64,
) -> (f64, f64, f64, bool) {
    use protocol::{Command, Echo, Id, StationStamp};
    use vehicle_control::predictor::{Ctra, Horizon, Predictor, TurnRate};
    use vehicle_sim::driver::LaneFollower;

    let mut sim = Sim::new(
        known_path(),
        SimConfig {
            start_lane: 0,
            start_s: 5.0,
            ..SimConfig::default()
        },
    )
    .unwrap();
    let params = sim.config().vehicle;
    let line = sim.centerlines()[0].clone();
    let lane = sim.network().roads[0].cross_section.forward_lane_center(0);
    let operator = LaneFollower {
        lane_offset: lane,
        cruise_speed: 8.0,
        max_lateral_accel: 3.0,
    };
    let mut aligner = Aligner::new(AlignerConfig::default());
    let mut ctra = Ctra {
        turn_rate: TurnRate::Command {
            max_steer: params.max_steer,
            wheelbase: params.wheelbase,
        },
        ..Ctra::default()
    };
    let mut stanley = Stanley::new(tracker(&params)).unwrap();
    let control_dt = STEPS_PER_CONTROL as f64 / f64::from(sim.config().physics_hz);
    let station = Id::new("station").unwrap();
    let one_way_ns = one_way.as_nanos() as u64;
    // In flight: (arrival, state) to the station, (arrival, command) back.
    let mut states_in_flight: std::collections::VecDeque<(u64, VehicleSnapshot)> =
        std::collections::VecDeque::new();
    let mut commands_in_flight: std::collections::VecDeque<(u64, Command)> =
        std::collections::VecDeque::new();
    let mut shown: Option<VehicleSnapshot> = None;
    let mut latest = None;
    let mut seq = 0;
    let mut errors = Vec::new();
    let mut delays = Vec::new();
    let mut controls = vehicle_control::vehicle::Controls {
        brake: 1.0,
        ..Default::default()
    };
    while sim.time() < duration {
        let car = sim.snapshot();
        let now = stamp(car.time);
        aligner
            .record_state(StateSample {
                stamp: now,
                world: planar(&car),
            })
            .unwrap();
        states_in_flight.push_back((now.as_nanos() + one_way_ns, car));
        // The station: show what has arrived, answer it.
        while states_in_flight
            .front()
            .is_some_and(|(at, _)| *at <= now.as_nanos())
        {
            shown = states_in_flight.pop_front().map(|(_, s)| s);
        }
        if let Some(view) = &shown {
            let c = operator.controls(&params, &line, view);
            seq += 1;
            commands_in_flight.push_back((
                now.as_nanos() + one_way_ns,
                Command {
                    station_id: station.clone(),
                    seq,
                    station_stamp: StationStamp::from_nanos(now.as_nanos() + 7_000_000_000),
                    steering: c.steering,
                    throttle: c.throttle,
                    brake: c.brake,
                    echo: Some(Echo {
                        vehicle_stamp: stamp(view.time),
                        held: Duration::ZERO,
                    }),
                    e_stop: false,
                    deadman: true,
                    lease: None,
                    reverse: false,
                },
            ));
        }
        // The vehicle: take what has arrived.
        while commands_in_flight
            .front()
            .is_some_and(|(at, _)| *at <= now.as_nanos())
        {
            if let Some((_, cmd)) = commands_in_flight.pop_front() {
                let aligned = aligner.on_command(&cmd, now).unwrap();
                delays.push(aligned.delay.as_secs_f64());
                latest = Some(aligned);
            }
        }
        if let Some(aligned) = &latest {
            controls = if ptgc {
                let input = aligner.predictor_input(aligned);
                let trajectory = ctra
                    .predict(&input, None, &Horizon::default())
                    .unwrap()
                    .remove(0);
                let t_d = now.checked_since(aligned.anchor.stamp).unwrap();
                let current = planar(&car).in_frame_of(&aligned.anchor.world);
                stanley
                    .track(
                        &trajectory,
                        t_d,
                        &current,
                        car.yaw_rate,
                        &aligned.input,
                        control_dt,
                    )
                    .unwrap()
                    .controls
            } else {
                vehicle_control::vehicle::Controls {
                    steering: aligned.input.steering,
                    throttle: aligned.input.throttle,
                    brake: aligned.input.brake,
                    reverse: false,
                }
            };
        }
        for _ in 0..STEPS_PER_CONTROL {
            sim.step(controls);
        }
        let p = sim.snapshot().position;
        let projection = line.project(&p);
        if projection.s > 40.0 && projection.s < line.length() - 20.0 {
            errors.push(projection.offset - lane);
        }
    }
    let on_road = !sim
        .take_events()
        .iter()
        .any(|e| matches!(e, SimEvent::LeftRoad { .. } | SimEvent::Collision { .. }));
    let worst = errors.iter().map(|e| e.abs()).fold(0.0, f64::max);
    let mean_delay = delays.iter().sum::<f64>() / delays.len() as f64;
    (rms(errors.into_iter()), worst, mean_delay, on_road)
}

#[test]
fn ptgc_with_ctra_beats_direct_control_under_delay_on_the_rapier_car() {
    // The lane follower does not adapt to delay at all. At 300 ms one way
    // (t_d 600 ms) DC loses the lane with it, and so does PTGC with the
    // shipped tracker, whose yaw-rate damping (chosen with operators that
    // adapt, `lab/results/tracker/`) gives up part of the lead that the
    // old stiff tracker (k 1.5, no damping) had: there PTGC held the lane
    // to 0.25 m RMS. 200 ms one way is the level where the comparison
    // says something of the tracker.
    for one_way_ms in [0, 200] {
        let one_way = Duration::from_millis(one_way_ms);
        let dc = teleoperate(false, StanleyConfig::for_vehicle, one_way, 36.0);
        let ptgc = teleoperate(true, StanleyConfig::for_vehicle, one_way, 36.0);
        for (name, (rms, worst, t_d, on_road)) in [("DC", dc), ("PTGC/CTRA", ptgc)] {
            println!(
                "{name} one-way {one_way_ms} ms (mean t_d {:.0} ms): lateral RMS {rms:.6} m, worst {worst:.3} m, on road {on_road}",
                t_d * 1e3
            );
        }
        if one_way_ms == 0 {
            // t_d = 0: the preview point is the car, e = 0 and θ_e is the
            // kinematic angle of the operator's steering, so without the
            // yaw-rate damping PTGC is DC up to the chord curvature of
            // CTRA's first 0.1 s (relative error (ω·0.1 s)²/24).
            let undamped = |params: &VehicleParams| StanleyConfig {
                yaw_damping: 0.0,
                ..StanleyConfig::for_vehicle(params)
            };
            let plain = teleoperate(true, undamped, one_way, 36.0);
            assert!((dc.0 - plain.0).abs() < 0.005, "{dc:?} vs {plain:?}");
            // The damping leads the car's turn rate towards the one the
            // operator steers for, which the lane follower (made for the
            // car's own lag) answers a few centimetres differently.
            assert!((dc.0 - ptgc.0).abs() < 0.05, "{dc:?} vs {ptgc:?}");
        } else {
            assert!(ptgc.3, "PTGC left the road at {one_way_ms} ms one way");
            assert!(ptgc.0 < 0.25 && ptgc.0 < dc.0 / 2.0, "{dc:?} vs {ptgc:?}");
        }
    }
}

/// Drives with the lane follower's commands through the safety gate until
/// `cut_at` seconds, then sends nothing: returns the car's speed when the
/// commands stopped, the distance it then travelled, the gate's states in
/// order of appearance after the cut, and whether it stayed on the road.
fn stop_when_commands_end(
    mode: protocol::ControlMode,
    cut_at: f64,
) -> (f64, f64, Vec<protocol::SafetyState>, bool) {
    use protocol::{Command, ControlAction, ControlRequest, Id, LeaseToken, StationStamp};
    use vehicle_control::gate::{GateConfig, SafetyGate};
    use vehicle_sim::driver::LaneFollower;

    let network = network(vec![Segment::Straight(400.0)]);
    let lane = network.roads[0].cross_section.forward_lane_center(1);
    let mut sim = Sim::new(network, SimConfig::default()).unwrap();
    let line = sim.centerlines()[0].clone();
    let params = sim.config().vehicle;
    let driver = LaneFollower {
        lane_offset: lane,
        cruise_speed: 12.0,
        max_lateral_accel: 3.0,
    };
    let config = GateConfig::for_vehicle(&params);
    let mut gate = SafetyGate::new(config, mode);
    let station = Id::new("station").unwrap();
    let (reply, _) = gate.on_request(
        &ControlRequest {
            station_id: station.clone(),
            request_id: 1,
            action: ControlAction::Claim,
            lease: None,
        },
        stamp(0.0),
        LeaseToken::new(0x1ea5e).unwrap(),
        0.0,
    );
    let lease = reply.lease;
    let dt = 1.0 / f64::from(sim.config().physics_hz);
    let mut cut = None;
    let mut states = Vec::new();
    let mut step = 0u64;
    while sim.time() < cut_at + 15.0 {
        let now = stamp(sim.time());
        let car = sim.snapshot();
        let wanted = driver.controls(&params, &line, &car);
        if sim.time() < cut_at {
            if step.is_multiple_of(STEPS_PER_CONTROL as u64) {
                gate.on_command(
                    &Command {
                        station_id: station.clone(),
                        seq: step,
                        station_stamp: StationStamp::from_nanos(0),
                        steering: wanted.steering,
                        throttle: wanted.throttle,
                        brake: wanted.brake,
                        echo: None,
                        e_stop: false,
                        deadman: true,
                        lease,
                        reverse: false,
                    },
                    now,
                );
            }
        } else if cut.is_none() {
            cut = Some((car.speed, car.position));
        }
        let motion = vehicle_control::gate::Motion {
            speed: car.speed,
            accel: car.accel,
        };
        let out = gate.apply(now, wanted, motion, dt, false);
        if cut.is_some() && states.last() != Some(&out.state) {
            states.push(out.state);
        }
        sim.step(out.controls);
        step += 1;
    }
    let (speed, from) = cut.unwrap();
    let end = sim.snapshot();
    assert!(end.speed.abs() < 0.05, "at rest: {} m/s", end.speed);
    let off_road = sim
        .take_events()
        .iter()
        .any(|e| matches!(e, SimEvent::LeftRoad { .. }));
    (speed, (end.position - from).norm(), states, !off_road)
}

#[test]
fn when_commands_stop_the_car_comes_to_rest_within_the_configured_distance() {
    use protocol::{ControlMode, SafetyState};
    let config = vehicle_control::gate::GateConfig::for_vehicle(&VehicleParams::default());
    for mode in [ControlMode::Ptgc, ControlMode::Dc] {
        let (speed, distance, states, on_road) = stop_when_commands_end(mode, 8.0);
        let bound = config.stop_distance(speed);
        eprintln!(
            "{mode:?}: from {speed:.2} m/s stopped in {distance:.1} m (bound {bound:.1} m), {states:?}"
        );
        assert!(speed > 8.0, "was driving: {speed}");
        assert!(distance <= bound, "{distance} m > {bound} m");
        // Every stage shows; at last the silent station's lease lapses.
        assert_eq!(
            states,
            vec![
                SafetyState::Nominal,
                SafetyState::Degraded,
                SafetyState::MinimalRiskStop,
                SafetyState::Idle
            ],
        );
        assert!(on_road);
    }
}
