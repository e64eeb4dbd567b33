//! What the vehicle's recording says of itself ([`recording::meta`]): the
//! build, the road (its file attached, with its hash), the car, the
//! framework, the predictor and its weights' hash, the tracker, the
//! safety envelope's limits, the boot
//! and the vehicle clock's start on the wall clock — what
//! `ptgc-lab replay` needs to drive the recorded session again.

use std::path::Path;

use recording::live::LiveServer;
use recording::meta::{self, build, sha256_hex, vehicle};
use recording::{RecordError, Recorder, Recording};
use vehicle_control::agent::{AgentConfig, Boot};
use vehicle_control::vehicle::VehicleParams;

use super::NodeOptions;

/// What the vehicle started with, for its recording.
pub(super) struct Described<'a> {
    pub options: &'a NodeOptions,
    pub road_text: &'a str,
    pub physics_hz: u32,
    pub params: &'a VehicleParams,
    pub agent: &'a AgentConfig,
    pub boot: Boot,
    /// Where the learned predictor's weights came from (None: CTRA).
    pub weights: Option<&'a Path>,
    /// The wall clock when the vehicle clock read 1 s, ns.
    pub clock_start_unix_ns: u64,
}

impl Described<'_> {
    /// The entries of [`meta::VEHICLE`].
    fn entries(&self) -> Vec<(String, String)> {
        let o = self.options;
        let weights_hash = self
            .weights
            .map(|p| match std::fs::read(p) {
                Ok(bytes) => sha256_hex(&bytes),
                Err(e) => format!("unreadable: {e}"),
            })
            .unwrap_or_default();
        let road = o
            .road
            .as_ref()
            .map_or("built-in paper test road".to_owned(), |p| {
                p.display().to_string()
            });
        [
            (vehicle::VEHICLE_ID, o.vehicle_id.to_string()),
            (vehicle::ROAD, road),
            (vehicle::ROAD_SHA256, sha256_hex(self.road_text.as_bytes())),
            (vehicle::START_LANE, o.start_lane.to_string()),
            (vehicle::PHYSICS_HZ, self.physics_hz.to_string()),
            (
                vehicle::VEHICLE_PARAMS,
                toml::to_string(self.params).unwrap_or_else(|e| format!("unwritable: {e}")),
            ),
            (vehicle::MODE, format!("{:?}", o.mode)),
            (vehicle::PREDICTOR, o.predictor.to_string()),
            (
                vehicle::WEIGHTS,
                self.weights
                    .map(|p| p.display().to_string())
                    .unwrap_or_default(),
            ),
            (vehicle::WEIGHTS_SHA256, weights_hash),
            (
                vehicle::TRACKER,
                format!("{:?} {:?}", self.agent.stanley, self.agent.stitching),
            ),
            (
                vehicle::SAFETY_ENVELOPE,
                toml::to_string(&self.agent.safety_settings())
                    .unwrap_or_else(|e| format!("unwritable: {e}")),
            ),
            (vehicle::BOOT_ID, self.boot.id.to_string()),
            (vehicle::LEASE_SEED, hex::encode(self.boot.lease_seed)),
            (
                vehicle::CLOCK_START_UNIX_NS,
                self.clock_start_unix_ns.to_string(),
            ),
            (vehicle::COMMAND_TIME, "arrival".to_owned()),
            (vehicle::REQUEST_TIME, "step".to_owned()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
    }

    /// The recording `--record` asks for, with these records in it, and
    /// shown by `live` where there is one.
    pub fn recording(&self, live: Option<&LiveServer>) -> Result<Recording, RecordError> {
        let mut recording = Recording::new("vehicle-agent", self.options.record.as_deref())?;
        recording.with(|r| self.write(r));
        if let Some(live) = live {
            recording.live(live.context());
        }
        Ok(recording)
    }

    /// Writes the build's and the vehicle's records and attaches the road.
    fn write(&self, recorder: &mut Recorder) -> Result<(), RecordError> {
        recorder.metadata(
            meta::BUILD,
            &[
                (build::VERSION.into(), env!("CARGO_PKG_VERSION").into()),
                (build::PROGRAM.into(), "vehicle-agent".into()),
            ],
        )?;
        recorder.metadata(meta::VEHICLE, &self.entries())?;
        recorder.attach(
            meta::ROAD_ATTACHMENT,
            "application/toml",
            self.clock_start_unix_ns,
            self.road_text.as_bytes(),
        )
    }
}
