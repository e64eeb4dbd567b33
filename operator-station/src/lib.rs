//! The operator station of the PTGC teleoperation system: the station core
//! and the simulated operator ([`station_core`]) over Zenoh, and the window
//! a person drives with.
//!
//! - [`session`]: a session over Zenoh, with the simulated operator
//!   (headless) or a person at the window;
//! - [`window`]: the window (eframe/egui on wgpu): video with the predicted
//!   trajectories, HUD, mini-map, plots, control buttons, screenshots;
//! - [`input`]: wheels, pedals and gamepads through gilrs with a mapping
//!   file, the keyboard, recorded event sequences;
//! - [`video`]: the video, decoded on its own thread; only the newest frame
//!   is shown;
//! - [`study`]: `operator-station study`, the paper's protocol around a
//!   person (or a simulated participant standing in): the training, the
//!   shuffled runs, the relay's delay and the vehicle's mode set for each,
//!   validity, `runs.csv`, resuming, the experimenter's view;
//! - [`fleet`]: the operations centre's list of vehicles over Zenoh
//!   (`operator-station fleet`, the window's panel, `--answer-help`);
//! - [`relay`]: the netem relay's HTTP control, as the study sets it;
//! - [`cli`]: the flags and the summary.

pub mod cli;
pub mod fleet;
pub mod input;
pub mod relay;
pub mod session;
pub mod study;
pub mod video;
pub mod window;

pub(crate) use process::lock;
