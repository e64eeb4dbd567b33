//! The operator side of the PTGC teleoperation system, sans-IO: nothing
//! here reads a clock, sleeps or touches a socket, so the same code runs in
//! the networked station, in lock-step experiments and in tests.
//!
//! - [`station`]: the station core: the newest vehicle state on the screen,
//!   commands that echo its stamp, control requests;
//! - [`operator`]: the simulated operator (two-point visual model with
//!   reaction time, neuromuscular lag, motor noise and a speed policy);
//! - [`recovery`]: how it backs up when the emergency brake holds the car
//!   at rest;
//! - [`cohort`]: its participants' parameters, each with its range, and the
//!   cohort file that holds them;
//! - [`fleet`]: the operations centre's list of vehicles, from their
//!   announcements and liveliness;
//! - [`lag`]: how late the car answers the operator's own actions, as the
//!   operator learns it (a bank of internal models over candidate lags);
//! - [`metrics`]: TCT, D2C and SE of a lap and the paper's validity rules;
//! - [`runs`]: `runs.csv`, the study's results, one row per run;
//! - [`study`]: the study's design, the same for a simulated cohort and for
//!   people: the tasks and each participant's shuffled order.

pub mod cohort;
pub mod fleet;
pub mod lag;
pub mod metrics;
pub mod operator;
pub mod recovery;
pub mod runs;
pub mod station;
pub mod study;
