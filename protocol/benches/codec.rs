//! Encode/decode cost of the two hot messages: a `Command` (sent at >= 20 Hz)
//! and a `VideoFrame` with a 100 KB payload (a typical 800 × 600 H.264 frame).
//!
//! `cargo bench -p protocol --bench codec`

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench set-up: a panic is the failure report"
)]

use std::time::Duration;

use divan::{Bencher, black_box};
use protocol::{
    CameraIntrinsics, Command, Echo, Id, Message, Pose3, StationStamp, VehicleStamp, VideoCodec,
    VideoFrame,
};

fn main() {
    divan::main();
}

fn command() -> Command {
    Command {
        station_id: Id::new("station-1").unwrap(),
        seq: 123_456,
        station_stamp: StationStamp::from_nanos(9_876_543_210),
        steering: -0.2,
        throttle: 0.45,
        brake: 0.0,
        echo: Some(Echo {
            vehicle_stamp: VehicleStamp::from_nanos(1_234_567_890),
            held: Duration::from_millis(17),
        }),
        e_stop: false,
        deadman: true,
    }
}

fn video_frame() -> VideoFrame {
    VideoFrame {
        camera_id: Id::new("front").unwrap(),
        seq: 9_000,
        capture_stamp: VehicleStamp::from_nanos(1_234_567_890),
        codec: VideoCodec::H264,
        key_frame: false,
        width: 800,
        height: 600,
        intrinsics: CameraIntrinsics {
            fx: 400.0,
            fy: 400.0,
            cx: 400.0,
            cy: 300.0,
        },
        vehicle_from_camera: Pose3 {
            x: 0.5,
            y: 0.0,
            z: 1.3,
            roll: 0.0,
            pitch: 0.05,
            yaw: 0.0,
        },
        payload: (0..100_000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
            .collect(),
    }
}

#[divan::bench]
fn encode_command(bencher: Bencher) {
    let message = command();
    bencher.bench(|| black_box(&message).encode());
}

#[divan::bench]
fn decode_command(bencher: Bencher) {
    let bytes = command().encode().unwrap();
    bencher.bench(|| Command::decode(black_box(&bytes)));
}

#[divan::bench]
fn encode_video_frame_100kb(bencher: Bencher) {
    let message = video_frame();
    bencher
        .counter(divan::counter::BytesCount::new(message.payload.len()))
        .bench(|| black_box(&message).encode());
}

#[divan::bench]
fn decode_video_frame_100kb(bencher: Bencher) {
    let bytes = video_frame().encode().unwrap();
    bencher
        .counter(divan::counter::BytesCount::new(bytes.len()))
        .bench(|| VideoFrame::decode(black_box(&bytes)));
}
