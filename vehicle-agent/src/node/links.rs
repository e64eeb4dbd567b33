//! The vehicle's side of Zenoh: the command subscriber, the control
//! queryable, the state, guidance and video publishers (each with its QoS
//! from the protocol's one table) and the liveliness token.

use std::time::Instant;

use protocol::Id;
use protocol::keys::{Channel, VehicleKeys};
use protocol::session::{publisher, vehicle_access_control};
use zenoh::Wait as _;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::query::{Query, Queryable};
use zenoh::sample::Sample;

use super::{NodeError, NodeOptions};

/// The open session and what the vehicle declared on it.
pub(crate) struct Links {
    session: zenoh::Session,
    pub(crate) keys: VehicleKeys,
    /// The camera whose frames go out, and their key.
    pub(crate) camera_id: Id,
    pub(crate) video_key: String,
    commands: Subscriber<FifoChannelHandler<Sample>>,
    control: Queryable<FifoChannelHandler<Query>>,
    state: Publisher<'static>,
    guidance: Publisher<'static>,
    video: Publisher<'static>,
    _alive: LivelinessToken,
}

impl std::fmt::Debug for Links {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Links")
            .field("keys", &self.keys)
            .finish_non_exhaustive()
    }
}

impl Links {
    /// Opens the session on the options' endpoints (in the secure mode with
    /// access for the options' stations only) and declares everything for
    /// the vehicle (video on `camera_id`).
    pub(crate) fn open(options: &NodeOptions, camera_id: &Id) -> Result<Self, NodeError> {
        let vehicle_id = &options.vehicle_id;
        let mut config = options.endpoints.config()?;
        if options.endpoints.secure.is_some() {
            vehicle_access_control(&mut config, vehicle_id, &options.stations)?;
        }
        let session = zenoh::open(config).wait()?;
        let keys = VehicleKeys::new(vehicle_id);
        let video_key = keys.video(camera_id);
        Ok(Self {
            commands: session.declare_subscriber(keys.command()).wait()?,
            control: session.declare_queryable(keys.control()).wait()?,
            state: publisher(&session, keys.state(), Channel::State)?,
            guidance: publisher(&session, keys.guidance(), Channel::Guidance)?,
            video: publisher(&session, video_key.clone(), Channel::Video)?,
            _alive: session.liveliness().declare_token(keys.alive()).wait()?,
            session,
            keys,
            camera_id: camera_id.clone(),
            video_key,
        })
    }

    /// The commands that arrive until `due`, each with the instant it
    /// arrived (so the measured delay holds no wait for the next step); and
    /// any that are already waiting when `due` has passed.
    pub(crate) fn commands_until(&self, due: Instant) -> Vec<(Instant, Sample)> {
        let mut arrived = Vec::new();
        loop {
            let wait = due.saturating_duration_since(Instant::now());
            let sample = if wait.is_zero() {
                self.commands.try_recv()
            } else {
                self.commands.recv_timeout(wait)
            };
            match sample {
                Ok(Some(sample)) => arrived.push((Instant::now(), sample)),
                _ if wait.is_zero() => return arrived,
                _ => {}
            }
        }
    }

    /// A control request that is waiting, if any.
    pub(crate) fn next_request(&self) -> Option<Query> {
        self.control.try_recv().ok().flatten()
    }

    /// Publishes an encoded state; whether Zenoh took it.
    pub(crate) fn put_state(&self, bytes: Vec<u8>) -> bool {
        self.state.put(bytes).wait().is_ok()
    }

    /// Publishes encoded guidance; whether Zenoh took it.
    pub(crate) fn put_guidance(&self, bytes: Vec<u8>) -> bool {
        self.guidance.put(bytes).wait().is_ok()
    }

    /// Publishes an encoded video frame; whether Zenoh took it.
    pub(crate) fn put_video(&self, bytes: Vec<u8>) -> bool {
        self.video.put(bytes).wait().is_ok()
    }

    /// Closes the session.
    pub(crate) fn close(self) {
        if let Err(e) = self.session.close().wait() {
            tracing::warn!("zenoh session did not close cleanly: {e}");
        }
    }
}
