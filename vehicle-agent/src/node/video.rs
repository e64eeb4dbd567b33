//! The vehicle's video under congestion control: frames are made at the
//! rung's size, rate and bitrate, cut into parts the pacer lets out one by
//! one, and steered by the lease holder's arrival reports
//! ([`congestion::VideoSender`]).

use std::collections::VecDeque;
use std::time::Duration;

use camera::stream::{HEIGHT, Quality, WIDTH};
use congestion::{Arrival, Config, Ladder, VideoSender};
use protocol::{VideoFrame, VideoRate, VideoReport};

/// What the summary tells of the video.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VideoSummary {
    /// Parts published.
    pub parts: u64,
    /// Reports taken (from the holder, or anyone while nobody held control).
    pub reports: u64,
    /// Parts the reports never named.
    pub lost_parts: u64,
    /// Frames not made because the pacer still held the last one's parts or
    /// a standing queue was draining.
    pub frames_held: u64,
    /// The last estimate of the link, bit/s.
    pub estimate_bps: f64,
    /// The last target, bit/s.
    pub target_bps: f64,
    /// The last rung, 0 the lowest.
    pub rung: usize,
}

/// The recording's video while no station watches (the vehicle's black
/// box): 400 × 300 at 10 fps, 250 kbit/s, made for the file only.
pub(super) const BLACK_BOX: Quality = Quality {
    divisor: 2,
    fps: 10.0,
    bitrate_bps: 250_000,
};

/// The video's sender and the frames whose parts are still going out.
pub(super) struct VideoOut {
    sender: VideoSender,
    frames: VecDeque<VideoFrame>,
    /// When the last frame for the recording alone was asked for.
    black_box_asked: Option<Duration>,
    pub(super) summary: VideoSummary,
}

impl VideoOut {
    pub(super) fn new() -> Self {
        Self {
            sender: VideoSender::new(Config::default(), Ladder::default()),
            frames: VecDeque::new(),
            black_box_asked: None,
            summary: VideoSummary::default(),
        }
    }

    /// Takes the plan at `now` (vehicle time since the start); a change of
    /// rung is logged.
    pub(super) fn update(&mut self, now: Duration) {
        let before = self.sender.plan().rung;
        let plan = self.sender.update(now);
        if plan.rung != before {
            let quality = self.quality();
            tracing::info!(
                "video: {}, {}x{} at {} fps",
                self.rate(),
                WIDTH / quality.divisor,
                HEIGHT / quality.divisor,
                quality.fps,
            );
        }
        self.summary.estimate_bps = plan.estimate_bps;
        self.summary.target_bps = plan.target_bps;
        self.summary.rung = plan.rung;
    }

    /// How the next frame is to be made.
    pub(super) fn quality(&self) -> Quality {
        let plan = self.sender.plan();
        let rung = self.sender.ladder().rungs()[plan.rung];
        Quality {
            divisor: rung.divisor,
            fps: rung.fps as f32,
            bitrate_bps: plan.target_bps as u32,
        }
    }

    /// Whether a frame is due at `now`; one held back is counted.
    pub(super) fn frame_due(&mut self, now: Duration) -> bool {
        let due = self.sender.frame_due(now);
        if !due && self.sender.plan().pause_until.is_some() {
            self.summary.frames_held += 1;
        }
        due
    }

    /// Whether a frame for the recording alone ([`BLACK_BOX`]) is due at
    /// `now`, nobody watching; if so, it counts as asked for.
    pub(super) fn black_box_due(&mut self, now: Duration) -> bool {
        let period = Duration::from_secs_f32(1.0 / BLACK_BOX.fps);
        let due = self
            .black_box_asked
            .is_none_or(|at| now.saturating_sub(at) >= period);
        if due {
            self.black_box_asked = Some(now);
        }
        due
    }

    /// The camera was asked for a frame at `now`.
    pub(super) fn requested(&mut self, now: Duration) {
        self.sender.frame_requested(now);
    }

    /// What the frames say of the video now.
    pub(super) fn rate(&self) -> VideoRate {
        let plan = self.sender.plan();
        VideoRate {
            link_estimate_bps: plan.estimate_bps as u32,
            target_bps: plan.target_bps as u32,
            rung: plan.rung as u32,
            rungs: self.sender.ladder().rungs().len() as u32,
            queue_delay_ms: plan.queue_delay.as_millis() as u32,
        }
    }

    /// Queues a finished frame (with the rate stamped on it) to go out in
    /// parts.
    pub(super) fn queue(&mut self, frame: VideoFrame) {
        if frame.payload.is_empty() {
            return;
        }
        self.sender.queue_frame(frame.seq, frame.payload.len());
        self.frames.push_back(frame);
    }

    /// The parts due at `now`, as messages.
    pub(super) fn due_parts(&mut self, now: Duration) -> Vec<VideoFrame> {
        let mut out = Vec::new();
        while let Some(part) = self.sender.pop_due(now) {
            while self.frames.front().is_some_and(|f| f.seq != part.seq) {
                self.frames.pop_front();
            }
            let Some(frame) = self.frames.front() else {
                continue;
            };
            out.push(VideoFrame {
                camera_id: frame.camera_id.clone(),
                seq: frame.seq,
                capture_stamp: frame.capture_stamp,
                codec: frame.codec,
                key_frame: frame.key_frame,
                width: frame.width,
                height: frame.height,
                intrinsics: frame.intrinsics,
                vehicle_from_camera: frame.vehicle_from_camera,
                payload: frame.payload[part.range.clone()].to_vec(),
                part: part.part,
                parts: part.parts,
                rate: frame.rate,
            });
            if part.part + 1 == part.parts {
                self.frames.pop_front();
            }
        }
        self.summary.parts += out.len() as u64;
        out
    }

    /// The vehicle sent `bytes` of state or guidance at `now`.
    pub(super) fn other_sent(&mut self, now: Duration, bytes: usize) {
        self.sender.on_other_sent(now, bytes as u64);
    }

    /// A report the caller has checked may steer the video.
    pub(super) fn on_report(&mut self, now: Duration, report: &VideoReport) {
        let arrivals: Vec<Arrival> = report
            .arrivals
            .iter()
            .map(|a| Arrival {
                seq: a.seq,
                part: a.part,
                at: Duration::from_nanos(a.arrival.as_nanos()),
                bytes: a.bytes,
            })
            .collect();
        if self.sender.on_report(now, &arrivals) > 0 {
            self.summary.reports += 1;
        }
        self.summary.lost_parts = self.sender.lost();
    }
}
