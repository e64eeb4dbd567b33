//! Scheduled outages (sans-IO): windows in which the link delivers nothing.

use std::time::Duration;

/// One outage window, relative to when the profile was installed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outage {
    /// Start.
    pub at: Duration,
    /// Length.
    pub duration: Duration,
}

/// A repeating outage: every `period`, starting at `offset`, for `duration`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodicOutage {
    /// Repeat period (> duration).
    pub period: Duration,
    /// Length of each outage.
    pub duration: Duration,
    /// Start of the first one.
    pub offset: Duration,
}

/// All outage windows of one direction.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OutageSchedule {
    /// One-shot windows.
    pub once: Vec<Outage>,
    /// Optional repeating window.
    pub periodic: Option<PeriodicOutage>,
}

impl OutageSchedule {
    /// If `t` lies in an outage, the end of that outage (merging windows that touch).
    pub fn end_of_outage_at(&self, t: Duration) -> Option<Duration> {
        let mut t_end = None;
        let mut probe = t;
        // Follow chains of overlapping windows (bounded: each step moves forward).
        for _ in 0..64 {
            match self.window_end(probe) {
                Some(end) if end > probe => {
                    t_end = Some(end);
                    probe = end;
                }
                _ => break,
            }
        }
        t_end
    }

    fn window_end(&self, t: Duration) -> Option<Duration> {
        let mut best: Option<Duration> = None;
        for o in &self.once {
            if t >= o.at && t < o.at + o.duration {
                best = Some(best.map_or(o.at + o.duration, |b| b.max(o.at + o.duration)));
            }
        }
        if let Some(p) = self.periodic
            && t >= p.offset
        {
            let since = (t - p.offset).as_nanos() % p.period.as_nanos();
            let since = Duration::from_nanos(since as u64);
            if since < p.duration {
                let end = t + (p.duration - since);
                best = Some(best.map_or(end, |b| b.max(end)));
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: f64) -> Duration {
        Duration::from_secs_f64(x)
    }

    #[test]
    fn one_shot_and_periodic_windows() {
        let sched = OutageSchedule {
            once: vec![Outage {
                at: s(10.0),
                duration: s(3.0),
            }],
            periodic: Some(PeriodicOutage {
                period: s(60.0),
                duration: s(2.0),
                offset: s(30.0),
            }),
        };
        assert_eq!(sched.end_of_outage_at(s(9.99)), None);
        assert_eq!(sched.end_of_outage_at(s(10.0)), Some(s(13.0)));
        assert_eq!(sched.end_of_outage_at(s(12.5)), Some(s(13.0)));
        assert_eq!(sched.end_of_outage_at(s(13.0)), None);
        assert_eq!(sched.end_of_outage_at(s(29.0)), None);
        assert_eq!(sched.end_of_outage_at(s(31.0)), Some(s(32.0)));
        assert_eq!(sched.end_of_outage_at(s(91.5)), Some(s(92.0)));
        assert_eq!(sched.end_of_outage_at(s(93.0)), None);
    }

    #[test]
    fn touching_windows_merge() {
        let sched = OutageSchedule {
            once: vec![
                Outage {
                    at: s(1.0),
                    duration: s(1.0),
                },
                Outage {
                    at: s(2.0),
                    duration: s(1.0),
                },
            ],
            periodic: None,
        };
        assert_eq!(sched.end_of_outage_at(s(1.5)), Some(s(3.0)));
    }
}
