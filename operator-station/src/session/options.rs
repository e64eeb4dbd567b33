//! How a session runs, who drives it, and why it failed.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use protocol::session::{Endpoints, SessionError, ZenohError};
use protocol::{ControlMode, Id};
use recording::RecordError;
use recording::live::LiveError;
use station_core::cohort::Participant;
use station_core::station::EchoSource;

use crate::input::replay::ReplayError;
use crate::video::VideoError;

use super::handover::Handover;
use super::person::{PersonOptions, WindowLink};
use super::run_start::RunStart;

/// Who drives.
#[derive(Debug, Clone)]
#[allow(
    clippy::large_enum_variant,
    reason = "one per session's options, never many of them"
)]
pub enum Driver {
    /// The simulated operator, headless or shown at a window (standing
    /// in for a person in a study).
    Simulated {
        /// Who (a participant of a cohort).
        participant: Participant,
        /// Seeds the operator's motor noise.
        seed: u64,
        /// The window it is shown at, if any.
        window: Option<WindowLink>,
    },
    /// A person at the window.
    Person(Box<PersonOptions>),
}

impl Driver {
    /// The window the driver is at, if any.
    pub fn window(&self) -> Option<&WindowLink> {
        match self {
            Self::Person(person) => Some(&person.window),
            Self::Simulated { window, .. } => window.as_ref(),
        }
    }
}

/// How the session runs.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    /// The road the vehicle drives (None: the paper's test road).
    pub road: Option<PathBuf>,
    /// The forward lane the operator keeps to.
    pub lane: u32,
    /// The vehicle to drive.
    pub vehicle_id: Id,
    /// This station.
    pub station_id: Id,
    /// Zenoh endpoints.
    pub endpoints: Endpoints,
    /// Who drives.
    pub driver: Driver,
    /// DC or PTGC.
    pub mode: ControlMode,
    /// Laps to drive (None: until stopped).
    pub laps: Option<u32>,
    /// Give up after this long.
    pub time_limit: Duration,
    /// Print a status line each second.
    pub status: bool,
    /// Record the session to this MCAP file.
    pub record: Option<PathBuf>,
    /// Serve the session live to Foxglove here.
    pub foxglove: Option<SocketAddr>,
    /// Scheduling of the command path and Zenoh's threads (the video
    /// decoding stays time-shared, so it yields to them).
    pub priority: realtime::Priority,
    /// What the commands echo: the state the simulated operator drives by,
    /// or the frame on the screen (the vehicle then measures the video
    /// path's loop delay).
    pub echo: EchoSource,
    /// A run of a study: control claimed by the session, the car put back
    /// at the start and the run started before the lap counts; the time
    /// limit then counts from the start of the lap.
    pub run_start: Option<RunStart>,
    /// Offer control to another station after a while, or drive only when
    /// offered control.
    pub handover: Option<Handover>,
}

/// Why a session failed.
#[derive(Debug, thiserror::Error)]
pub enum StationError {
    /// The road file.
    #[error(transparent)]
    Road(#[from] road::RoadError),
    /// The Zenoh configuration is not usable.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// Zenoh could not be opened or refused a declaration.
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    /// The recording could not be created.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The video decoder could not start.
    #[error(transparent)]
    Video(#[from] VideoError),
    /// Real-time scheduling was required and is not permitted.
    #[error(transparent)]
    Priority(#[from] realtime::Refused),
    /// The input events to replay or record.
    #[error(transparent)]
    Input(#[from] ReplayError),
    /// The vehicle did not answer or refused control.
    #[error("control of {vehicle}: {reason}")]
    Control {
        /// The vehicle.
        vehicle: Id,
        /// What happened.
        reason: String,
    },
    /// The live view could not start.
    #[error(transparent)]
    Live(#[from] LiveError),
}
