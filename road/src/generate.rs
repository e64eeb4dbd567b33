//! Seeded procedural roads: varied closed loops (tight to gentle turns,
//! S-bends) and open roads with a fork where the driver must choose a branch.
//! The same seed always gives the same network.

use nalgebra::{DMatrix, DVector, Point2};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use super::{
    Centerline, CrossSection, ObjectKind, Road, RoadNetwork, RoadsideObject, Segment, StartPose,
};

/// Clearance between far-apart parts of a loop, m (two carriageways and sidewalks).
const MIN_CLEARANCE_M: f64 = 40.0;
/// Shortest straight the loop solver may produce, m.
const MIN_STRAIGHT_M: f64 = 8.0;

/// What kind of network to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A closed loop, like the paper's test road.
    Loop,
    /// An open road that forks into two branches.
    Fork,
}

/// A network from `seed`. Loops are retried with derived seeds until one
/// closes cleanly without coming near itself.
pub fn network(kind: Kind, seed: u64) -> RoadNetwork {
    let mut rng = StdRng::seed_from_u64(seed);
    let roads = match kind {
        Kind::Loop => loop {
            if let Some(road) = try_loop(&mut rng) {
                break vec![road];
            }
        },
        Kind::Fork => fork(&mut rng),
    };
    let kind_name = match kind {
        Kind::Loop => "loop",
        Kind::Fork => "fork",
    };
    RoadNetwork {
        name: format!("generated-{kind_name}-{seed}"),
        roads,
    }
}

fn random_turn(rng: &mut StdRng) -> (f64, f64) {
    // Radii from tight (15 m) to gentle (150 m), drawn log-uniformly.
    let radius = (rng.random_range(15f64.ln()..150f64.ln())).exp();
    let angle = rng.random_range(30.0..110.0);
    (radius, angle)
}

/// Turns summing to 360° (some right-hand, some S-bends), with straights
/// solved by least squares so that the loop closes.
fn try_loop(rng: &mut StdRng) -> Option<Road> {
    let mut turns: Vec<(f64, f64)> = Vec::new();
    let mut total = 0.0;
    while total < 360.0 - 1e-9 {
        let (radius, mut angle) = random_turn(rng);
        if rng.random_bool(0.25) && !turns.is_empty() {
            // An S-bend: a right turn followed by a left that makes up for it.
            let right = rng.random_range(20.0..60.0);
            turns.push((radius, -right));
            total -= right;
        }
        angle = angle.min(360.0 - total);
        if angle < 15.0 && !turns.is_empty() {
            // Fold a tiny remainder into the previous left turn.
            if let Some(last) = turns.iter_mut().rev().find(|t| t.1 > 0.0) {
                last.1 += angle;
            }
            total += angle;
            continue;
        }
        turns.push((radius, angle));
        total += angle;
    }
    let cross_section = CrossSection::default();
    let half_width = cross_section
        .right_edge()
        .abs()
        .max(cross_section.left_edge());
    if turns.iter().any(|t| t.0 <= half_width + 2.0) {
        return None;
    }
    let preferred: Vec<f64> = turns.iter().map(|_| rng.random_range(15.0..90.0)).collect();
    let straights = solve_straights(&turns, &preferred)?;
    let mut segments = Vec::with_capacity(turns.len() * 2);
    for (&straight, &(radius, angle_deg)) in straights.iter().zip(&turns) {
        segments.push(Segment::Straight(round_mm(straight)));
        segments.push(Segment::Arc { radius, angle_deg });
    }
    let mut road = Road {
        id: "loop".to_owned(),
        closed: true,
        start: StartPose {
            x: 0.0,
            y: 0.0,
            heading_deg: 0.0,
        },
        cross_section,
        segments,
        objects: Vec::new(),
    };
    // Rounding the straights to millimetres leaves a gap of at most a few mm.
    let centerline = Centerline::new(&road);
    if centerline.closure_gap().0 > 0.02 || comes_near_itself(&centerline) {
        return None;
    }
    road.objects = scatter_objects(rng, &centerline, &road.cross_section);
    Some(road)
}

fn round_mm(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// The straight before each turn, as close to `preferred` as closure allows,
/// or `None` if that needs a straight shorter than [`MIN_STRAIGHT_M`].
fn solve_straights(turns: &[(f64, f64)], preferred: &[f64]) -> Option<Vec<f64>> {
    let n = turns.len();
    let mut heading: f64 = 0.0;
    let mut arc_displacement = nalgebra::Vector2::zeros();
    let mut directions = DMatrix::zeros(2, n);
    for (i, &(radius, angle_deg)) in turns.iter().enumerate() {
        directions[(0, i)] = heading.cos();
        directions[(1, i)] = heading.sin();
        let k = angle_deg.signum() / radius;
        let end = heading + angle_deg.to_radians();
        arc_displacement += nalgebra::Vector2::new(
            (end.sin() - heading.sin()) / k,
            (heading.cos() - end.cos()) / k,
        );
        heading = end;
    }
    // Minimum-norm correction: l = p + Aᵀ (A Aᵀ)⁻¹ (b − A p).
    let p = DVector::from_column_slice(preferred);
    let b = DVector::from_column_slice(&[-arc_displacement.x, -arc_displacement.y]);
    let gram = &directions * directions.transpose();
    let correction = gram.try_inverse()? * (b - &directions * &p);
    let lengths = p + directions.transpose() * correction;
    lengths
        .iter()
        .all(|&l| l >= MIN_STRAIGHT_M)
        .then(|| lengths.iter().copied().collect())
}

fn comes_near_itself(centerline: &Centerline) -> bool {
    let step = 2.0;
    let points = centerline.sample(step, 0.0);
    let length = centerline.length();
    // Parts less than this far apart along the loop are neighbours, not crossings.
    let neighbourhood = 3.0 * MIN_CLEARANCE_M;
    for (i, a) in points.iter().enumerate() {
        for (j, b) in points.iter().enumerate().skip(i + 1) {
            let along = (j - i) as f64 * step;
            if along.min(length - along) > neighbourhood && (a - b).norm() < MIN_CLEARANCE_M {
                return true;
            }
        }
    }
    false
}

/// An open road with a fork: a trunk, then a branch that leaves it with a
/// turn to one side while the trunk goes on or turns the other way.
fn fork(rng: &mut StdRng) -> Vec<Road> {
    let cross_section = CrossSection::default();
    let mut trunk_segments = vec![Segment::Straight(round_mm(rng.random_range(60.0..120.0)))];
    // A few varied turns and S-bends before the fork.
    for _ in 0..rng.random_range(1..3usize) {
        let (radius, angle) = random_turn(rng);
        let angle = angle.min(60.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        trunk_segments.push(Segment::Arc {
            radius: radius.max(25.0),
            angle_deg: angle,
        });
        trunk_segments.push(Segment::Straight(round_mm(rng.random_range(30.0..80.0))));
    }
    let trunk_probe = Road {
        id: "trunk".to_owned(),
        closed: false,
        start: StartPose {
            x: 0.0,
            y: 0.0,
            heading_deg: 0.0,
        },
        cross_section,
        segments: trunk_segments.clone(),
        objects: Vec::new(),
    };
    let fork_s = Centerline::new(&trunk_probe).length();
    let (fork_point, fork_heading) = Centerline::new(&trunk_probe).pose_at(fork_s);
    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    // After the fork the trunk bends gently one way, the branch sharply the other.
    trunk_segments.push(Segment::Arc {
        radius: rng.random_range(60.0..120.0),
        angle_deg: -side * rng.random_range(20.0..40.0),
    });
    trunk_segments.push(Segment::Straight(round_mm(rng.random_range(60.0..100.0))));
    let branch_segments = vec![
        Segment::Arc {
            radius: rng.random_range(25.0..45.0),
            angle_deg: side * rng.random_range(60.0..90.0),
        },
        Segment::Straight(round_mm(rng.random_range(60.0..100.0))),
    ];
    let mut trunk = Road {
        segments: trunk_segments,
        ..trunk_probe
    };
    let mut branch = Road {
        id: "branch".to_owned(),
        closed: false,
        start: StartPose {
            x: round_mm(fork_point.x),
            y: round_mm(fork_point.y),
            heading_deg: fork_heading.to_degrees(),
        },
        cross_section,
        segments: branch_segments,
        objects: Vec::new(),
    };
    let trunk_line = Centerline::new(&trunk);
    let branch_line = Centerline::new(&branch);
    // Objects only where neither carriageway (nor its sidewalk) is.
    let clear = |p: &Point2<f64>| {
        [&trunk_line, &branch_line].iter().all(|line| {
            let projection = line.project(p);
            let end = projection.s <= 0.0 || projection.s >= line.length();
            end || projection.offset.abs() > 11.0
        })
    };
    trunk.objects = scatter_objects(rng, &trunk_line, &cross_section)
        .into_iter()
        .filter(|o| clear(&trunk_line.point_at(o.s, o.offset)))
        .collect();
    branch.objects = scatter_objects(rng, &branch_line, &cross_section)
        .into_iter()
        .filter(|o| clear(&branch_line.point_at(o.s, o.offset)))
        .collect();
    vec![trunk, branch]
}

/// Trees, poles, buildings, parked cars and barriers beside a road, keeping
/// clear of the inside of tight turns.
fn scatter_objects(
    rng: &mut StdRng,
    centerline: &Centerline,
    cross_section: &CrossSection,
) -> Vec<RoadsideObject> {
    let sidewalk = cross_section.left_edge() + cross_section.sidewalk_width / 2.0;
    let beyond = cross_section.left_edge() + cross_section.sidewalk_width + 2.0;
    let mut objects = Vec::new();
    let mut s = rng.random_range(2.0..10.0);
    while s < centerline.length() - 2.0 {
        let side: f64 = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        // Inside a turn, stay well within the radius.
        let curvature = centerline.curvature_at(s);
        let room = if curvature * side > 0.0 {
            1.0 / curvature.abs()
        } else {
            f64::INFINITY
        };
        let pick = rng.random_range(0..10u32);
        let (kind, offset) = match pick {
            0..=3 => (ObjectKind::Tree, sidewalk),
            4 | 5 => (ObjectKind::Pole, cross_section.left_edge() + 0.6),
            6 | 7 => (ObjectKind::Building, beyond + 10.0),
            8 => (ObjectKind::ParkedCar, beyond + 1.0),
            _ => (ObjectKind::Barrier, beyond),
        };
        if offset + 5.0 < room {
            objects.push(RoadsideObject {
                kind,
                s: round_mm(s),
                offset: side * offset,
                length: None,
                width: None,
                height: None,
            });
        }
        s += rng.random_range(8.0..30.0);
    }
    objects
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_network() {
        for kind in [Kind::Loop, Kind::Fork] {
            assert_eq!(network(kind, 7), network(kind, 7));
            assert_ne!(network(kind, 7), network(kind, 8));
        }
    }

    #[test]
    fn generated_networks_are_valid_road_files() {
        for seed in 0..20 {
            for kind in [Kind::Loop, Kind::Fork] {
                let generated = network(kind, seed);
                let reread = RoadNetwork::parse(&generated.to_toml())
                    .unwrap_or_else(|e| panic!("{kind:?} seed {seed}: {e}"));
                assert_eq!(reread, generated);
            }
        }
    }

    #[test]
    fn loops_vary_from_tight_to_gentle_and_include_s_bends() {
        let mut radii = Vec::new();
        let mut right_turns = 0;
        for seed in 0..20 {
            let road = &network(Kind::Loop, seed).roads[0];
            for segment in &road.segments {
                if let Segment::Arc { radius, angle_deg } = *segment {
                    radii.push(radius);
                    right_turns += usize::from(angle_deg < 0.0);
                }
            }
        }
        let min = radii.iter().copied().fold(f64::INFINITY, f64::min);
        let max = radii.iter().copied().fold(0.0, f64::max);
        assert!(min < 25.0 && max > 100.0, "radii {min}..{max}");
        assert!(right_turns > 0);
    }

    #[test]
    fn a_fork_has_two_branches_leaving_one_point_in_different_directions() {
        let network = network(Kind::Fork, 3);
        assert_eq!(network.roads.len(), 2);
        let trunk = Centerline::new(&network.roads[0]);
        let branch = Centerline::new(&network.roads[1]);
        let (branch_start, _) = branch.pose_at(0.0);
        assert!(trunk.project(&branch_start).offset.abs() < 0.01);
        let (trunk_end, _) = trunk.pose_at(trunk.length());
        let (branch_end, _) = branch.pose_at(branch.length());
        assert!((trunk_end - branch_end).norm() > 40.0);
    }
}
