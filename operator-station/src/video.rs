//! The station's video, decoded on its own time-shared thread, off the command
//! path: a decode takes milliseconds, and a state must be answered at once.
//!
//! Frames that arrived together are all decoded, oldest first (an H.264 P-frame
//! refers to the frames before it), but only the newest is shown: a frame older
//! than the newest is dropped, never shown late. After a frame that does not
//! decode, or a gap in the sequence (joined mid-stream, frames lost), the station
//! asks the camera for a key frame rather than wait for the next one.
//!
//! The vehicle sends each frame in parts, paced by its congestion control;
//! the sink puts them together (a frame whose parts did not all come is lost
//! once a newer one is whole) and the thread reports, about every 50 ms, when
//! each part arrived, for the session to send to the vehicle.
//!
//! One sink decodes one camera's stream; the vehicle streams one (`front`).
//! A camera's first frame is key frame 1; seeing it again means the camera
//! restarted, and the sink follows the new stream.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use openh264::formats::YUVSource as _;
use protocol::refusals::{Refusals, decode_reason};
use protocol::{
    CameraIntrinsics, Id, MAX_REPORT_ARRIVALS, Message, PartArrival, Pose3, StationStamp,
    VehicleStamp, VideoFrame, VideoRate,
};

use crate::lock;

/// Key frames are asked for at most this often.
const KEY_FRAME_EVERY: Duration = Duration::from_secs(1);
/// Arrivals are reported about this often.
const REPORT_EVERY: Duration = Duration::from_millis(50);
/// Frames being put together at once; older ones are given up.
const ASSEMBLING: usize = 8;

/// Why the video could not start.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// OpenH264's decoder did not start.
    #[error("H.264 decoder: {0}")]
    Decoder(#[from] openh264::Error),
    /// The decoding thread could not be spawned.
    #[error("cannot spawn the video thread: {0}")]
    Thread(#[from] std::io::Error),
}

/// What happened to the frames received.
#[derive(Debug, Default)]
pub struct VideoCounts {
    /// Frames decoded and shown.
    pub shown: AtomicU64,
    /// Frames decoded but not shown, because a newer one had arrived with them.
    pub superseded: AtomicU64,
    /// Frames not newer than the one shown (late or repeated): dropped.
    pub stale: AtomicU64,
    /// Frames that did not decode.
    pub bad: AtomicU64,
    /// Samples that are not a valid `VideoFrame`.
    pub malformed: AtomicU64,
    /// Frames never received: the gaps in the sequence numbers.
    pub lost: AtomicU64,
    /// Payload bytes of the valid frames received.
    pub bytes: AtomicU64,
    /// What the vehicle's congestion control last said: its estimate of
    /// the link and its target, bit/s, the rung and how many, the queueing
    /// delay, ms (all 0 before the first frame that says).
    pub link_estimate_bps: AtomicU64,
    /// See `link_estimate_bps`.
    pub target_bps: AtomicU64,
    /// See `link_estimate_bps`.
    pub rung: AtomicU64,
    /// See `link_estimate_bps`.
    pub rungs: AtomicU64,
    /// See `link_estimate_bps`.
    pub queue_delay_ms: AtomicU64,
}

impl VideoCounts {
    fn add(counter: &AtomicU64) {
        Self::add_n(counter, 1);
    }

    fn add_n(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }

    /// A counter's value.
    pub fn get(counter: &AtomicU64) -> u64 {
        counter.load(Ordering::Relaxed)
    }

    fn set_rate(&self, rate: &VideoRate) {
        let set = |c: &AtomicU64, v: u32| c.store(v.into(), Ordering::Relaxed);
        set(&self.link_estimate_bps, rate.link_estimate_bps);
        set(&self.target_bps, rate.target_bps);
        set(&self.rung, rate.rung);
        set(&self.rungs, rate.rungs);
        set(&self.queue_delay_ms, rate.queue_delay_ms);
    }

    /// What the vehicle's congestion control last said, if anything.
    pub fn rate(&self) -> Option<VideoRate> {
        let get = |c: &AtomicU64| u32::try_from(Self::get(c)).unwrap_or(u32::MAX);
        (get(&self.rungs) > 0).then(|| VideoRate {
            link_estimate_bps: get(&self.link_estimate_bps),
            target_bps: get(&self.target_bps),
            rung: get(&self.rung),
            rungs: get(&self.rungs),
            queue_delay_ms: get(&self.queue_delay_ms),
        })
    }
}

/// The parts of one frame received so far.
#[derive(Debug)]
struct Assembly {
    payloads: Vec<Option<Vec<u8>>>,
    got: usize,
}

/// What one batch of frames gave.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Batch {
    /// The capture stamp of the frame now on the screen, if one was shown.
    pub shown: Option<VehicleStamp>,
    /// A camera whose stream cannot be decoded until its next key frame.
    pub key_frame_wanted: Option<Id>,
}

/// The image on the screen, for a window to draw: RGBA, row by row, and
/// the camera it came from.
#[derive(Debug, Clone)]
pub struct Picture {
    /// The frame's sequence number.
    pub seq: u64,
    /// When the camera captured it, vehicle clock.
    pub capture_stamp: VehicleStamp,
    /// When its sample arrived at this station.
    pub arrived: Instant,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width × height × 4` bytes.
    pub rgba: Vec<u8>,
    /// The camera model the frame was sent with.
    pub intrinsics: CameraIntrinsics,
    /// Where the camera sits on the vehicle.
    pub vehicle_from_camera: Pose3,
}

/// The newest picture, handed from the decoding thread to whoever draws it;
/// an undrawn picture is replaced by a newer one, never queued.
#[derive(Clone, Default)]
pub struct PictureSlot {
    newest: Arc<Mutex<Option<Picture>>>,
    wake: Arc<Mutex<Option<Waker>>>,
}

type Waker = Box<dyn Fn() + Send + Sync>;

impl std::fmt::Debug for PictureSlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PictureSlot").finish_non_exhaustive()
    }
}

impl PictureSlot {
    /// Calls `wake` whenever a new picture is put in the slot (a window
    /// repaints at once, rather than at its next frame).
    pub fn wake_with(&self, wake: impl Fn() + Send + Sync + 'static) {
        *lock(&self.wake) = Some(Box::new(wake));
    }

    fn put(&self, picture: Picture) {
        *lock(&self.newest) = Some(picture);
        if let Some(wake) = &*lock(&self.wake) {
            wake();
        }
    }

    /// The picture put since the last call, if any.
    pub fn take(&self) -> Option<Picture> {
        lock(&self.newest).take()
    }
}

/// The decoder and what it has shown, sans threads.
pub struct VideoSink {
    decoder: openh264::decoder::Decoder,
    last_seq: Option<u64>,
    /// Frames whose parts are still coming, by sequence number.
    assembling: BTreeMap<u64, Assembly>,
    /// The newest frame put together: parts of older ones come too late.
    completed: Option<u64>,
    /// Frames do not decode until the next key frame (logged once).
    broken: bool,
    counts: Arc<VideoCounts>,
    /// Where the shown frames' images go, for a window.
    pictures: Option<PictureSlot>,
}

impl std::fmt::Debug for VideoSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoSink")
            .field("last_seq", &self.last_seq)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl VideoSink {
    /// A sink with a fresh H.264 decoder.
    pub fn new(counts: Arc<VideoCounts>) -> Result<Self, VideoError> {
        Ok(Self {
            decoder: openh264::decoder::Decoder::new()?,
            last_seq: None,
            assembling: BTreeMap::new(),
            completed: None,
            broken: false,
            counts,
            pictures: None,
        })
    }

    /// Puts the image of each frame shown into `slot`.
    #[must_use]
    pub fn with_pictures(mut self, slot: PictureSlot) -> Self {
        self.pictures = Some(slot);
        self
    }

    /// Takes a part of a frame; the frame, whole, once its last part is in
    /// (a frame sent whole at once). Parts of frames already shown, and
    /// parts that do not fit the frame's, are dropped.
    pub fn assemble(&mut self, mut part: VideoFrame) -> Option<VideoFrame> {
        if let Some(rate) = &part.rate {
            self.counts.set_rate(rate);
        }
        if part.parts == 1 {
            return Some(part);
        }
        if part.seq == 1 && part.key_frame {
            // A new stream (the camera restarted): nothing before counts.
            self.completed = None;
            self.assembling.retain(|seq, _| *seq == 1);
        } else if self
            .last_seq
            .max(self.completed)
            .is_some_and(|last| part.seq <= last)
        {
            VideoCounts::add(&self.counts.stale);
            return None;
        }
        let parts = part.parts as usize;
        let entry = self.assembling.entry(part.seq).or_insert_with(|| Assembly {
            payloads: vec![None; parts],
            got: 0,
        });
        let same_shape = entry.payloads.len() == parts;
        let Some(slot) = entry
            .payloads
            .get_mut(part.part as usize)
            .filter(|slot| same_shape && slot.is_none())
        else {
            // Another frame's parts under this number, or this part twice.
            VideoCounts::add(&self.counts.malformed);
            return None;
        };
        *slot = Some(std::mem::take(&mut part.payload));
        entry.got += 1;
        if entry.got < parts {
            while self.assembling.len() > ASSEMBLING {
                self.assembling.pop_first();
            }
            return None;
        }
        let whole = self.assembling.remove(&part.seq)?;
        // Older frames still missing parts will not be decoded now.
        self.assembling.retain(|seq, _| *seq > part.seq);
        self.completed = Some(part.seq);
        let payload = whole.payloads.into_iter().flatten().flatten().collect();
        Some(VideoFrame {
            payload,
            part: 0,
            parts: 1,
            ..part
        })
    }

    /// Takes the frames that arrived since the last call, oldest first (the
    /// first of them at `arrived`).
    pub fn on_frames(&mut self, frames: Vec<VideoFrame>, arrived: Instant) -> Batch {
        let mut batch = Batch::default();
        let newest = frames.iter().map(|f| f.seq).max();
        for frame in frames {
            // The first frame a camera makes (after a restart of the
            // vehicle's software, too) is key frame 1: a new stream.
            if frame.seq == 1 && frame.key_frame && self.last_seq.is_some() {
                tracing::info!("the video stream starts again (the camera restarted)");
                self.last_seq = None;
            }
            if self.last_seq.is_some_and(|last| frame.seq <= last) {
                VideoCounts::add(&self.counts.stale);
                continue;
            }
            let gap = self.last_seq.map_or(0, |last| frame.seq - last - 1);
            VideoCounts::add_n(&self.counts.lost, gap);
            VideoCounts::add_n(&self.counts.bytes, frame.payload.len() as u64);
            let lost = gap > 0;
            self.last_seq = Some(frame.seq);
            let shown = Some(frame.seq) == newest;
            let decoded = match self.decoder.decode(&frame.payload) {
                Ok(Some(image)) => {
                    if shown && let Some(slot) = &self.pictures {
                        let (width, height) = image.dimensions();
                        let mut rgba = vec![0; width * height * 4];
                        image.write_rgba8(&mut rgba);
                        slot.put(Picture {
                            seq: frame.seq,
                            capture_stamp: frame.capture_stamp,
                            arrived,
                            width,
                            height,
                            rgba,
                            intrinsics: frame.intrinsics,
                            vehicle_from_camera: frame.vehicle_from_camera,
                        });
                    }
                    true
                }
                Ok(None) => false,
                Err(e) => {
                    VideoCounts::add(&self.counts.bad);
                    if !self.broken {
                        tracing::warn!(
                            "video frame {} does not decode ({e}); waiting for a key frame",
                            frame.seq
                        );
                    }
                    false
                }
            };
            self.broken = !decoded;
            if decoded && shown {
                VideoCounts::add(&self.counts.shown);
                batch.shown = Some(frame.capture_stamp);
            } else if decoded {
                VideoCounts::add(&self.counts.superseded);
            }
            if (!decoded || lost) && !frame.key_frame {
                batch.key_frame_wanted = Some(frame.camera_id.clone());
            }
        }
        batch
    }
}

/// A video sample as it arrived.
#[derive(Debug)]
pub struct VideoSample {
    /// Its key expression.
    pub key: String,
    /// Its payload.
    pub bytes: Vec<u8>,
    /// When it arrived.
    pub arrived: Instant,
}

/// A video sample for the command loop to record.
#[derive(Debug)]
pub struct Received {
    /// Its key expression.
    pub key: String,
    /// When it arrived, wall clock.
    pub wall: u64,
    /// The sample as received.
    pub bytes: Vec<u8>,
    /// The frame this part completed, whole (Foxglove's view of it).
    pub whole: Option<VideoFrame>,
}

/// When parts of a camera's frames arrived, for the vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrivals {
    /// The camera.
    pub camera_id: Id,
    /// 1 ..= [`MAX_REPORT_ARRIVALS`] parts, on the video thread's clock.
    pub arrivals: Vec<PartArrival>,
}

/// What the video thread tells the command loop.
#[derive(Debug)]
pub enum VideoEvent {
    /// A frame to record (only when recording).
    Received(Box<Received>),
    /// A frame is now on the screen: its capture stamp.
    Shown(VehicleStamp),
    /// Parts arrived: to report to the vehicle.
    Arrivals(Arrivals),
}

/// The decoding thread. It ends when every sender of its samples is gone.
#[derive(Debug)]
pub struct VideoThread {
    handle: JoinHandle<()>,
    /// What it did so far.
    pub counts: Arc<VideoCounts>,
}

impl VideoThread {
    /// Starts decoding the samples of `samples`,
    /// telling `emit` what happened and `want_key_frame` which camera to ask
    /// for a key frame (at most once a second); the images shown go to
    /// `pictures` where given.
    pub fn spawn(
        samples: Receiver<VideoSample>,
        emit: impl Fn(VideoEvent) + Send + 'static,
        want_key_frame: impl Fn(Id) + Send + 'static,
        record: bool,
        pictures: Option<PictureSlot>,
    ) -> Result<Self, VideoError> {
        let counts = Arc::new(VideoCounts::default());
        let mut sink = VideoSink::new(counts.clone())?;
        if let Some(slot) = pictures {
            sink = sink.with_pictures(slot);
        }
        let handle = std::thread::Builder::new()
            .name("station-video".into())
            .spawn(move || {
                // Time-shared whatever spawned it: commands come first.
                realtime::Scheduling::Normal.apply();
                run(&mut sink, &samples, &emit, &want_key_frame, record)
            })?;
        Ok(Self { handle, counts })
    }

    /// Waits for the thread to end (after its samples' senders are gone).
    pub fn join(self) -> Arc<VideoCounts> {
        if self.handle.join().is_err() {
            tracing::error!("the video thread panicked");
        }
        self.counts
    }
}

fn run(
    sink: &mut VideoSink,
    samples: &Receiver<VideoSample>,
    emit: &impl Fn(VideoEvent),
    want_key_frame: &impl Fn(Id),
    record: bool,
) {
    let mut last_key_request: Option<Instant> = None;
    let mut refusals = Refusals::default();
    // Arrivals are stamped on this thread's own clock: the vehicle compares
    // them only with each other.
    let epoch = Instant::now();
    let mut report = Report::default();
    loop {
        let first = match samples.recv_timeout(REPORT_EVERY) {
            Ok(first) => first,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                report.flush(emit);
                continue;
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        };
        let arrived = first.arrived;
        let mut frames = Vec::new();
        for sample in std::iter::once(first).chain(samples.try_iter()) {
            let VideoSample {
                key,
                bytes,
                arrived,
            } = sample;
            let part = match VideoFrame::decode(&bytes) {
                Ok(part) => part,
                Err(e) => {
                    VideoCounts::add(&sink.counts.malformed);
                    refusals.refuse(&decode_reason("video frame", &e), &e, Instant::now());
                    continue;
                }
            };
            report.add(
                &part,
                StationStamp::from_duration(arrived.duration_since(epoch)),
            );
            let whole = sink.assemble(part);
            if record {
                let received = Received {
                    key,
                    wall: recording::wall_nanos(),
                    bytes,
                    whole: whole.clone(),
                };
                emit(VideoEvent::Received(Box::new(received)));
            }
            frames.extend(whole);
        }
        let batch = sink.on_frames(frames, arrived);
        if let Some(stamp) = batch.shown {
            emit(VideoEvent::Shown(stamp));
        }
        if let Some(camera) = batch.key_frame_wanted
            && last_key_request.is_none_or(|t| t.elapsed() >= KEY_FRAME_EVERY)
        {
            last_key_request = Some(Instant::now());
            want_key_frame(camera);
        }
        if report.is_due() {
            report.flush(emit);
        }
    }
    report.flush(emit);
}

/// The arrivals not yet reported.
#[derive(Debug, Default)]
struct Report {
    camera_id: Option<Id>,
    arrivals: Vec<PartArrival>,
    since: Option<Instant>,
}

impl Report {
    fn add(&mut self, part: &VideoFrame, at: StationStamp) {
        if self.camera_id.as_ref() != Some(&part.camera_id) {
            // One camera per report (the vehicle streams one).
            self.arrivals.clear();
            self.camera_id = Some(part.camera_id.clone());
        }
        if self.arrivals.len() < MAX_REPORT_ARRIVALS
            && let Ok(bytes) = u32::try_from(part.payload.len())
            && bytes > 0
        {
            self.arrivals.push(PartArrival {
                seq: part.seq,
                part: part.part,
                arrival: at,
                bytes,
            });
        }
        self.since.get_or_insert_with(Instant::now);
    }

    fn is_due(&self) -> bool {
        self.since.is_some_and(|t| t.elapsed() >= REPORT_EVERY)
            || self.arrivals.len() >= MAX_REPORT_ARRIVALS
    }

    fn flush(&mut self, emit: &impl Fn(VideoEvent)) {
        self.since = None;
        if self.arrivals.is_empty() {
            return;
        }
        if let Some(camera_id) = self.camera_id.clone() {
            emit(VideoEvent::Arrivals(Arrivals {
                camera_id,
                arrivals: std::mem::take(&mut self.arrivals),
            }));
        }
    }
}
