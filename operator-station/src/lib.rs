//! The operator station of the PTGC teleoperation system: the station core
//! and the simulated operator ([`station_core`]) over Zenoh.
//!
//! - [`headless`]: a session over Zenoh with the simulated operator;
//! - [`video`]: the video, decoded on its own thread; only the newest frame
//!   is shown;
//! - [`cli`]: the flags and the summary.

pub mod cli;
pub mod headless;
pub mod video;
