//! The station's window as a person sees it: `operator-station` (no
//! `--headless`) under Xvfb, on Mesa's software Vulkan, against a vehicle
//! with its camera, driven by a recorded gamepad event sequence
//! (`tests/input/gamepad-drive.jsonl`) through the built-in gamepad mapping.
//!
//! - The screenshots: the video area is not blank and changes between
//!   frames, and the followed trajectory is drawn where this test's own
//!   pinhole projection of the sidecar's guidance, capture pose and camera
//!   puts it.
//! - The input mapping: the station's recorded commands carry the mapped
//!   trigger and stick values while the pad drives, and a full brake with
//!   no throttle once it disconnects.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "a test: a panic is the failure report"
)]

use std::path::{Path, PathBuf};

use nalgebra::{Isometry2, Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector2};
use protocol::Message as _;
use ptgc_tests::{Xvfb, free_port, vehicle_with_camera, window_command};
use serde_json::Value;

fn input_file() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/input/gamepad-drive.jsonl"
    ))
}

/// RGBA pixels of a PNG.
fn read_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut pixels).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgba);
    pixels.truncate(info.buffer_size());
    (info.width, info.height, pixels)
}

fn sidecar(path: &Path) -> Value {
    let mut name = path.as_os_str().to_owned();
    name.push(".json");
    serde_json::from_slice(&std::fs::read(PathBuf::from(name)).unwrap()).unwrap()
}

fn numbers(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

/// The video rectangle's pixels, grey levels.
fn video_area(png: &(u32, u32, Vec<u8>), rect: &[f64]) -> Vec<f64> {
    let (width, _, pixels) = png;
    let mut grey = Vec::new();
    for y in (rect[1].ceil() as u32..rect[3].floor() as u32).step_by(2) {
        for x in (rect[0].ceil() as u32..rect[2].floor() as u32).step_by(2) {
            let i = ((y * width + x) * 4) as usize;
            grey.push(
                (f64::from(pixels[i]) + f64::from(pixels[i + 1]) + f64::from(pixels[i + 2])) / 3.0,
            );
        }
    }
    grey
}

/// Where the followed trajectory's points land in the screenshot, by this
/// test's own projection: anchor frame → world → capture vehicle frame →
/// camera (x forward, y left, z up) → pinhole → the video rectangle.
fn expected_overlay(drawn: &Value) -> Vec<(f64, f64)> {
    let picture = &drawn["picture"];
    let guidance = &drawn["guidance"];
    let rect = numbers(&drawn["video_rect"]);
    let pose = |v: &Value| {
        let p = numbers(v);
        Isometry2::new(Vector2::new(p[0], p[1]), p[2])
    };
    let anchor = pose(&guidance["anchor"]);
    let capture = pose(&picture["world_from_vehicle"]);
    let m = numbers(&picture["vehicle_from_camera"]);
    let mount = Isometry3::from_parts(
        Translation3::new(m[0], m[1], m[2]),
        UnitQuaternion::from_euler_angles(m[3], m[4], m[5]),
    );
    let f = |k: &str| picture[k].as_f64().unwrap();
    let (w, h) = (f("width"), f("height"));
    let mut expected = Vec::new();
    for point in guidance["chosen"].as_array().unwrap() {
        let p = numbers(point);
        let vehicle = capture.inverse() * (anchor * Point2::new(p[0], p[1]));
        let c = mount.inverse() * Point3::new(vehicle.x, vehicle.y, 0.0);
        if c.x < 3.0 {
            continue;
        }
        let (u, v) = (f("cx") - f("fx") * c.y / c.x, f("cy") - f("fy") * c.z / c.x);
        if !(5.0..w - 5.0).contains(&u) || !(5.0..h - 5.0).contains(&v) {
            continue;
        }
        expected.push((
            rect[0] + u / w * (rect[2] - rect[0]),
            rect[1] + v / h * (rect[3] - rect[1]),
        ));
    }
    expected
}

/// Whether the overlay's colour (magenta) is within 3 pixels of `at`.
fn magenta_near(png: &(u32, u32, Vec<u8>), at: (f64, f64)) -> bool {
    let (width, height, pixels) = png;
    let (cx, cy) = (at.0.round() as i64, at.1.round() as i64);
    (-3..=3).any(|dy| {
        (-3..=3).any(|dx| {
            let (x, y) = (cx + dx, cy + dy);
            if x < 0 || y < 0 || x >= i64::from(*width) || y >= i64::from(*height) {
                return false;
            }
            let i = ((y as u32 * width + x as u32) * 4) as usize;
            let (r, g, b) = (pixels[i], pixels[i + 1], pixels[i + 2]);
            r > 200 && g < 90 && b > 200
        })
    })
}

/// The station's commands, in order: (steering, throttle, brake).
fn commands(path: &Path) -> Vec<(f64, f64, f64)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic.ends_with("/cmd"))
        .map(|m| {
            let c = protocol::Command::decode(m.data.as_ref()).unwrap();
            (c.steering, c.throttle, c.brake)
        })
        .collect()
}

#[test]
fn the_window_shows_the_video_with_the_trajectory_and_drives_from_a_recorded_gamepad() {
    let x = Xvfb::start();
    let port = free_port();
    let vehicle = vehicle_with_camera(port);
    let dir = tempfile::tempdir().unwrap();
    let shot = dir.path().join("window.png");
    let record = dir.path().join("station.mcap");
    let runtime = tempfile::tempdir().unwrap();
    let output = window_command(&x, port, runtime.path(), &input_file())
        .arg("--screenshot")
        .arg(&shot)
        .args(["--seconds", "6", "--seconds", "8", "--seconds", "12"])
        .arg("--record")
        .arg(&record)
        .output()
        .unwrap();
    let summary = vehicle.stop();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stdout}\n{stderr}");
    assert!(summary.commands > 0 && summary.frames > 0, "{summary:?}");

    let shots: Vec<PathBuf> = (1..=3)
        .map(|i| dir.path().join(format!("window-{i}.png")))
        .collect();
    let pngs: Vec<_> = shots.iter().map(|p| read_png(p)).collect();
    let drawn: Vec<Value> = shots.iter().map(|p| sidecar(p)).collect();
    assert_eq!((pngs[0].0, pngs[0].1), (1280, 800), "the window's size");
    // The fleet's panel lists the vehicle driven.
    let fleet = drawn[2]["fleet"].as_array().unwrap();
    assert!(
        fleet
            .iter()
            .any(|l| l.as_str().unwrap().starts_with("car1 ")),
        "{fleet:?}"
    );

    // The video is not blank, and it changes from one frame to the next.
    let rect = numbers(&drawn[0]["video_rect"]);
    assert!(rect[2] - rect[0] > 600.0, "the video is large: {rect:?}");
    let first = video_area(&pngs[0], &rect);
    let second = video_area(&pngs[1], &numbers(&drawn[1]["video_rect"]));
    let mean = first.iter().sum::<f64>() / first.len() as f64;
    let spread =
        (first.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / first.len() as f64).sqrt();
    assert!(
        spread > 10.0,
        "the video area is flat (σ {spread:.1} grey levels)"
    );
    assert_ne!(drawn[0]["picture"]["seq"], drawn[1]["picture"]["seq"]);
    let changed = first
        .iter()
        .zip(&second)
        .filter(|(a, b)| (*a - *b).abs() > 8.0)
        .count();
    assert!(
        changed * 50 > first.len(),
        "only {changed} of {} pixels changed between frames",
        first.len()
    );

    // The followed trajectory is where the camera's projection puts it.
    for (png, drawn) in pngs[..2].iter().zip(&drawn) {
        // On a slow host the frame may be stale: the window's banner then
        // covers the middle of the video, and the points under it are not
        // looked for.
        let stale = drawn["picture"]["stale"].as_bool().unwrap();
        let video = numbers(&drawn["video_rect"]);
        let (mid_x, mid_y) = ((video[0] + video[2]) / 2.0, (video[1] + video[3]) / 2.0);
        let half_width = 0.4 * (video[2] - video[0]) + 5.0;
        let under_banner = |&(u, v): &(f64, f64)| {
            stale && (u - mid_x).abs() < half_width && (v - mid_y).abs() < 35.0
        };
        let expected: Vec<(f64, f64)> = expected_overlay(drawn)
            .into_iter()
            .filter(|p| !under_banner(p))
            .collect();
        assert!(
            expected.len() >= 5,
            "too few trajectory points in view: {drawn}"
        );
        let hits = expected.iter().filter(|&&at| magenta_near(png, at)).count();
        assert!(
            hits * 10 >= expected.len() * 9,
            "{hits} of {} projected points have the overlay drawn there",
            expected.len()
        );
        // And it is not simply everywhere: 40 px to either side of the
        // path, across its direction, no magenta.
        let sides: Vec<(f64, f64)> = expected
            .windows(2)
            .flat_map(|w| {
                let (dx, dy) = (w[1].0 - w[0].0, w[1].1 - w[0].1);
                let length = dx.hypot(dy).max(1e-9);
                let (nx, ny) = (-dy / length * 40.0, dx / length * 40.0);
                [(w[0].0 + nx, w[0].1 + ny), (w[0].0 - nx, w[0].1 - ny)]
            })
            .filter(|&(u, v)| {
                u > rect[0] + 5.0 && u < rect[2] - 5.0 && v > rect[1] + 5.0 && v < rect[3] - 5.0
            })
            .collect();
        let away = sides.iter().filter(|&&at| magenta_near(png, at)).count();
        assert!(
            away * 10 < sides.len(),
            "magenta off the path at {away} of {} places",
            sides.len()
        );
    }

    // The recorded pad drove the commands: the trigger at 0.5 through a
    // 0.05 dead zone is 0.474 throttle, the stick at +0.1 (right) through
    // 0.08 is −0.022 steering; after the disconnect a full brake.
    let commands = commands(&record);
    let (steer, throttle) = (-(0.1 - 0.08) / 0.92, (0.5 - 0.05) / 0.95);
    let driving = commands
        .iter()
        .filter(|c| (c.0 - steer).abs() < 1e-3 && (c.1 - throttle).abs() < 1e-3 && c.2 == 0.0)
        .count();
    assert!(
        driving > 40,
        "{driving} commands carry the pad's input\n{stderr}"
    );
    let last = commands.last().unwrap();
    assert_eq!(
        (last.1, last.2),
        (0.0, 1.0),
        "braking after the pad went away\n{stderr}"
    );
    assert!(stdout.contains("input to command on the wire"), "{stdout}");
}
