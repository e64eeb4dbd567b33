//! The paper's metrics of one lap (§V-C) and its validity rules (§V-D).
//!
//! - **TCT**: the time to complete one loop, s.
//! - **D2C**: the area between the driven path (the rear axle's) and the
//!   lane's centre line, m²: ∫ |offset − lane| along the lane.
//! - **SE**: the mean absolute road-wheel steering angle, degrees.
//!
//! A run is valid unless the car was off the road for 5 s at a stretch,
//! rolled over, or averaged less than 18 km/h.

use nalgebra::Point2;
use road::Centerline;

/// Off the road this long at a stretch invalidates a run, s.
pub const OFF_ROAD_LIMIT_S: f64 = 5.0;
/// A run slower than this on average is invalid, m/s (18 km/h).
pub const MIN_MEAN_SPEED: f64 = 5.0;
/// Tilted further than this from upright, the car has rolled over, rad (60°).
pub const ROLLOVER_TILT: f64 = std::f64::consts::FRAC_PI_3;
/// An open road's lap ends this far before its end, m.
const OPEN_ROAD_END_MARGIN: f64 = 10.0;

/// The car at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time, s.
    pub time: f64,
    /// Position of the rear axle, m, world frame.
    pub position: Point2<f64>,
    /// Road-wheel steering angle, rad.
    pub steer: f64,
    /// Whether the car is on the carriageway.
    pub on_road: bool,
    /// Angle between the car's up axis and the vertical, rad.
    pub tilt: f64,
}

/// Why a run does not count (§V-D).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Invalid {
    /// Off the road for 5 s at a stretch.
    OffRoad,
    /// Rolled over.
    Rollover,
    /// Slower than 18 km/h on average.
    TooSlow,
    /// The lap was not completed.
    Unfinished,
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::OffRoad => "off the road for 5 s",
            Self::Rollover => "rolled over",
            Self::TooSlow => "slower than 18 km/h on average",
            Self::Unfinished => "lap not completed",
        })
    }
}

/// The metrics of one lap.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LapMetrics {
    /// The lap was completed.
    pub completed: bool,
    /// TCT, s (the time so far if not completed).
    pub tct: f64,
    /// D2C, m².
    pub d2c: f64,
    /// SE, degrees.
    pub se: f64,
    /// Distance along the lane, m.
    pub distance: f64,
    /// How much of the lap was driven, 0 ..= 1 (1 when completed).
    pub lap_fraction: f64,
    /// Distance over time, m/s.
    pub mean_speed: f64,
    /// Time off the carriageway, s.
    pub time_off_road: f64,
    /// The longest stretch off it, s.
    pub longest_off_road: f64,
    /// Collisions with objects.
    pub collisions: u32,
    /// The car rolled over.
    pub rolled_over: bool,
}

impl LapMetrics {
    /// The rules of §V-D this lap breaks (none: valid).
    pub fn invalid(&self) -> Vec<Invalid> {
        let mut broken = Vec::new();
        if !self.completed {
            broken.push(Invalid::Unfinished);
        }
        if self.longest_off_road >= OFF_ROAD_LIMIT_S {
            broken.push(Invalid::OffRoad);
        }
        if self.rolled_over {
            broken.push(Invalid::Rollover);
        }
        if self.mean_speed < MIN_MEAN_SPEED {
            broken.push(Invalid::TooSlow);
        }
        broken
    }

    /// Whether the lap counts.
    pub fn is_valid(&self) -> bool {
        self.invalid().is_empty()
    }
}

#[derive(Debug, Clone, Copy)]
struct Last {
    sample: Sample,
    s: f64,
    error: f64,
}

/// Measures one lap of the lane `lane_offset` left of a road's reference
/// line, from samples of the car.
#[derive(Debug, Clone)]
pub struct LapRecorder {
    line: Centerline,
    lane_offset: f64,
    lap_length: f64,
    last: Option<Last>,
    progress: f64,
    distance: f64,
    complete: bool,
    d2c: f64,
    steer_time: f64,
    time: f64,
    off_road: f64,
    off_road_run: f64,
    longest_off_road: f64,
    collisions: u32,
    rolled_over: bool,
}

impl LapRecorder {
    /// A recorder for the lane `lane_offset` left of `line`. A lap of a
    /// closed road is its length; of an open one, from the first sample to
    /// 10 m before the end.
    pub fn new(line: Centerline, lane_offset: f64) -> Self {
        Self {
            lap_length: line.length(),
            line,
            lane_offset,
            last: None,
            progress: 0.0,
            distance: 0.0,
            complete: false,
            d2c: 0.0,
            steer_time: 0.0,
            time: 0.0,
            off_road: 0.0,
            off_road_run: 0.0,
            longest_off_road: 0.0,
            collisions: 0,
            rolled_over: false,
        }
    }

    /// The lap's length along the road's reference line, m.
    pub fn lap_length(&self) -> f64 {
        self.lap_length
    }

    /// How far along the lap the car is, m of the reference line.
    pub fn progress(&self) -> f64 {
        self.progress
    }

    /// Whether the lap is complete (later samples are not counted).
    pub fn is_complete(&self) -> bool {
        self.complete
    }

    /// Counts a collision with an object.
    pub fn collision(&mut self) {
        if !self.is_complete() {
            self.collisions += 1;
        }
    }

    /// Takes the car's next sample (times must not decrease).
    pub fn add(&mut self, sample: &Sample) {
        if self.is_complete() {
            return;
        }
        let projection = self.line.project(&sample.position);
        let s = projection.s;
        let error = (projection.offset - self.lane_offset).abs();
        self.rolled_over |= sample.tilt > ROLLOVER_TILT;
        let Some(last) = self.last else {
            if !self.line.is_closed() {
                self.lap_length = (self.line.length() - s - OPEN_ROAD_END_MARGIN).max(0.0);
            }
            self.last = Some(Last {
                sample: *sample,
                s,
                error,
            });
            return;
        };
        let dt = (sample.time - last.sample.time).max(0.0);
        let mut ds = s - last.s;
        if self.line.is_closed() {
            let length = self.line.length();
            ds = (ds + length / 2.0).rem_euclid(length) - length / 2.0;
        }
        // Along the lane, which is longer outside a turn than the reference.
        let curvature = self.line.curvature_at(s);
        let along_lane = ds * (1.0 - curvature * self.lane_offset);
        self.progress += ds;
        self.distance += along_lane;
        self.d2c += 0.5 * (error + last.error) * along_lane.abs();
        self.time += dt;
        self.steer_time += 0.5 * (sample.steer.abs() + last.sample.steer.abs()) * dt;
        if sample.on_road {
            self.off_road_run = 0.0;
        } else {
            self.off_road += dt;
            self.off_road_run += dt;
            self.longest_off_road = self.longest_off_road.max(self.off_road_run);
        }
        self.last = Some(Last {
            sample: *sample,
            s,
            error,
        });
        if self.progress >= self.lap_length {
            self.complete = true;
        }
    }

    /// The lap's metrics so far.
    pub fn metrics(&self) -> LapMetrics {
        let elapsed = self.time;
        LapMetrics {
            completed: self.is_complete(),
            tct: elapsed,
            d2c: self.d2c,
            se: if elapsed > 0.0 {
                (self.steer_time / elapsed).to_degrees()
            } else {
                0.0
            },
            distance: self.distance,
            lap_fraction: if self.lap_length > 0.0 {
                (self.progress / self.lap_length).clamp(0.0, 1.0)
            } else {
                1.0
            },
            mean_speed: if elapsed > 0.0 {
                self.distance / elapsed
            } else {
                0.0
            },
            time_off_road: self.off_road,
            longest_off_road: self.longest_off_road,
            collisions: self.collisions,
            rolled_over: self.rolled_over,
        }
    }
}

/// The `q` quantile (0 ..= 1, nearest rank) of `values`, ignoring NaN;
/// None where there is none.
pub fn percentile(values: &[f64], q: f64) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    sorted.sort_by(f64::total_cmp);
    let last = sorted.len().checked_sub(1)?;
    sorted
        .get((last as f64 * q.clamp(0.0, 1.0)).round() as usize)
        .copied()
}

#[cfg(test)]
mod tests {
    use super::*;
    use road::{RoadNetwork, Segment};

    fn recorder(segments: Vec<Segment>) -> (LapRecorder, f64) {
        let network = RoadNetwork::single_road(segments, vec![]);
        let line = Centerline::new(&network.roads[0]);
        let lane = network.roads[0].cross_section.forward_lane_center(0);
        (LapRecorder::new(line, lane), lane)
    }

    fn sample(time: f64, x: f64, y: f64, steer: f64) -> Sample {
        Sample {
            time,
            position: Point2::new(x, y),
            steer,
            on_road: true,
            tilt: 0.0,
        }
    }

    #[test]
    fn a_straight_drive_half_a_metre_off_gives_its_area_time_and_steering() {
        let (mut lap, lane) = recorder(vec![Segment::Straight(210.0)]);
        // 10 m/s from x = 0, 0.5 m left of the lane, steering 0.1 rad.
        let mut t = 0.0;
        while !lap.is_complete() {
            lap.add(&sample(t, 10.0 * t, lane + 0.5, 0.1));
            t += 0.01;
        }
        let m = lap.metrics();
        assert!((lap.lap_length() - 200.0).abs() < 1e-9);
        assert!((m.tct - 20.0).abs() < 0.02, "{m:?}");
        assert!((m.d2c - 100.0).abs() < 0.2, "{m:?}");
        assert!((m.se - 0.1f64.to_degrees()).abs() < 1e-6, "{m:?}");
        assert!((m.mean_speed - 10.0).abs() < 0.05);
        assert!(m.is_valid(), "{:?}", m.invalid());
        // Nothing after the lap counts.
        lap.add(&sample(t + 10.0, 10.0 * t + 100.0, lane + 5.0, 1.0));
        assert_eq!(lap.metrics(), m);
    }

    #[test]
    fn a_lap_of_a_closed_road_ends_where_it_began() {
        let network = RoadNetwork::paper_test_road();
        let line = Centerline::new(&network.roads[0]);
        let lane = network.roads[0].cross_section.forward_lane_center(0);
        let mut lap = LapRecorder::new(line.clone(), lane);
        // Along the lane at 1 m steps of the reference line, across s = 0.
        let mut s = 600.0;
        let mut t = 0.0;
        let mut steps = 0;
        while !lap.is_complete() && steps < 2000 {
            lap.add(&sample(
                t,
                line.point_at(s, lane).x,
                line.point_at(s, lane).y,
                0.0,
            ));
            s += 1.0;
            t += 0.1;
            steps += 1;
        }
        let m = lap.metrics();
        assert!(m.completed);
        // The first sample and 622 steps of 1 m (one more for rounding).
        assert!((623..=624).contains(&steps), "{steps} samples");
        // The lane, right of the line, is longer in left turns and shorter
        // in right ones: the loop turns 360° left in all, so the lane is
        // longer by 2π·1.75 m.
        let expected = 622.0 + std::f64::consts::TAU * 1.75;
        assert!((m.distance - expected).abs() < 1.5, "{m:?}");
        assert!(m.d2c < 1e-6, "{m:?}");
    }

    #[test]
    fn the_validity_rules_of_the_paper() {
        let (mut lap, lane) = recorder(vec![Segment::Straight(100.0)]);
        for i in 0..=700 {
            let t = f64::from(i) * 0.01;
            lap.add(&Sample {
                on_road: !(1.0..6.5).contains(&t),
                tilt: if t > 6.0 { 1.2 } else { 0.0 },
                ..sample(t, t, lane, 0.0)
            });
        }
        let m = lap.metrics();
        assert!(m.longest_off_road >= 5.0, "{m:?}");
        assert_eq!(
            m.invalid(),
            vec![
                Invalid::Unfinished,
                Invalid::OffRoad,
                Invalid::Rollover,
                Invalid::TooSlow
            ]
        );
    }

    #[test]
    fn percentiles_are_nearest_rank_and_none_when_empty() {
        let values = [5.0, 1.0, f64::NAN, 3.0, 2.0, 4.0];
        assert_eq!(percentile(&values, 0.0), Some(1.0));
        assert_eq!(percentile(&values, 0.5), Some(3.0));
        assert_eq!(percentile(&values, 1.0), Some(5.0));
        assert_eq!(percentile(&[], 0.5), None);
        assert_eq!(percentile(&[f64::NAN], 0.5), None);
    }
}
