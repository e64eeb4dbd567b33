//! MCAP recordings of sessions, readable by the mcap crate, Python's `mcap`
//! package and Foxglove.
//!
//! - Every protocol message goes on a channel named by its key expression
//!   (`teleop/car1/state`, …), as the bytes on the wire: a
//!   `ptgc.v1.Envelope`, encoding `protobuf`, with the compiled schema
//!   ([`protocol::FILE_DESCRIPTOR_SET`]) so any reader can decode it.
//! - Views for Foxglove use its well-known schemas (protobuf, from the
//!   `foxglove` crate): `/tf` (`foxglove.FrameTransform`, world → vehicle
//!   and vehicle → camera), `/guidance` (`foxglove.SceneUpdate`, the
//!   predicted trajectories in the world), `/lidar` (`foxglove.PointCloud`),
//!   `/camera` (`foxglove.CompressedVideo`, h264) and its
//!   `/camera/calibration`; JSON ones the plottable `/status`, and the
//!   vehicle's `/plans` and `/steps` for a replay ([`topics`]).
//! - What the recording is of is in its metadata ([`meta`]).
//!
//! Messages are written in compressed chunks, each closed and handed to the
//! operating system at least once a second ([`CHUNK_PERIOD`]), so a writer
//! killed outright loses at most the last second: [`read::Readout`] reads
//! such a file and [`read::recover`] rewrites it whole. [`Recorder::finish`]
//! writes the summary and footer, so a recording is complete once it
//! returns; the binaries call it on Ctrl-C and SIGTERM too.
//!
//! A [`Recording`] can also show the same channels live
//! ([`Recording::live`]): each message goes to a Foxglove [`Context`] as
//! well, whose sinks (the binaries' WebSocket server) drop what a slow
//! viewer cannot take, so a viewer never holds up the writer.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

pub use foxglove::Context;
use foxglove::{Encode, PartialMetadata, RawChannel};
use protocol::{Guidance, Pose2, VehicleState, VideoFrame};

#[cfg(feature = "live")]
pub mod live;
pub mod meta;
pub mod read;
pub mod views;

/// The longest a written message waits in an open chunk: what a crash of
/// the writer can lose.
pub const CHUNK_PERIOD: Duration = Duration::from_secs(1);

/// A schema as the writer takes it: name, encoding, data.
pub type SchemaRef<'a> = (&'a str, &'a str, &'a [u8]);

/// The Foxglove views' topics.
pub mod topics {
    /// world → vehicle (`foxglove.FrameTransform`).
    pub const TF: &str = "/tf";
    /// The predicted trajectories in the world (`foxglove.SceneUpdate`).
    pub const GUIDANCE: &str = "/guidance";
    /// The LiDAR in the vehicle frame (`foxglove.PointCloud`).
    pub const LIDAR: &str = "/lidar";
    /// The driver's view (`foxglove.CompressedVideo`, h264); the camera's
    /// mount is on [`TF`] (vehicle → camera, the optical frame).
    pub const CAMERA: &str = "/camera";
    /// The driver's view's camera model (`foxglove.CameraCalibration`), so
    /// Foxglove's image panel draws the trajectories into the picture.
    pub const CAMERA_CALIBRATION: &str = "/camera/calibration";
    /// The vehicle's state as plottable values: speed, steering, loop delay,
    /// safety state (JSON, [`crate::views::status`]).
    pub const STATUS: &str = "/status";
    /// When the vehicle's core took each plan its planning thread made
    /// (JSON, [`crate::views::plan_taken`]): what a replay needs to give the
    /// plans back when the vehicle did.
    pub const PLANS: &str = "/plans";
    /// When each of the vehicle's physics steps ran, on its clock (JSON,
    /// [`crate::views::steps`]): a replay runs each step at the time the
    /// vehicle's did.
    pub const STEPS: &str = "/steps";
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created.
    #[error("cannot create recording {path}: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Writing failed (disk full, …).
    #[error("recording {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What the writer said.
        message: String,
    },
}

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingSummary {
    /// The file.
    pub path: PathBuf,
    /// Messages per channel.
    pub messages: Vec<(String, u64)>,
}

/// Now on the wall clock, ns since the UNIX epoch (MCAP's log time).
pub fn wall_nanos() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// An MCAP file being written.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<String, u16>,
    channels: HashMap<String, (u16, u32)>,
    counts: Vec<(String, u64)>,
    /// When the last chunk was closed.
    flushed: Instant,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl Recorder {
    /// Creates (or truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.to_owned(),
            source,
        })?;
        let writer = mcap::WriteOptions::new()
            .profile("ptgc")
            .create(BufWriter::new(file))
            .map_err(|e| RecordError::Write {
                path: path.to_owned(),
                message: e.to_string(),
            })?;
        Ok(Self {
            path: path.to_owned(),
            writer,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            counts: Vec::new(),
            flushed: Instant::now(),
        })
    }

    /// A metadata record `name` with `entries` (what the recording is of:
    /// a study's participant and task, for instance).
    pub fn metadata(
        &mut self,
        name: &str,
        entries: &[(String, String)],
    ) -> Result<(), RecordError> {
        let metadata = mcap::records::Metadata {
            name: name.to_owned(),
            metadata: entries.iter().cloned().collect(),
        };
        self.writer
            .write_metadata(&metadata)
            .map_err(|e| self.error(e))
    }

    /// An attachment `name` (a file the recording carries: the road it was
    /// driven on, for instance).
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let attachment = mcap::Attachment {
            log_time,
            create_time: log_time,
            name: name.to_owned(),
            media_type: media_type.to_owned(),
            data: std::borrow::Cow::Borrowed(data),
        };
        self.writer.attach(&attachment).map_err(|e| self.error(e))
    }

    fn error(&self, e: impl std::fmt::Display) -> RecordError {
        RecordError::Write {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    /// The id of `topic`'s channel, declared with `schema` (None: none) the
    /// first time.
    pub(crate) fn channel(
        &mut self,
        topic: &str,
        schema: Option<SchemaRef<'_>>,
        encoding: &str,
    ) -> Result<u16, RecordError> {
        if let Some((id, _)) = self.channels.get(topic) {
            return Ok(*id);
        }
        let schema_id = match schema {
            None => 0,
            Some((name, _, _)) if self.schemas.contains_key(name) => self.schemas[name],
            Some((name, schema_encoding, data)) => {
                let id = self
                    .writer
                    .add_schema(name, schema_encoding, data)
                    .map_err(|e| self.error(e))?;
                self.schemas.insert(name.to_owned(), id);
                id
            }
        };
        let id = self
            .writer
            .add_channel(schema_id, topic, encoding, &Default::default())
            .map_err(|e| self.error(e))?;
        self.channels.insert(topic.to_owned(), (id, 0));
        self.counts.push((topic.to_owned(), 0));
        Ok(id)
    }

    /// Writes a message on `topic`'s channel `id`, closing the chunk when
    /// it has been open for [`CHUNK_PERIOD`].
    pub(crate) fn write(
        &mut self,
        topic: &str,
        id: u16,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let sequence = self.channels.get_mut(topic).map_or(0, |(_, seq)| {
            *seq += 1;
            *seq
        });
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence,
                    log_time,
                    publish_time: log_time,
                },
                data,
            )
            .map_err(|e| self.error(e))?;
        if let Some((_, n)) = self.counts.iter_mut().find(|(t, _)| t == topic) {
            *n += 1;
        }
        if self.flushed.elapsed() >= CHUNK_PERIOD {
            self.writer.flush().map_err(|e| self.error(e))?;
            self.flushed = Instant::now();
        }
        Ok(())
    }

    /// Records a protocol sample (an encoded `ptgc.v1.Envelope`) on `topic`,
    /// its key expression, at `log_time` (ns since the UNIX epoch).
    pub fn protocol(
        &mut self,
        topic: &str,
        log_time: u64,
        envelope: &[u8],
    ) -> Result<(), RecordError> {
        let id = self.channel(topic, Some(ENVELOPE), "protobuf")?;
        self.write(topic, id, log_time, envelope)
    }

    /// Writes the summary and footer: the file is complete.
    pub fn finish(mut self) -> Result<RecordingSummary, RecordError> {
        self.writer.finish().map_err(|e| self.error(e))?;
        Ok(RecordingSummary {
            path: self.path.clone(),
            messages: std::mem::take(&mut self.counts),
        })
    }
}

/// A message as both outputs take it.
struct Out<'a> {
    topic: &'a str,
    schema: SchemaRef<'a>,
    encoding: &'a str,
    log_time: u64,
    data: &'a [u8],
}

/// The protocol's schema: every protocol message is a `ptgc.v1.Envelope`.
const ENVELOPE: SchemaRef<'static> = (
    protocol::ENVELOPE_NAME,
    "protobuf",
    protocol::FILE_DESCRIPTOR_SET,
);

/// A Foxglove message encoded: its schema's name, encoding and data, the
/// message's encoding, the bytes.
struct Encoded {
    schema: foxglove::Schema,
    encoding: String,
    data: Vec<u8>,
}

fn encoded<T: Encode>(message: &T) -> Option<Encoded> {
    let schema = T::get_schema()?;
    let mut data = Vec::with_capacity(message.encoded_len().unwrap_or(256));
    message.encode(&mut data).ok()?;
    Some(Encoded {
        schema,
        encoding: T::get_message_encoding(),
        data,
    })
}

/// The live view's channels in a Foxglove [`Context`], made as their first
/// message comes.
struct Live {
    context: Arc<Context>,
    channels: HashMap<String, Arc<RawChannel>>,
}

impl Live {
    fn log(&mut self, out: &Out<'_>) {
        let channel = match self.channels.get(out.topic) {
            Some(channel) => channel,
            None => {
                let (name, encoding, data) = out.schema;
                let built = foxglove::ChannelBuilder::new(out.topic)
                    .context(&self.context)
                    .message_encoding(out.encoding)
                    .schema(foxglove::Schema::new(name, encoding, data.to_vec()))
                    .build_raw();
                match built {
                    Ok(channel) => self.channels.entry(out.topic.to_owned()).or_insert(channel),
                    Err(e) => {
                        tracing::warn!("live view: no channel {}: {e}", out.topic);
                        return;
                    }
                }
            }
        };
        channel.log_with_meta(
            out.data,
            PartialMetadata {
                log_time: Some(out.log_time),
            },
        );
    }
}

/// A session's recording, if one was asked for, and its live view, if one
/// was: a write error is reported once and ends the recording (what was
/// written is finished and kept), so the session it records goes on.
pub struct Recording {
    who: &'static str,
    recorder: Option<Recorder>,
    live: Option<Live>,
    finished: Option<RecordingSummary>,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("who", &self.who)
            .field("recorder", &self.recorder)
            .field("live", &self.live.is_some())
            .finish_non_exhaustive()
    }
}

impl Recording {
    /// Records to `path` if given; `who` names the program in messages.
    pub fn new(who: &'static str, path: Option<&Path>) -> Result<Self, RecordError> {
        Ok(Self {
            who,
            recorder: path.map(Recorder::create).transpose()?,
            live: None,
            finished: None,
        })
    }

    /// Shows every message recorded from now on live too, on the same
    /// channels, through `context`'s sinks.
    pub fn live(&mut self, context: Arc<Context>) {
        self.live = Some(Live {
            context,
            channels: HashMap::new(),
        });
    }

    /// Whether it is recording or showing live.
    pub fn is_on(&self) -> bool {
        self.recorder.is_some() || self.live.is_some()
    }

    /// Runs `f` on the recorder, if recording (not on the live view: the
    /// file's own records, such as its metadata).
    pub fn with(&mut self, f: impl FnOnce(&mut Recorder) -> Result<(), RecordError>) {
        let Some(recorder) = self.recorder.as_mut() else {
            return;
        };
        if let Err(e) = f(recorder) {
            tracing::error!("{}: recording stopped: {e}", self.who);
            self.stop();
        }
    }

    fn out(&mut self, out: &Out<'_>) {
        if let Some(live) = self.live.as_mut() {
            live.log(out);
        }
        self.with(|r| {
            let id = r.channel(out.topic, Some(out.schema), out.encoding)?;
            r.write(out.topic, id, out.log_time, out.data)
        });
    }

    fn envelope(&mut self, topic: &str, log_time: u64, data: &[u8]) {
        self.out(&Out {
            topic,
            schema: ENVELOPE,
            encoding: "protobuf",
            log_time,
            data,
        });
    }

    /// A JSON message with `schema` on `topic` at `log_time`.
    fn json(&mut self, topic: &str, schema: SchemaRef<'_>, log_time: u64, text: &str) {
        self.out(&Out {
            topic,
            schema,
            encoding: "json",
            log_time,
            data: text.as_bytes(),
        });
    }

    /// A Foxglove message on `topic` at `log_time`.
    pub fn foxglove<T: Encode>(&mut self, topic: &str, log_time: u64, message: &T) {
        let Some(e) = encoded(message) else {
            tracing::error!(
                "{}: {topic}: a Foxglove message that does not encode",
                self.who
            );
            return;
        };
        self.out(&Out {
            topic,
            schema: (&e.schema.name, &e.schema.encoding, &e.schema.data),
            encoding: &e.encoding,
            log_time,
            data: &e.data,
        });
    }

    /// A protocol message (an encoded envelope) sent or received on `key`,
    /// now.
    pub fn message(&mut self, key: &str, bytes: &[u8]) {
        self.message_at(key, wall_nanos(), bytes);
    }

    /// A protocol message (an encoded envelope) on `key` at `wall` (ns since
    /// the UNIX epoch): a command when it arrived, for instance.
    pub fn message_at(&mut self, key: &str, wall: u64, bytes: &[u8]) {
        self.envelope(key, wall, bytes);
    }

    /// A state sent or received on `key`, now, and the pose as [`topics::TF`].
    pub fn state(&mut self, key: &str, bytes: &[u8], state: &VehicleState) {
        let wall = wall_nanos();
        self.envelope(key, wall, bytes);
        self.foxglove(
            topics::TF,
            wall,
            &views::transform(wall, &state.world_from_vehicle),
        );
        self.json(
            topics::STATUS,
            views::STATUS_SCHEMA,
            wall,
            &views::status(state),
        );
    }

    /// Guidance sent or received on `key`, now, and, where the pose it is
    /// anchored at is known (world frame), its trajectories as
    /// [`topics::GUIDANCE`].
    pub fn guidance(
        &mut self,
        key: &str,
        bytes: &[u8],
        guidance: &Guidance,
        world_from_anchor: Option<&Pose2>,
    ) {
        let wall = wall_nanos();
        self.envelope(key, wall, bytes);
        if let Some(anchor) = world_from_anchor {
            self.foxglove(
                topics::GUIDANCE,
                wall,
                &views::guidance(wall, anchor, guidance),
            );
        }
    }

    /// A video frame sent or received on `key` at `wall` (ns since the UNIX
    /// epoch), and as [`topics::CAMERA`].
    pub fn video(&mut self, key: &str, wall: u64, bytes: &[u8], frame: &VideoFrame) {
        self.envelope(key, wall, bytes);
        self.camera(wall, frame);
    }

    /// A whole frame's Foxglove views: the picture, the camera's mount and
    /// model.
    fn camera(&mut self, wall: u64, frame: &VideoFrame) {
        self.foxglove(topics::TF, wall, &views::camera_mount(wall, frame));
        self.foxglove(
            topics::CAMERA_CALIBRATION,
            wall,
            &views::calibration(wall, frame),
        );
        self.foxglove(topics::CAMERA, wall, &views::video(wall, frame));
    }

    /// A part of a video frame as it arrived, on `key`, and, where it
    /// completed its frame, the frame's Foxglove view (a part alone does
    /// not decode).
    pub fn video_part(&mut self, key: &str, wall: u64, bytes: &[u8], whole: Option<&VideoFrame>) {
        self.envelope(key, wall, bytes);
        if let Some(frame) = whole {
            self.camera(wall, frame);
        }
    }

    /// The core took the plan anchored at `anchor` at `taken`, now, as
    /// [`topics::PLANS`].
    pub fn plan_taken(&mut self, anchor: protocol::VehicleStamp, taken: protocol::VehicleStamp) {
        let wall = wall_nanos();
        self.json(
            topics::PLANS,
            views::PLAN_TAKEN_SCHEMA,
            wall,
            &views::plan_taken(anchor, taken),
        );
    }

    /// When physics steps `first`, `first + 1`, … ran (`now`, their times on
    /// the vehicle clock), now, as [`topics::STEPS`].
    pub fn steps(&mut self, first: u64, now: &[protocol::VehicleStamp]) {
        let wall = wall_nanos();
        self.json(
            topics::STEPS,
            views::STEPS_SCHEMA,
            wall,
            &views::steps(first, now),
        );
    }

    /// A LiDAR frame (x, y, z in the vehicle frame, intensity), now, as
    /// [`topics::LIDAR`].
    pub fn lidar(&mut self, points: &[[f32; 4]]) {
        let wall = wall_nanos();
        self.foxglove(topics::LIDAR, wall, &views::point_cloud(wall, points));
    }

    fn stop(&mut self) {
        if let Some(recorder) = self.recorder.take() {
            match recorder.finish() {
                Ok(summary) => self.finished = Some(summary),
                Err(e) => tracing::error!("{}: recording not finished: {e}", self.who),
            }
        }
    }

    /// Finishes the file; what it holds, if anything was recorded.
    pub fn finish(mut self) -> Option<RecordingSummary> {
        self.stop();
        self.finished.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::messages::{FrameTransform, Quaternion, Timestamp, Vector3};
    use protocol::{Command, Id, Message, StationStamp};

    #[test]
    fn a_recording_reads_back_with_its_schemas_and_counts() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("session.mcap");
        let mut recording = Recording::new("test", Some(&path)).unwrap();
        let command = Command {
            station_id: Id::new("station1").unwrap(),
            seq: 1,
            station_stamp: StationStamp::from_nanos(5),
            steering: 0.25,
            throttle: 0.5,
            brake: 0.0,
            echo: None,
            e_stop: false,
            deadman: true,
            lease: None,
            reverse: false,
        };
        for i in 0..3 {
            recording.message_at("teleop/car1/cmd", 1_000 + i, &command.encode().unwrap());
        }
        let tf = FrameTransform {
            timestamp: Some(Timestamp::new(1, 2)),
            parent_frame_id: "world".into(),
            child_frame_id: "vehicle".into(),
            translation: Some(Vector3 {
                x: 1.0,
                y: 2.0,
                z: 0.0,
            }),
            rotation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        };
        recording.foxglove("/tf", 2_000, &tf);
        let summary = recording.finish().unwrap();
        assert_eq!(
            summary.messages,
            vec![("teleop/car1/cmd".to_owned(), 3), ("/tf".to_owned(), 1)]
        );

        let bytes = std::fs::read(&path).unwrap();
        let mut seen = HashMap::new();
        for message in mcap::MessageStream::new(&bytes).unwrap() {
            let message = message.unwrap();
            let schema = message.channel.schema.as_ref().unwrap();
            *seen
                .entry((message.channel.topic.clone(), schema.name.clone()))
                .or_insert(0) += 1;
            if message.channel.topic == "teleop/car1/cmd" {
                assert_eq!(Command::decode(&message.data).unwrap(), command);
                assert_eq!(schema.data.as_ref(), protocol::FILE_DESCRIPTOR_SET);
            }
        }
        assert_eq!(
            seen.get(&("teleop/car1/cmd".into(), "ptgc.v1.Envelope".into())),
            Some(&3)
        );
        assert_eq!(
            seen.get(&("/tf".into(), "foxglove.FrameTransform".into())),
            Some(&1)
        );
    }
}
