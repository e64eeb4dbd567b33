//! # realtime — scheduling of the threads that carry time-critical work
//!
//! A deadline is only as punctual as the thread that meets it is woken. Under the
//! default time-sharing scheduler a woken thread may wait for the running task's
//! slice (milliseconds) when the cores are busy, as they are when relay, vehicle,
//! station and camera share a host. Under `SCHED_FIFO` it preempts any time-sharing
//! task at once. Used by netem's release threads (the way `tc netem` runs in the
//! kernel's softirq), the vehicle's control loop and the station's command path;
//! the camera's rendering and the video decoding stay time-shared, so they yield
//! to those. Every thread made real-time blocks (on a socket, a channel, a
//! condition variable or a bounded sleep) and never spins, and the kernel's
//! real-time throttling (`sched_rt_runtime_us`) leaves the rest of the host a share
//! regardless.
//!
//! A thread's policy is inherited by the threads it spawns: make a thread
//! real-time before it starts the runtime (Zenoh's, tokio's) that should be.

use serde::{Deserialize, Serialize};
use thread_priority::{
    NormalThreadSchedulePolicy, RealtimeThreadSchedulePolicy, ThreadPriority,
    ThreadPriorityOsValue, ThreadSchedulePolicy, set_thread_priority_and_policy, thread_native_id,
};

/// `SCHED_FIFO` priority: above every time-sharing task, below the kernel's own
/// real-time threads (watchdogs, migration at 99).
const FIFO_PRIORITY: u8 = 50;

/// What a program asks of the scheduler.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Priority {
    /// Real-time if the process may (root, `CAP_SYS_NICE` or `RLIMIT_RTPRIO`),
    /// otherwise time-sharing with a warning.
    #[default]
    Auto,
    /// Real-time or refuse to start.
    Realtime,
    /// Time-sharing, like any other process.
    Normal,
}

/// How the threads are actually scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scheduling {
    /// `SCHED_FIFO`.
    Realtime,
    /// The default time-sharing scheduler.
    Normal,
}

/// Put the calling thread under `SCHED_FIFO`.
fn realtime_here() -> Result<(), String> {
    let priority = ThreadPriority::Crossplatform(
        FIFO_PRIORITY
            .try_into()
            .map_err(|e| format!("priority {FIFO_PRIORITY}: {e}"))?,
    );
    set_thread_priority_and_policy(
        thread_native_id(),
        priority,
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(describe)
}

/// The scheduler's refusal in words ("Operation not permitted (os error 1)").
fn describe(e: thread_priority::Error) -> String {
    match e {
        thread_priority::Error::OS(code) => std::io::Error::from_raw_os_error(code).to_string(),
        e => format!("{e:?}"),
    }
}

/// What [`Priority::resolve`] decided.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resolved {
    /// How the threads will be scheduled.
    pub scheduling: Scheduling,
    /// Where `auto` fell back to time-sharing: why, for the program to warn with.
    pub fallback: Option<String>,
}

/// `--priority realtime` where real-time scheduling is not permitted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "--priority realtime: SCHED_FIFO is not permitted ({0}); run as root, grant \
     CAP_SYS_NICE or raise RLIMIT_RTPRIO (ulimit -r), or use --priority auto or normal"
)]
pub struct Refused(String);

impl Priority {
    /// Decide the scheduling by trying it on a probe thread (never on the caller's).
    pub fn resolve(self) -> Result<Resolved, Refused> {
        let resolved = |scheduling, fallback| Resolved {
            scheduling,
            fallback,
        };
        if self == Self::Normal {
            return Ok(resolved(Scheduling::Normal, None));
        }
        let probe = std::thread::Builder::new()
            .name("realtime-probe".into())
            .spawn(realtime_here)
            .map_err(|e| Refused(format!("cannot spawn a probe thread: {e}")))?
            .join()
            .unwrap_or_else(|_| Err("the probe thread panicked".into()));
        match (probe, self) {
            (Ok(()), _) => Ok(resolved(Scheduling::Realtime, None)),
            (Err(e), Self::Realtime) => Err(Refused(e)),
            (Err(e), _) => Ok(resolved(
                Scheduling::Normal,
                Some(format!(
                    "real-time scheduling (SCHED_FIFO) is not permitted ({e}); running \
                     time-shared, so deadlines may slip when the cores are busy. Run as root, \
                     grant CAP_SYS_NICE or raise RLIMIT_RTPRIO (ulimit -r) to be punctual"
                )),
            )),
        }
    }

    /// [`Priority::resolve`], with a warning logged where `auto` fell back.
    pub fn decide(self) -> Result<Scheduling, Refused> {
        let resolved = self.resolve()?;
        if let Some(warning) = &resolved.fallback {
            tracing::warn!("{warning}");
        }
        Ok(resolved.scheduling)
    }

    /// [`Priority::decide`], applied to the calling thread (the threads it
    /// spawns later inherit it).
    pub fn take(self) -> Result<Scheduling, Refused> {
        let scheduling = self.decide()?;
        scheduling.apply();
        Ok(scheduling)
    }
}

impl Scheduling {
    /// Apply to the calling thread; threads it spawns later inherit it.
    ///
    /// `Normal` returns a thread to time-sharing (nice 0) whatever its creator
    /// was: the camera's rendering and the video decoding call it, so they
    /// yield to the real-time threads even when spawned by one.
    pub fn apply(self) {
        let result = match self {
            Self::Realtime => realtime_here(),
            Self::Normal => set_thread_priority_and_policy(
                thread_native_id(),
                ThreadPriority::Os(ThreadPriorityOsValue::default()),
                ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other),
            )
            .map_err(describe),
        };
        if let Err(e) = result {
            // Only a refused real-time policy or a negative nice value; the
            // thread works either way.
            eprintln!("realtime: cannot make a thread {self:?}-scheduled: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_is_never_refused() {
        assert_eq!(
            Priority::Normal.resolve().map(|r| r.scheduling),
            Ok(Scheduling::Normal)
        );
    }

    fn policy_of_a_thread_spawned_after(scheduling: Scheduling) -> ThreadSchedulePolicy {
        std::thread::spawn(move || {
            scheduling.apply();
            std::thread::spawn(|| thread_priority::thread_schedule_policy().unwrap())
                .join()
                .unwrap()
        })
        .join()
        .unwrap()
    }

    #[test]
    fn threads_inherit_the_policy_and_normal_undoes_realtime() {
        let time_shared = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other);
        assert_eq!(
            policy_of_a_thread_spawned_after(Scheduling::Normal),
            time_shared
        );
        if Priority::Auto.resolve().map(|r| r.scheduling) == Ok(Scheduling::Realtime) {
            assert_eq!(
                policy_of_a_thread_spawned_after(Scheduling::Realtime),
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo)
            );
            let undone = std::thread::spawn(|| {
                Scheduling::Realtime.apply();
                policy_of_a_thread_spawned_after(Scheduling::Normal)
            })
            .join()
            .unwrap();
            assert_eq!(undone, time_shared);
        }
    }

    #[test]
    fn auto_always_starts_and_realtime_agrees_with_it() {
        let auto = Priority::Auto.resolve().expect("auto never refuses");
        match Priority::Realtime.resolve() {
            Ok(r) => {
                assert_eq!(r.scheduling, Scheduling::Realtime);
                assert_eq!(auto, r, "auto takes real-time where permitted");
            }
            Err(e) => {
                assert_eq!(auto.scheduling, Scheduling::Normal);
                assert!(auto.fallback.is_some_and(|w| w.contains("not permitted")));
                assert!(e.to_string().contains("--priority normal"), "{e}");
            }
        }
    }
}
