//! Lock-step runs of the whole loop with no networking: the vehicle's
//! control core ([`vehicle_agent::control::agent::AgentCore`]) on the
//! simulated car, the station's core
//! ([`operator_station::station::StationCore`]) with the simulated operator,
//! and a delay line each way (netem's delay processes, constant or
//! variable), all stepped in simulated time. These are the cores the
//! networked binaries use.
//!
//! One run is one lap of a participant in DC or PTGC at one delay, measured
//! with the paper's metrics ([`operator_station::metrics`]). [`table`] runs
//! a cohort over the paper's delay levels.

pub mod table;

use std::collections::VecDeque;
use std::time::Duration;

use netem::delay::{DelayProcess, DelaySpec};
use operator_station::metrics::{LapMetrics, LapRecorder, Sample};
use operator_station::operator::{Participant, SimulatedOperator};
use operator_station::station::StationCore;
use protocol::{
    Command, ControlAction, ControlMode, Id, ReplyStatus, StationStamp, VehicleStamp, VehicleState,
};
use road::RoadNetwork;
use vehicle_agent::control::agent::{AgentConfig, AgentCore, CarState, CommandError};
use vehicle_agent::control::predictor::{Ctra, TurnRate};
use vehicle_agent::sim::{Sim, SimConfig, SimEvent, VehicleSnapshot};

/// One lock-step run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The road; the operator drives the first road.
    pub network: RoadNetwork,
    /// The forward lane driven (0: next to the reference line).
    pub lane: u32,
    /// DC or PTGC.
    pub mode: ControlMode,
    /// Delay of the commands, station → vehicle (one way).
    pub uplink: DelaySpec,
    /// Delay of the states, vehicle → station (one way).
    pub downlink: DelaySpec,
    /// Who drives.
    pub participant: Participant,
    /// Seeds the operator's motor noise and the delay processes.
    pub seed: u64,
    /// The station's clock runs this far ahead of the vehicle's (the cores
    /// must not depend on synchronised clocks).
    pub station_clock_offset: Duration,
    /// States and commands per second.
    pub control_hz: u32,
    /// Give up after this long in simulated time, s.
    pub time_limit: f64,
}

impl RunConfig {
    /// One lap of the paper's test road in its inner forward lane (next to
    /// the centre line, the opposing lanes beside it), with a
    /// constant loop delay `round_trip` split evenly between the two ways.
    pub fn paper(mode: ControlMode, round_trip: Duration, participant: Participant) -> Self {
        let one_way = DelaySpec::Constant {
            delay: round_trip / 2,
        };
        Self {
            network: RoadNetwork::paper_test_road(),
            lane: 0,
            mode,
            uplink: one_way.clone(),
            downlink: one_way,
            participant,
            seed: 1,
            station_clock_offset: Duration::from_secs(7),
            control_hz: 20,
            time_limit: 300.0,
        }
    }
}

/// Why a run could not be made.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    /// The simulation refused the road or its configuration.
    #[error("simulation: {0}")]
    Sim(#[from] vehicle_agent::sim::SimError),
    /// The configuration is inconsistent.
    #[error("run configuration: {0}")]
    Config(String),
}

/// One accepted command's delays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayRecord {
    /// t_d as the vehicle measured it.
    pub measured: Duration,
    /// What the two delay lines injected: the echoed state's way down plus
    /// the command's way up.
    pub injected: Duration,
    /// How long the station had shown the echoed state before sending.
    pub held: Duration,
}

/// What a run gave.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// The lap's metrics.
    pub metrics: LapMetrics,
    /// The delays of every accepted command.
    pub delays: Vec<DelayRecord>,
    /// Commands the vehicle did not accept.
    pub rejected: u64,
    /// Simulated time, s.
    pub sim_time: f64,
}

impl RunResult {
    /// Mean measured t_d, s.
    pub fn mean_delay(&self) -> f64 {
        let n = self.delays.len().max(1) as f64;
        self.delays
            .iter()
            .map(|d| d.measured.as_secs_f64())
            .sum::<f64>()
            / n
    }
}

/// A one-way link: items leave in the order they came (as over TCP), each
/// when its sampled delay has passed and not before the one ahead of it.
struct DelayLine<T> {
    process: DelayProcess,
    /// (release, sent, item).
    queue: VecDeque<(u64, u64, T)>,
    last_release: u64,
}

impl<T> DelayLine<T> {
    fn new(spec: &DelaySpec, seed: u64) -> Self {
        Self {
            process: DelayProcess::new(spec, seed),
            queue: VecDeque::new(),
            last_release: 0,
        }
    }

    /// Sends `item` at `now_ns`; returns the delay it will have.
    fn send(&mut self, now_ns: u64, item: T) -> Duration {
        let delay = self.process.sample(Duration::from_nanos(now_ns)).delay;
        let release = (now_ns + delay.as_nanos() as u64).max(self.last_release);
        self.last_release = release;
        self.queue.push_back((release, now_ns, item));
        Duration::from_nanos(release - now_ns)
    }

    /// The next item due at `now_ns`, with the delay it had.
    fn receive(&mut self, now_ns: u64) -> Option<(T, Duration)> {
        if self.queue.front()?.0 <= now_ns {
            self.queue
                .pop_front()
                .map(|(release, sent, item)| (item, Duration::from_nanos(release - sent)))
        } else {
            None
        }
    }
}

fn tilt(s: &VehicleSnapshot) -> f64 {
    let up = s.world_from_vehicle.rotation * nalgebra::Vector3::z();
    up.z.clamp(-1.0, 1.0).acos()
}

fn id(name: &str) -> Result<Id, LabError> {
    Id::new(name).map_err(|e| LabError::Config(e.to_string()))
}

/// Runs one lap.
pub fn run(config: &RunConfig) -> Result<RunResult, LabError> {
    let mut sim = Sim::new(
        config.network.clone(),
        SimConfig {
            start_lane: config.lane,
            ..SimConfig::default()
        },
    )?;
    let physics_hz = sim.config().physics_hz;
    if config.control_hz == 0 || !physics_hz.is_multiple_of(config.control_hz) {
        return Err(LabError::Config(format!(
            "control_hz {} must divide the physics rate {physics_hz} Hz",
            config.control_hz
        )));
    }
    let params = sim.config().vehicle;
    let line = sim.centerlines()[0].clone();
    let lane_offset = sim.network().roads[0]
        .cross_section
        .forward_lane_center(config.lane);

    let vehicle_id = id("sim-car")?;
    let mut core = AgentCore::new(
        AgentConfig {
            mode: config.mode,
            ..AgentConfig::for_vehicle(vehicle_id.clone(), &params)
        },
        Box::new(Ctra {
            turn_rate: TurnRate::Command {
                max_steer: params.max_steer,
                wheelbase: params.wheelbase,
            },
            ..Ctra::default()
        }),
    )
    .map_err(|e| LabError::Config(e.to_string()))?;
    let mut station = StationCore::new(id("lab-station")?, vehicle_id);
    let mut operator = SimulatedOperator::new(
        config.participant.clone(),
        line.clone(),
        lane_offset,
        params.max_steer,
        config.seed,
    );
    let mut recorder = LapRecorder::new(line, lane_offset);
    let mut down: DelayLine<VehicleState> =
        DelayLine::new(&config.downlink, config.seed.wrapping_mul(2));
    let mut up: DelayLine<Command> =
        DelayLine::new(&config.uplink, config.seed.wrapping_mul(2) + 1);
    // Which downlink delay each state had, by stamp, for the records.
    let mut state_delays: VecDeque<(VehicleStamp, Duration)> = VecDeque::new();

    // The vehicle's clock starts at 1 s, the station's is ahead by the offset.
    let vehicle_epoch = 1_000_000_000u64;
    let offset = config.station_clock_offset.as_nanos() as u64;
    let dt_ns = 1_000_000_000 / u64::from(physics_hz);
    let dt = 1.0 / f64::from(physics_hz);
    let period = u64::from(physics_hz / config.control_hz);
    // The station ticks between the vehicle's publications, not with them.
    let station_phase = period / 3;

    let now0 = VehicleStamp::from_nanos(vehicle_epoch);
    for action in [ControlAction::Claim, ControlAction::SetMode(config.mode)] {
        let reply = core.on_request(&station.request(action), now0);
        if reply.status != ReplyStatus::Accepted {
            return Err(LabError::Config(format!(
                "the vehicle refused control: {}",
                reply.reason
            )));
        }
    }

    let mut delays = Vec::new();
    let mut rejected = 0;
    let mut step: u64 = 0;
    while !recorder.is_complete() && sim.time() < config.time_limit {
        let t = step * dt_ns;
        let now = VehicleStamp::from_nanos(vehicle_epoch + t);
        let station_now = StationStamp::from_nanos(vehicle_epoch + t + offset);
        let snapshot = sim.snapshot();
        let car = CarState::of(&snapshot);
        core.record_state(now, &car)
            .map_err(|e| LabError::Config(e.to_string()))?;

        while let Some((command, uplink)) = up.receive(t) {
            let held = command.echo.map_or(Duration::ZERO, |e| e.held);
            match core.on_command(&command, now, None) {
                Ok(aligned) => {
                    let downlink = state_delays
                        .iter()
                        .find(|(stamp, _)| *stamp == aligned.anchor.stamp)
                        .map_or(Duration::ZERO, |(_, d)| *d);
                    delays.push(DelayRecord {
                        measured: aligned.delay,
                        injected: downlink + uplink,
                        held,
                    });
                }
                // Accepted, only without a new plan.
                Err(CommandError::Predictor(_)) => {}
                Err(_) => rejected += 1,
            }
        }
        if step.is_multiple_of(period) {
            let state = core.vehicle_state(now, &car);
            let stamp = state.stamp;
            let delay = down.send(t, state);
            state_delays.push_back((stamp, delay));
            while state_delays.len() > 200 {
                state_delays.pop_front();
            }
        }
        while let Some((state, _)) = down.receive(t) {
            station.on_state(state, station_now);
        }
        if step % period == station_phase {
            let view = station.view();
            let input = operator.step(station_now.as_nanos() as f64 * 1e-9, view.as_ref());
            // Nothing to answer before the first state is on the screen.
            if view.is_some() {
                let command = station.command(&input, station_now, false, true);
                up.send(t, command);
            }
        }

        let out = core.control(now, &car, dt);
        sim.step(out.controls);
        let after = sim.snapshot();
        recorder.add(&Sample {
            time: after.time,
            position: after.position,
            steer: after.steer,
            on_road: sim.is_on_carriageway(&after.position),
            tilt: tilt(&after),
        });
        for event in sim.take_events() {
            if matches!(event, SimEvent::Collision { .. }) {
                recorder.collision();
            }
        }
        step += 1;
    }
    Ok(RunResult {
        metrics: recorder.metrics(),
        delays,
        rejected,
        sim_time: sim.time(),
    })
}
