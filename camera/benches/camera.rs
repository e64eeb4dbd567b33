//! Camera benchmarks: render + read-back at 800×600 and H.264 encoding of 800×600 frames.
//!
//! `cargo bench -p camera --bench camera`. On a machine without a GPU the renderer
//! runs on Mesa's software Vulkan (lavapipe/llvmpipe); the adapter is printed first.
//! Targets: render + read-back ≤ 10 ms with the paper's test road (ptgc-test-road.toml), encode ≤ 5 ms.
#![allow(
    clippy::expect_used,
    reason = "bench set-up: a panic is the failure report"
)]

use std::cell::Cell;

#[path = "../tests/support/track.rs"]
mod track;
use track::Track;

use camera::{CameraModel, EncoderSettings, H264Encoder, Renderer, RgbImage, Scene};

fn main() {
    match Renderer::new(CameraModel::default()) {
        Ok(renderer) => {
            let info = renderer.adapter_info();
            println!(
                "adapter: {} ({:?}, {:?}, {})",
                info.name, info.device_type, info.backend, info.driver_info
            );
        }
        Err(e) => println!("no renderer: {e}"),
    }
    println!(
        "test road: {} triangles",
        Track::new().scene.triangle_count()
    );
    divan::main();
}

fn renderer_with(scene: &Scene) -> Renderer {
    let mut renderer = Renderer::new(CameraModel::default()).expect("renderer");
    renderer.set_scene(scene).expect("scene");
    renderer
}

/// One frame of the test road (a new pose every iteration, 1 m further along the loop).
#[divan::bench]
fn render_readback_800x600_track(bencher: divan::Bencher) {
    let track = Track::new();
    let mut renderer = renderer_with(&track.scene);
    let s = Cell::new(0.0);
    bencher.bench_local(|| {
        s.set(s.get() + 1.0);
        renderer
            .render(&track.driver_pose(s.get()))
            .expect("render")
            .data
            .len()
    });
}

/// The fixed cost: no triangles, only the sky pass, the copy and the read-back.
#[divan::bench]
fn render_readback_800x600_empty(bencher: divan::Bencher) {
    let track = Track::new();
    let mut renderer = renderer_with(&Scene::new());
    bencher.bench_local(|| {
        renderer
            .render(&track.driver_pose(0.0))
            .expect("render")
            .data
            .len()
    });
}

/// 40 consecutive rendered frames of the track, encoded in a loop.
fn track_frames() -> Vec<RgbImage> {
    let track = Track::new();
    let mut renderer = renderer_with(&track.scene);
    (0..40)
        .map(|i| {
            renderer
                .render(&track.driver_pose(f64::from(i)))
                .expect("render")
                .clone()
        })
        .collect()
}

/// Steady state with the default settings (2 Mbit/s, 20 fps, IDR every 40 frames: the mean
/// includes one IDR per 40 frames), by thread count.
#[divan::bench(args = [1, 2])]
fn encode_800x600_default(bencher: divan::Bencher, threads: u16) {
    let settings = EncoderSettings {
        threads,
        ..EncoderSettings::default()
    };
    encode_track_frames(bencher, settings, false);
}

/// P frames only (no periodic IDR).
#[divan::bench]
fn encode_800x600_p_frame(bencher: divan::Bencher) {
    let settings = EncoderSettings {
        idr_interval: 0,
        ..EncoderSettings::default()
    };
    encode_track_frames(bencher, settings, false);
}

/// Every frame an IDR (worst case, e.g. after a key-frame request).
#[divan::bench]
fn encode_800x600_idr_frame(bencher: divan::Bencher) {
    encode_track_frames(bencher, EncoderSettings::default(), true);
}

/// Encodes the track's frames in a loop, each one a requested key frame if
/// `every_frame_key`.
fn encode_track_frames(bencher: divan::Bencher, settings: EncoderSettings, every_frame_key: bool) {
    let frames = track_frames();
    let mut encoder = H264Encoder::new(800, 600, settings).expect("encoder");
    let i = Cell::new(0usize);
    bencher.bench_local(|| {
        i.set((i.get() + 1) % frames.len());
        if every_frame_key {
            encoder.request_key_frame();
        }
        encoder.encode(&frames[i.get()]).expect("encode").data.len()
    });
}

/// Render, read back and encode: the whole per-frame camera cost on the vehicle.
#[divan::bench]
fn render_and_encode_800x600_track(bencher: divan::Bencher) {
    let track = Track::new();
    let mut renderer = renderer_with(&track.scene);
    let mut encoder = H264Encoder::new(800, 600, EncoderSettings::default()).expect("encoder");
    let s = Cell::new(0.0);
    bencher.bench_local(|| {
        s.set(s.get() + 1.0);
        let image = renderer
            .render(&track.driver_pose(s.get()))
            .expect("render");
        encoder.encode(image).expect("encode").data.len()
    });
}
