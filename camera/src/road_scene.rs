//! The world as the camera sees it: road surfaces, lane paint, curbs,
//! sidewalks and roadside objects as coloured triangles, built from the same
//! road network and markings as the colliders and the LiDAR.

use nalgebra::{Isometry3, Point2, Point3, Vector3};

use crate::Scene;
use road::markings::{self, Paint};
use road::{Centerline, ObjectKind, Road, RoadNetwork, RoadsideObject};

/// Step along a reference line when meshing, m.
const STEP_M: f64 = 1.0;

/// Colours, linear RGB.
mod color {
    pub const GRASS: [f32; 3] = [0.28, 0.45, 0.22];
    pub const ASPHALT: [f32; 3] = [0.22, 0.22, 0.23];
    pub const CURB: [f32; 3] = [0.62, 0.62, 0.60];
    pub const SIDEWALK: [f32; 3] = [0.52, 0.51, 0.49];
    pub const WHITE: [f32; 3] = [0.95, 0.95, 0.95];
    pub const YELLOW: [f32; 3] = [0.95, 0.75, 0.10];
    pub const BUILDING: [f32; 3] = [0.70, 0.62, 0.50];
    pub const TRUNK: [f32; 3] = [0.35, 0.24, 0.14];
    pub const CROWN: [f32; 3] = [0.15, 0.38, 0.12];
    pub const POLE: [f32; 3] = [0.45, 0.45, 0.48];
    pub const CAR: [f32; 3] = [0.15, 0.25, 0.65];
    pub const BARRIER: [f32; 3] = [0.85, 0.15, 0.10];
}

/// Heights that keep coplanar layers apart, m.
const ROAD_Z: f64 = 0.0;
const PAINT_Z: f64 = 0.01;
const GRASS_Z: f64 = -0.02;

/// The camera scene of `network`.
pub fn build(network: &RoadNetwork) -> Scene {
    let lines: Vec<Centerline> = network.roads.iter().map(Centerline::new).collect();
    let mut scene = Scene::new();
    let (min, max) = road::bounds(&lines);
    let margin = 300.0;
    scene.push_ground_rect(
        Point2::new(min.x - margin, min.y - margin),
        Point2::new(max.x + margin, max.y + margin),
        GRASS_Z,
        color::GRASS,
    );
    for (road, line) in network.roads.iter().zip(&lines) {
        carriageway(&mut scene, road, line);
        for object in &road.objects {
            push_object(&mut scene, object, line);
        }
    }
    scene
}

/// A road's asphalt, curbs, sidewalks and markings.
fn carriageway(scene: &mut Scene, road: &Road, line: &Centerline) {
    let cs = &road.cross_section;
    let stations = stations(line, STEP_M);
    strip(
        scene,
        line,
        &stations,
        cs.right_edge(),
        cs.left_edge(),
        ROAD_Z,
        color::ASPHALT,
    );
    let h = cs.curb_height;
    for (edge, outward) in [(cs.right_edge(), -1.0), (cs.left_edge(), 1.0)] {
        let outer = edge + outward * cs.sidewalk_width;
        wall(scene, line, &stations, edge, 0.0, h, color::CURB);
        if cs.sidewalk_width > 0.0 {
            strip(
                scene,
                line,
                &stations,
                edge.min(outer),
                edge.max(outer),
                h,
                color::SIDEWALK,
            );
            wall(scene, line, &stations, outer, 0.0, h, color::CURB);
        }
    }
    for paint in markings::lines(cs) {
        let rgb = match paint.paint {
            Paint::White => color::WHITE,
            Paint::Yellow => color::YELLOW,
        };
        let (lo, hi) = paint.band();
        for (s0, s1) in paint.spans(line.length()) {
            let span = stations_between(line, s0, s1);
            strip(scene, line, &span, lo, hi, PAINT_Z, rgb);
        }
    }
}

/// An object beside the road: a box, or a tree's trunk and crown.
fn push_object(scene: &mut Scene, object: &RoadsideObject, line: &Centerline) {
    let (length, width, height) = object.size();
    let p = line.point_at(object.s, object.offset);
    let (_, yaw) = line.pose_at(object.s);
    let at = |z: f64| Point3::new(p.x, p.y, z);
    match object.kind {
        ObjectKind::Tree => {
            let trunk = height * 0.4;
            scene.push_box(at(0.0), Vector3::new(0.4, 0.4, trunk), yaw, color::TRUNK);
            scene.push_box(
                at(trunk),
                Vector3::new(length, width, height - trunk),
                yaw,
                color::CROWN,
            );
        }
        kind => {
            let rgb = match kind {
                ObjectKind::Building => color::BUILDING,
                ObjectKind::Pole => color::POLE,
                ObjectKind::ParkedCar => color::CAR,
                _ => color::BARRIER,
            };
            scene.push_box(at(0.0), Vector3::new(length, width, height), yaw, rgb);
        }
    }
}

/// The car standing in the lane at `lane_offset`, arc length `s`, facing
/// along the road: `world_from_vehicle`.
pub fn vehicle_on_road(line: &Centerline, s: f64, lane_offset: f64) -> Isometry3<f64> {
    let p = line.point_at(s, lane_offset);
    let (_, heading) = line.pose_at(s);
    Isometry3::new(Vector3::new(p.x, p.y, 0.0), Vector3::z() * heading)
}

/// Arc lengths every `step` along the whole line.
fn stations(line: &Centerline, step: f64) -> Vec<f64> {
    let n = (line.length() / step).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| line.length() * i as f64 / n as f64)
        .collect()
}

/// Arc lengths from `s0` to `s1`, at most [`STEP_M`] apart.
fn stations_between(line: &Centerline, s0: f64, s1: f64) -> Vec<f64> {
    let n = ((s1 - s0) / STEP_M).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| line.normalize_s(s0 + (s1 - s0) * i as f64 / n as f64))
        .collect()
}

/// A horizontal band between two lateral offsets.
fn strip(
    scene: &mut Scene,
    line: &Centerline,
    stations: &[f64],
    lo: f64,
    hi: f64,
    z: f64,
    rgb: [f32; 3],
) {
    ribbon(scene, line, stations, rgb, |first| {
        if first { (lo, z) } else { (hi, z) }
    });
}

/// A vertical face at one lateral offset.
fn wall(
    scene: &mut Scene,
    line: &Centerline,
    stations: &[f64],
    offset: f64,
    z0: f64,
    z1: f64,
    rgb: [f32; 3],
) {
    ribbon(scene, line, stations, rgb, |first| {
        if first { (offset, z0) } else { (offset, z1) }
    });
}

/// Quads along the line between two edges, each an (offset, height):
/// `edge(true)` and `edge(false)`.
fn ribbon(
    scene: &mut Scene,
    line: &Centerline,
    stations: &[f64],
    rgb: [f32; 3],
    edge: impl Fn(bool) -> (f64, f64),
) {
    let at = |s: f64, first: bool| {
        let (offset, z) = edge(first);
        let p = line.point_at(s, offset);
        Point3::new(p.x, p.y, z)
    };
    for pair in stations.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        scene.push_quad([at(a, true), at(b, true), at(b, false), at(a, false)], rgb);
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

    use super::*;
    use crate::{CameraModel, Renderer};
    use road::markings::{DASH_PERIOD_M, LINE_WIDTH_M};
    use road::{CrossSection, Road, Segment, StartPose};
    use vehicle_sim::rig::vehicle_from_camera;

    fn straight() -> RoadNetwork {
        RoadNetwork {
            name: "straight".to_owned(),
            roads: vec![Road {
                id: "r".to_owned(),
                closed: false,
                start: StartPose {
                    x: -50.0,
                    y: 0.0,
                    heading_deg: 0.0,
                },
                cross_section: CrossSection::default(),
                segments: vec![Segment::Straight(300.0)],
                objects: vec![],
            }],
        }
    }

    #[test]
    fn lane_paint_appears_where_the_camera_model_projects_it() {
        let model = CameraModel::driver_view(800, 600, 90f64.to_radians());
        let mut renderer = Renderer::new(model.clone()).unwrap();
        renderer.set_scene(&build(&straight())).unwrap();
        let lane = CrossSection::default().forward_lane_center(1);
        let world_from_vehicle = Isometry3::from_parts(
            Translation3::new(0.0, lane, 0.0),
            UnitQuaternion::identity(),
        );
        let world_from_camera = world_from_vehicle * vehicle_from_camera();
        let image = renderer.render(&world_from_camera).unwrap().clone();
        let camera_from_world = world_from_camera.inverse();
        let project = |x: f64, y: f64| {
            let uv = model
                .project(camera_from_world * Point3::new(x, y, PAINT_Z))
                .unwrap();
            (uv.x as u32, uv.y as u32)
        };
        // A thin line seen obliquely moves several pixels sideways per row,
        // and the rasteriser samples pixel centres: look within one pixel.
        let near = |x: f64, y: f64, wanted: &dyn Fn([u8; 3]) -> bool| {
            let (u, v) = project(x, y);
            (u - 1..=u + 1).any(|uu| (v - 1..=v + 1).any(|vv| wanted(image.pixel(uu, vv).unwrap())))
        };
        let white = |[r, g, b]: [u8; 3]| r > 200 && g > 200 && b > 200;
        let yellow = |[r, g, b]: [u8; 3]| r > 180 && g > 140 && b < 100;
        let dark = |[r, g, b]: [u8; 3]| r < 90 && g < 90 && b < 90;
        let edge = CrossSection::default().right_edge() + LINE_WIDTH_M;
        for x in [8.0, 12.0, 20.0] {
            assert!(near(x, edge, &white), "edge line at {x} m");
            assert!(near(x, LINE_WIDTH_M, &yellow), "yellow line at {x} m");
            let (u, v) = project(x, lane);
            assert!(dark(image.pixel(u, v).unwrap()), "asphalt at {x} m");
            assert!(
                !near(x, lane, &white) && !near(x, lane, &yellow),
                "no paint mid-lane at {x} m"
            );
        }
        // A dash of the lane divider (painted where s mod 9 < 3) and the gap after it.
        let divider = -CrossSection::default().lane_width;
        let dash_x = (0..40)
            .map(|k| f64::from(k) * 0.5 + 6.0)
            .find(|x| {
                (x + 50.0).rem_euclid(DASH_PERIOD_M) > 1.0
                    && (x + 50.0).rem_euclid(DASH_PERIOD_M) < 2.0
            })
            .unwrap();
        assert!(near(dash_x, divider, &white), "dash at {dash_x} m");
        assert!(
            !near(dash_x + 4.5, divider, &white),
            "gap at {} m",
            dash_x + 4.5
        );
        // Sky at the top of the image, varied content overall.
        let [r, g, b] = image.pixel(400, 5).unwrap();
        assert!(b > r && b > g, "sky {r} {g} {b}");
        let distinct: std::collections::BTreeSet<_> = image.data.chunks(3).collect();
        assert!(distinct.len() > 20);
    }
}
