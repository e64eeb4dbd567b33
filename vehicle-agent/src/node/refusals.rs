//! Why the vehicle refused a command, as counted (the counting itself is
//! [`protocol::refusals::Refusals`]).

use vehicle_control::agent::CommandError;
use vehicle_control::aligner::RejectionKind;

/// Why a command was refused, as counted.
pub(crate) fn command_reason(e: &CommandError) -> &'static str {
    match e {
        CommandError::NotInControl { .. } => "not in control",
        CommandError::Rejected(r) => match r.kind() {
            RejectionKind::Stale => "stale",
            RejectionKind::Duplicate => "duplicate",
            RejectionKind::OutOfOrder => "out of order",
            RejectionKind::SeqJump => "seq jump",
            RejectionKind::NoEcho => "no echo",
            RejectionKind::FutureEcho => "future echo",
            RejectionKind::UnknownEcho => "unknown echo",
        },
    }
}
