//! Lane paint: where the lines of a road are, shared by the camera (to draw
//! them) and the LiDAR (retro-reflective paint returns a high intensity).

use super::CrossSection;

/// Width of a painted line, m.
pub const LINE_WIDTH_M: f64 = 0.15;
/// Length of a dash of a lane divider, m.
pub const DASH_M: f64 = 3.0;
/// Length of a dash plus its gap, m.
pub const DASH_PERIOD_M: f64 = 9.0;

/// The colour of a painted line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Paint {
    /// Lane dividers and edge lines.
    White,
    /// The double line between the two directions.
    Yellow,
}

/// One painted line along a road.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// Lateral offset of its middle, m (positive: left of the reference line).
    pub offset: f64,
    /// Dashed (lane divider) or solid.
    pub dashed: bool,
    /// Its colour.
    pub paint: Paint,
}

/// Every line painted on a road of this cross-section.
pub fn lines(cs: &CrossSection) -> Vec<Line> {
    let w = cs.lane_width;
    let mut lines = Vec::new();
    let edge_inset = LINE_WIDTH_M;
    lines.push(solid(cs.right_edge() + edge_inset, Paint::White));
    for lane in 1..cs.lanes_forward {
        lines.push(dashed(-f64::from(lane) * w));
    }
    if cs.lanes_backward > 0 {
        lines.push(solid(-LINE_WIDTH_M, Paint::Yellow));
        lines.push(solid(LINE_WIDTH_M, Paint::Yellow));
        for lane in 1..cs.lanes_backward {
            lines.push(dashed(f64::from(lane) * w));
        }
        lines.push(solid(cs.left_edge() - edge_inset, Paint::White));
    }
    lines
}

fn solid(offset: f64, paint: Paint) -> Line {
    Line {
        offset,
        dashed: false,
        paint,
    }
}

fn dashed(offset: f64) -> Line {
    Line {
        offset,
        dashed: true,
        paint: Paint::White,
    }
}

impl Line {
    /// The lateral extent of the paint: (right side, left side) offsets.
    pub fn band(&self) -> (f64, f64) {
        (
            self.offset - LINE_WIDTH_M / 2.0,
            self.offset + LINE_WIDTH_M / 2.0,
        )
    }

    /// The stretches `(s0, s1)` of a road of `length` that this line paints:
    /// all of it when solid, one dash per period when dashed.
    pub fn spans(&self, length: f64) -> Vec<(f64, f64)> {
        if !self.dashed {
            return vec![(0.0, length)];
        }
        let mut spans = Vec::new();
        let mut s = 0.0;
        while s < length {
            spans.push((s, (s + DASH_M).min(length)));
            s += DASH_PERIOD_M;
        }
        spans
    }
}

/// Whether the road surface at (`s`, `offset`) is painted.
pub fn is_painted(lines: &[Line], s: f64, offset: f64) -> bool {
    lines.iter().any(|line| {
        (offset - line.offset).abs() <= LINE_WIDTH_M / 2.0
            && (!line.dashed || s.rem_euclid(DASH_PERIOD_M) < DASH_M)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_four_lane_road_has_edges_dividers_and_a_double_centre_line() {
        let lines = lines(&CrossSection::default());
        assert_eq!(lines.len(), 6);
        assert_eq!(lines.iter().filter(|l| l.paint == Paint::Yellow).count(), 2);
        assert_eq!(lines.iter().filter(|l| l.dashed).count(), 2);
        assert!(is_painted(&lines, 1.0, -3.5));
        assert!(!is_painted(&lines, 5.0, -3.5), "gap between dashes");
        assert!(!is_painted(&lines, 1.0, -1.75), "middle of a lane");
        assert!(is_painted(&lines, 5.0, 0.15));
    }
}
