//! How the binaries configure Zenoh (behind the `zenoh` feature): peer mode,
//! explicit endpoints, scouting off unless asked.
//!
//! With multicast scouting off and gossip off, a session talks only to the
//! endpoints it is given. That keeps a station and a vehicle that meet
//! through a relay (netem) from finding each other's direct addresses and
//! bypassing it.

use std::path::PathBuf;

/// Where a session listens and what it connects to.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Endpoints {
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// A Zenoh configuration file (JSON5) to start from; `listen` and
    /// `connect`, where given, replace its endpoints.
    pub config_file: Option<PathBuf>,
    /// Find peers by multicast (and gossip) scouting.
    pub scouting: bool,
}

/// Why a session could not be configured.
#[derive(Debug, thiserror::Error)]
#[error("zenoh configuration: {0}")]
pub struct SessionError(String);

impl Endpoints {
    /// The Zenoh configuration for these endpoints.
    pub fn config(&self) -> Result<zenoh::Config, SessionError> {
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| SessionError(format!("{}: {e}", path.display())))?,
            None => {
                let mut config = zenoh::Config::default();
                set(&mut config, "mode", r#""peer""#)?;
                config
            }
        };
        let scouting = if self.scouting { "true" } else { "false" };
        if self.config_file.is_none() || self.scouting {
            set(&mut config, "scouting/multicast/enabled", scouting)?;
            set(&mut config, "scouting/gossip/enabled", scouting)?;
        }
        for (key, endpoints) in [
            ("listen/endpoints", &self.listen),
            ("connect/endpoints", &self.connect),
        ] {
            if !endpoints.is_empty() || self.config_file.is_none() {
                let json = format!("{endpoints:?}");
                set(&mut config, key, &json).map_err(|e| {
                    SessionError(format!(
                        "{e} (endpoints {endpoints:?}; e.g. tcp/127.0.0.1:7447)"
                    ))
                })?;
            }
        }
        Ok(config)
    }
}

/// A publisher on `key` with `channel`'s QoS (the one table,
/// [`crate::keys::Channel::qos`]).
pub fn publisher(
    session: &zenoh::Session,
    key: String,
    channel: crate::keys::Channel,
) -> zenoh::Result<zenoh::pubsub::Publisher<'static>> {
    use zenoh::Wait as _;
    let qos = channel.qos();
    session
        .declare_publisher(key)
        .priority(qos.priority.into())
        .congestion_control(qos.congestion.into())
        .express(qos.express)
        .wait()
}

fn set(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), SessionError> {
    config
        .insert_json5(key, value)
        .map_err(|e| SessionError(format!("{key} = {value}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_and_scouting_go_into_the_config() {
        let endpoints = Endpoints {
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: vec![],
            config_file: None,
            scouting: false,
        };
        let config = endpoints.config().unwrap();
        let json = format!("{config}");
        assert!(json.contains("127.0.0.1:7447"), "{json}");
        let bad = Endpoints {
            connect: vec!["nonsense".into()],
            ..endpoints
        };
        let e = bad.config().unwrap_err().to_string();
        assert!(
            e.contains("connect/endpoints") && e.contains("nonsense"),
            "{e}"
        );
    }
}
