//! The networked vehicle of the PTGC teleoperation system: the control
//! core ([`vehicle_control`]) on the simulated car ([`vehicle_sim`]) with its
//! camera ([`camera`]), over Zenoh.
//!
//! - [`node`]: `vehicle-agent run`, the vehicle in real time over Zenoh;
//! - [`preview`]: `vehicle-agent sim`, the simulated world's sensors written
//!   to files for a person to look at;
//! - [`cli`]: the flags of both.

pub mod cli;
pub mod node;
pub mod preview;
