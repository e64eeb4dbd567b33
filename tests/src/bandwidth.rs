//! A session over a slow link, as the bandwidth test and bench run it: the
//! vehicle (with its camera, unless told otherwise) behind the netem relay
//! with a profile, a headless station driving in PTGC for a fixed time and
//! recording, and what its recording says, on the relay's clock (so a rate
//! step at `at_s` in the profile is at `at_s` here).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test support: a panic is the failure report"
)]

use std::net::SocketAddr;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use operator_station::session;
use protocol::session::Endpoints;
use protocol::{Message, SafetyState, VehicleState, VideoFrame};
use station_core::metrics::percentile;
use vehicle_agent::node::{NodeOptions, NodeSummary};

use crate::{LINK, Vehicle, free_port, relay_with, station_options, wait_for_listener};

/// States the loop delay is judged over for a queue: half a second's (the
/// vehicle reports its state at 20 Hz).
const QUEUE_STATES: usize = 10;

/// What to run.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Its name in the output.
    pub name: String,
    /// The relay's profile, both ways (TOML).
    pub link: String,
    /// How long the station drives, s.
    pub seconds: u64,
    /// Whether the vehicle streams its camera.
    pub camera: bool,
}

impl Scenario {
    /// `name` over `link` for `seconds`, with the camera.
    pub fn new(name: &str, link: &str, seconds: u64) -> Self {
        Self {
            name: name.to_owned(),
            link: link.to_owned(),
            seconds,
            camera: true,
        }
    }

    /// The same without the camera.
    #[must_use]
    pub fn without_camera(mut self) -> Self {
        self.camera = false;
        self
    }
}

/// What a scenario's station saw, times in seconds on the relay's clock.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    /// (arrival, loop delay the vehicle measured, ms) of every state.
    pub delays: Vec<(f64, f64)>,
    /// (arrival, payload bytes) of every video part.
    pub video: Vec<(f64, f64)>,
    /// Arrival of every frame that came whole.
    pub frames: Vec<f64>,
    /// (arrival, the vehicle's target bit/s) of every video part.
    pub targets: Vec<(f64, f64)>,
    /// Every safety state the vehicle reported, in order of appearance.
    pub safety: Vec<SafetyState>,
    /// How long the station drove, s.
    pub seconds: f64,
    /// The vehicle's summary.
    pub vehicle: NodeSummary,
}

impl Outcome {
    fn delays_between(&self, from: f64, to: f64) -> Vec<f64> {
        self.delays
            .iter()
            .filter(|(t, _)| (from..to).contains(t))
            .map(|(_, d)| *d)
            .collect()
    }

    /// The loop delay's p95 from `from` s to the end, ms.
    pub fn delay_p95(&self, from: f64) -> f64 {
        self.delay_p95_between(from, f64::INFINITY)
    }

    /// The loop delay's p50 from `from` s to the end, ms.
    pub fn delay_p50(&self, from: f64) -> f64 {
        percentile(&self.delays_between(from, f64::INFINITY), 0.5).unwrap_or(f64::NAN)
    }

    /// The loop delay's p95 between `from` and `to` s, ms.
    pub fn delay_p95_between(&self, from: f64, to: f64) -> f64 {
        percentile(&self.delays_between(from, to), 0.95).unwrap_or(f64::NAN)
    }

    /// How long after `from` (and before `to`) a queue last held the loop
    /// delay above `limit` ms (0 if never): the last state whose median with
    /// the `QUEUE_STATES` − 1 before it was above. A queue holds every state
    /// behind it; a few states above the limit among others below it were
    /// late on their own (a video part in front of each, a host's stall).
    pub fn drained_between(&self, from: f64, to: f64, limit: f64) -> f64 {
        let states: Vec<&(f64, f64)> = self
            .delays
            .iter()
            .filter(|(t, _)| (from..to).contains(t))
            .collect();
        states
            .windows(QUEUE_STATES)
            .filter(|w| {
                let d: Vec<f64> = w.iter().map(|(_, d)| *d).collect();
                percentile(&d, 0.5).is_some_and(|m| m > limit)
            })
            .map(|w| w[w.len() - 1].0 - from)
            .fold(0.0, f64::max)
    }

    /// The vehicle's video target in the last part that arrived before `at`,
    /// kbit/s.
    pub fn target_kbit_s_at(&self, at: f64) -> f64 {
        self.targets
            .iter()
            .rev()
            .find(|(t, _)| *t < at)
            .map_or(0.0, |(_, b)| b / 1e3)
    }

    /// Video payload received between `from` and `to` s, kbit/s.
    pub fn video_kbit_s(&self, from: f64, to: f64) -> f64 {
        let bytes: f64 = self
            .video
            .iter()
            .filter(|(t, _)| (from..to).contains(t))
            .map(|(_, b)| b)
            .sum();
        bytes * 8.0 / 1e3 / (to - from)
    }

    /// Whole frames received per second between `from` and `to` s.
    pub fn fps(&self, from: f64, to: f64) -> f64 {
        self.frames
            .iter()
            .filter(|t| (from..to).contains(*t))
            .count() as f64
            / (to - from)
    }

    /// Whether the vehicle fell into a minimal-risk stop.
    pub fn minimal_risk_stop(&self) -> bool {
        self.safety.contains(&SafetyState::MinimalRiskStop)
    }
}

/// Runs `scenario` and reads the station's recording back.
pub fn run(scenario: &Scenario) -> Outcome {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let vehicle = Vehicle::with(NodeOptions {
        camera: scenario.camera,
        duration: Some(Duration::from_secs(scenario.seconds + 60)),
        ..Vehicle::options("car1", port)
    });
    wait_for_listener(port);
    let listen: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    let upstream: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let start = recording::wall_nanos();
    let relay = relay_with(listen, upstream, &scenario.link);
    let record = dir.path().join("station.mcap");
    let options = session::SessionOptions {
        laps: None,
        time_limit: Duration::from_secs(scenario.seconds),
        record: Some(record.clone()),
        ..station_options(
            "car1",
            Endpoints {
                connect: vec![format!("tcp/{}", relay.handle().listen_addr(LINK).unwrap())],
                ..Endpoints::default()
            },
        )
    };
    let summary = session::run(&options, &AtomicBool::new(false)).unwrap();
    let vehicle = vehicle.stop();
    drop(relay);
    let mut outcome = read(&record, start);
    outcome.safety = summary.safety;
    outcome.seconds = (recording::wall_nanos() - start) as f64 / 1e9;
    outcome.vehicle = vehicle;
    println!(
        "{}: {:.0} s, {} states, {} video parts, {} frames; the vehicle: {:?}",
        scenario.name,
        outcome.seconds,
        outcome.delays.len(),
        outcome.video.len(),
        outcome.frames.len(),
        outcome.vehicle.video
    );
    outcome
}

/// The states' loop delays, the video parts and the whole frames of the
/// recording at `path`, times from `start` (wall ns).
fn read(path: &std::path::Path, start: u64) -> Outcome {
    let bytes = std::fs::read(path).unwrap();
    let mut outcome = Outcome::default();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let t = (message.log_time.saturating_sub(start)) as f64 / 1e9;
        let topic = message.channel.topic.as_str();
        if topic == "teleop/car1/state" {
            let state = VehicleState::decode(&message.data).unwrap();
            if let Some(delay) = state.measured_delay {
                outcome.delays.push((t, delay.as_secs_f64() * 1e3));
            }
        } else if topic.starts_with("teleop/car1/video/") {
            let part = VideoFrame::decode(&message.data).unwrap();
            outcome.video.push((t, part.payload.len() as f64));
            if let Some(rate) = part.rate {
                outcome.targets.push((t, f64::from(rate.target_bps)));
            }
        } else if topic == recording::topics::CAMERA {
            outcome.frames.push(t);
        }
    }
    outcome
}
