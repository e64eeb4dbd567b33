//! The station's side of Zenoh: the state and video subscribers (each
//! feeding an inbox as samples arrive), the guidance subscriber, the command
//! and video-report publishers with their QoS from the protocol's one table.

use std::sync::mpsc::Sender;
use std::time::Instant;

use protocol::Id;
use protocol::keys::{Channel, VehicleKeys};
use protocol::session::{Endpoints, VehicleSession, ZenohError, publisher};
use zenoh::Wait as _;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

use super::StationError;
use crate::video::{VideoEvent, VideoSample};

/// What the command loop is woken by.
#[derive(Debug)]
pub(crate) enum Inbound {
    /// A state sample.
    State(Vec<u8>),
    /// Something from the video thread.
    Video(VideoEvent),
    /// A reply to a control request sent without waiting.
    Reply(Vec<u8>),
}

/// The open session and what the station declared on it.
#[derive(Debug)]
pub(crate) struct Links {
    link: VehicleSession,
    states: Subscriber<()>,
    guidance: Subscriber<FifoChannelHandler<Sample>>,
    video: Subscriber<()>,
    commands: Publisher<'static>,
    /// Video reports, by camera key.
    reports: Vec<(String, Publisher<'static>)>,
}

impl Links {
    /// Opens the session on `endpoints` for `vehicle_id`: states go to
    /// `inbox`, video samples to `video`.
    pub(crate) fn open(
        endpoints: &Endpoints,
        vehicle_id: &Id,
        inbox: Sender<Inbound>,
        video: Sender<VideoSample>,
    ) -> Result<Self, StationError> {
        let link = VehicleSession::open(endpoints.config()?, vehicle_id)?;
        Ok(Self::declare(link, inbox, video)?)
    }

    /// Declares the station's subscribers and publishers on `link`.
    fn declare(
        link: VehicleSession,
        inbox: Sender<Inbound>,
        video: Sender<VideoSample>,
    ) -> Result<Self, ZenohError> {
        let (session, keys) = (&link.session, &link.keys);
        let states = session
            .declare_subscriber(keys.state())
            .callback(move |sample| {
                let _ = inbox.send(Inbound::State(sample.payload().to_bytes().into_owned()));
            })
            .wait()?;
        let video = session
            .declare_subscriber(keys.all_video())
            .callback(move |sample| {
                let _ = video.send(VideoSample {
                    key: sample.key_expr().to_string(),
                    bytes: sample.payload().to_bytes().into_owned(),
                    arrived: Instant::now(),
                });
            })
            .wait()?;
        Ok(Self {
            guidance: session.declare_subscriber(keys.guidance()).wait()?,
            commands: publisher(session, keys.command(), Channel::Command)?,
            states,
            video,
            reports: Vec::new(),
            link,
        })
    }

    /// The vehicle's keys.
    pub(crate) fn keys(&self) -> &VehicleKeys {
        &self.link.keys
    }

    /// The session, for the control client's queries.
    pub(crate) fn session(&self) -> zenoh::Session {
        self.link.session.clone()
    }

    /// A guidance sample that is waiting, if any.
    pub(crate) fn next_guidance(&self) -> Option<Sample> {
        self.guidance.try_recv().ok().flatten()
    }

    /// Publishes an encoded command; whether Zenoh took it.
    pub(crate) fn put_command(&self, bytes: Vec<u8>) -> bool {
        self.commands.put(bytes).wait().is_ok()
    }

    /// Publishes an encoded video report on `key` (declaring its publisher
    /// the first time); whether Zenoh took it.
    pub(crate) fn put_video_report(&mut self, key: &str, bytes: Vec<u8>) -> bool {
        let index = match self.reports.iter().position(|(k, _)| k == key) {
            Some(i) => i,
            None => match publisher(&self.link.session, key.to_owned(), Channel::VideoReport) {
                Ok(p) => {
                    self.reports.push((key.to_owned(), p));
                    self.reports.len() - 1
                }
                Err(e) => {
                    tracing::warn!("cannot publish video reports on {key}: {e}");
                    return false;
                }
            },
        };
        self.reports[index].1.put(bytes).wait().is_ok()
    }

    /// Stops taking video, so the video thread (fed by the subscriber)
    /// ends, then states.
    pub(crate) fn stop_video(self) -> Closing {
        if let Err(e) = self.video.undeclare().wait() {
            tracing::warn!("video subscriber: {e}");
        }
        Closing {
            link: self.link,
            states: self.states,
        }
    }
}

/// A session whose video has stopped.
pub(crate) struct Closing {
    link: VehicleSession,
    states: Subscriber<()>,
}

impl Closing {
    /// Stops taking states and closes the session.
    pub(crate) fn close(self) {
        if let Err(e) = self.states.undeclare().wait() {
            tracing::warn!("state subscriber: {e}");
        }
        self.link.close();
    }
}
