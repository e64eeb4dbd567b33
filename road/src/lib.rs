//! Roads as files, and the geometry built from them.
//!
//! # The road file (TOML)
//!
//! A file describes a network of one or more roads. Each road is a reference
//! line — the line between the two directions of travel — made of straight
//! and arc segments, plus a cross-section and the objects beside it. Vehicles
//! keep to the right: the forward lanes lie to the right of the reference
//! line when looking along it.
//!
//! ```toml
//! name = "example"
//!
//! [[roads]]
//! id = "main"
//! closed = true                  # the last segment must end where the first starts
//! start = { x = 0.0, y = 0.0, heading_deg = 0.0 }   # world frame: x east, y north
//! cross_section = { lanes_forward = 2, lanes_backward = 2, lane_width = 3.5,
//!                   curb_height = 0.15, sidewalk_width = 2.5 }
//! segments = [
//!   { straight = 100.0 },                       # length, m
//!   { arc = { radius = 30.0, angle_deg = 90.0 } },  # positive angle: left turn
//! ]
//! objects = [
//!   # `s`: arc length along the reference line; `offset`: left of it (m, negative: right)
//!   { kind = "building", s = 50.0, offset = 20.0, length = 15.0, width = 10.0, height = 12.0 },
//!   { kind = "tree", s = 80.0, offset = -11.0 },
//! ]
//! ```
//!
//! Object kinds: `building`, `tree`, `pole`, `parked_car`, `barrier`; their
//! size fields (`length` along the road, `width` across it, `height`) default
//! to typical values. A network with forks has further roads whose `start`
//! lies on an earlier road ([`generate`] writes such networks). A
//! `cross_section` field may be left out: the defaults are those above.
//!
//! Every error names the field that is wrong (see [`RoadError`]).

pub mod generate;
mod geometry;
pub mod markings;

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use geometry::{Centerline, Projection, bounds, wrap_angle};

/// How far the end of a closed road may be from its start, m.
const CLOSURE_TOLERANCE_M: f64 = 0.05;
/// How far the end heading of a closed road may be from its start, rad.
const CLOSURE_TOLERANCE_RAD: f64 = 1e-3;

/// A network of roads, as read from a road file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadNetwork {
    /// A name for logs and recordings.
    pub name: String,
    /// The roads; the first is where vehicles start.
    pub roads: Vec<Road>,
}

/// One road: a reference line, a cross-section and the objects beside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Road {
    /// Unique within the network.
    pub id: String,
    /// The last segment ends where the first begins.
    #[serde(default)]
    pub closed: bool,
    /// Where the reference line begins.
    pub start: StartPose,
    /// Lanes, curbs and sidewalks.
    #[serde(default)]
    pub cross_section: CrossSection,
    /// The reference line, in order.
    pub segments: Vec<Segment>,
    /// Roadside objects.
    #[serde(default)]
    pub objects: Vec<RoadsideObject>,
}

/// A planar pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartPose {
    /// East, m.
    pub x: f64,
    /// North, m.
    pub y: f64,
    /// Counter-clockwise from east, degrees.
    pub heading_deg: f64,
}

/// The road across its width.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrossSection {
    /// Lanes to the right of the reference line (driving along it).
    pub lanes_forward: u32,
    /// Lanes to the left of the reference line (driving against it).
    pub lanes_backward: u32,
    /// Width of every lane, m.
    pub lane_width: f64,
    /// Height of the curbs at both edges, m (0: no curb).
    pub curb_height: f64,
    /// Width of the sidewalk behind each curb, m (0: none).
    pub sidewalk_width: f64,
}

impl Default for CrossSection {
    fn default() -> Self {
        Self {
            lanes_forward: 2,
            lanes_backward: 2,
            lane_width: 3.5,
            curb_height: 0.15,
            sidewalk_width: 2.5,
        }
    }
}

impl CrossSection {
    /// Lateral offset of the right edge of the carriageway (negative).
    pub fn right_edge(&self) -> f64 {
        -f64::from(self.lanes_forward) * self.lane_width
    }

    /// Lateral offset of the left edge of the carriageway (positive).
    pub fn left_edge(&self) -> f64 {
        f64::from(self.lanes_backward) * self.lane_width
    }

    /// Lateral offset of the centre of forward lane `lane` (0: next to the
    /// reference line), negative: right of the reference line.
    pub fn forward_lane_center(&self, lane: u32) -> f64 {
        -(f64::from(lane) + 0.5) * self.lane_width
    }
}

/// One piece of a reference line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Segment {
    /// A straight of this length, m.
    Straight(f64),
    /// A circular arc.
    Arc {
        /// Radius of the reference line, m.
        radius: f64,
        /// Turn angle, degrees; positive turns left.
        angle_deg: f64,
    },
}

impl Segment {
    /// Length along the reference line, m.
    pub fn length(&self) -> f64 {
        match *self {
            Self::Straight(length) => length,
            Self::Arc { radius, angle_deg } => radius * angle_deg.to_radians().abs(),
        }
    }

    /// Signed curvature, 1/m (positive: left).
    pub fn curvature(&self) -> f64 {
        match *self {
            Self::Straight(_) => 0.0,
            Self::Arc { radius, angle_deg } => angle_deg.signum() / radius,
        }
    }
}

/// What stands beside a road.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    /// A block of a building.
    Building,
    /// A tree (trunk and crown).
    Tree,
    /// A lamp or sign pole.
    Pole,
    /// A car parked at the curb.
    ParkedCar,
    /// A road barrier.
    Barrier,
}

impl ObjectKind {
    /// Typical (length, width, height), m.
    pub fn default_size(self) -> (f64, f64, f64) {
        match self {
            Self::Building => (20.0, 12.0, 10.0),
            Self::Tree => (1.5, 1.5, 6.0),
            Self::Pole => (0.25, 0.25, 6.0),
            Self::ParkedCar => (4.5, 1.8, 1.5),
            Self::Barrier => (2.0, 0.5, 1.0),
        }
    }
}

/// An object beside the road, placed along its reference line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadsideObject {
    /// What it is.
    pub kind: ObjectKind,
    /// Arc length along the reference line, m.
    pub s: f64,
    /// Lateral offset, m, positive to the left of the reference line.
    pub offset: f64,
    /// Extent along the road, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    /// Extent across the road, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
    /// Height, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<f64>,
}

impl RoadsideObject {
    /// (length, width, height) with the kind's defaults filled in.
    pub fn size(&self) -> (f64, f64, f64) {
        let (l, w, h) = self.kind.default_size();
        (
            self.length.unwrap_or(l),
            self.width.unwrap_or(w),
            self.height.unwrap_or(h),
        )
    }
}

/// Why a road file was refused.
#[derive(Debug, thiserror::Error)]
pub enum RoadError {
    /// The file could not be read.
    #[error("cannot read road file {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid TOML of the road format (the message names the
    /// key and line).
    #[error("road file {path}: {source}")]
    Parse {
        /// The file.
        path: String,
        /// What the parser says.
        source: Box<toml::de::Error>,
    },
    /// A value breaks a rule of the format.
    #[error("{field}: {reason}")]
    Invalid {
        /// Path of the field, e.g. `roads[0].segments[3].arc.radius`.
        field: String,
        /// What is wrong and what is allowed.
        reason: String,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> RoadError {
    RoadError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

fn positive(field: String, value: f64, max: f64) -> Result<(), RoadError> {
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("is {value}; allowed: more than 0, at most {max}"),
        ))
    }
}

/// The text of the paper's test road file (`road/roads/ptgc-test-road.toml`).
pub const PAPER_TEST_ROAD: &str = include_str!("../roads/ptgc-test-road.toml");

/// The text of the road with a parked car and a barrier in its driving
/// lanes (`road/roads/obstacles-in-lane.toml`).
pub const OBSTACLES_IN_LANE: &str = include_str!("../roads/obstacles-in-lane.toml");

impl RoadNetwork {
    /// Reads and checks a road file.
    pub fn load(path: &Path) -> Result<Self, RoadError> {
        Self::load_or_test_road_with_text(Some(path)).map(|(network, _)| network)
    }

    /// Parses and checks the text of a road file.
    pub fn parse(text: &str) -> Result<Self, RoadError> {
        let network: Self = toml::from_str(text).map_err(|source| RoadError::Parse {
            path: "<text>".to_owned(),
            source: Box::new(source),
        })?;
        network.validate()?;
        Ok(network)
    }

    /// The network as the text of a road file.
    pub fn to_toml(&self) -> String {
        // Serialising plain structs of numbers and strings cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// A network of one open road from the origin heading east, with the
    /// default cross-section.
    pub fn single_road(segments: Vec<Segment>, objects: Vec<RoadsideObject>) -> Self {
        Self {
            name: "single-road".to_owned(),
            roads: vec![Road {
                id: "road".to_owned(),
                closed: false,
                start: StartPose {
                    x: 0.0,
                    y: 0.0,
                    heading_deg: 0.0,
                },
                cross_section: CrossSection::default(),
                segments,
                objects,
            }],
        }
    }

    /// The shipped test road of the paper (§V-B): a 622 m closed loop, two-way
    /// four lanes, six turns of radius 17–45 m.
    #[allow(
        clippy::expect_used,
        reason = "the file is part of the crate and checked by the tests, so it cannot fail for users"
    )]
    pub fn paper_test_road() -> Self {
        Self::parse(PAPER_TEST_ROAD).expect("the shipped test road is valid")
    }

    /// The shipped loop with a car parked in its inner forward lane and a
    /// barrier across its outer one, 180 m from the start.
    #[allow(
        clippy::expect_used,
        reason = "the file is part of the crate and checked by the tests, so it cannot fail for users"
    )]
    pub fn obstacles_in_lane() -> Self {
        Self::parse(OBSTACLES_IN_LANE).expect("the shipped obstacle road is valid")
    }

    /// The road file at `path` if one is given, else the paper's test road:
    /// what every program runs on by default.
    pub fn load_or_test_road(path: Option<&Path>) -> Result<Self, RoadError> {
        path.map_or_else(|| Ok(Self::paper_test_road()), Self::load)
    }

    /// As [`Self::load_or_test_road`], with the file's text beside the
    /// network (what a recording carries, so it can be driven again).
    pub fn load_or_test_road_with_text(path: Option<&Path>) -> Result<(Self, String), RoadError> {
        let Some(path) = path else {
            return Ok((Self::paper_test_road(), PAPER_TEST_ROAD.to_owned()));
        };
        let text = std::fs::read_to_string(path).map_err(|source| RoadError::Read {
            path: path.display().to_string(),
            source,
        })?;
        let network = Self::parse(&text).map_err(|error| match error {
            RoadError::Parse { source, .. } => RoadError::Parse {
                path: path.display().to_string(),
                source,
            },
            other => other,
        })?;
        Ok((network, text))
    }

    /// Checks the rules a file cannot express in its types.
    pub fn validate(&self) -> Result<(), RoadError> {
        if self.roads.is_empty() {
            return Err(invalid(
                "roads",
                "is empty; a network needs at least one road",
            ));
        }
        for (i, road) in self.roads.iter().enumerate() {
            let path = format!("roads[{i}]");
            if self.roads[..i].iter().any(|other| other.id == road.id) {
                return Err(invalid(
                    format!("{path}.id"),
                    format!("{:?} is used twice", road.id),
                ));
            }
            road.validate(&path)?;
        }
        Ok(())
    }
}

impl Road {
    /// Checks the start, the cross-section, the segments, the closure of a
    /// closed road and the objects, naming the field under `path`.
    fn validate(&self, path: &str) -> Result<(), RoadError> {
        self.validate_start(path)?;
        self.validate_cross_section(path)?;
        self.validate_segments(path)?;
        let centerline = Centerline::new(self);
        if self.closed {
            let gap = centerline.closure_gap();
            if gap.0 > CLOSURE_TOLERANCE_M || gap.1 > CLOSURE_TOLERANCE_RAD {
                return Err(invalid(
                    format!("{path}.segments"),
                    format!(
                        "the road is closed but ends {:.3} m and {:.4} rad from its start; \
                         allowed: {CLOSURE_TOLERANCE_M} m, {CLOSURE_TOLERANCE_RAD} rad",
                        gap.0, gap.1
                    ),
                ));
            }
        }
        self.validate_objects(path, centerline.length())
    }

    fn validate_start(&self, path: &str) -> Result<(), RoadError> {
        let start = &self.start;
        for (name, value) in [
            ("x", start.x),
            ("y", start.y),
            ("heading_deg", start.heading_deg),
        ] {
            if !value.is_finite() || value.abs() > 1e6 {
                return Err(invalid(
                    format!("{path}.start.{name}"),
                    format!("is {value}; allowed: a finite number within ±1e6"),
                ));
            }
        }
        Ok(())
    }

    fn validate_cross_section(&self, path: &str) -> Result<(), RoadError> {
        let cs = &self.cross_section;
        let cs_path = format!("{path}.cross_section");
        if cs.lanes_forward == 0 || cs.lanes_forward > 8 || cs.lanes_backward > 8 {
            return Err(invalid(
                cs_path,
                format!(
                    "has {} forward and {} backward lanes; allowed: 1..=8 forward, 0..=8 backward",
                    cs.lanes_forward, cs.lanes_backward
                ),
            ));
        }
        positive(format!("{cs_path}.lane_width"), cs.lane_width, 10.0)?;
        for (name, value, max) in [
            ("curb_height", cs.curb_height, 1.0),
            ("sidewalk_width", cs.sidewalk_width, 20.0),
        ] {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return Err(invalid(
                    format!("{cs_path}.{name}"),
                    format!("is {value}; allowed: 0 ..= {max}"),
                ));
            }
        }
        Ok(())
    }

    fn validate_segments(&self, path: &str) -> Result<(), RoadError> {
        if self.segments.is_empty() {
            return Err(invalid(
                format!("{path}.segments"),
                "is empty; a road needs a segment",
            ));
        }
        let cs = &self.cross_section;
        let half_width = cs.right_edge().abs().max(cs.left_edge());
        for (j, segment) in self.segments.iter().enumerate() {
            let seg_path = format!("{path}.segments[{j}]");
            match *segment {
                Segment::Straight(length) => {
                    positive(format!("{seg_path}.straight"), length, 1e5)?;
                }
                Segment::Arc { radius, angle_deg } => {
                    positive(format!("{seg_path}.arc.radius"), radius, 1e5)?;
                    if radius <= half_width {
                        return Err(invalid(
                            format!("{seg_path}.arc.radius"),
                            format!(
                                "is {radius} m; allowed: more than the carriageway's half width \
                                 {half_width} m"
                            ),
                        ));
                    }
                    if !angle_deg.is_finite() || angle_deg == 0.0 || angle_deg.abs() > 360.0 {
                        return Err(invalid(
                            format!("{seg_path}.arc.angle_deg"),
                            format!("is {angle_deg}; allowed: non-zero, within ±360"),
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// Each object on the road's `length` and within reach of it, of a
    /// positive size.
    fn validate_objects(&self, path: &str, length: f64) -> Result<(), RoadError> {
        for (k, object) in self.objects.iter().enumerate() {
            let obj_path = format!("{path}.objects[{k}]");
            if !(object.s.is_finite() && (0.0..=length).contains(&object.s)) {
                return Err(invalid(
                    format!("{obj_path}.s"),
                    format!(
                        "is {}; allowed: 0 ..= {length:.3} (the road's length)",
                        object.s
                    ),
                ));
            }
            if !object.offset.is_finite() || object.offset.abs() > 1e3 {
                return Err(invalid(
                    format!("{obj_path}.offset"),
                    format!("is {}; allowed: within ±1000", object.offset),
                ));
            }
            let (l, w, h) = object.size();
            for (name, value) in [("length", l), ("width", w), ("height", h)] {
                positive(format!("{obj_path}.{name}"), value, 200.0)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
