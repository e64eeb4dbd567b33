//! How the binaries configure Zenoh (behind the `zenoh` feature): peer mode,
//! explicit endpoints, scouting off unless asked.
//!
//! With multicast scouting off and gossip off, a session talks only to the
//! endpoints it is given. That keeps a station and a vehicle that meet
//! through a relay (netem) from finding each other's direct addresses and
//! bypassing it.
//!
//! The secure mode (`--secure DIR`) makes every link mutual TLS: a peer
//! presents the certificate of its principal (`DIR/<principal>.pem`, its
//! common name the principal) and accepts only peers whose certificates the
//! project's CA (`DIR/ca.pem`) signed; `scripts/make-test-pki.sh` makes a
//! test set. On the vehicle, [`vehicle_access_control`] then lets only the
//! station principals named put commands, query `control` and read the
//! vehicle's keys: anyone else's samples never reach the agent.

use std::path::PathBuf;

/// Where the binaries meet on one machine when told no endpoints.
pub const LOOPBACK_ENDPOINT: &str = "tcp/127.0.0.1:7447";
/// The same, in the secure mode.
pub const SECURE_LOOPBACK_ENDPOINT: &str = "tls/127.0.0.1:7447";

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
    /// Authenticate and encrypt every link with mutual TLS, with the
    /// certificates in DIR: `ca.pem` and `<principal>.pem`/`.key`
    /// (`scripts/make-test-pki.sh DIR` makes a test set). Endpoints are
    /// then `tls/…`.
    #[cfg_attr(feature = "clap", arg(long, value_name = "DIR"))]
    pub secure: Option<PathBuf>,
    /// Whose certificate in --secure's directory this peer presents
    /// (default: the vehicle's or the station's id).
    #[cfg_attr(feature = "clap", arg(long, requires = "secure"))]
    pub principal: Option<String>,
    /// Join as a Zenoh client of a router (given with --connect) rather
    /// than as a peer: for deployments with a router at the operator
    /// centre or in the cloud, where station and vehicle both reach it.
    #[cfg_attr(feature = "clap", arg(long))]
    pub client: bool,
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
            self.listen = vec![self.loopback().to_owned()];
        }
        self
    }

    fn loopback(&self) -> &'static str {
        if self.secure.is_some() {
            SECURE_LOOPBACK_ENDPOINT
        } else {
            LOOPBACK_ENDPOINT
        }
    }

    /// These endpoints presenting `principal`'s certificate in the secure
    /// mode, unless a principal was given.
    #[must_use]
    pub fn or_principal(mut self, principal: &str) -> Self {
        if self.secure.is_some() && self.principal.is_none() {
            self.principal = Some(principal.to_owned());
        }
        self
    }

    /// These endpoints, or, where nothing was given, connecting to
    /// [`LOOPBACK_ENDPOINT`] (the station).
    #[must_use]
    pub fn or_connect_to_loopback(mut self) -> Self {
        if self.is_unset() {
            self.connect = vec![self.loopback().to_owned()];
        }
        self
    }

    /// The Zenoh configuration for these endpoints.
    pub fn config(&self) -> Result<zenoh::Config, SessionError> {
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| SessionError(format!("{}: {e}", path.display())))?,
            None => zenoh::Config::default(),
        };
        if self.config_file.is_none() || self.client {
            let mode = if self.client {
                r#""client""#
            } else {
                r#""peer""#
            };
            set(&mut config, "mode", mode)?;
        }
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
        if let Some(dir) = &self.secure {
            self.mutual_tls(&mut config, dir)?;
        }
        Ok(config)
    }

    /// Mutual TLS on every link, with `dir`'s certificates.
    fn mutual_tls(
        &self,
        config: &mut zenoh::Config,
        dir: &std::path::Path,
    ) -> Result<(), SessionError> {
        let principal = self.principal.as_deref().ok_or_else(|| {
            SessionError("--secure needs --principal: whose certificate this peer presents".into())
        })?;
        for endpoint in self.listen.iter().chain(&self.connect) {
            if !endpoint.starts_with("tls/") {
                return Err(SessionError(format!(
                    "endpoint {endpoint} is not tls/…; the secure mode authenticates every link"
                )));
            }
        }
        let file = |name: String| -> Result<String, SessionError> {
            let path = dir.join(&name);
            if !path.is_file() {
                return Err(SessionError(format!(
                    "{} is missing (scripts/make-test-pki.sh {} {principal} makes a test set)",
                    path.display(),
                    dir.display()
                )));
            }
            Ok(path.display().to_string())
        };
        let (ca, cert, key) = (
            file("ca.pem".into())?,
            file(format!("{principal}.pem"))?,
            file(format!("{principal}.key"))?,
        );
        let tls = serde_json::json!({
            "root_ca_certificate": ca,
            "listen_certificate": cert,
            "listen_private_key": key,
            "connect_certificate": cert,
            "connect_private_key": key,
            "enable_mtls": true,
            "verify_name_on_connect": true,
        });
        set(config, "transport/link/tls", &tls.to_string())
    }
}

/// Zenoh's access control for vehicle `vehicle` in the secure mode: only the
/// authenticated principals in `stations` (certificate common names) may
/// put commands on its keys, query its `control` and read its state,
/// guidance and video, and subscribe to the fleet's announcements (the
/// vehicle announces only itself); everything from anyone else is denied
/// before it reaches the agent.
pub fn vehicle_access_control(
    config: &mut zenoh::Config,
    vehicle: &crate::Id,
    stations: &[String],
) -> Result<(), SessionError> {
    if stations.is_empty() {
        return Err(SessionError(
            "the secure mode needs at least one station principal that may drive".into(),
        ));
    }
    let acl = serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [{
            "id": "drive",
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": [
                "put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
            ],
            "key_exprs": [crate::keys::VehicleKeys::new(vehicle).all(), crate::keys::all_stations()],
        }, {
            // A station's interest in the whole fleet (`operator-station
            // fleet`) reaches the vehicle, which announces only itself.
            "id": "fleet",
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": [crate::keys::all_announcements(), crate::keys::all_vehicles_alive()],
        }],
        "subjects": [{ "id": "stations", "cert_common_names": stations }],
        "policies": [{ "rules": ["drive", "fleet"], "subjects": ["stations"] }],
    });
    set(config, "access_control", &acl.to_string())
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

/// Zenoh refused: a session did not open, or a declaration on it failed.
#[derive(Debug, thiserror::Error)]
#[error("zenoh: {0}")]
pub struct ZenohError(zenoh::Error);

impl From<zenoh::Error> for ZenohError {
    fn from(e: zenoh::Error) -> Self {
        Self(e)
    }
}

/// A Zenoh session opened for one vehicle's keys: what the vehicle's links
/// and a station's stand on.
pub struct VehicleSession {
    /// The session.
    pub session: zenoh::Session,
    /// The vehicle's keys.
    pub keys: crate::keys::VehicleKeys,
}

impl std::fmt::Debug for VehicleSession {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VehicleSession")
            .field("keys", &self.keys)
            .finish_non_exhaustive()
    }
}

impl VehicleSession {
    /// Opens a session with `config` for `vehicle`'s keys.
    pub fn open(config: zenoh::Config, vehicle: &crate::Id) -> Result<Self, ZenohError> {
        use zenoh::Wait as _;
        Ok(Self {
            session: zenoh::open(config).wait()?,
            keys: crate::keys::VehicleKeys::new(vehicle),
        })
    }

    /// Closes the session, with a warning where it did not close cleanly.
    pub fn close(self) {
        close(self.session);
    }
}

/// Closes `session`, with a warning where it did not close cleanly.
pub fn close(session: zenoh::Session) {
    use zenoh::Wait as _;
    if let Err(e) = session.close().wait() {
        tracing::warn!("zenoh session did not close cleanly: {e}");
    }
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
            ..Endpoints::default()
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

    #[test]
    fn the_secure_mode_needs_tls_endpoints_and_the_certificates() {
        let dir = tempfile::tempdir().unwrap();
        let secure = Endpoints {
            listen: vec!["tls/127.0.0.1:7447".into()],
            secure: Some(dir.path().to_owned()),
            ..Endpoints::default()
        };
        let e = secure.config().unwrap_err().to_string();
        assert!(e.contains("--principal"), "{e}");
        let secure = secure.or_principal("vehicle");
        let e = secure.config().unwrap_err().to_string();
        assert!(
            e.contains("ca.pem is missing") && e.contains("make-test-pki"),
            "{e}"
        );
        for name in ["ca.pem", "vehicle.pem", "vehicle.key"] {
            std::fs::write(dir.path().join(name), "x").unwrap();
        }
        let json = format!("{}", secure.config().unwrap());
        assert!(
            json.contains("enable_mtls") && json.contains("vehicle.pem"),
            "{json}"
        );
        let plain = Endpoints {
            listen: vec!["tcp/127.0.0.1:7447".into()],
            ..secure
        };
        let e = plain.config().unwrap_err().to_string();
        assert!(e.contains("not tls/"), "{e}");
        let defaults = Endpoints {
            secure: Some(dir.path().to_owned()),
            ..Endpoints::default()
        };
        assert_eq!(
            defaults.or_listen_on_loopback().listen,
            [SECURE_LOOPBACK_ENDPOINT]
        );
    }
}
