//! The vehicle side of the PTGC teleoperation system.

pub mod camera;
pub mod control;
pub mod node;
pub mod preview;
pub mod sim;
pub mod stream;
