//! Zenoh key expressions and the QoS each channel is sent with.
//!
//! | key | direction | priority | congestion | express |
//! |---|---|---|---|---|
//! | `teleop/<vehicle>/cmd` | station → vehicle | RealTime | Drop | yes |
//! | `teleop/<vehicle>/state` | vehicle → station | InteractiveHigh | Drop | yes |
//! | `teleop/<vehicle>/video/<camera>` | vehicle → station | DataHigh | Drop | no |
//! | `teleop/<vehicle>/guidance` | vehicle → station | InteractiveLow | Drop | no |
//! | `teleop/<vehicle>/video-report/<camera>` | station → vehicle | InteractiveLow | Drop | yes |
//! | `teleop/<vehicle>/control` | queryable | InteractiveHigh | Block | yes |
//! | `teleop/<vehicle>/announce` | vehicle → every station | InteractiveLow | Block | yes |
//! | `teleop/<vehicle>/alive`, `teleop/station/<id>/alive` | liveliness | Data | Block | no |
//!
//! Periodic streams drop under congestion (a newer sample is coming);
//! control requests block, because losing an e-stop or a lease change is
//! worse than waiting for it. With the `zenoh` feature, [`Priority`] and
//! [`CongestionControl`] convert into Zenoh's types.

use crate::Id;

/// The first chunk of every key.
pub const ROOT: &str = "teleop";

/// Zenoh's message priorities, highest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Priority {
    /// Control loop traffic.
    RealTime,
    /// Feedback the operator acts on.
    InteractiveHigh,
    /// Feedback that helps but is not acted on directly.
    InteractiveLow,
    /// Bulk data that matters (video).
    DataHigh,
    /// Ordinary data.
    Data,
}

/// What a publisher does when the link is congested.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CongestionControl {
    /// Drop the sample: a newer one will follow.
    Drop,
    /// Wait until it can be sent.
    Block,
}

/// How a channel is sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Qos {
    /// Zenoh priority.
    pub priority: Priority,
    /// Behaviour under congestion.
    pub congestion: CongestionControl,
    /// Send at once instead of batching.
    pub express: bool,
}

/// The channels of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Station → vehicle commands.
    Command,
    /// Vehicle → station state.
    State,
    /// Vehicle → station encoded video.
    Video,
    /// Vehicle → station predicted trajectories.
    Guidance,
    /// Station → vehicle: when the video's parts arrived.
    VideoReport,
    /// The vehicle's control queryable.
    Control,
    /// Liveliness tokens.
    Alive,
    /// Vehicle → every station: what the fleet's list shows of it.
    Announce,
}

impl Channel {
    /// The one QoS table of the system.
    pub const fn qos(self) -> Qos {
        let (priority, congestion, express) = match self {
            Self::Command => (Priority::RealTime, CongestionControl::Drop, true),
            Self::State => (Priority::InteractiveHigh, CongestionControl::Drop, true),
            Self::Video => (Priority::DataHigh, CongestionControl::Drop, false),
            Self::Guidance => (Priority::InteractiveLow, CongestionControl::Drop, false),
            Self::VideoReport => (Priority::InteractiveLow, CongestionControl::Drop, true),
            Self::Control => (Priority::InteractiveHigh, CongestionControl::Block, true),
            Self::Alive => (Priority::Data, CongestionControl::Block, false),
            // Rare, and a request for help must not wait for a batch.
            Self::Announce => (Priority::InteractiveLow, CongestionControl::Block, true),
        };
        Qos {
            priority,
            congestion,
            express,
        }
    }
}

/// The keys of one vehicle: `teleop/<vehicle>/…`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VehicleKeys {
    prefix: String,
}

impl VehicleKeys {
    /// The keys of `vehicle`.
    pub fn new(vehicle: &Id) -> Self {
        Self {
            prefix: format!("{ROOT}/{vehicle}"),
        }
    }

    /// Station → vehicle commands.
    pub fn command(&self) -> String {
        format!("{}/cmd", self.prefix)
    }

    /// Vehicle → station state.
    pub fn state(&self) -> String {
        format!("{}/state", self.prefix)
    }

    /// One camera's video.
    pub fn video(&self, camera: &Id) -> String {
        format!("{}/video/{camera}", self.prefix)
    }

    /// Station → vehicle arrival reports of `camera`'s video.
    pub fn video_report(&self, camera: &Id) -> String {
        format!("{}/video-report/{camera}", self.prefix)
    }

    /// Every camera's video (a key expression to subscribe with).
    pub fn all_video(&self) -> String {
        format!("{}/video/*", self.prefix)
    }

    /// Predicted trajectories.
    pub fn guidance(&self) -> String {
        format!("{}/guidance", self.prefix)
    }

    /// The control queryable.
    pub fn control(&self) -> String {
        format!("{}/control", self.prefix)
    }

    /// The vehicle's liveliness token.
    pub fn alive(&self) -> String {
        format!("{}/alive", self.prefix)
    }

    /// What the vehicle announces to every station.
    pub fn announce(&self) -> String {
        format!("{}/announce", self.prefix)
    }

    /// Every key of the vehicle (a key expression, for access control).
    pub fn all(&self) -> String {
        format!("{}/**", self.prefix)
    }
}

/// A station's liveliness token: `teleop/station/<id>/alive`.
pub fn station_alive(station: &Id) -> String {
    format!("{ROOT}/station/{station}/alive")
}

/// Every vehicle's announcements: `teleop/*/announce` (a key expression
/// to subscribe with).
pub fn all_announcements() -> String {
    format!("{ROOT}/*/announce")
}

/// Every vehicle's liveliness token: `teleop/*/alive`.
pub fn all_vehicles_alive() -> String {
    format!("{ROOT}/*/alive")
}

/// The vehicle a key of [`all_announcements`] or [`all_vehicles_alive`]
/// names, if it is one.
pub fn vehicle_of(key: &str) -> Option<Id> {
    let mut chunks = key.split('/');
    let (root, vehicle) = (chunks.next()?, chunks.next()?);
    (root == ROOT && vehicle != "station")
        .then(|| Id::new(vehicle).ok())
        .flatten()
}

/// Every station's keys: `teleop/station/**` (a key expression, for access
/// control).
pub fn all_stations() -> String {
    format!("{ROOT}/station/**")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn access_control_covers_the_vehicle_s_keys_and_every_station_s() {
        let keys = VehicleKeys::new(&Id::new("car1").unwrap());
        assert_eq!(keys.all(), "teleop/car1/**");
        assert_eq!(all_stations(), "teleop/station/**");
    }

    #[test]
    fn builds_the_keys_of_the_design() {
        let keys = VehicleKeys::new(&Id::new("car1").unwrap());
        let front = Id::new("front").unwrap();
        assert_eq!(keys.command(), "teleop/car1/cmd");
        assert_eq!(keys.state(), "teleop/car1/state");
        assert_eq!(keys.video(&front), "teleop/car1/video/front");
        assert_eq!(keys.all_video(), "teleop/car1/video/*");
        assert_eq!(keys.guidance(), "teleop/car1/guidance");
        assert_eq!(keys.control(), "teleop/car1/control");
        assert_eq!(keys.alive(), "teleop/car1/alive");
        assert_eq!(keys.announce(), "teleop/car1/announce");
        assert_eq!(all_announcements(), "teleop/*/announce");
        assert_eq!(all_vehicles_alive(), "teleop/*/alive");
        assert_eq!(
            vehicle_of("teleop/car1/announce"),
            Some(Id::new("car1").unwrap())
        );
        assert_eq!(vehicle_of("teleop/station/op-7/alive"), None);
        assert_eq!(vehicle_of("other/car1/alive"), None);
        assert_eq!(
            station_alive(&Id::new("op-7").unwrap()),
            "teleop/station/op-7/alive"
        );
    }

    #[test]
    fn commands_outrank_everything_and_periodic_streams_drop() {
        let all = [
            Channel::Command,
            Channel::State,
            Channel::Video,
            Channel::Guidance,
            Channel::VideoReport,
            Channel::Control,
            Channel::Alive,
        ];
        for channel in all {
            assert!(Channel::Command.qos().priority <= channel.qos().priority);
        }
        for channel in [
            Channel::Command,
            Channel::State,
            Channel::Video,
            Channel::Guidance,
            Channel::VideoReport,
        ] {
            assert_eq!(
                channel.qos().congestion,
                CongestionControl::Drop,
                "{channel:?}"
            );
        }
        assert_eq!(Channel::Control.qos().congestion, CongestionControl::Block);
        assert!(Channel::Command.qos().express && Channel::State.qos().express);
    }
}

#[cfg(feature = "zenoh")]
mod to_zenoh {
    use super::{CongestionControl, Priority};

    impl From<Priority> for zenoh::qos::Priority {
        fn from(priority: Priority) -> Self {
            match priority {
                Priority::RealTime => Self::RealTime,
                Priority::InteractiveHigh => Self::InteractiveHigh,
                Priority::InteractiveLow => Self::InteractiveLow,
                Priority::DataHigh => Self::DataHigh,
                Priority::Data => Self::Data,
            }
        }
    }

    impl From<CongestionControl> for zenoh::qos::CongestionControl {
        fn from(congestion: CongestionControl) -> Self {
            match congestion {
                CongestionControl::Drop => Self::Drop,
                CongestionControl::Block => Self::Block,
            }
        }
    }
}
