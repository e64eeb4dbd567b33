//! The sender against a simulated bottleneck: a FIFO link whose capacity and
//! one-way delay change over time, with the state and the guidance sharing
//! it, and the station's reports coming back over a delayed return path.
//! Stepped at 1 ms; everything is deterministic.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::collections::VecDeque;
use std::time::Duration;

use congestion::{Arrival, Config, Ladder, VideoSender};

#[derive(Debug, Clone, Copy)]
enum Packet {
    Video { seq: u64, part: u32, bytes: u32 },
    State { sent: f64 },
    Guidance,
}

impl Packet {
    fn bytes(&self) -> f64 {
        match self {
            Self::Video { bytes, .. } => f64::from(*bytes) + 80.0,
            Self::State { .. } => 180.0,
            Self::Guidance => 1000.0,
        }
    }
}

struct Link<C, D> {
    capacity: C,
    delay: D,
    queue: VecDeque<Packet>,
    /// The packet on the wire, when its last bit leaves.
    serving: Option<(f64, Packet)>,
    /// Left the bottleneck, arriving at the given time.
    flying: VecDeque<(f64, Packet)>,
    last_arrival: f64,
}

impl<C: Fn(f64) -> f64, D: Fn(f64) -> f64> Link<C, D> {
    fn new(capacity: C, delay: D) -> Self {
        Self {
            capacity,
            delay,
            queue: VecDeque::new(),
            serving: None,
            flying: VecDeque::new(),
            last_arrival: 0.0,
        }
    }

    /// Advances to `t`; returns what arrived at the station by then.
    fn step(&mut self, t: f64) -> Vec<(f64, Packet)> {
        loop {
            match self.serving {
                Some((done, packet)) if done <= t => {
                    let arrival = (done + (self.delay)(done)).max(self.last_arrival);
                    self.last_arrival = arrival;
                    self.flying.push_back((arrival, packet));
                    self.serving = None;
                    if let Some(next) = self.queue.pop_front() {
                        let start = done;
                        let time = next.bytes() * 8.0 / (self.capacity)(start);
                        self.serving = Some((start + time, next));
                    }
                }
                Some(_) => break,
                None => match self.queue.pop_front() {
                    Some(next) => {
                        let time = next.bytes() * 8.0 / (self.capacity)(t);
                        self.serving = Some((t + time, next));
                    }
                    None => break,
                },
            }
        }
        let mut arrived = Vec::new();
        while self.flying.front().is_some_and(|(at, _)| *at <= t) {
            arrived.push(self.flying.pop_front().unwrap());
        }
        arrived
    }
}

/// What a run measured, per second of simulated time.
#[derive(Debug, Default)]
struct Run {
    /// (arrival time, queueing delay of a state: its one-way delay above the path's).
    state_queueing: Vec<(f64, f64)>,
    /// (arrival time, bytes) of video parts.
    video: Vec<(f64, f64)>,
    /// Capture times of frames sent whole.
    frames: Vec<f64>,
    /// The rung every 100 ms.
    rungs: Vec<usize>,
}

impl Run {
    fn state_p95(&self, from: f64, to: f64) -> f64 {
        let mut q: Vec<f64> = self
            .state_queueing
            .iter()
            .filter(|(t, _)| (from..to).contains(t))
            .map(|(_, q)| *q)
            .collect();
        q.sort_by(f64::total_cmp);
        if q.is_empty() {
            return f64::NAN;
        }
        q[((q.len() as f64 * 0.95) as usize).saturating_sub(1)]
    }

    fn video_bps(&self, from: f64, to: f64) -> f64 {
        let bytes: f64 = self
            .video
            .iter()
            .filter(|(t, _)| (from..to).contains(t))
            .map(|(_, b)| b)
            .sum();
        bytes * 8.0 / (to - from)
    }

    fn fps(&self, from: f64, to: f64) -> f64 {
        self.frames
            .iter()
            .filter(|t| (from..to).contains(*t))
            .count() as f64
            / (to - from)
    }
}

/// How long the camera takes to make a frame, ms.
const CAMERA_MS: u64 = 30;

fn simulate(
    seconds: f64,
    capacity: impl Fn(f64) -> f64,
    delay: impl Fn(f64) -> f64,
    back_delay: f64,
) -> Run {
    let mut sender = VideoSender::new(Config::default(), Ladder::default());
    let mut link = Link::new(capacity, &delay);
    let mut run = Run::default();
    let mut reports: VecDeque<(f64, Vec<Arrival>)> = VecDeque::new();
    let mut pending: Vec<Arrival> = Vec::new();
    let mut frame_parts: std::collections::HashMap<u64, (u32, u32, f64)> = Default::default();
    let mut seq = 0;
    let mut making: Option<(u64, u64, usize, f64)> = None;
    let mut last_report = 0.0;
    let steps = (seconds * 1000.0) as u64;
    for ms in 0..steps {
        let t = ms as f64 / 1000.0;
        let now = Duration::from_millis(ms);
        while reports.front().is_some_and(|(at, _)| *at <= t) {
            let (_, arrivals) = reports.pop_front().unwrap();
            sender.on_report(now, &arrivals);
        }
        let plan = sender.update(now);
        if ms % 100 == 0 {
            run.rungs.push(plan.rung);
        }
        if ms % 50 == 0 {
            link.queue.push_back(Packet::State { sent: t });
            link.queue.push_back(Packet::Guidance);
            sender.on_other_sent(now, 1180);
            if sender.frame_due(now) {
                seq += 1;
                let rung = sender.ladder().rungs()[plan.rung];
                let mut bytes = plan.target_bps / rung.fps / 8.0;
                if seq % 40 == 1 {
                    bytes *= 4.0; // a key frame
                }
                // The camera takes 30 ms to render and encode it.
                sender.frame_requested(now);
                making = Some((ms + CAMERA_MS, seq, bytes as usize, t));
            }
        }
        if let Some((ready, seq, bytes, captured)) = making
            && ready == ms
        {
            let parts = sender.queue_frame(seq, bytes);
            frame_parts.insert(seq, (parts, 0, captured));
            making = None;
        }
        while let Some(part) = sender.pop_due(now) {
            link.queue.push_back(Packet::Video {
                seq: part.seq,
                part: part.part,
                bytes: part.range.len() as u32,
            });
        }
        for (at, packet) in link.step(t) {
            match packet {
                Packet::Video { seq, part, bytes } => {
                    pending.push(Arrival {
                        seq,
                        part,
                        at: Duration::from_secs_f64(at + 7.0), // the station's own clock
                        bytes,
                    });
                    run.video.push((at, f64::from(bytes)));
                    let entry = frame_parts.get_mut(&seq).unwrap();
                    entry.1 += 1;
                    if entry.1 == entry.0 {
                        run.frames.push(entry.2);
                    }
                }
                Packet::State { sent } => {
                    // The path's own delay at about when it left the queue.
                    let path = delay(at - delay(at));
                    run.state_queueing.push((at, at - sent - path));
                }
                Packet::Guidance => {}
            }
        }
        if t - last_report >= 0.05 && !pending.is_empty() {
            reports.push_back((t + back_delay, std::mem::take(&mut pending)));
            last_report = t;
        }
    }
    run
}

#[test]
fn at_one_megabit_states_do_not_queue_behind_video() {
    let run = simulate(60.0, |_| 1e6, |_| 0.15, 0.15);
    let q = run.state_p95(10.0, 60.0);
    let video = run.video_bps(10.0, 60.0);
    let fps = run.fps(10.0, 60.0);
    println!(
        "state queueing p95 {:.1} ms, video {:.0} kbit/s, {fps:.1} fps",
        q * 1e3,
        video / 1e3
    );
    assert!(q < 0.020, "state queueing p95 {q}");
    assert!(video > 0.55e6, "video {video}");
    assert!(fps >= 10.0, "{fps} fps");
}

#[test]
fn a_step_down_drains_within_two_seconds_and_a_step_up_is_used_within_ten() {
    let capacity = |t: f64| {
        if (20.0..40.0).contains(&t) {
            0.8e6
        } else {
            4e6
        }
    };
    let run = simulate(60.0, capacity, |_| 0.15, 0.15);
    let before = run.state_p95(10.0, 20.0);
    let after_down = run.state_p95(23.0, 40.0);
    let worst_down = run
        .state_queueing
        .iter()
        .filter(|(t, _)| (20.0..40.0).contains(t))
        .map(|(_, q)| *q)
        .fold(0.0, f64::max);
    let drained = run
        .state_queueing
        .iter()
        .filter(|(t, q)| *t >= 20.0 && *q > 0.05)
        .map(|(t, _)| *t)
        .fold(20.0, f64::max);
    let video_up = run.video_bps(48.0, 50.0);
    println!(
        "before {:.1} ms, after the step down p95 {:.1} ms (worst {:.0} ms), drained {:.2} s after it; \
         video 8–10 s after the step up {:.0} kbit/s",
        before * 1e3,
        after_down * 1e3,
        worst_down * 1e3,
        drained - 20.0,
        video_up / 1e3
    );
    // What was sent at 3 Mbit/s before the vehicle could know (a round trip
    // of 300 ms and a report) drains at the 0.6 Mbit/s the state and the
    // guidance leave: about 0.41 s × 3.06 / 0.61 ≈ 2.1 s at best, and a drop
    // is believed after a second report.
    assert!(
        drained - 20.0 <= 2.5,
        "drained {:.2} s after",
        drained - 20.0
    );
    assert!(after_down < 0.02, "{after_down}");
    assert!(video_up >= 0.75 * 4e6, "{video_up}");
    let rung_up = run.rungs[run.rungs.len() - 1];
    assert_eq!(rung_up, 3, "back on the best rung");
}

#[test]
fn a_wandering_path_delay_is_not_mistaken_for_a_queue() {
    // 90–275 ms, wandering over seconds, with a spike a minute.
    let delay = |t: f64| {
        let spike = if (t % 20.0) < 0.5 { 0.08 } else { 0.0 };
        0.18 + 0.06 * (t * 0.7).sin() + 0.03 * (t * 3.1).sin() + spike
    };
    let run = simulate(60.0, |_| 1e6, delay, 0.15);
    let q = run.state_p95(10.0, 60.0);
    let video = run.video_bps(10.0, 60.0);
    let fps = run.fps(10.0, 60.0);
    println!(
        "state queueing p95 {:.1} ms, video {:.0} kbit/s, {fps:.1} fps",
        q * 1e3,
        video / 1e3
    );
    assert!(q < 0.030, "{q}");
    assert!(video > 0.45e6, "{video}");
    assert!(fps >= 10.0, "{fps}");
}

#[test]
fn without_reports_the_video_backs_off_to_its_lowest() {
    let mut sender = VideoSender::new(Config::default(), Ladder::default());
    let mut seq = 0;
    for ms in (0..6000).step_by(50) {
        let now = Duration::from_millis(ms);
        sender.update(now);
        if sender.frame_due(now) {
            seq += 1;
            sender.frame_requested(now);
            sender.queue_frame(seq, 3000);
        }
        while sender.pop_due(now).is_some() {}
    }
    let plan = sender.update(Duration::from_millis(6000));
    assert_eq!(plan.rung, 0, "{plan:?}");
    assert!(plan.target_bps <= 150e3, "{plan:?}");
}
