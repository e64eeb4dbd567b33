//! The planning thread: the predictor runs beside the control loop, never
//! in it, so a learned model's inference (milliseconds) cannot make a
//! physics step late. The loop hands over each accepted command's
//! [`PlanRequest`] with the newest BEV and takes the plans back at its
//! next steps; only the newest request waits, so a planner that falls
//! behind skips requests instead of queueing them. The thread is
//! time-shared: it yields to the real-time control loop.

use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;

use protocol::Trajectory;
use vehicle_control::agent::PlanRequest;
use vehicle_control::bev::Bev;
use vehicle_control::predictor::{PredictError, Predictor};

/// A request and what the predictor made of it.
pub(super) type Planned = (PlanRequest, Result<Vec<Trajectory>, PredictError>);

/// The request that waits for the planner, if any.
#[derive(Default)]
struct Slot {
    job: Option<(PlanRequest, Option<Arc<Bev>>)>,
    closed: bool,
}

#[derive(Default)]
struct Waiting {
    slot: Mutex<Slot>,
    wake: Condvar,
}

impl Waiting {
    fn lock(&self) -> std::sync::MutexGuard<'_, Slot> {
        process::lock(&self.slot)
    }
}

/// The planning thread and its two ends.
pub(super) struct Planner {
    waiting: Arc<Waiting>,
    plans: Receiver<Planned>,
    thread: Option<JoinHandle<()>>,
    /// Requests replaced by a newer one before the planner took them.
    skipped: u64,
    /// Whether the thread has been found stopped (said once).
    stopped: bool,
}

impl Planner {
    /// Starts the thread with `predictor`.
    pub(super) fn start(predictor: Box<dyn Predictor + Send>) -> std::io::Result<Self> {
        let waiting = Arc::<Waiting>::default();
        let (send, plans) = mpsc::channel();
        let thread = std::thread::Builder::new().name("planner".into()).spawn({
            let waiting = waiting.clone();
            move || plan_until_closed(predictor, &waiting, &send)
        })?;
        Ok(Self {
            waiting,
            plans,
            thread: Some(thread),
            skipped: 0,
            stopped: false,
        })
    }

    /// Hands `request` over, with the BEV the predictor may read; a request
    /// still waiting is replaced (and counted as skipped).
    pub(super) fn ask(&mut self, request: PlanRequest, bev: Option<Arc<Bev>>) {
        let replaced = self.waiting.lock().job.replace((request, bev)).is_some();
        self.skipped += u64::from(replaced);
        self.waiting.wake.notify_one();
    }

    /// The plans made since the last call, oldest first.
    pub(super) fn plans(&mut self) -> Vec<Planned> {
        let mut out = Vec::new();
        loop {
            match self.plans.try_recv() {
                Ok(planned) => out.push(planned),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    if !self.stopped {
                        self.stopped = true;
                        tracing::error!("the planning thread stopped: PTGC gets no new plans");
                    }
                    break;
                }
            }
        }
        out
    }

    /// Requests replaced by a newer one before the planner took them.
    pub(super) fn skipped(&self) -> u64 {
        self.skipped
    }
}

impl Drop for Planner {
    fn drop(&mut self) {
        self.waiting.lock().closed = true;
        self.waiting.wake.notify_one();
        if let Some(thread) = self.thread.take()
            && thread.join().is_err()
        {
            tracing::error!("the planning thread panicked");
        }
    }
}

/// The thread: takes the waiting request, predicts, sends the plan back,
/// until the planner is dropped.
fn plan_until_closed(
    mut predictor: Box<dyn Predictor + Send>,
    waiting: &Waiting,
    plans: &Sender<Planned>,
) {
    // Spawned by the control loop, it would inherit its real-time policy.
    realtime::Scheduling::Normal.apply();
    loop {
        let (request, bev) = {
            let mut slot = waiting.lock();
            loop {
                if slot.closed {
                    return;
                }
                if let Some(job) = slot.job.take() {
                    break job;
                }
                slot = waiting
                    .wake
                    .wait(slot)
                    .unwrap_or_else(PoisonError::into_inner);
            }
        };
        let predicted = request.predict(predictor.as_mut(), bev.as_deref());
        if plans.send((request, predicted)).is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc::SyncSender;
    use std::time::{Duration, Instant};

    use protocol::{Command, ControlAction, ControlRequest, Echo, Id, StationStamp, VehicleStamp};
    use vehicle_control::PlanarState;
    use vehicle_control::agent::{AgentConfig, AgentCore, Boot};
    use vehicle_control::history::PredictorInput;
    use vehicle_control::predictor::{Ctra, Horizon};
    use vehicle_control::vehicle::{CarState, VehicleParams};

    /// CTRA that first waits for a go from the test, and says which
    /// anchors it was asked about.
    struct Gated {
        go: Receiver<()>,
        asked: SyncSender<VehicleStamp>,
    }

    impl Predictor for Gated {
        fn predict(
            &mut self,
            input: &PredictorInput,
            bev: Option<&Bev>,
            horizon: &Horizon,
        ) -> Result<Vec<Trajectory>, PredictError> {
            self.asked
                .send(input.anchor.stamp)
                .map_err(|e| PredictError::Model(e.to_string()))?;
            self.go
                .recv()
                .map_err(|e| PredictError::Model(e.to_string()))?;
            Ctra::default().predict(input, bev, horizon)
        }
    }

    fn at(ms: u64) -> VehicleStamp {
        VehicleStamp::from_nanos(ms * 1_000_000)
    }

    /// A core with a station in control, 1 s of states, and the requests of
    /// commands that echo the states at `echoes` (ms).
    fn requests(echoes: &[u64]) -> Vec<PlanRequest> {
        let boot = Boot {
            id: 1,
            lease_seed: [1; 32],
        };
        let params = VehicleParams::default();
        let mut core = AgentCore::new(
            AgentConfig::for_vehicle(Id::new("car").unwrap(), &params),
            boot,
        )
        .unwrap();
        for k in 0..=20 {
            let car = CarState {
                world: PlanarState {
                    x: 0.25 * k as f64,
                    y: 0.0,
                    yaw: 0.0,
                    speed: 5.0,
                },
                yaw_rate: 0.0,
                accel: 0.0,
                steer: 0.0,
            };
            core.record_state(at(k * 50), &car).unwrap();
        }
        let claim = ControlRequest {
            station_id: Id::new("s").unwrap(),
            request_id: 1,
            action: ControlAction::Claim,
            lease: None,
        };
        let lease = core.on_request(&claim, at(1000)).lease;
        echoes
            .iter()
            .zip(1..)
            .map(|(&echo, seq)| {
                let command = Command {
                    station_id: Id::new("s").unwrap(),
                    seq,
                    station_stamp: StationStamp::from_nanos(seq),
                    steering: 0.0,
                    throttle: 0.2,
                    brake: 0.0,
                    echo: Some(Echo {
                        vehicle_stamp: at(echo),
                        held: Duration::ZERO,
                    }),
                    e_stop: false,
                    deadman: true,
                    lease,
                    reverse: false,
                };
                core.on_command(&command, at(1000)).unwrap().plan
            })
            .collect()
    }

    /// Waits up to 10 s for `n` plans.
    fn wait_for(planner: &mut Planner, n: usize) -> Vec<Planned> {
        let start = Instant::now();
        let mut out = Vec::new();
        while out.len() < n && start.elapsed() < Duration::from_secs(10) {
            out.extend(planner.plans());
            std::thread::sleep(Duration::from_millis(1));
        }
        out
    }

    #[test]
    fn a_busy_planner_skips_to_the_newest_request_and_never_blocks_the_asker() {
        let (go, gate) = mpsc::channel();
        let (told, asked) = mpsc::sync_channel(8);
        let mut planner = Planner::start(Box::new(Gated {
            go: gate,
            asked: told,
        }))
        .unwrap();
        let mut requests = requests(&[600, 650, 700, 750]).into_iter();
        planner.ask(requests.next().unwrap(), None);
        // The planner is busy with the first request; the asker is not held.
        assert_eq!(asked.recv_timeout(Duration::from_secs(10)), Ok(at(600)));
        for request in requests {
            planner.ask(request, None);
        }
        assert!(planner.plans().is_empty());
        go.send(()).unwrap();
        go.send(()).unwrap();
        let plans = wait_for(&mut planner, 2);
        let anchors: Vec<_> = plans.iter().map(|(r, _)| r.anchor()).collect();
        assert_eq!(anchors, [at(600), at(750)], "the middle two were skipped");
        assert!(plans.iter().all(|(_, p)| p.is_ok()), "{plans:?}");
        assert_eq!(planner.skipped(), 2);
        assert_eq!(asked.try_iter().collect::<Vec<_>>(), [at(750)]);
        // Dropped while it waits for work: the thread ends, the drop returns.
        drop(planner);
    }
}
