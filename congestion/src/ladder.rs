//! The rungs a video steps down to when the link cannot carry its best.

use std::time::Duration;

/// One rung: a resolution (the camera's divided by `divisor`), a frame rate
/// and the lowest target bitrate it is used at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rung {
    /// The camera's width and height are divided by this (1, 2, 4, …).
    pub divisor: u32,
    /// Frames per second.
    pub fps: f64,
    /// The lowest target, bit/s, this rung is chosen at.
    pub floor_bps: u32,
}

/// Rungs from the lowest to the best, and how long the target must hold
/// above the next rung's floor before the video steps up.
#[derive(Debug, Clone, PartialEq)]
pub struct Ladder {
    rungs: Vec<Rung>,
    /// How long the target must stay above the next rung before stepping up.
    pub up_after: Duration,
    /// How far above the next rung's floor the target must be to step up.
    pub up_margin: f64,
}

impl Default for Ladder {
    /// For an 800 × 600, 20 Hz camera: 200 × 150 at 10 fps below 120 kbit/s,
    /// 400 × 300 at 10 fps from 120 and at 20 fps from 250 kbit/s, 800 × 600
    /// at 20 fps from 900 kbit/s. The frame rate goes last: under delay, a
    /// late picture costs more than a coarse one.
    fn default() -> Self {
        let rung = |divisor, fps, floor_bps| Rung {
            divisor,
            fps,
            floor_bps,
        };
        Self {
            rungs: vec![
                rung(4, 10.0, 0),
                rung(2, 10.0, 120_000),
                rung(2, 20.0, 250_000),
                rung(1, 20.0, 900_000),
            ],
            up_after: Duration::from_secs(2),
            up_margin: 1.1,
        }
    }
}

impl Ladder {
    /// The rungs, lowest first; `None` if empty, the first floor is not 0 or
    /// the floors do not increase.
    pub fn new(rungs: Vec<Rung>, up_after: Duration, up_margin: f64) -> Option<Self> {
        let valid = rungs.first().is_some_and(|r| r.floor_bps == 0)
            && rungs.windows(2).all(|w| w[0].floor_bps < w[1].floor_bps)
            && rungs
                .iter()
                .all(|r| r.divisor >= 1 && r.fps.is_finite() && r.fps > 0.0)
            && up_margin.is_finite()
            && up_margin >= 1.0;
        valid.then_some(Self {
            rungs,
            up_after,
            up_margin,
        })
    }

    /// The rungs, lowest first.
    pub fn rungs(&self) -> &[Rung] {
        &self.rungs
    }

    /// The highest rung whose floor `target_bps` reaches.
    pub fn highest_for(&self, target_bps: f64) -> usize {
        self.rungs
            .iter()
            .rposition(|r| f64::from(r.floor_bps) <= target_bps)
            .unwrap_or(0)
    }

    /// The best rung.
    pub fn top(&self) -> usize {
        self.rungs.len() - 1
    }
}

/// Which rung is in use: down at once, up only after the target has held.
#[derive(Debug, Clone)]
pub(crate) struct Climb {
    pub(crate) rung: usize,
    above_since: Option<Duration>,
}

impl Climb {
    pub(crate) fn new(rung: usize) -> Self {
        Self {
            rung,
            above_since: None,
        }
    }

    /// The rung for `target_bps` at `now`.
    pub(crate) fn update(&mut self, ladder: &Ladder, now: Duration, target_bps: f64) -> usize {
        let fits = ladder.highest_for(target_bps);
        if fits < self.rung {
            self.rung = fits;
            self.above_since = None;
        } else if self.rung < ladder.top() {
            let next = f64::from(ladder.rungs[self.rung + 1].floor_bps);
            if target_bps >= next * ladder.up_margin {
                let since = *self.above_since.get_or_insert(now);
                if now.saturating_sub(since) >= ladder.up_after {
                    self.rung += 1;
                    self.above_since = None;
                }
            } else {
                self.above_since = None;
            }
        }
        self.rung
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_down_at_once_and_up_after_holding() {
        let ladder = Ladder::default();
        let s = Duration::from_secs;
        let mut climb = Climb::new(ladder.top());
        assert_eq!(climb.update(&ladder, s(0), 2e6), 3);
        assert_eq!(climb.update(&ladder, s(1), 200e3), 1, "down at once");
        // Above rung 2's floor (× 1.1) for under two seconds: stays.
        assert_eq!(climb.update(&ladder, s(2), 400e3), 1);
        assert_eq!(climb.update(&ladder, s(3), 400e3), 1);
        // A dip restarts the wait.
        assert_eq!(climb.update(&ladder, s(3), 260e3), 1);
        assert_eq!(climb.update(&ladder, s(4), 400e3), 1);
        assert_eq!(climb.update(&ladder, s(6), 400e3), 2, "one rung at a time");
        assert_eq!(climb.update(&ladder, s(20), 5e6), 2);
        // Each rung up waits its own two seconds.
        assert_eq!(climb.update(&ladder, s(22), 5e6), 3);
        assert_eq!(climb.update(&ladder, s(30), 5e6), 3);
    }

    #[test]
    fn bad_ladders_are_refused() {
        let r = |floor_bps| Rung {
            divisor: 1,
            fps: 20.0,
            floor_bps,
        };
        let d = Duration::from_secs(1);
        assert!(Ladder::new(vec![], d, 1.1).is_none());
        assert!(Ladder::new(vec![r(10)], d, 1.1).is_none());
        assert!(Ladder::new(vec![r(0), r(5), r(5)], d, 1.1).is_none());
        assert!(Ladder::new(vec![r(0), r(5)], d, 0.9).is_none());
        assert!(Ladder::new(vec![r(0), r(5)], d, 1.1).is_some());
    }
}
