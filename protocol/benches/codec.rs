//! Encode/decode cost of the two hot messages: a `Command` (sent at >= 20 Hz)
//! and a `VideoFrame` with a 100 KB payload (a typical 800 × 600 H.264 frame).
//!
//! `cargo bench -p protocol --bench codec`

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench set-up: a panic is the failure report"
)]

use divan::{Bencher, black_box};
use protocol::{Command, Message, VideoFrame};

#[path = "../tests/common/mod.rs"]
mod common;

fn main() {
    divan::main();
}

fn command() -> Command {
    common::command()
}

fn video_frame() -> VideoFrame {
    common::video_frame(100_000)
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
