//! The station's video against the vehicle's camera: frames rendered and
//! encoded by `camera::stream::CameraStream` (lavapipe + OpenH264),
//! decoded by `operator_station::video::VideoSink`.
//!
//! - Of frames that arrive together, only the newest is shown: older ones are
//!   dropped (decoded for reference), never shown late.
//! - A frame older than the one shown is dropped.
//! - A station that joins mid-stream asks for a key frame; the camera makes
//!   its next frame one, and it decodes.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: failed setup should panic"
)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use camera::stream::{CameraStream, Quality, StreamSettings};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use operator_station::video::{PictureSlot, VideoCounts, VideoSink};
use protocol::{Id, VideoFrame};
use road::RoadNetwork;
use vehicle_control::vehicle_clock;
use vehicle_sim::rig::vehicle_from_camera;

fn camera() -> CameraStream {
    let settings = StreamSettings {
        camera_id: Id::new("front").unwrap(),
        vehicle_from_camera: vehicle_from_camera(),
        bitrate_bps: 2_000_000,
    };
    CameraStream::start(&RoadNetwork::paper_test_road(), settings).unwrap()
}

/// Captures one frame `i` metres along the x axis and waits for it (the
/// camera refuses a capture until it is back waiting for one).
fn frame(camera: &CameraStream, i: u64) -> VideoFrame {
    frame_at(camera, i, FULL)
}

/// The camera's own size, rate and bitrate.
const FULL: Quality = Quality {
    divisor: 1,
    fps: 20.0,
    bitrate_bps: 2_000_000,
};

/// Frame `i` made at `quality`.
fn frame_at(camera: &CameraStream, i: u64, quality: Quality) -> VideoFrame {
    let pose = Isometry3::from_parts(
        Translation3::new(i as f64, 0.0, 0.0),
        UnitQuaternion::identity(),
    );
    // The vehicle clock at 20 Hz.
    let stamp = vehicle_clock(Duration::from_millis(50 * i));
    let deadline = Instant::now() + Duration::from_secs(20);
    while !camera.capture(stamp, pose, quality) {
        assert!(Instant::now() < deadline, "the camera stays busy");
        std::thread::sleep(Duration::from_millis(1));
    }
    loop {
        if let Some(f) = camera.try_frame() {
            return f.unwrap();
        }
        assert!(Instant::now() < deadline, "no frame from the camera");
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn counts(c: &VideoCounts) -> [u64; 4] {
    [&c.shown, &c.superseded, &c.stale, &c.bad].map(VideoCounts::get)
}

#[test]
fn only_the_newest_frame_is_shown_and_a_late_joiner_gets_a_key_frame() {
    let camera = camera();
    let frames: Vec<VideoFrame> = (0..6).map(|i| frame(&camera, i)).collect();
    assert!(frames[0].key_frame, "a stream starts with a key frame");
    assert!(frames[1..].iter().all(|f| !f.key_frame));

    // Four frames that arrived together: all decoded, the newest shown.
    let counted = Arc::new(VideoCounts::default());
    let mut sink = VideoSink::new(counted.clone()).unwrap();
    let batch = sink.on_frames(frames[..4].to_vec(), Instant::now());
    assert_eq!(batch.shown, Some(frames[3].capture_stamp));
    assert_eq!(batch.key_frame_wanted, None);
    assert_eq!(counts(&counted), [1, 3, 0, 0]);

    // One that comes after a newer one was shown: dropped.
    let batch = sink.on_frames(vec![frames[2].clone(), frames[4].clone()], Instant::now());
    assert_eq!(batch.shown, Some(frames[4].capture_stamp));
    assert_eq!(counts(&counted), [2, 3, 1, 0]);

    // A gap (frame 5 of 0..6 lost on the way): the stream is asked to restart.
    let lost = frame(&camera, 6);
    let batch = sink.on_frames(vec![lost], Instant::now());
    assert_eq!(batch.key_frame_wanted, Some(Id::new("front").unwrap()));
    assert_eq!(VideoCounts::get(&counted.lost), 1);

    // A station that joins mid-stream cannot decode until a key frame comes.
    let joined = Arc::new(VideoCounts::default());
    let pictures = PictureSlot::default();
    let mut late = VideoSink::new(joined.clone())
        .unwrap()
        .with_pictures(pictures.clone());
    let batch = late.on_frames(vec![frames[5].clone()], Instant::now());
    assert_eq!(batch.shown, None);
    assert_eq!(batch.key_frame_wanted, Some(Id::new("front").unwrap()));
    camera.request_key_frame();
    let key = frame(&camera, 7);
    assert!(key.key_frame, "the frame after a request is a key frame");
    let batch = late.on_frames(vec![key.clone()], Instant::now());
    assert_eq!(batch.shown, Some(key.capture_stamp));
    assert_eq!(batch.key_frame_wanted, None);
    assert_eq!(VideoCounts::get(&joined.shown), 1);

    // The window gets the image shown, once.
    let picture = pictures.take().expect("the shown frame's picture");
    assert_eq!((picture.width, picture.height), (800, 600));
    assert_eq!(picture.capture_stamp, key.capture_stamp);
    assert_eq!(picture.rgba.len(), 800 * 600 * 4);
    let first = &picture.rgba[..4];
    assert!(
        picture.rgba.chunks(4).any(|px| px != first),
        "the picture is not one flat colour"
    );
    assert!(pictures.take().is_none(), "a picture is handed over once");
}

/// A smaller rung of the ladder: a key frame of a quarter the pixels with the
/// camera model scaled alike, which the same sink decodes on; back at full
/// size, again a key frame.
#[test]
fn the_picture_steps_down_and_up_the_ladder() {
    let camera = camera();
    let full = frame(&camera, 0);
    let _ = frame(&camera, 1);
    let small = Quality {
        divisor: 2,
        fps: 10.0,
        bitrate_bps: 300_000,
    };
    let down = frame_at(&camera, 2, small);
    assert!(down.key_frame, "a new size starts with a key frame");
    assert_eq!((down.width, down.height), (400, 300));
    assert!((down.intrinsics.fx - full.intrinsics.fx / 2.0).abs() < 1e-9);
    assert!((down.intrinsics.cx - 200.0).abs() < 1e-9);
    let next = frame_at(&camera, 3, small);
    assert!(!next.key_frame);
    let counted = Arc::new(VideoCounts::default());
    let pictures = PictureSlot::default();
    let mut sink = VideoSink::new(counted.clone())
        .unwrap()
        .with_pictures(pictures.clone());
    let _ = sink.on_frames(vec![down.clone()], Instant::now());
    let picture = pictures.take().expect("the small key frame is shown");
    assert_eq!((picture.width, picture.height), (400, 300));
    let up = frame_at(&camera, 4, FULL);
    assert!(up.key_frame, "back at full size, a key frame");
    let _ = sink.on_frames(vec![next, up], Instant::now());
    let picture = pictures.take().expect("the full key frame is shown");
    assert_eq!((picture.width, picture.height), (800, 600));
    assert_eq!(VideoCounts::get(&counted.bad), 0);
}

/// Frames in parts, as the congestion control sends them: parts in any
/// order make the frame; a part twice is refused; a frame missing a part is
/// given up once a newer one is whole, and the gap asks for a key frame.
#[test]
fn frames_in_parts_are_put_together() {
    let camera = camera();
    let frames: Vec<VideoFrame> = (0..3).map(|i| frame(&camera, i)).collect();
    let split = |f: &VideoFrame, n: usize| -> Vec<VideoFrame> {
        let len = f.payload.len();
        (0..n)
            .map(|i| VideoFrame {
                payload: f.payload[len * i / n..len * (i + 1) / n].to_vec(),
                part: i as u32,
                parts: n as u32,
                ..f.clone()
            })
            .collect()
    };
    let counted = Arc::new(VideoCounts::default());
    let mut sink = VideoSink::new(counted.clone()).unwrap();
    let mut parts = split(&frames[0], 3);
    parts.reverse();
    let mut whole: Vec<VideoFrame> = Vec::new();
    for (i, part) in parts.into_iter().enumerate() {
        if i == 1 {
            assert_eq!(sink.assemble(part.clone()), None);
            assert_eq!(sink.assemble(part), None, "the same part twice");
        } else {
            whole.extend(sink.assemble(part));
        }
    }
    assert_eq!(VideoCounts::get(&counted.malformed), 1);
    assert_eq!(whole.len(), 1, "the key frame, whole");
    assert_eq!(whole[0].payload, frames[0].payload);
    assert_eq!((whole[0].part, whole[0].parts), (0, 1));
    assert_eq!(
        sink.on_frames(whole, Instant::now()).shown,
        Some(frames[0].capture_stamp)
    );

    // Frame 1 loses its last part; frame 2 comes whole.
    let lossy = split(&frames[1], 2);
    assert_eq!(sink.assemble(lossy[0].clone()), None);
    let newer: Vec<VideoFrame> = split(&frames[2], 2)
        .into_iter()
        .filter_map(|p| sink.assemble(p))
        .collect();
    assert_eq!(newer.len(), 1);
    // Its last part, late: frame 1 was given up.
    assert_eq!(sink.assemble(lossy[1].clone()), None);
    assert_eq!(VideoCounts::get(&counted.stale), 1);
    let batch = sink.on_frames(newer, Instant::now());
    assert_eq!(batch.key_frame_wanted, Some(Id::new("front").unwrap()));
    assert_eq!(VideoCounts::get(&counted.lost), 1);
}
