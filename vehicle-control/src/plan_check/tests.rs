use super::*;

fn pose(x: f64, y: f64, yaw: f64) -> PlanarState {
    PlanarState {
        x,
        y,
        yaw,
        speed: 10.0,
    }
}

/// An arc of `curvature` at 10 m/s for 2 s, a point every 0.1 s.
fn arc(curvature: f64) -> Vec<TrajectoryPoint> {
    (0..=20)
        .map(|i| {
            let t = f64::from(i) * 0.1;
            let s = 10.0 * t;
            let yaw = curvature * s;
            let (x, y) = if curvature == 0.0 {
                (s, 0.0)
            } else {
                (yaw.sin() / curvature, (1.0 - yaw.cos()) / curvature)
            };
            TrajectoryPoint {
                t,
                x,
                y,
                yaw,
                speed: 10.0,
            }
        })
        .collect()
}

#[test]
fn a_plan_close_to_the_followed_one_is_taken() {
    let limits = PlanLimits::default();
    let followed = pose(10.0, 0.0, 0.0);
    let new = pose(10.2, 0.3, 0.1);
    assert_eq!(
        check(&limits, &new, Some(&followed), &arc(0.01), 10.0, 5.0),
        Ok(())
    );
    assert_eq!(
        check(&limits, &new, None, &arc(0.01), 10.0, 5.0),
        Ok(()),
        "nothing followed yet"
    );
}

#[test]
fn a_jumping_plan_is_refused_by_reason() {
    let limits = PlanLimits::default();
    let followed = pose(10.0, 0.0, 0.0);
    assert!(matches!(
        check(&limits, &pose(10.0, 0.8, 0.0), Some(&followed), &arc(0.0), 10.0, 5.0),
        Err(PlanRejection::PreviewJump { moved_m }) if (moved_m - 0.8).abs() < 1e-9
    ));
    // The unfinished lap's jump: 0.61 rad between two plans.
    let turned = check(
        &limits,
        &pose(10.0, 0.1, 0.61),
        Some(&followed),
        &arc(0.0),
        10.0,
        5.0,
    );
    assert!(
        matches!(turned, Err(PlanRejection::HeadingJump { .. })),
        "{turned:?}"
    );
    assert_eq!(
        turned.unwrap_err().to_string(),
        "its preview heading turned 0.61 rad from the followed plan's"
    );
}

#[test]
fn a_plan_too_sharp_for_the_speed_is_refused_and_the_same_at_a_crawl_is_not() {
    let limits = PlanLimits::default();
    // R = 10 m: 10 m/s² at 10 m/s, 0.4 at 2 m/s.
    let sharp = arc(0.1);
    assert!(matches!(
        check(&limits, &pose(0.0, 0.0, 0.0), None, &sharp, 10.0, 5.0),
        Err(PlanRejection::Curvature { lateral_accel }) if (lateral_accel - 10.0).abs() < 0.1
    ));
    assert_eq!(
        check(&limits, &pose(0.0, 0.0, 0.0), None, &sharp, 2.0, 5.0),
        Ok(())
    );
}

#[test]
fn refusals_are_counted_by_reason() {
    let mut counts = RefusalCounts::default();
    counts.add(&PlanRejection::HeadingJump { turned_rad: 1.0 });
    counts.add(&PlanRejection::HeadingJump { turned_rad: 1.0 });
    counts.add(&PlanRejection::Curvature { lateral_accel: 9.0 });
    assert_eq!(counts.0, [0, 2, 1]);
    assert_eq!(counts.total(), 3);
}
