//! Stamps on the two clocks of the system, kept apart by type.
//!
//! The vehicle's and the station's clocks are never assumed to agree, so a
//! [`VehicleStamp`] and a [`StationStamp`] cannot be compared or subtracted
//! with each other.

use std::time::Duration;

macro_rules! stamp {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
        pub struct $name(u64);

        impl $name {
            /// The stamp `nanos` nanoseconds after the clock's origin.
            pub const fn from_nanos(nanos: u64) -> Self {
                Self(nanos)
            }

            /// Nanoseconds since the clock's origin.
            pub const fn as_nanos(self) -> u64 {
                self.0
            }

            /// The stamp `elapsed` after the clock's origin, saturating at
            /// `u64::MAX` nanoseconds (about 584 years).
            pub fn from_duration(elapsed: Duration) -> Self {
                Self(u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX))
            }

            /// Time since the clock's origin.
            pub const fn as_duration(self) -> Duration {
                Duration::from_nanos(self.0)
            }

            /// How long after `earlier` this stamp is; `None` if it is before.
            pub fn checked_since(self, earlier: Self) -> Option<Duration> {
                self.0.checked_sub(earlier.0).map(Duration::from_nanos)
            }
        }
    };
}

stamp!(
    /// A reading of the vehicle's monotonic clock.
    VehicleStamp
);
stamp!(
    /// A reading of the operator station's monotonic clock.
    StationStamp
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measures_elapsed_time_on_one_clock() {
        let sent = VehicleStamp::from_nanos(1_000);
        let now = VehicleStamp::from_duration(Duration::from_micros(301));
        assert_eq!(now.checked_since(sent), Some(Duration::from_nanos(300_000)));
        assert_eq!(sent.checked_since(now), None);
    }

    #[test]
    fn saturates_durations_beyond_the_clock() {
        assert_eq!(
            StationStamp::from_duration(Duration::MAX).as_nanos(),
            u64::MAX
        );
    }
}
