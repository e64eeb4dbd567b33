//! The operator side of the PTGC teleoperation system; all but [`headless`]
//! and [`video`]'s thread is sans-IO:
//!
//! - [`station`]: the station core: the newest vehicle state on the screen,
//!   commands that echo its stamp, control requests;
//! - [`operator`]: the simulated operator (two-point visual model with
//!   reaction time, neuromuscular lag, motor noise and a speed policy) and
//!   its cohorts of participants;
//! - [`metrics`]: TCT, D2C and SE of a lap and the paper's validity rules;
//! - [`video`]: the video, decoded on its own thread; only the newest frame
//!   is shown;
//! - [`headless`]: a session over Zenoh with the simulated operator.

pub mod headless;
pub mod metrics;
pub mod operator;
pub mod station;
pub mod video;
