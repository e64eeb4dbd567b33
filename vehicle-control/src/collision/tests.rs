use super::*;

fn config() -> CollisionConfig {
    CollisionConfig::for_vehicle(&VehicleParams::default())
}

fn footprint() -> Footprint {
    config().footprint
}

/// A wall of points across the lane `ahead` m in front of the rear axle,
/// from the ground to 1.5 m.
fn wall(ahead: f32, half_width: f32) -> Vec<Point3<f32>> {
    let mut points = Vec::new();
    let mut y = -half_width;
    while y <= half_width {
        for z in [0.05, 0.5, 1.0, 1.5] {
            points.push(Point3::new(ahead, y, z));
        }
        y += 0.1;
    }
    points
}

/// The road seen by the LiDAR, 40 m ahead and 4 m to each side, tilted
/// `pitch` (rad, nose down positive: the road ahead rises in the car's
/// frame).
fn road(pitch: f32) -> Vec<Point3<f32>> {
    let mut points = Vec::new();
    for i in 0..80 {
        for j in -8..=8 {
            let (x, y) = (i as f32 * 0.5, j as f32 * 0.5);
            points.push(Point3::new(x, y, x * pitch.tan()));
        }
    }
    points
}

/// `object` on the flat road.
fn on_road(object: Vec<Point3<f32>>) -> Vec<Point3<f32>> {
    road(0.0).into_iter().chain(object).collect()
}

fn at(ms: u64) -> VehicleStamp {
    VehicleStamp::from_nanos(ms * 1_000_000)
}

#[test]
fn the_stopping_distance_is_rss_style() {
    let c = config();
    assert!((c.stopping_distance(0.0) - 1.0).abs() < 1e-12, "the margin");
    // 10 m/s: 3.5 + 12.5 + 1; 15 m/s: 5.25 + 28.125 + 1.
    assert!((c.stopping_distance(10.0) - 17.0).abs() < 1e-9);
    assert!((c.stopping_distance(15.0) - 34.375).abs() < 1e-9);
}

#[test]
fn paths_are_arcs_or_the_plan_as_far_as_it_goes() {
    let quarter = arc(0.1, std::f64::consts::FRAC_PI_2 * 10.0, 0.25);
    let end = quarter.last().unwrap().pose;
    assert!((end.x - 10.0).abs() < 1e-9 && (end.y - 10.0).abs() < 1e-9);
    assert!((end.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    let straight = arc(0.0, 5.0, 0.25);
    assert_eq!(straight.len(), 21);
    let corner = [
        Point2::new(0.0, 0.0),
        Point2::new(4.0, 0.0),
        Point2::new(4.0, 4.0),
    ];
    let plan = along(&corner, 12.0, 0.5);
    let end = plan.last().unwrap();
    assert!((end.s - 8.0).abs() < 1e-9, "ends with the plan: {end:?}");
    assert!(
        (end.pose.x - 4.0).abs() < 1e-9 && (end.pose.y - 4.0).abs() < 1e-9,
        "{end:?}"
    );
    let short = along(&corner, 6.0, 0.5);
    assert!(
        (short.last().unwrap().s - 6.0).abs() < 1e-9,
        "or at the length"
    );
    // A plan a metre to the car's left starts there, headed along itself.
    let beside = along(&[Point2::new(1.0, 1.0), Point2::new(5.0, 1.0)], 12.0, 0.5);
    let start = beside[0].pose;
    assert!(
        (start.x - 1.0).abs() < 1e-9 && (start.y - 1.0).abs() < 1e-9 && start.yaw.abs() < 1e-9,
        "{start:?}"
    );
    assert!(along(&[], 12.0, 0.5).is_empty());
    assert!(
        plan.windows(2)
            .all(|w| (w[1].s - w[0].s - 0.5).abs() < 1e-9)
    );
}

#[test]
fn the_first_hit_is_where_the_bumper_meets_the_object() {
    let wall = wall(20.0, 1.0);
    let c = config();
    let obstacles = obstacles(on_road(wall.clone()), &c, 60.0);
    assert_eq!(
        obstacles.len(),
        wall.len() / 4 * 3,
        "the road and the wall's foot left out"
    );
    let hit = first_hit(&arc(0.0, 30.0, 0.25), &footprint(), &obstacles).unwrap();
    // The bumper is 3.85 m ahead of the rear axle.
    assert!((hit - 16.15).abs() <= 0.25, "{hit}");
    assert_eq!(
        first_hit(&arc(0.0, 10.0, 0.25), &footprint(), &obstacles),
        None,
        "beyond the path"
    );
}

#[test]
fn objects_beside_the_path_curbs_and_signs_overhead_are_not_hits() {
    let c = config();
    let beside: Vec<_> = wall(10.0, 0.3)
        .into_iter()
        .map(|p| Point3::new(p.x, p.y + 1.6, p.z))
        .collect();
    let curb: Vec<_> = wall(10.0, 3.0)
        .into_iter()
        .map(|p| Point3::new(p.x, p.y, 0.15))
        .collect();
    let sign: Vec<_> = wall(10.0, 3.0)
        .into_iter()
        .map(|p| Point3::new(p.x, p.y, 2.5))
        .collect();
    for points in [beside, curb, sign] {
        let obstacles = obstacles(on_road(points), &c, 60.0);
        assert_eq!(
            first_hit(&arc(0.0, 30.0, 0.25), &footprint(), &obstacles),
            None
        );
    }
    // The same object is hit by an arc that turns into it.
    let beside: Vec<_> = wall(10.0, 0.3)
        .into_iter()
        .map(|p| Point3::new(p.x, p.y + 2.5, p.z))
        .collect();
    let obstacles = obstacles(on_road(beside), &c, 60.0);
    assert!(first_hit(&arc(0.05, 30.0, 0.25), &footprint(), &obstacles).is_some());
}

#[test]
fn a_pitched_body_does_not_see_the_road_as_an_obstacle() {
    // Braking tilts the car nose down: the road ahead rises 0.7 m in 20 m.
    let c = config();
    for pitch in [-0.035f32, 0.035] {
        let obstacles = obstacles(road(pitch), &c, 60.0);
        assert!(obstacles.is_empty(), "{pitch}: {} points", obstacles.len());
    }
    // The wall still stands on the tilted road.
    let mut tilted = road(0.035);
    tilted.extend(
        wall(20.0, 1.0)
            .into_iter()
            .map(|p| Point3::new(p.x, p.y, p.z + 0.7)),
    );
    let obstacles = obstacles(tilted, &c, 60.0);
    assert!(first_hit(&arc(0.0, 30.0, 0.25), &footprint(), &obstacles).is_some());
}

#[test]
fn the_brake_is_pressed_within_the_stopping_distance_and_held_until_the_holder_s_command_at_rest() {
    let mut aeb = EmergencyBrake::new(config());
    let points = on_road(wall(25.0, 1.0));
    // The bumper 21.15 m from it: beyond 17 m at 10 m/s, within 34.4 m at 15.
    let path = arc(0.0, aeb.path_length(10.0), 0.25);
    assert_eq!(
        aeb.check(
            at(0),
            10.0,
            Direction::Forward,
            &[path],
            points.iter().copied()
        ),
        None
    );
    let path = arc(0.0, aeb.path_length(15.0), 0.25);
    let hit = aeb
        .check(
            at(50),
            15.0,
            Direction::Forward,
            std::slice::from_ref(&path),
            points.iter().copied(),
        )
        .unwrap();
    assert!((hit - 21.15).abs() <= 0.25, "{hit}");
    let braking = aeb.braking().unwrap().clone();
    assert_eq!(braking.since, at(50));
    assert!(
        braking.reason().starts_with("AEB: object 21."),
        "{}",
        braking.reason()
    );
    aeb.on_holder_command(at(1_000), 0.0);
    assert!(aeb.braking().is_some(), "held 3 s");
    aeb.on_holder_command(at(3_100), 2.0);
    assert!(aeb.braking().is_some(), "not at rest");
    // A second check while it holds is not a second event.
    aeb.check(
        at(3_150),
        2.0,
        Direction::Forward,
        &[path],
        points.iter().copied(),
    );
    aeb.on_holder_command(at(3_200), 0.0);
    assert!(aeb.braking().is_none());
    assert_eq!(aeb.events(), 1);
}

#[test]
fn in_reverse_the_path_behind_the_rear_bumper_is_checked() {
    let footprint = footprint();
    // The road behind the car, and a wall across it `gap` m behind the
    // rear bumper.
    let behind = |gap: f32| -> Vec<Point3<f32>> {
        road(0.0)
            .into_iter()
            .chain(wall(0.0, 1.0))
            .map(|p| Point3::new(footprint.rear_m as f32 - gap - p.x, p.y, p.z))
            .collect()
    };
    let mut aeb = EmergencyBrake::new(config());
    let path = arc(0.3, aeb.path_length(1.0), 0.25);
    let far = behind(2.0);
    assert_eq!(
        aeb.check(
            at(0),
            -1.0,
            Direction::Forward,
            std::slice::from_ref(&path),
            far.iter().copied()
        ),
        None,
        "nothing ahead"
    );
    let hit = aeb
        .check(
            at(0),
            -1.0,
            Direction::Reverse,
            &[arc(0.0, 3.0, 0.25)],
            far.iter().copied(),
        )
        .unwrap();
    assert!((hit - 2.0).abs() <= 0.25, "{hit}");
    assert!(aeb.braking().is_none(), "2 m behind: beyond 1.5 m at 1 m/s");
    let near = behind(1.2);
    aeb.check(
        at(50),
        -1.0,
        Direction::Reverse,
        &[path],
        near.iter().copied(),
    );
    let braking = aeb.braking().unwrap();
    assert!(
        braking
            .reason()
            .contains("m behind on the path at 3.6 km/h"),
        "{}",
        braking.reason()
    );
}

#[test]
fn the_mirrored_footprint_leads_with_the_rear_bumper() {
    let f = footprint();
    let m = f.mirrored();
    assert_eq!(
        (m.front_m, m.rear_m, m.half_width_m, m.margin_m),
        (-f.rear_m, -f.front_m, f.half_width_m, f.margin_m)
    );
    assert_eq!(m.mirrored(), f);
}

#[test]
fn an_object_already_beside_the_car_within_the_margin_is_passed_but_not_driven_into() {
    let f = footprint();
    // A pole 0.15 m from the car's left side, level with its middle.
    let pole = [Point2::new(
        (f.front_m + f.rear_m) / 2.0,
        f.half_width_m - f.margin_m + 0.15,
    )];
    assert_eq!(
        first_hit(&arc(0.0, 10.0, 0.25), &f, &pole),
        None,
        "straight on: past it"
    );
    assert_eq!(
        first_hit(&arc(-0.1, 10.0, 0.25), &f, &pole),
        None,
        "turning away"
    );
    let into = first_hit(&arc(0.2, 10.0, 0.25), &f, &pole);
    assert!(into.is_some(), "turning into it");
    // The same pole 0.15 m further out is met by the margin on the way.
    let approached = [Point2::new(f.front_m + 3.0, f.half_width_m - 0.1)];
    assert!(
        first_hit(&arc(0.0, 10.0, 0.25), &f, &approached).is_some_and(|d| (d - 3.0).abs() <= 0.25)
    );
}
