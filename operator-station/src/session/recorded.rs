//! The station's recording: what it says of itself ([`recording::meta`]),
//! and the live view that shows it.

use recording::live::LiveServer;
use recording::meta::{self, build, station};
use recording::{RecordError, Recording};

use super::{Driver, SessionOptions, StationError};

/// The recording `options` ask for, described, and shown by `live` where
/// there is one.
pub(super) fn open(
    options: &SessionOptions,
    live: Option<&LiveServer>,
) -> Result<Recording, StationError> {
    let mut recording = Recording::new("operator-station", options.record.as_deref())?;
    recording.with(|r| describe(r, options));
    if let Some(live) = live {
        recording.live(live.context());
    }
    Ok(recording)
}

/// What the station's recording says of itself ([`recording::meta`]).
fn describe(
    recorder: &mut recording::Recorder,
    options: &SessionOptions,
) -> Result<(), RecordError> {
    recorder.metadata(
        meta::BUILD,
        &[
            (build::VERSION.into(), env!("CARGO_PKG_VERSION").into()),
            (build::PROGRAM.into(), "operator-station".into()),
        ],
    )?;
    let driver = match &options.driver {
        Driver::Simulated { participant, .. } => participant.name.clone(),
        Driver::Person(_) => "person".to_owned(),
    };
    recorder.metadata(
        meta::STATION,
        &[
            (station::STATION_ID.into(), options.station_id.to_string()),
            (station::VEHICLE_ID.into(), options.vehicle_id.to_string()),
            (station::DRIVER.into(), driver),
            (station::MODE.into(), format!("{:?}", options.mode)),
        ],
    )
}
