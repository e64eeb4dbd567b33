//! How the binaries configure Zenoh (behind the `zenoh` feature): peer mode,
//! explicit endpoints, scouting off unless asked.
//!
//! With multicast scouting off and gossip off, a session talks only to the
//! endpoints it is given. That keeps a station and a vehicle that meet
//! through a relay (netem) from finding each other's direct addresses and
//! bypassing it.

use std::path::PathBuf;

/// Where the binaries meet on one machine when told no endpoints.
pub const LOOPBACK_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Where a session listens and what it connects to; with the `clap`
/// feature, the binaries' `--listen`, `--connect`, `--zenoh-config` and
/// `--scouting` flags.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct Endpoints {
    /// Zenoh endpoint to listen on, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[cfg_attr(feature = "clap", arg(long))]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable).
    #[cfg_attr(feature = "clap", arg(long))]
    pub connect: Vec<String>,
    /// Zenoh configuration file (JSON5) for separate machines;
    /// --listen/--connect replace its endpoints.
    #[cfg_attr(feature = "clap", arg(long = "zenoh-config", value_name = "FILE"))]
    pub config_file: Option<PathBuf>,
    /// Find peers by multicast and gossip scouting.
    #[cfg_attr(feature = "clap", arg(long))]
    pub scouting: bool,
}

/// Why a session could not be configured.
#[derive(Debug, thiserror::Error)]
#[error("zenoh configuration: {0}")]
pub struct SessionError(String);

impl Endpoints {
    /// Nothing given (no endpoint, no file).
    fn is_unset(&self) -> bool {
        self.listen.is_empty() && self.connect.is_empty() && self.config_file.is_none()
    }

    /// These endpoints, or, where nothing was given, listening on
    /// [`LOOPBACK_ENDPOINT`] (the vehicle).
    #[must_use]
    pub fn or_listen_on_loopback(mut self) -> Self {
        if self.is_unset() {
            self.listen = vec![LOOPBACK_ENDPOINT.to_owned()];
        }
        self
    }

    /// These endpoints, or, where nothing was given, connecting to
    /// [`LOOPBACK_ENDPOINT`] (the station).
    #[must_use]
    pub fn or_connect_to_loopback(mut self) -> Self {
        if self.is_unset() {
            self.connect = vec![LOOPBACK_ENDPOINT.to_owned()];
        }
        self
    }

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
                        "{e} (endpoints {endpoints:?}; e.g. {LOOPBACK_ENDPOINT})"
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

    #[test]
    fn with_nothing_given_the_binaries_meet_on_loopback() {
        let none = Endpoints::default();
        assert_eq!(
            none.clone().or_listen_on_loopback().listen,
            [LOOPBACK_ENDPOINT]
        );
        assert_eq!(none.or_connect_to_loopback().connect, [LOOPBACK_ENDPOINT]);
        let file = Endpoints {
            config_file: Some("site.json5".into()),
            ..Endpoints::default()
        };
        assert_eq!(
            file.clone().or_listen_on_loopback(),
            file,
            "the file decides"
        );
        let given = Endpoints {
            connect: vec!["tcp/10.0.0.2:7447".into()],
            ..Endpoints::default()
        };
        assert_eq!(given.clone().or_listen_on_loopback(), given);
    }
}
