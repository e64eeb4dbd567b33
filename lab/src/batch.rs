//! Many lock-step laps at once: a list of jobs run on a few threads, each
//! lap on its own thread from start to end, the results in the jobs' order.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use netem_core::delay::DelaySpec;
use netem_core::delay::radio::RadioSpec;
use protocol::ControlMode;
use road::RoadNetwork;
use station_core::cohort::Participant;

use crate::{LabError, PredictorSpec, RunConfig, RunResult, run};

/// The loop delay of a lap.
#[derive(Debug, Clone)]
pub enum LapDelay {
    /// A constant round trip, split evenly between the two ways.
    Constant(Duration),
    /// The paper's radio, 180–550 ms round trip, varying (each way its own
    /// process).
    Radio,
    /// A measured one-way trace replayed on both ways, with its name.
    Trace {
        /// The name the results give it.
        name: String,
        /// The trace.
        spec: DelaySpec,
    },
}

impl LapDelay {
    /// A constant round trip of `ms`.
    pub fn ms(ms: u64) -> Self {
        Self::Constant(Duration::from_millis(ms))
    }

    /// The constant round trip, ms; None where it varies.
    pub fn constant_ms(&self) -> Option<u64> {
        match self {
            Self::Constant(d) => Some(d.as_millis() as u64),
            Self::Radio | Self::Trace { .. } => None,
        }
    }

    /// The level's name in results: the round trip in ms, `radio`, or the
    /// trace's name.
    pub fn label(&self) -> String {
        match self {
            Self::Constant(d) => d.as_millis().to_string(),
            Self::Radio => "radio".to_owned(),
            Self::Trace { name, .. } => name.clone(),
        }
    }

    /// The delay of each way.
    pub(crate) fn one_way(&self) -> DelaySpec {
        match self {
            Self::Constant(round_trip) => DelaySpec::Constant {
                delay: *round_trip / 2,
            },
            Self::Radio => DelaySpec::Radio(RadioSpec::paper_one_way()),
            Self::Trace { spec, .. } => spec.clone(),
        }
    }
}

/// One lap to run.
#[derive(Debug, Clone)]
pub struct Job {
    /// Who drives.
    pub participant: Participant,
    /// DC or PTGC.
    pub mode: ControlMode,
    /// The loop delay.
    pub delay: LapDelay,
    /// Which repetition of its task.
    pub repetition: u32,
    /// Seeds the operator's motor noise and the delay processes.
    pub seed: u64,
    /// What predicts for PTGC.
    pub predictor: PredictorSpec,
}

impl Job {
    /// The lap's configuration on `network`.
    pub fn config(&self, network: &RoadNetwork) -> RunConfig {
        let one_way = self.delay.one_way();
        RunConfig {
            network: network.clone(),
            seed: self.seed,
            uplink: one_way.clone(),
            downlink: one_way,
            predictor: self.predictor.clone(),
            ..RunConfig::paper(self.mode, Duration::ZERO, self.participant.clone())
        }
    }
}

/// Runs `jobs` on `network` with `threads` threads, calling `done` after
/// each lap; the results are in the jobs' order.
pub fn run_batch(
    network: &RoadNetwork,
    jobs: &[Job],
    threads: usize,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<RunResult>, LabError> {
    par_map(jobs, threads, &|job| run(&job.config(network)), done)?
        .into_iter()
        .collect()
}

/// `f` of every item on `threads` threads, calling `done` after each; the
/// results are in the items' order. An error only where a thread panicked.
pub fn par_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    f: &(dyn Fn(&T) -> R + Sync),
    done: &(dyn Fn() + Sync),
) -> Result<Vec<R>, LabError> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, items.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(item) = items.get(i) else {
                        break;
                    };
                    let outcome = f(item);
                    if let Ok(mut slots) = results.lock() {
                        slots[i] = Some(outcome);
                    }
                    done();
                }
            });
        }
    });
    let slots = results
        .into_inner()
        .map_err(|_| LabError::Config("a run panicked".to_owned()))?;
    slots
        .into_iter()
        .map(|slot| slot.ok_or_else(|| LabError::Config("a run panicked".to_owned())))
        .collect()
}

/// The cores there are (1 where that cannot be told).
pub fn available_threads() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
}

#[cfg(test)]
mod tests {
    use super::*;
    use station_core::cohort::Cohort;

    #[test]
    fn results_come_in_the_jobs_order_whatever_the_threads() {
        let participant = Cohort::default_cohort().participants[0].clone();
        let network = RoadNetwork::single_road(
            vec![
                road::Segment::Straight(60.0),
                road::Segment::Arc {
                    radius: 30.0,
                    angle_deg: 30.0,
                },
            ],
            vec![],
        );
        let jobs: Vec<Job> = [0, 400]
            .iter()
            .map(|&ms| Job {
                participant: participant.clone(),
                mode: ControlMode::Dc,
                delay: LapDelay::ms(ms),
                repetition: 0,
                seed: 3,
                predictor: PredictorSpec::Ctra,
            })
            .collect();
        let laps = AtomicUsize::new(0);
        let counted = || {
            laps.fetch_add(1, Ordering::Relaxed);
        };
        let one = run_batch(&network, &jobs, 1, &counted).unwrap();
        let two = run_batch(&network, &jobs, 2, &counted).unwrap();
        assert_eq!(one, two);
        assert_eq!(laps.load(Ordering::Relaxed), 4);
        assert!(one[1].mean_delay() > one[0].mean_delay() + 0.3, "{one:?}");
    }
}
