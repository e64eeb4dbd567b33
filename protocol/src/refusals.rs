//! What a receiver refused, counted by reason and logged at most once a
//! second per reason, so a flood of bad samples cannot flood the log. Both
//! binaries count their refusals this way; the caller gives the time, so
//! nothing here reads a clock.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use crate::DecodeError;

/// A reason is logged at most this often.
const LOG_EVERY: Duration = Duration::from_secs(1);

/// Counts of refusals by reason, and when each reason was last logged.
#[derive(Debug, Default)]
pub struct Refusals {
    counts: HashMap<String, u64>,
    last_logged: HashMap<String, Instant>,
}

impl Refusals {
    /// Counts one refusal for `reason` at `now` and logs it (at WARN, with
    /// `detail` and the count so far) unless that reason was logged within
    /// the last second.
    pub fn refuse(&mut self, reason: &str, detail: &dyn std::fmt::Display, now: Instant) {
        let count = self.counts.entry(reason.to_owned()).or_insert(0);
        *count += 1;
        let due = self
            .last_logged
            .get(reason)
            .is_none_or(|t| now.duration_since(*t) >= LOG_EVERY);
        if due {
            tracing::warn!("refused ({reason}, {count} so far): {detail}");
            self.last_logged.insert(reason.to_owned(), now);
        }
    }

    /// How many were refused for `reason`.
    pub fn count(&self, reason: &str) -> u64 {
        self.counts.get(reason).copied().unwrap_or(0)
    }

    /// How many were refused, all reasons together.
    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }

    /// The counts, by reason.
    pub fn into_counts(self) -> HashMap<String, u64> {
        self.counts
    }
}

/// The reason a sample of `what` (command, request, state, …) that did not
/// decode is counted under: oversized, invalid (decoded, but a value is NaN,
/// out of range or missing) or malformed.
pub fn decode_reason(what: &str, e: &DecodeError) -> String {
    match e {
        DecodeError::TooLarge { .. } => format!("oversized {what}"),
        DecodeError::Invalid(_) => format!("invalid {what}"),
        _ => format!("malformed {what}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_refusal_counts_and_a_reason_is_logged_once_a_second() {
        let mut refusals = Refusals::default();
        let t0 = Instant::now();
        for i in 0..10 {
            refusals.refuse("stale", &"old", t0 + Duration::from_millis(i * 10));
        }
        refusals.refuse("duplicate", &"again", t0);
        assert_eq!(refusals.count("stale"), 10);
        assert_eq!(refusals.total(), 11);
        // Logged at the first, not again within the second.
        assert_eq!(refusals.last_logged["stale"], t0);
        refusals.refuse("stale", &"old", t0 + LOG_EVERY);
        assert_eq!(refusals.last_logged["stale"], t0 + LOG_EVERY);
    }
}
