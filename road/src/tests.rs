use std::f64::consts::FRAC_PI_2;

use nalgebra::Point2;
use proptest::prelude::*;

use super::*;

fn test_road() -> (Road, Centerline) {
    let network = RoadNetwork::paper_test_road();
    let road = network.roads[0].clone();
    let centerline = Centerline::new(&road);
    (road, centerline)
}

/// The radius of the circle through three points.
fn circumradius(a: Point2<f64>, b: Point2<f64>, c: Point2<f64>) -> f64 {
    let (ab, bc, ca) = ((b - a).norm(), (c - b).norm(), (a - c).norm());
    let area2 = (b - a).perp(&(c - a)).abs();
    ab * bc * ca / (2.0 * area2)
}

#[test]
fn the_test_road_matches_the_paper() {
    let (road, centerline) = test_road();
    assert!(centerline.is_closed());
    assert!(
        (centerline.length() - 622.0).abs() / 622.0 < 0.01,
        "{}",
        centerline.length()
    );
    assert_eq!(
        road.cross_section.lanes_forward + road.cross_section.lanes_backward,
        4
    );
    // Measure each turn's radius from points on the line, not from the file.
    let mut radii = Vec::new();
    for (s0, length, _) in centerline.arcs() {
        let points = [0.1, 0.5, 0.9].map(|f| centerline.point_at(s0 + f * length, 0.0));
        radii.push(circumradius(points[0], points[1], points[2]));
    }
    assert_eq!(radii.len(), 6, "six turns");
    let min = radii.iter().copied().fold(f64::INFINITY, f64::min);
    let max = radii.iter().copied().fold(0.0, f64::max);
    assert!((min - 17.0).abs() / 17.0 < 0.01, "tightest turn {min}");
    assert!((max - 45.0).abs() / 45.0 < 0.01, "widest turn {max}");
    assert!(
        radii
            .iter()
            .all(|r| (17.0 * 0.99..=45.0 * 1.01).contains(r))
    );
}

#[test]
fn the_test_road_closes_and_does_not_cross_itself() {
    let (_, centerline) = test_road();
    let (gap, heading_gap) = centerline.closure_gap();
    assert!(
        gap < 0.01 && heading_gap < 1e-6,
        "{gap} m, {heading_gap} rad"
    );
    let points = centerline.sample(1.0, 0.0);
    let n = points.len();
    for (i, a) in points.iter().enumerate() {
        for (j, b) in points.iter().enumerate().skip(i + 1) {
            if (j - i).min(n - (j - i)) > 60 {
                assert!((a - b).norm() > 30.0, "{i} m and {j} m are close");
            }
        }
    }
}

#[test]
fn poses_follow_straights_and_arcs() {
    let road = Road {
        id: "r".to_owned(),
        closed: false,
        start: StartPose {
            x: 1.0,
            y: 2.0,
            heading_deg: 90.0,
        },
        cross_section: CrossSection::default(),
        segments: vec![
            Segment::Straight(10.0),
            Segment::Arc {
                radius: 20.0,
                angle_deg: -90.0,
            },
        ],
        objects: vec![],
    };
    let line = Centerline::new(&road);
    let (p, h) = line.pose_at(10.0);
    assert!((p - Point2::new(1.0, 12.0)).norm() < 1e-9 && (h - FRAC_PI_2).abs() < 1e-12);
    // A right turn of radius 20 from heading north ends 20 m east, 20 m north.
    let (p, h) = line.pose_at(line.length());
    assert!((p - Point2::new(21.0, 32.0)).norm() < 1e-9, "{p}");
    assert!(h.abs() < 1e-12);
    assert!((line.curvature_at(15.0) + 1.0 / 20.0).abs() < 1e-12);
    assert_eq!(line.curvature_at(5.0), 0.0);
}

#[test]
fn projection_gives_arc_length_and_signed_offset() {
    let (road, line) = test_road();
    let lane = road.cross_section.forward_lane_center(1);
    for s in [3.0, 130.0, 280.0, 400.0, 610.0] {
        let p = line.point_at(s, lane);
        let projection = line.project(&p);
        assert!((projection.s - s).abs() < 1e-6, "s {s}: {projection:?}");
        assert!((projection.offset - lane).abs() < 1e-6);
    }
    // Left of the line is positive.
    let left = line.project(&Point2::new(50.0, 2.0));
    assert!((left.offset - 2.0).abs() < 1e-9 && (left.s - 50.0).abs() < 1e-9);
}

proptest! {
    /// The projection is the nearest point of the line, and gives the point
    /// back. At the seam of the closed test road the end misses the start by
    /// 0.2 mm (the paper's lengths are given to the millimetre), so a point
    /// just behind the start on the inside of the last bend is nearer the
    /// start itself than its own foot, and is not given back (the case below).
    #[test]
    fn projecting_a_point_of_the_road_finds_it(s in 0.0..622.0f64, offset in -6.9..6.9f64) {
        let (_, line) = test_road();
        let p = line.point_at(s, offset);
        let projection = line.project(&p);
        prop_assert!((p - projection.point).norm() <= offset.abs() + 1e-9);
        let seam = s.min(line.length() - s) < 0.1;
        if !seam {
            prop_assert!((line.point_at(projection.s, projection.offset) - p).norm() < 1e-6);
            prop_assert!((projection.offset - offset).abs() < 1e-6);
        }
    }
}

/// proptest found it: 12 mm before the end of the closed test road, 6.83 m to
/// the left (inside the last bend).
#[test]
fn a_point_behind_the_seam_projects_to_the_nearest_point_of_the_line() {
    let (_, line) = test_road();
    let ends = line.sample(line.length(), 0.0);
    let gap = (ends[ends.len() - 1] - ends[0]).norm();
    assert!(line.is_closed() && gap > 0.0 && gap < 1e-3, "{gap}");
    let (s, offset) = (621.987_789_033_464_5, 6.832_217_076_004_472);
    let p = line.point_at(s, offset);
    let projection = line.project(&p);
    assert!((p - projection.point).norm() <= offset, "{projection:?}");
    assert!((projection.offset - offset).abs() < 1e-3, "{projection:?}");
}

#[test]
fn errors_name_the_field_and_the_allowed_values() {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/roads/ptgc-test-road.toml"
    ))
    .unwrap();
    let cases = [
        (
            "{ arc = { radius = 17.0, angle_deg = 90.0 } }",
            "{ arc = { radius = 5.0, angle_deg = 90.0 } }",
            "roads[0].segments[3].arc.radius: is 5 m; allowed: more than the carriageway's half width 7 m",
        ),
        (
            "{ straight = 114.171 }",
            "{ straight = -1.0 }",
            "roads[0].segments[0].straight: is -1; allowed: more than 0, at most 100000",
        ),
        (
            "lane_width = 3.5",
            "lane_width = nan",
            "roads[0].cross_section.lane_width: is NaN; allowed: more than 0, at most 10",
        ),
        (
            "{ straight = 44.816 }",
            "{ straight = 54.816 }",
            "roads[0].segments: the road is closed but ends",
        ),
    ];
    for (from, to, expected) in cases {
        assert!(base.contains(from), "{from}");
        let error = RoadNetwork::parse(&base.replacen(from, to, 1))
            .unwrap_err()
            .to_string();
        assert!(error.starts_with(expected), "{error}");
    }
    let error = RoadNetwork::parse(&base.replacen("kind = \"tree\"", "kind = \"troll\"", 1))
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("unknown variant `troll`") && error.contains("parked_car"),
        "{error}"
    );
    let error = RoadNetwork::parse(&base.replacen("closed = true", "closd = true", 1))
        .unwrap_err()
        .to_string();
    assert!(error.contains("unknown field `closd`"), "{error}");
    let missing = RoadNetwork::load(Path::new("/nonexistent/road.toml")).unwrap_err();
    assert!(
        missing
            .to_string()
            .starts_with("cannot read road file /nonexistent/road.toml")
    );
}

#[test]
fn the_obstacle_road_has_a_car_and_a_barrier_in_its_forward_lanes() {
    let network = RoadNetwork::obstacles_in_lane();
    let road = &network.roads[0];
    let centerline = Centerline::new(road);
    assert!(centerline.is_closed());
    let lanes = [0, 1].map(|lane| road.cross_section.forward_lane_center(lane));
    let kinds: Vec<_> = road
        .objects
        .iter()
        .map(|o| (o.kind, o.s, o.offset))
        .collect();
    assert_eq!(
        kinds,
        [
            (ObjectKind::ParkedCar, 180.0, lanes[0]),
            (ObjectKind::Barrier, 180.0, lanes[1])
        ]
    );
    // The barrier closes its lane.
    let (_, width, _) = road.objects[1].size();
    assert!(width >= road.cross_section.lane_width * 0.8);
}
