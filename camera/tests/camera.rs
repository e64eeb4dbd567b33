//! Camera end to end: render on whatever wgpu adapter the machine has (software Vulkan on
//! CI), check the pixels against the camera model, encode to H.264 and decode the stream
//! with OpenH264's own decoder.
//!
//! Test names start with `camera_` so `cargo test -p camera camera` selects them.

#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
use std::collections::HashSet;

#[path = "support/track.rs"]
mod track;
use track::Track;

use camera::{
    CameraError, CameraModel, EncoderSettings, H264Encoder, RenderSettings, Renderer, RgbImage,
    Scene, annex_b_nal_types,
};
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use openh264::decoder::Decoder;
use openh264::formats::YUVSource;

const GRAY: [f32; 3] = [0.5, 0.5, 0.5];
const WHITE: [f32; 3] = [1.0, 1.0, 1.0];
const RED: [f32; 3] = [1.0, 0.0, 0.0];

fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

/// The pixel a world point lands on, via the public camera model.
fn pixel_of(
    model: &CameraModel,
    world_from_camera: &Isometry3<f64>,
    point_in_world: Point3<f64>,
) -> (u32, u32) {
    let point_in_camera = world_from_camera.inverse_transform_point(&point_in_world);
    let uv = model
        .project(point_in_camera)
        .unwrap_or_else(|| panic!("{point_in_world:?} is not in view from {world_from_camera:?}"));
    (uv.x.floor() as u32, uv.y.floor() as u32)
}

fn px(image: &RgbImage, (u, v): (u32, u32)) -> [u8; 3] {
    image
        .pixel(u, v)
        .unwrap_or_else(|| panic!("pixel ({u}, {v}) is outside the image"))
}

fn is_whiteish(p: [u8; 3]) -> bool {
    p.iter().all(|&c| c >= 220)
}

fn is_gray(p: [u8; 3]) -> bool {
    let (lo, hi) = (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
    (100..=160).contains(&lo) && (100..=160).contains(&hi) && hi - lo <= 8
}

fn is_red(p: [u8; 3]) -> bool {
    p[0] >= 200 && p[1] <= 40 && p[2] <= 40
}

fn is_sky(p: [u8; 3]) -> bool {
    // Blue-ish gradient: blue clearly above red.
    i32::from(p[2]) - i32::from(p[0]) >= 20
}

/// Pure vertex colors (no shading, no fog) so a pixel's color says which surface it shows.
fn unlit() -> RenderSettings {
    RenderSettings {
        ambient: 1.0,
        fog_density: 0.0,
        ..RenderSettings::default()
    }
}

#[test]
fn camera_image_is_not_blank_sky_above_ground_below() {
    let model = CameraModel::default();
    let mut renderer = Renderer::new(model.clone()).unwrap();
    eprintln!("adapter: {:?}", renderer.adapter_info());
    let mut scene = Scene::new();
    scene.push_ground_rect(
        Point2::new(-300.0, -300.0),
        Point2::new(300.0, 300.0),
        0.0,
        GRAY,
    );
    for k in 0..8 {
        let k = f64::from(k);
        scene.push_box(
            Point3::new(15.0 + 6.0 * k, -12.0 + 3.5 * k, 0.0),
            Vector3::new(2.0, 2.0, 1.0 + k),
            0.4 * k,
            [0.2 + 0.1 * k as f32, 0.8 - 0.08 * k as f32, 0.5],
        );
    }
    renderer.set_scene(&scene).unwrap();
    let camera = pose(0.0, 0.0, 1.5, 0.0);
    let image = renderer.render(&camera).unwrap().clone();
    assert_eq!(
        (image.width, image.height, image.data.len()),
        (800, 600, 800 * 600 * 3)
    );
    if let Ok(dir) = std::env::var("CAMERA_TEST_PNG_DIR") {
        image
            .write_png(std::path::Path::new(&dir).join("camera_not_blank.png"))
            .unwrap();
    }

    let distinct: HashSet<[u8; 3]> = image
        .data
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    assert!(
        distinct.len() >= 30,
        "only {} distinct colors",
        distinct.len()
    );

    // A level camera: the horizon is the middle row (v = cy = 300).
    for u in (0..800).step_by(50) {
        let top = px(&image, (u, 5));
        let above = px(&image, (u, 200));
        let below = px(&image, (u, 590));
        assert!(
            is_sky(top) && is_sky(above),
            "sky expected at u={u}: {top:?} {above:?}"
        );
        assert!(!is_sky(below), "ground expected at u={u}: {below:?}");
        let (lo, hi) = (*below.iter().min().unwrap(), *below.iter().max().unwrap());
        assert!(
            hi - lo <= 10 && (80..=170).contains(&lo),
            "gray ground expected at u={u}: {below:?}"
        );
        // The sky gets bluer/darker towards the zenith.
        assert_ne!(top, above);
    }
    // Shading: two visible faces of one box differ in brightness (box k = 0 is not
    // rotated: its faces towards the camera are x = 14 and y = -11).
    let front = px(
        &image,
        pixel_of(&model, &camera, Point3::new(14.0, -12.0, 0.5)),
    );
    let side = px(
        &image,
        pixel_of(&model, &camera, Point3::new(15.0, -11.0, 0.5)),
    );
    assert_ne!(front, side, "flat shading should tell the faces apart");
}

#[test]
fn camera_lane_markings_and_box_are_where_the_model_projects_them() {
    let model = CameraModel::default();
    let mut renderer = Renderer::with_settings(model.clone(), unlit()).unwrap();
    let mut scene = Scene::new();
    scene.push_ground_rect(
        Point2::new(-50.0, -20.0),
        Point2::new(200.0, 20.0),
        0.0,
        GRAY,
    );
    // A solid stripe on the right, a dashed one on the left.
    scene.push_stripe(
        Point2::new(4.0, -1.75),
        Point2::new(60.0, -1.75),
        0.3,
        0.01,
        WHITE,
    );
    for start in [10.0, 20.0, 30.0] {
        scene.push_stripe(
            Point2::new(start, 1.75),
            Point2::new(start + 4.0, 1.75),
            0.3,
            0.01,
            WHITE,
        );
    }
    scene.push_box(
        Point3::new(20.0, 4.0, 0.0),
        Vector3::new(2.0, 2.0, 2.0),
        0.0,
        RED,
    );
    renderer.set_scene(&scene).unwrap();

    for camera in [
        pose(0.0, 0.0, 1.5, 0.0),
        pose(-3.0, -0.5, 1.3, 0.05),
        pose(2.0, 0.8, 1.8, -0.08),
    ] {
        let image = renderer.render(&camera).unwrap();
        let on = |x: f64, y: f64| px(image, pixel_of(&model, &camera, Point3::new(x, y, 0.01)));
        for x in [8.0, 12.0, 16.0, 22.0, 30.0] {
            assert!(
                is_whiteish(on(x, -1.75)),
                "solid stripe at x={x}: {:?} from {camera:?}",
                on(x, -1.75)
            );
            assert!(
                is_gray(on(x, -0.9)),
                "left of solid stripe at x={x}: {:?}",
                on(x, -0.9)
            );
            assert!(
                is_gray(on(x, -2.6)),
                "right of solid stripe at x={x}: {:?}",
                on(x, -2.6)
            );
        }
        for x in [12.0, 22.0, 32.0] {
            assert!(is_whiteish(on(x, 1.75)), "dash at x={x}: {:?}", on(x, 1.75));
        }
        for x in [17.0, 27.0] {
            assert!(
                is_gray(on(x, 1.75)),
                "gap between dashes at x={x}: {:?}",
                on(x, 1.75)
            );
        }
        // The red box: the face towards the camera and its top, sky above it, road beside it.
        let box_px = |p: Point3<f64>| px(image, pixel_of(&model, &camera, p));
        for p in [
            Point3::new(19.0, 4.0, 1.0),
            Point3::new(19.0, 3.4, 0.3),
            Point3::new(19.0, 4.6, 1.7),
        ] {
            assert!(is_red(box_px(p)), "box at {p:?}: {:?}", box_px(p));
        }
        assert!(
            is_gray(box_px(Point3::new(19.0, 6.0, 0.0))),
            "road beside the box"
        );
        assert!(
            is_sky(box_px(Point3::new(19.0, 4.0, 2.6))),
            "sky above the box"
        );
    }
}

#[test]
fn camera_h264_stream_decodes_with_openh264_and_keeps_key_frame_rules() {
    let track = Track::new();
    let model = CameraModel::default();
    let mut renderer = Renderer::new(model.clone()).unwrap();
    renderer.set_scene(&track.scene).unwrap();
    let settings = EncoderSettings {
        idr_interval: 10,
        ..EncoderSettings::default()
    };
    let mut encoder = H264Encoder::new(model.width, model.height, settings).unwrap();

    let mut originals = Vec::new();
    let mut frames = Vec::new();
    for i in 0..30 {
        if i == 15 {
            encoder.request_key_frame();
        }
        let image = renderer.render(&track.driver_pose(f64::from(i))).unwrap();
        frames.push(encoder.encode(image).unwrap());
        originals.push(image.clone());
    }
    let key_frames: Vec<usize> = (0..frames.len()).filter(|&i| frames[i].key_frame).collect();
    assert_eq!(
        key_frames,
        vec![0, 10, 15, 25],
        "first, periodic, requested, periodic after the request"
    );
    for (i, frame) in frames.iter().enumerate() {
        assert_eq!(&frame.data[..4], &[0, 0, 0, 1], "frame {i} is not Annex-B");
        let types = annex_b_nal_types(&frame.data);
        if frame.key_frame {
            for t in [7, 8, 5] {
                assert!(
                    types.contains(&t),
                    "IDR frame {i} lacks NAL type {t}: {types:?}"
                );
            }
        } else {
            assert!(
                types.contains(&1) && !types.contains(&5),
                "P frame {i}: {types:?}"
            );
        }
    }
    // Baseline profile (profile_idc 66): no B-frames, no CABAC.
    let sps = frames[0]
        .data
        .windows(5)
        .position(|w| w[..4] == [0, 0, 0, 1] && w[4] & 0x1f == 7)
        .unwrap();
    assert_eq!(frames[0].data[sps + 5], 66, "profile_idc");
    let total_bytes: usize = frames.iter().map(|f| f.data.len()).sum();
    let bitrate = total_bytes as f64 * 8.0 / (frames.len() as f64 / 20.0);
    eprintln!(
        "mean bitrate {:.0} kbit/s over {} frames",
        bitrate / 1000.0,
        frames.len()
    );
    assert!(
        bitrate < 3.0 * 2_000_000.0,
        "bitrate {bitrate} far above the 2 Mbit/s target"
    );

    // Decode the whole stream, and separately join it at the periodic IDR of frame 10.
    for start in [0, 10] {
        let mut decoder = Decoder::new().unwrap();
        for i in start..frames.len() {
            let decoded = decoder
                .decode(&frames[i].data)
                .unwrap_or_else(|e| panic!("frame {i}: {e}"))
                .unwrap_or_else(|| panic!("frame {i} gave no picture"));
            assert_eq!(decoded.dimensions(), (800, 600), "frame {i}");
            let mut rgb = RgbImage::new(800, 600);
            decoded.write_rgb8(&mut rgb.data);
            let psnr = rgb.psnr_db(&originals[i]).unwrap();
            assert!(psnr > 25.0, "frame {i} (start {start}): PSNR {psnr:.1} dB");
            if let (Ok(dir), 0, 12) = (std::env::var("CAMERA_TEST_PNG_DIR"), start, i) {
                let dir = std::path::Path::new(&dir);
                originals[i]
                    .write_png(dir.join("camera_track_rendered.png"))
                    .unwrap();
                rgb.write_png(dir.join("camera_track_decoded.png")).unwrap();
            }
            if start == 0 && i % 5 == 0 {
                eprintln!(
                    "frame {i}: {} bytes, key {}, PSNR {psnr:.1} dB",
                    frames[i].data.len(),
                    frames[i].key_frame
                );
            }
        }
    }
}

#[test]
fn camera_errors_are_typed_not_panics() {
    assert!(matches!(
        Renderer::new(CameraModel::driver_view(0, 600, 1.5)),
        Err(CameraError::InvalidSize { width: 0, .. })
    ));
    let bad_model = CameraModel {
        far: -1.0,
        ..CameraModel::default()
    };
    assert!(matches!(
        Renderer::new(bad_model),
        Err(CameraError::InvalidModel(_))
    ));

    let model = CameraModel::driver_view(64, 48, 1.5);
    let mut renderer = Renderer::new(model.clone()).unwrap();
    let mut scene = Scene::new();
    scene.push_ground_rect(
        Point2::new(-10.0, -10.0),
        Point2::new(10.0, 10.0),
        0.0,
        GRAY,
    );
    let mut out_of_range = scene.clone();
    out_of_range.indices[2] = 99;
    assert!(matches!(
        renderer.set_scene(&out_of_range),
        Err(CameraError::InvalidScene(_))
    ));
    let mut not_triangles = scene.clone();
    not_triangles.indices.pop();
    assert!(matches!(
        renderer.set_scene(&not_triangles),
        Err(CameraError::InvalidScene(_))
    ));
    let mut nan = scene.clone();
    nan.vertices[0].position[1] = f32::NAN;
    assert!(matches!(
        renderer.set_scene(&nan),
        Err(CameraError::InvalidScene(_))
    ));
    let nan_pose = pose(f64::NAN, 0.0, 1.0, 0.0);
    assert!(matches!(
        renderer.render(&nan_pose),
        Err(CameraError::InvalidModel(_))
    ));

    // The renderer still works after the rejected calls, and is deterministic.
    renderer.set_scene(&scene).unwrap();
    let camera = pose(0.0, 0.0, 1.5, 0.3);
    let first = renderer.render(&camera).unwrap().clone();
    let second = renderer.render(&camera).unwrap().clone();
    assert_eq!(first, second);
    // An empty scene is fine too: sky above, below-horizon color under it.
    renderer.set_scene(&Scene::new()).unwrap();
    let empty = renderer.render(&camera).unwrap();
    assert!(is_sky(px(empty, (32, 2))) && !is_sky(px(empty, (32, 46))));

    // The encoder refuses a frame of another size, and odd sizes up front.
    let mut encoder = H264Encoder::new(800, 600, EncoderSettings::default()).unwrap();
    assert!(matches!(
        encoder.encode(&first),
        Err(CameraError::SizeMismatch { got_width: 64, .. })
    ));
    assert!(matches!(
        H264Encoder::new(0, 600, EncoderSettings::default()),
        Err(CameraError::InvalidSize { .. })
    ));
    assert!(matches!(
        H264Encoder::new(63, 48, EncoderSettings::default()),
        Err(CameraError::InvalidSize { .. })
    ));
}

#[test]
fn camera_later_coplanar_triangle_wins() {
    let model = CameraModel::driver_view(160, 120, 1.5);
    let mut renderer = Renderer::with_settings(model.clone(), unlit()).unwrap();
    let mut scene = Scene::new();
    scene.push_ground_rect(
        Point2::new(-50.0, -50.0),
        Point2::new(50.0, 50.0),
        0.0,
        GRAY,
    );
    // Exactly in the ground's plane: a decal without any height offset.
    scene.push_ground_rect(Point2::new(4.0, -1.0), Point2::new(12.0, 1.0), 0.0, WHITE);
    renderer.set_scene(&scene).unwrap();
    let camera = pose(0.0, 0.0, 1.5, 0.0);
    let image = renderer.render(&camera).unwrap();
    for x in [5.0, 8.0, 11.0] {
        let p = px(image, pixel_of(&model, &camera, Point3::new(x, 0.0, 0.0)));
        assert!(is_whiteish(p), "decal at x={x}: {p:?}");
    }
    assert!(is_gray(px(
        image,
        pixel_of(&model, &camera, Point3::new(8.0, 3.0, 0.0))
    )));
}

/// Sub-pixel agreement: an edge that projects to u = 400.3 covers pixel 400 (centre
/// 400.5) but not 399; at u = 400.7 it covers 401 but not 400. Same for v. A half-pixel
/// offset between the GPU and `CameraModel::project` fails this.
#[test]
fn camera_edges_land_on_the_right_pixel_centres() {
    let model = CameraModel::default();
    let mut renderer = Renderer::with_settings(model.clone(), unlit()).unwrap();
    let camera = pose(0.0, 0.0, 0.0, 0.0);
    let depth = 10.0;
    for frac in [0.3, 0.7] {
        // A wall at x = 10 whose left edge is at u = 400 + frac and top edge at v = 300 + frac:
        // it covers u > 400 + frac, v > 300 + frac.
        let y_edge = -frac * depth / model.fx;
        let z_edge = -frac * depth / model.fy;
        let mut scene = Scene::new();
        scene.push_quad(
            [
                Point3::new(depth, y_edge, z_edge),
                Point3::new(depth, -50.0, z_edge),
                Point3::new(depth, -50.0, -50.0),
                Point3::new(depth, y_edge, -50.0),
            ],
            WHITE,
        );
        renderer.set_scene(&scene).unwrap();
        let image = renderer.render(&camera).unwrap();
        let first = if frac < 0.5 { 400 } else { 401 };
        let first_v = if frac < 0.5 { 300 } else { 301 };
        assert!(
            is_whiteish(px(image, (first, 450))),
            "u {first} should be covered for edge at 400+{frac}"
        );
        assert!(
            !is_whiteish(px(image, (first - 1, 450))),
            "u {} should be free for edge at 400+{frac}",
            first - 1
        );
        assert!(
            is_whiteish(px(image, (600, first_v))),
            "v {first_v} should be covered for edge at 300+{frac}"
        );
        assert!(
            !is_whiteish(px(image, (600, first_v - 1))),
            "v {} should be free",
            first_v - 1
        );
    }
}

#[test]
fn camera_renderer_and_encoder_can_move_to_a_worker_thread() {
    fn is_send<T: Send>() {}
    is_send::<Renderer>();
    is_send::<H264Encoder>();
    is_send::<CameraError>();
}
