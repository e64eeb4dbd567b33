//! The vehicle's side of Zenoh: the command and video-report subscribers,
//! the control queryable, the state, guidance, announcement and video
//! publishers (each with its QoS from the protocol's one table) and the
//! liveliness token.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::time::Instant;

use protocol::Id;
use protocol::keys::{Channel, VehicleKeys};
use protocol::session::{VehicleSession, ZenohError, publisher, vehicle_access_control};
use zenoh::Wait as _;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::query::{Query, Queryable};
use zenoh::sample::Sample;

use super::{NodeError, NodeOptions};

/// What reaches the vehicle from stations, in the order it arrived: a
/// command and a control request are taken in that order, so a release
/// that arrives after a command is never handled before it.
#[derive(Debug)]
pub(crate) enum Inbound {
    /// A command sample and when it arrived.
    Command(Instant, Sample),
    /// A control request.
    Request(Query),
    /// A station's report of when the video's parts arrived.
    VideoReport(Sample),
}

/// The open session and what the vehicle declared on it.
#[derive(Debug)]
pub(crate) struct Links {
    link: VehicleSession,
    /// The camera whose frames go out, and their key.
    pub(crate) camera_id: Id,
    pub(crate) video_key: String,
    /// Where stations report when the video's parts arrived.
    pub(crate) video_report_key: String,
    /// Commands and control requests, in arrival order.
    inbound: Receiver<Inbound>,
    _commands: Subscriber<()>,
    _reports: Subscriber<()>,
    _control: Queryable<()>,
    state: Publisher<'static>,
    guidance: Publisher<'static>,
    announce: Publisher<'static>,
    video: Publisher<'static>,
    /// Whether any station subscribes to the video (Zenoh's matching
    /// status): without one, no frame is made.
    video_watched: Arc<AtomicBool>,
    _alive: LivelinessToken,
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
        Ok(Self::declare(
            VehicleSession::open(config, vehicle_id)?,
            camera_id,
        )?)
    }

    /// Declares everything for the vehicle on `link` (video on `camera_id`).
    fn declare(link: VehicleSession, camera_id: &Id) -> Result<Self, ZenohError> {
        let (session, keys) = (&link.session, &link.keys);
        let video_key = keys.video(camera_id);
        let video_report_key = keys.video_report(camera_id);
        let video = publisher(session, video_key.clone(), Channel::Video)?;
        let video_watched = Arc::new(AtomicBool::new(false));
        let watched = video_watched.clone();
        video
            .matching_listener()
            .callback(move |status| watched.store(status.matching(), Ordering::Relaxed))
            .background()
            .wait()?;
        let (to_inbound, inbound) = mpsc::channel();
        let requests = to_inbound.clone();
        let reports = to_inbound.clone();
        Ok(Self {
            _commands: session
                .declare_subscriber(keys.command())
                .callback(move |sample| {
                    let _ = to_inbound.send(Inbound::Command(Instant::now(), sample));
                })
                .wait()?,
            _reports: session
                .declare_subscriber(&video_report_key)
                .callback(move |sample| {
                    let _ = reports.send(Inbound::VideoReport(sample));
                })
                .wait()?,
            _control: session
                .declare_queryable(keys.control())
                .callback(move |query| {
                    let _ = requests.send(Inbound::Request(query));
                })
                .wait()?,
            inbound,
            state: publisher(session, keys.state(), Channel::State)?,
            guidance: publisher(session, keys.guidance(), Channel::Guidance)?,
            announce: publisher(session, keys.announce(), Channel::Announce)?,
            video,
            video_watched,
            _alive: session.liveliness().declare_token(keys.alive()).wait()?,
            link,
            camera_id: camera_id.clone(),
            video_report_key,
            video_key,
        })
    }

    /// The commands and control requests that arrive until `due`, in
    /// arrival order, each command with the instant it arrived (so the
    /// measured delay holds no wait for the next step); and any that are
    /// already waiting when `due` has passed.
    pub(crate) fn inbound_until(&self, due: Instant) -> Vec<Inbound> {
        let mut arrived = Vec::new();
        loop {
            let wait = due.saturating_duration_since(Instant::now());
            let item = if wait.is_zero() {
                self.inbound.try_recv().ok()
            } else {
                self.inbound.recv_timeout(wait).ok()
            };
            match item {
                Some(item) => arrived.push(item),
                None if wait.is_zero() => return arrived,
                None => {}
            }
        }
    }

    /// Publishes an encoded state; whether Zenoh took it.
    pub(crate) fn put_state(&self, bytes: Vec<u8>) -> bool {
        self.state.put(bytes).wait().is_ok()
    }

    /// Publishes encoded guidance; whether Zenoh took it.
    pub(crate) fn put_guidance(&self, bytes: Vec<u8>) -> bool {
        self.guidance.put(bytes).wait().is_ok()
    }

    /// Publishes an encoded announcement; whether Zenoh took it.
    pub(crate) fn put_announce(&self, bytes: Vec<u8>) -> bool {
        self.announce.put(bytes).wait().is_ok()
    }

    /// Whether a station subscribes to the video now.
    pub(crate) fn video_watched(&self) -> bool {
        self.video_watched.load(Ordering::Relaxed)
    }

    /// Publishes an encoded video frame; whether Zenoh took it.
    pub(crate) fn put_video(&self, bytes: Vec<u8>) -> bool {
        self.video.put(bytes).wait().is_ok()
    }

    /// The vehicle's keys.
    pub(crate) fn keys(&self) -> &VehicleKeys {
        &self.link.keys
    }

    /// Closes the session.
    pub(crate) fn close(self) {
        self.link.close();
    }
}
