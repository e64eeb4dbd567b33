//! The vehicle side of the system. Nothing of it is built yet: the simulated
//! world and sensors, the control core and the Zenoh I/O come with their own
//! issues. Until then the binary says so instead of pretending to run.

use std::process::ExitCode;

fn main() -> ExitCode {
    eprintln!(
        "vehicle-agent {}: not built yet. The simulated world and sensors, the control core \
         and the networked agent are open issues; see ARCHITECTURE.md.",
        env!("CARGO_PKG_VERSION")
    );
    ExitCode::FAILURE
}
