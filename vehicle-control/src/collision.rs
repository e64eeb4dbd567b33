//! The collision check and the emergency brake: the car's footprint swept
//! along the path it is about to drive, against the LiDAR's points above
//! the ground; the brake pressed fully when the first hit is nearer than the
//! distance the car needs to stop, and held.
//!
//! After Autoware's `autoware_autonomous_emergency_braking` and
//! `obstacle_collision_checker`: the path is the followed plan in PTGC and,
//! in DC, the arc the steering now applied drives; the footprint is the
//! body widened by Autoware AEB's `expand_width`, 0.1 m a side (0.3 m
//! before: the study's PTGC laps at 1000 ms that lost their validity to
//! 6–13 brakes hit nothing with no brake at all); the stopping distance is RSS-style,
//! v·t_resp + v²/(2·a) + margin. Autoware's AEB takes t_resp = 1 s and
//! a = 3 m/s² (a person's reaction and a comfortable stop); here the
//! vehicle's own brake acts with only the LiDAR's period and the brake's
//! lag before it (50 ms + 2.5 × 0.12 s), so t_resp = 0.35 s, and it presses
//! fully, which gives the simulated car 4.6 m/s² (measured by `ptgc-lab
//! obstacle`: the deceleration settles at 4.58–4.59 m/s² 0.4 s after the
//! brake from 15 m/s), so a = 4 m/s² leaves an eighth of it in hand; the
//! 1 m margin is Autoware's. The brake holds at least 3 s (Autoware's hold)
//! and until the holder's command at rest.
//!
//! Sans-IO: points come in the vehicle frame at the scan's instant
//! (`point_in_vehicle`; the frame's origin on the ground below the rear
//! axle, so z is the height above the ground under the car).

use std::time::Duration;

use nalgebra::{Matrix3, Point2, Point3, Vector3};
use protocol::VehicleStamp;
use serde::{Deserialize, Serialize};

use crate::PlanarState;
use crate::vehicle::{AT_REST, VehicleParams};

/// How the check sees the world and when it brakes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollisionConfig {
    /// Points lower than this above the ground are the road, its paint and
    /// its curbs (0.15 m), m.
    pub min_height_m: f64,
    /// Points higher than this pass over the car (a sign, a branch), m.
    pub max_height_m: f64,
    /// The car's body widened by 0.1 m on each side (Autoware AEB's
    /// `expand_width`).
    pub footprint: Footprint,
    /// Arc length between the footprint's poses along the path, m.
    pub step_m: f64,
    /// t_resp of the stopping distance, s.
    pub response_s: f64,
    /// Deceleration the stopping distance counts on, m/s².
    pub decel: f64,
    /// Margin of the stopping distance, m.
    pub margin_m: f64,
    /// The brake holds at least this long, s.
    pub hold_s: f64,
}

impl CollisionConfig {
    /// The defaults above for `params`' car (its body sets the footprint
    /// and the top).
    pub fn for_vehicle(params: &VehicleParams) -> Self {
        Self {
            min_height_m: 0.3,
            max_height_m: params.body_size[2] + 0.5,
            footprint: Footprint::of(params, 0.1),
            step_m: 0.25,
            response_s: 0.35,
            decel: 4.0,
            margin_m: 1.0,
            hold_s: 3.0,
        }
    }

    /// How far ahead of the bumper an object must be for the car at
    /// `speed` to stop short of it, m: v·t_resp + v²/(2·a) + margin.
    pub fn stopping_distance(&self, speed: f64) -> f64 {
        let v = speed.abs();
        v * self.response_s + v * v / (2.0 * self.decel) + self.margin_m
    }
}

/// The car's body seen from above, widened by a margin, in its vehicle
/// frame (x forward from the rear axle, y left).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Footprint {
    /// The front bumper, m ahead of the rear axle.
    pub front_m: f64,
    /// The rear bumper, m ahead of the rear axle (negative: behind it).
    pub rear_m: f64,
    /// Half the width with the margin, m.
    pub half_width_m: f64,
    /// The margin in that, m (absent in recordings made before it was
    /// kept: 0, the footprint as it was checked then).
    #[serde(default)]
    pub margin_m: f64,
}

impl Footprint {
    /// `params`' body widened by `margin_m` on each side.
    pub fn of(params: &VehicleParams, margin_m: f64) -> Self {
        let [length, width, _] = params.body_size;
        Self {
            front_m: params.body_center_ahead_of_rear_axle + length / 2.0,
            rear_m: params.body_center_ahead_of_rear_axle - length / 2.0,
            half_width_m: width / 2.0 + margin_m,
            margin_m,
        }
    }

    /// The footprint of the car driven backwards, in the mirror x → −x
    /// (what was the rear bumper leads): reversing along the arc of
    /// curvature κ is, mirrored, driving forwards along the same arc, so
    /// the forward check answers for reverse with the obstacles mirrored
    /// too.
    pub fn mirrored(&self) -> Self {
        Self {
            front_m: -self.rear_m,
            rear_m: -self.front_m,
            half_width_m: self.half_width_m,
            margin_m: self.margin_m,
        }
    }

    /// The body alone, without the margin.
    fn body(&self) -> Self {
        Self {
            half_width_m: self.half_width_m - self.margin_m,
            margin_m: 0.0,
            ..*self
        }
    }

    /// How far the bumper is behind `point` (in the frame of the pose the
    /// footprint stands at) when the footprint covers it.
    fn covers(&self, point: &Point2<f64>) -> Option<f64> {
        let inside =
            (self.rear_m..=self.front_m).contains(&point.x) && point.y.abs() <= self.half_width_m;
        inside.then_some(self.front_m - point.x)
    }
}

/// A pose on the path, in the vehicle frame at the scan, with the arc
/// length driven to reach it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPose {
    /// Arc length from the car's pose, m.
    pub s: f64,
    /// The pose (its speed unused).
    pub pose: PlanarState,
}

/// The pose at (`x`, `y`) headed `yaw`, `s` along the path.
fn path_pose(x: f64, y: f64, yaw: f64, s: f64) -> PathPose {
    PathPose {
        s,
        pose: PlanarState {
            x,
            y,
            yaw,
            speed: 0.0,
        },
    }
}

/// The arc of constant `curvature` (1/m, positive left) from the car's
/// pose, `length` long, a pose every `step`.
pub fn arc(curvature: f64, length: f64, step: f64) -> Vec<PathPose> {
    let n = (length / step).ceil().max(0.0) as usize;
    (0..=n)
        .map(|i| {
            let s = (i as f64 * step).min(length);
            let yaw = curvature * s;
            let (x, y) = if curvature.abs() < 1e-9 {
                (s, 0.0)
            } else {
                (yaw.sin() / curvature, (1.0 - yaw.cos()) / curvature)
            };
            path_pose(x, y, yaw, s)
        })
        .collect()
}

/// The path through `points` (in the vehicle frame) from the first on, a
/// pose every `step` of arc length, headed along each stretch, at most
/// `length` long: the plan's own poses. It starts at the first point, not
/// at the car: a plan the car follows a metre to its side would otherwise
/// be swept across sideways from the car into the roadside; and it ends
/// where the points end: nothing says where a plan goes past its horizon,
/// and straight on from its end leaves the road in every bend (both
/// measured in `ptgc-lab safeguards`, as the emergency brakes of PTGC at
/// 1000 ms). The arc of the steering applied, from the car, is checked
/// beside it.
pub fn along(points: &[Point2<f64>], length: f64, step: f64) -> Vec<PathPose> {
    let Some((&first, rest)) = points.split_first() else {
        return Vec::new();
    };
    let heading = rest
        .iter()
        .find(|p| (*p - first).norm() >= 1e-6)
        .map_or(0.0, |p| (p.y - first.y).atan2(p.x - first.x));
    let mut out = vec![path_pose(first.x, first.y, heading, 0.0)];
    let mut from = first;
    let mut s = 0.0;
    let mut next = step;
    for to in rest {
        let d = to - from;
        let len = d.norm();
        if len < 1e-6 {
            continue;
        }
        let yaw = d.y.atan2(d.x);
        while next <= s + len && next <= length {
            let at = from + d * ((next - s) / len);
            out.push(path_pose(at.x, at.y, yaw, next));
            next += step;
        }
        s += len;
        from = *to;
        if s >= length {
            break;
        }
    }
    out
}

/// The side of the cells whose lowest points the ground is fitted to, m.
const GROUND_CELL_M: f32 = 1.0;
/// Cells further than this from the car do not take part in the fit, m.
const GROUND_FIT_M: f32 = 25.0;
/// A cell's lowest point further above the fitted plane than this is not
/// ground (a curb is 0.15 m), m.
const GROUND_RESIDUAL_M: f64 = 0.1;

/// The points of a scan that stand in the car's way, within `reach` of the
/// car, seen from above: between [`CollisionConfig::min_height_m`] and
/// [`CollisionConfig::max_height_m`] above the ground. The ground is a
/// plane fitted to the lowest point of each 1 m cell within 25 m, those
/// more than 0.1 m above the fit dropped and the fit made again, rather
/// than the vehicle frame's plane: the body pitches and rolls under the
/// brake, the throttle and in turns, and 2° tilts the road 0.3 m at 9 m.
pub fn obstacles(
    points: impl IntoIterator<Item = Point3<f32>>,
    config: &CollisionConfig,
    reach: f64,
) -> Vec<Point2<f64>> {
    let fit = GROUND_FIT_M.max(reach as f32);
    let near: Vec<Point3<f32>> = points
        .into_iter()
        .filter(|p| p.coords.iter().all(|v| v.is_finite()) && p.x.hypot(p.y) <= fit)
        .collect();
    let ground = ground_plane(&near);
    let (low, high) = (config.min_height_m, config.max_height_m);
    let reach2 = (reach * reach) as f32;
    near.iter()
        .filter(|p| p.x * p.x + p.y * p.y <= reach2)
        .filter(|p| {
            let above = height_above(&ground, &Vector3::new(p.x, p.y, p.z).cast());
            above >= low && above <= high
        })
        .map(|p| Point2::new(f64::from(p.x), f64::from(p.y)))
        .collect()
}

/// The ground z = g₀ + g₁·x + g₂·y (vehicle frame) that fits the lowest
/// point of each cell within [`GROUND_FIT_M`]; the vehicle frame's plane
/// (z = 0) where too few cells saw the ground.
fn ground_plane(points: &[Point3<f32>]) -> Vector3<f64> {
    // A grid of cells around the car, row by row (the same order, and so
    // the same sums, at every run).
    let half = (GROUND_FIT_M / GROUND_CELL_M).ceil() as i32;
    let side = 2 * half as usize + 1;
    let mut lowest: Vec<Option<Point3<f32>>> = vec![None; side * side];
    for p in points.iter().filter(|p| p.x.hypot(p.y) <= GROUND_FIT_M) {
        let (col, row) = (
            (p.x / GROUND_CELL_M).floor() as i32 + half,
            (p.y / GROUND_CELL_M).floor() as i32 + half,
        );
        let Some(low) = usize::try_from(row * side as i32 + col)
            .ok()
            .and_then(|i| lowest.get_mut(i))
        else {
            continue;
        };
        if low.is_none_or(|low| p.z < low.z) {
            *low = Some(*p);
        }
    }
    let cells: Vec<Vector3<f64>> = lowest
        .iter()
        .flatten()
        .map(|p| Vector3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)))
        .collect();
    let mut plane: Option<Vector3<f64>> = None;
    // The road's lowest points first, then without what stands above.
    for _ in 0..3 {
        let (mut ata, mut atz, mut n) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros(), 0);
        let ground = cells
            .iter()
            .filter(|c| plane.is_none_or(|p| height_above(&p, c) <= GROUND_RESIDUAL_M));
        for c in ground {
            let a = Vector3::new(1.0, c.x, c.y);
            ata += a * a.transpose();
            atz += a * c.z;
            n += 1;
        }
        match ata.try_inverse() {
            Some(inverse) if n >= 10 => plane = Some(inverse * atz),
            _ => return Vector3::zeros(),
        }
    }
    plane.unwrap_or_else(Vector3::zeros)
}

/// How far `point` (x, y, z in the vehicle frame) stands above the plane
/// z = g₀ + g₁·x + g₂·y, m.
fn height_above(plane: &Vector3<f64>, point: &Vector3<f64>) -> f64 {
    point.z - plane.dot(&Vector3::new(1.0, point.x, point.y))
}

/// How far the bumper can go along `path` before `footprint` first covers
/// one of `obstacles`, m; `None` where it covers none. An object the
/// footprint covers already where the path starts is beside the car,
/// within the margin (a car the brake stopped next to a pole, say): it is
/// checked against the body alone, so the car may drive past it but not
/// into it — with the margin the car could move neither way.
pub fn first_hit(
    path: &[PathPose],
    footprint: &Footprint,
    obstacles: &[Point2<f64>],
) -> Option<f64> {
    let start = path.first()?;
    let (beside, ahead): (Vec<Point2<f64>>, Vec<Point2<f64>>) = obstacles
        .iter()
        .partition(|p| footprint.covers(&local_to(&start.pose, p)).is_some());
    let body = footprint.body();
    [
        first_cover(path, footprint, &ahead),
        first_cover(path, &body, &beside),
    ]
    .into_iter()
    .flatten()
    .min_by(f64::total_cmp)
}

/// `p` in the frame of `pose`.
fn local_to(pose: &PlanarState, p: &Point2<f64>) -> Point2<f64> {
    let local = PlanarState {
        x: p.x,
        y: p.y,
        yaw: 0.0,
        speed: 0.0,
    }
    .in_frame_of(pose);
    Point2::new(local.x, local.y)
}

/// How far the bumper can go along `path` before `footprint` first covers
/// one of `obstacles`, m.
fn first_cover(path: &[PathPose], footprint: &Footprint, obstacles: &[Point2<f64>]) -> Option<f64> {
    if obstacles.is_empty() {
        return None;
    }
    let reach = footprint
        .front_m
        .max(-footprint.rear_m)
        .hypot(footprint.half_width_m);
    path.iter().find_map(|at| {
        obstacles
            .iter()
            .filter(|p| (p.x - at.pose.x).hypot(p.y - at.pose.y) <= reach)
            .filter_map(|p| footprint.covers(&local_to(&at.pose, p)))
            .map(|behind| (at.s - behind).max(0.0))
            .min_by(f64::total_cmp)
    })
}

/// The emergency brake while it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Braking {
    /// When it was pressed.
    pub since: VehicleStamp,
    /// How far ahead on the path the object was, m.
    pub distance_m: f64,
    /// The speed then, m/s.
    pub speed: f64,
    /// Which way the car was about to drive.
    pub direction: Direction,
}

impl Braking {
    /// What the station shows.
    pub fn reason(&self) -> String {
        let side = match self.direction {
            Direction::Forward => "ahead on",
            Direction::Reverse => "behind on",
        };
        format!(
            "AEB: object {:.1} m {side} the path at {:.1} km/h",
            self.distance_m,
            self.speed.abs() * 3.6
        )
    }
}

/// Which way the car is about to drive along the paths checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Forwards: the paths are ahead of the front bumper.
    Forward,
    /// In reverse: the paths are given mirrored (x → −x; see
    /// [`Footprint::mirrored`]), the rear bumper leading.
    Reverse,
}

/// The emergency brake: pressed by a check that found an object nearer
/// than the stopping distance, held at least [`CollisionConfig::hold_s`]
/// and until the holder's command at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct EmergencyBrake {
    config: CollisionConfig,
    braking: Option<Braking>,
    events: u64,
}

impl EmergencyBrake {
    /// A released brake.
    pub fn new(config: CollisionConfig) -> Self {
        Self {
            config,
            braking: None,
            events: 0,
        }
    }

    /// The brake, while it holds.
    pub fn braking(&self) -> Option<&Braking> {
        self.braking.as_ref()
    }

    /// How many times it was pressed.
    pub fn events(&self) -> u64 {
        self.events
    }

    /// How long the path to check is for the car at `speed`: the stopping
    /// distance, m.
    pub fn path_length(&self, speed: f64) -> f64 {
        self.config.stopping_distance(speed)
    }

    /// Checks the scan `points` (vehicle frame) against each of `paths`
    /// for the car at `speed` at `now`, driving in `direction`; presses the
    /// brake where the first hit on any is within the stopping distance.
    /// Returns the nearest first hit's distance, m.
    pub fn check(
        &mut self,
        now: VehicleStamp,
        speed: f64,
        direction: Direction,
        paths: &[Vec<PathPose>],
        points: impl IntoIterator<Item = Point3<f32>>,
    ) -> Option<f64> {
        let length = paths
            .iter()
            .filter_map(|path| path.last().map(|p| p.s))
            .fold(0.0, f64::max);
        let footprint = match direction {
            Direction::Forward => self.config.footprint,
            Direction::Reverse => self.config.footprint.mirrored(),
        };
        let reach = length + footprint.front_m + footprint.half_width_m;
        let mut obstacles = obstacles(points, &self.config, reach);
        if direction == Direction::Reverse {
            obstacles.iter_mut().for_each(|p| p.x = -p.x);
        }
        let hit = paths
            .iter()
            .filter_map(|path| first_hit(path, &footprint, &obstacles))
            .min_by(f64::total_cmp)?;
        if hit < self.config.stopping_distance(speed) && self.braking.is_none() {
            self.events += 1;
            self.braking = Some(Braking {
                since: now,
                distance_m: hit,
                speed,
                direction,
            });
        }
        Some(hit)
    }

    /// The holder's command at `now`, the car at `speed`: releases the brake
    /// if it has held long enough and the car is at rest.
    pub fn on_holder_command(&mut self, now: VehicleStamp, speed: f64) {
        let hold = Duration::from_secs_f64(self.config.hold_s.max(0.0));
        let held = self
            .braking
            .as_ref()
            .is_some_and(|b| now.checked_since(b.since).is_some_and(|t| t >= hold));
        if held && speed.abs() < AT_REST {
            self.braking = None;
        }
    }
}

#[cfg(test)]
mod tests;
