//! The operator side of the system. Nothing of it is built yet: the simulated
//! operator, the video decoder and the Zenoh I/O come with their own issues.
//! Until then the binary says so instead of pretending to run.

use std::process::ExitCode;

fn main() -> ExitCode {
    eprintln!(
        "operator-station {}: not built yet. The simulated operator, the station core and the \
         networked station are open issues; see ARCHITECTURE.md.",
        env!("CARGO_PKG_VERSION")
    );
    ExitCode::FAILURE
}
