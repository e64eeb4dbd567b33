//! The reference line of a road in closed form: pose and curvature at an arc
//! length, and the nearest point to a position (what D2C needs).

use std::f64::consts::{PI, TAU};

use nalgebra::{Point2, Vector2};

use super::Road;

/// A piece of the reference line with its start pose.
#[derive(Debug, Clone, Copy)]
struct Piece {
    s0: f64,
    length: f64,
    /// Signed curvature, 1/m.
    curvature: f64,
    start: Point2<f64>,
    heading: f64,
}

impl Piece {
    fn point(&self, ds: f64) -> (Point2<f64>, f64) {
        let heading = self.heading + self.curvature * ds;
        if self.curvature == 0.0 {
            let dir = Vector2::new(self.heading.cos(), self.heading.sin());
            (self.start + dir * ds, heading)
        } else {
            let k = self.curvature;
            let d = Vector2::new(
                (heading.sin() - self.heading.sin()) / k,
                (self.heading.cos() - heading.cos()) / k,
            );
            (self.start + d, heading)
        }
    }

    /// Arc length within the piece of the point nearest to `p`.
    fn nearest(&self, p: &Point2<f64>) -> f64 {
        if self.curvature == 0.0 {
            let dir = Vector2::new(self.heading.cos(), self.heading.sin());
            return (p - self.start).dot(&dir).clamp(0.0, self.length);
        }
        let k = self.curvature;
        let left = Vector2::new(-self.heading.sin(), self.heading.cos());
        let center = self.start + left / k;
        let radius = 1.0 / k.abs();
        // Angle travelled around the centre from the start to p's direction.
        let from = self.start - center;
        let to = p - center;
        let mut swept = from.perp(&to).atan2(from.dot(&to)) * k.signum();
        if swept < 0.0 {
            swept += TAU;
        }
        let total = self.length / radius;
        if swept <= total {
            return swept * radius;
        }
        // Outside the arc's sweep: the nearer end wins.
        if swept - total < TAU - swept {
            self.length
        } else {
            0.0
        }
    }
}

/// Where a position lies relative to a reference line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Arc length of the nearest point, m.
    pub s: f64,
    /// Signed lateral offset, m, positive to the left of the line.
    pub offset: f64,
    /// Heading of the line at the nearest point, rad.
    pub heading: f64,
    /// The nearest point on the line.
    pub point: Point2<f64>,
}

/// The reference line of one road.
#[derive(Debug, Clone)]
pub struct Centerline {
    pieces: Vec<Piece>,
    length: f64,
    closed: bool,
}

impl Centerline {
    /// The reference line of `road` (which must have been validated).
    pub fn new(road: &Road) -> Self {
        let mut pieces = Vec::with_capacity(road.segments.len());
        let mut start = Point2::new(road.start.x, road.start.y);
        let mut heading = road.start.heading_deg.to_radians();
        let mut s0 = 0.0;
        for segment in &road.segments {
            let piece = Piece {
                s0,
                length: segment.length(),
                curvature: segment.curvature(),
                start,
                heading,
            };
            (start, heading) = piece.point(piece.length);
            s0 += piece.length;
            pieces.push(piece);
        }
        Self {
            pieces,
            length: s0,
            closed: road.closed,
        }
    }

    /// Total arc length, m.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// The line loops back to its start.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// How far the end is from the start: (distance m, heading difference rad).
    pub fn closure_gap(&self) -> (f64, f64) {
        let (end, end_heading) = self.pose_at_unwrapped(self.length);
        let (start, start_heading) = self.pose_at_unwrapped(0.0);
        let dh = wrap_angle(end_heading - start_heading).abs();
        ((end - start).norm(), dh)
    }

    fn piece_at(&self, s: f64) -> &Piece {
        let index = self.pieces.partition_point(|p| p.s0 <= s).saturating_sub(1);
        &self.pieces[index]
    }

    /// `s` mapped into the line: wrapped on a closed line, clamped otherwise.
    pub fn normalize_s(&self, s: f64) -> f64 {
        if self.closed {
            s.rem_euclid(self.length)
        } else {
            s.clamp(0.0, self.length)
        }
    }

    fn pose_at_unwrapped(&self, s: f64) -> (Point2<f64>, f64) {
        let s = s.clamp(0.0, self.length);
        let piece = self.piece_at(s);
        piece.point((s - piece.s0).min(piece.length))
    }

    /// Position and heading (rad) of the line at arc length `s`.
    pub fn pose_at(&self, s: f64) -> (Point2<f64>, f64) {
        let (point, heading) = self.pose_at_unwrapped(self.normalize_s(s));
        (point, wrap_angle(heading))
    }

    /// The point `offset` to the left of the line at arc length `s`.
    pub fn point_at(&self, s: f64, offset: f64) -> Point2<f64> {
        let (point, heading) = self.pose_at(s);
        point + Vector2::new(-heading.sin(), heading.cos()) * offset
    }

    /// Signed curvature at arc length `s`, 1/m (positive: turning left).
    pub fn curvature_at(&self, s: f64) -> f64 {
        self.piece_at(self.normalize_s(s)).curvature
    }

    /// The nearest point of the line to `p`, with the signed lateral offset.
    pub fn project(&self, p: &Point2<f64>) -> Projection {
        let mut best = (f64::INFINITY, 0.0);
        for piece in &self.pieces {
            let ds = piece.nearest(p);
            let (q, _) = piece.point(ds);
            let d2 = (p - q).norm_squared();
            if d2 < best.0 {
                best = (d2, piece.s0 + ds);
            }
        }
        let s = self.normalize_s(best.1);
        let (point, heading) = self.pose_at(s);
        let left = Vector2::new(-heading.sin(), heading.cos());
        Projection {
            s,
            offset: (p - point).dot(&left),
            heading,
            point,
        }
    }

    /// Points every `step` metres along the line, offset to the left by
    /// `offset` (the last point is the end, or the start again when closed).
    pub fn sample(&self, step: f64, offset: f64) -> Vec<Point2<f64>> {
        let n = (self.length / step).ceil().max(1.0) as usize;
        (0..=n)
            .map(|i| self.point_at_unwrapped(self.length * i as f64 / n as f64, offset))
            .collect()
    }

    fn point_at_unwrapped(&self, s: f64, offset: f64) -> Point2<f64> {
        let (point, heading) = self.pose_at_unwrapped(s);
        point + Vector2::new(-heading.sin(), heading.cos()) * offset
    }

    /// Every arc of the line: (arc length where it starts, length, signed curvature).
    pub fn arcs(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        self.pieces
            .iter()
            .filter(|p| p.curvature != 0.0)
            .map(|p| (p.s0, p.length, p.curvature))
    }
}

/// `angle` wrapped into (-π, π].
pub fn wrap_angle(angle: f64) -> f64 {
    let wrapped = (angle + PI).rem_euclid(TAU) - PI;
    if wrapped <= -PI {
        wrapped + TAU
    } else {
        wrapped
    }
}

/// The corners of the box around every reference line.
pub fn bounds(lines: &[Centerline]) -> (Point2<f64>, Point2<f64>) {
    let mut min = Point2::new(f64::INFINITY, f64::INFINITY);
    let mut max = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for line in lines {
        for p in line.sample(5.0, 0.0) {
            min = min.inf(&p);
            max = max.sup(&p);
        }
    }
    (min, max)
}
