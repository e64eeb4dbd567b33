//! The station's control client: claims control (waiting for a vehicle that
//! is not up yet) and keeps the lease token the vehicle answers with, sets
//! the framework, claims back a lease that lapsed while the link was down
//! or was lost to a restart of the vehicle, asks for key frames without
//! waiting, and hands control back at the end. Every request and reply is
//! recorded.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::time::{Duration, Instant};

use protocol::{
    ControlAction, ControlMode, ControlReply, DecodeError, FieldError, Id, Message, ReplyStatus,
    SafetyState,
};
use recording::Recording;
use station_core::station::StationCore;
use zenoh::Wait as _;

use super::StationError;
use super::links::Inbound;
use super::person::Person;
use crate::lock;

/// How long the station waits for the vehicle to answer a control request.
const REPLY_TIMEOUT: Duration = Duration::from_secs(2);
/// How long the station tries to reach the vehicle before giving up.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);
/// The longest a claim waits for a lease to lapse (a lease lapses after 5
/// s without its holder; this leaves room for a slow link).
const MAX_LAPSE_WAIT: Duration = Duration::from_secs(30);
/// A lapsed lease is claimed back at most this often.
const RECLAIM_EVERY: Duration = Duration::from_secs(1);

/// Why a control request got no usable answer.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    /// The request broke the protocol's rules.
    #[error("request does not encode: {0}")]
    Encode(#[from] FieldError),
    /// Zenoh did not send it.
    #[error("zenoh: {0}")]
    Zenoh(zenoh::Error),
    /// The reply did not decode.
    #[error("malformed reply: {0}")]
    Malformed(#[from] DecodeError),
    /// The vehicle's queryable answered with an error.
    #[error("error reply: {0}")]
    ErrorReply(String),
    /// Nothing came back in time.
    #[error("no reply within {REPLY_TIMEOUT:?}")]
    NoReply,
}

/// The control requests of one session.
#[derive(Debug)]
pub(crate) struct ControlClient {
    session: zenoh::Session,
    key: String,
    vehicle_id: Id,
    station_id: Id,
    mode: ControlMode,
    /// Cameras the video thread wants a key frame of.
    key_frames: Receiver<Id>,
    /// Where the replies to requests sent without waiting go.
    replies: Sender<Inbound>,
    /// When control was last claimed (None: a claim may go out at once).
    last_claim: Option<Instant>,
    /// How long a claim refused for another's live lease is tried again
    /// (zero: the refusal ends the claim).
    lapse_wait: Duration,
    /// Times control was lost and claimed back.
    pub(crate) reclaims: u64,
}

impl ControlClient {
    pub(crate) fn new(
        session: zenoh::Session,
        key: String,
        station: &StationCore,
        mode: ControlMode,
        key_frames: Receiver<Id>,
        replies: Sender<Inbound>,
    ) -> Self {
        Self {
            session,
            key,
            vehicle_id: station.vehicle_id().clone(),
            station_id: station.station_id().clone(),
            mode,
            key_frames,
            replies,
            last_claim: None,
            lapse_wait: Duration::ZERO,
            reclaims: 0,
        }
    }

    /// Tries a claim refused for a live lease again for up to `wait` (a
    /// station restarted after a crash waits for its old lease to lapse).
    pub(crate) fn waiting_for_lapse(mut self, wait: Duration) -> Self {
        self.lapse_wait = wait;
        self
    }

    /// Claims control, trying until the vehicle answers (it may not be up
    /// yet) or `stop` is set, then sets the framework. A claim refused for
    /// a live lease waits for it to lapse, saying how long, where that
    /// lease is this station's own (an earlier session that crashed), where
    /// the car stands in its minimal-risk stop (its holder went silent), or
    /// for up to `lapse_wait`; never for a lease another station took in
    /// the meantime.
    pub(crate) fn claim(
        &mut self,
        station: &mut StationCore,
        recording: &mut Recording,
        stop: &AtomicBool,
        endpoints: &[String],
    ) -> Result<(), StationError> {
        let start = Instant::now();
        let mut waited_for: Option<Id> = None;
        loop {
            if stop.load(Ordering::Relaxed) {
                return Err(self.error("stopped before the vehicle answered".into()));
            }
            // A station joining a running stream asks for a key frame at once.
            self.ask_for_key_frames(station, recording);
            match self.request(station, recording, ControlAction::Claim) {
                Ok(reply) if reply.status == ReplyStatus::Accepted => break,
                Ok(reply) if self.waits_for(&reply, waited_for.as_ref(), start) => {
                    let holder = reply.controller_id.clone();
                    let lapses_in = reply.lease_lapses_in.unwrap_or(Duration::from_millis(500));
                    if waited_for.is_none() {
                        tracing::warn!(
                            "claim refused: {}; waiting {:.1} s for that lease to lapse",
                            reply.reason,
                            lapses_in.as_secs_f64()
                        );
                    }
                    waited_for = holder;
                    std::thread::sleep(
                        (lapses_in + Duration::from_millis(100)).min(Duration::from_secs(1)),
                    );
                }
                Ok(reply) => return Err(self.error(format!("claim refused: {}", reply.reason))),
                Err(e) if start.elapsed() > CONNECT_TIMEOUT => {
                    return Err(self.error(format!(
                        "no answer within {CONNECT_TIMEOUT:?} ({e}); is vehicle-agent running and reachable at {endpoints:?}?"
                    )));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(200)),
            }
        }
        self.ask_for_key_frames(station, recording);
        let reply = self
            .request(station, recording, ControlAction::SetMode(self.mode))
            .map_err(|e| self.error(e.to_string()))?;
        if reply.status != ReplyStatus::Accepted {
            return Err(self.error(format!("mode refused: {}", reply.reason)));
        }
        self.last_claim = Some(Instant::now());
        if waited_for.is_some() {
            tracing::info!(
                "control claimed after {:.1} s",
                start.elapsed().as_secs_f64()
            );
        }
        Ok(())
    }

    /// Whether a claim refused with `reply` waits for the live lease to
    /// lapse: the lease of the holder waited for so far (if any), and it
    /// is this station's own, or the car stands in its minimal-risk stop,
    /// or `lapse_wait` has not passed since `start`.
    fn waits_for(&self, reply: &ControlReply, waited_for: Option<&Id>, start: Instant) -> bool {
        let Some(holder) = &reply.controller_id else {
            return false;
        };
        if waited_for.is_some_and(|h| h != holder) || start.elapsed() > MAX_LAPSE_WAIT {
            return false;
        }
        *holder == self.station_id
            || reply.safety == SafetyState::MinimalRiskStop
            || start.elapsed() < self.lapse_wait
    }

    /// The vehicle restarted: claim it at the next chance, not a second
    /// later.
    pub(crate) fn claim_at_once(&mut self) {
        self.last_claim = None;
    }

    /// Where the vehicle's state says someone else (or nobody) holds
    /// control — the lease lapsed while the link was down — claims it back
    /// and sets the framework again, at most once a second.
    pub(crate) fn reclaim_if_lost(&mut self, station: &mut StationCore, recording: &mut Recording) {
        let lost = station
            .shown()
            .is_some_and(|s| s.controller_id.as_ref() != Some(&self.station_id));
        if !lost || self.last_claim.is_some_and(|t| t.elapsed() < RECLAIM_EVERY) {
            return;
        }
        self.last_claim = Some(Instant::now());
        match self.request(station, recording, ControlAction::Claim) {
            Ok(reply) if reply.status == ReplyStatus::Accepted => {
                self.reclaims += 1;
                tracing::info!("control claimed back");
                if let Err(e) = self.request(station, recording, ControlAction::SetMode(self.mode))
                {
                    tracing::warn!("mode not set after claiming back: {e}");
                }
            }
            Ok(reply) => tracing::warn!("claim refused: {}", reply.reason),
            Err(e) => tracing::warn!("claim not answered: {e}"),
        }
    }

    /// Asks the vehicle for the key frames the video thread wants, without
    /// waiting for the replies (they come to the inbox, and are recorded):
    /// driving must not pause for them.
    pub(crate) fn ask_for_key_frames(&self, station: &mut StationCore, recording: &mut Recording) {
        for camera_id in self.key_frames.try_iter() {
            let action = ControlAction::RequestKeyFrame { camera_id };
            if let Err(e) = self.send(station, recording, action) {
                tracing::warn!("key frame request not sent: {e}");
            }
        }
    }

    /// Sends `action` without waiting: the reply comes to the session's
    /// inbox. The request's id, to match the reply.
    pub(crate) fn send(
        &self,
        station: &mut StationCore,
        recording: &mut Recording,
        action: ControlAction,
    ) -> Result<u64, RequestError> {
        let (id, bytes) = self.outgoing(station, recording, action)?;
        let replies = self.replies.clone();
        self.session
            .get(&self.key)
            .payload(bytes)
            .timeout(REPLY_TIMEOUT)
            .callback(move |reply| {
                if let Ok(sample) = reply.result() {
                    let _ = replies.send(Inbound::Reply(sample.payload().to_bytes().into_owned()));
                }
            })
            .wait()
            .map_err(RequestError::Zenoh)?;
        Ok(id)
    }

    /// Sends a person's `action` without waiting, and notes it as
    /// pending; a request that cannot be sent is said on the screen.
    pub(crate) fn send_for(
        &self,
        person: &mut Person,
        station: &mut StationCore,
        recording: &mut Recording,
        action: ControlAction,
    ) {
        match self.send(station, recording, action.clone()) {
            Ok(id) => person.sent(id, action),
            Err(e) => lock(&person.window.screen).notice(format!("request not sent: {e}")),
        }
    }

    /// The request for `action`, encoded and recorded: its id and bytes.
    fn outgoing(
        &self,
        station: &mut StationCore,
        recording: &mut Recording,
        action: ControlAction,
    ) -> Result<(u64, Vec<u8>), RequestError> {
        let request = station.request(action);
        let bytes = request.encode()?;
        recording.message(&self.key, &bytes);
        Ok((request.request_id, bytes))
    }

    /// Hands control back; the vehicle stops on its own if this is lost.
    pub(crate) fn release(&self, station: &mut StationCore, recording: &mut Recording) {
        if let Err(e) = self.request(station, recording, ControlAction::Release) {
            tracing::warn!("release not confirmed: {e}");
        }
    }

    /// Asks the vehicle to put the car back at the start, and waits for
    /// the answer.
    pub(crate) fn reset_to_start(
        &self,
        station: &mut StationCore,
        recording: &mut Recording,
    ) -> Result<ControlReply, RequestError> {
        self.request(station, recording, ControlAction::ResetToStart)
    }

    /// Sends `action` to the vehicle's control queryable and waits for the
    /// reply to it.
    pub(crate) fn request(
        &self,
        station: &mut StationCore,
        recording: &mut Recording,
        action: ControlAction,
    ) -> Result<ControlReply, RequestError> {
        let (id, bytes) = self.outgoing(station, recording, action)?;
        let replies = self
            .session
            .get(&self.key)
            .payload(bytes)
            .timeout(REPLY_TIMEOUT)
            .wait()
            .map_err(RequestError::Zenoh)?;
        while let Ok(reply) = replies.recv() {
            let sample = reply
                .result()
                .map_err(|e| RequestError::ErrorReply(format!("{e:?}")))?;
            let bytes = sample.payload().to_bytes();
            let reply = ControlReply::decode(&bytes)?;
            if reply.request_id == id {
                recording.message(&self.key, &bytes);
                // A granted claim's reply carries the lease token.
                station.on_reply(&reply);
                return Ok(reply);
            }
        }
        Err(RequestError::NoReply)
    }

    /// A control failure of this session's vehicle.
    pub(crate) fn error(&self, reason: String) -> StationError {
        StationError::Control {
            vehicle: self.vehicle_id.clone(),
            reason,
        }
    }
}
