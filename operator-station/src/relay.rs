//! The netem relay's HTTP control (`netem --control ADDR`), as a study
//! uses it: each task's delay set on both directions of the link between
//! station and vehicle (netem's presets `rtt-N`, N ms round trip, and
//! `radio`), and what the relay applied, for the experimenter: the mean
//! delay of a run's packets, from the relay's counts before and after it.

use std::time::Duration;

use serde::Deserialize;
use station_core::runs::TaskDelay;

/// How long one request to the relay may take.
const TIMEOUT: Duration = Duration::from_secs(5);

/// Why the relay could not be controlled.
#[derive(Debug, thiserror::Error)]
pub enum RelayError {
    /// Nothing answered, or not over HTTP.
    #[error(
        "the relay's control at {url}: {source}; is netem running with --control at that address?"
    )]
    Request {
        /// What was asked.
        url: String,
        /// What the HTTP client said.
        source: Box<ureq::Error>,
    },
    /// The relay refused (its `{"error": …}` names what was wrong).
    #[error("the relay's control at {url} answered {status}: {body}")]
    Status {
        /// What was asked.
        url: String,
        /// The HTTP status.
        status: u16,
        /// The answer.
        body: String,
    },
    /// The answer was not the JSON the relay serves.
    #[error("the relay's control at {url} answered something that is not netem's JSON: {source}")]
    Json {
        /// What was asked.
        url: String,
        /// What the parser said.
        source: serde_json::Error,
    },
    /// The link to set is not one of the relay's.
    #[error("the relay has the links {links:?}: {what}")]
    Link {
        /// The relay's links.
        links: Vec<String>,
        /// What is wrong.
        what: String,
    },
}

/// The relay's control and the link a study sets.
#[derive(Debug)]
pub struct RelayControl {
    agent: ureq::Agent,
    base: String,
    link: String,
}

/// What the relay applied on the link, each way.
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    /// The profile now, in netem's words, station → vehicle.
    pub forward: String,
    /// And vehicle → station.
    pub reverse: String,
    /// Packets delayed since it started and their mean delay, ms: station →
    /// vehicle.
    pub forward_delayed: (u64, f64),
    /// And vehicle → station.
    pub reverse_delayed: (u64, f64),
}

impl Applied {
    /// The mean delay the relay applied, ms, each way, to the packets
    /// between `before` and this (None where none passed).
    pub fn mean_since(&self, before: &Self) -> (Option<f64>, Option<f64>) {
        let since = |(n1, m1): (u64, f64), (n0, m0): (u64, f64)| {
            (n1 > n0).then(|| (n1 as f64 * m1 - n0 as f64 * m0) / (n1 - n0) as f64)
        };
        (
            since(self.forward_delayed, before.forward_delayed),
            since(self.reverse_delayed, before.reverse_delayed),
        )
    }
}

#[derive(Deserialize)]
struct Links {
    links: Vec<String>,
}

#[derive(Deserialize)]
struct Stats {
    links: Vec<LinkStats>,
}

#[derive(Deserialize)]
struct LinkStats {
    name: String,
    forward: DirectionStats,
    reverse: DirectionStats,
}

#[derive(Deserialize)]
struct DirectionStats {
    profile: String,
    applied_delay: AppliedDelay,
}

/// Of netem's applied-delay percentiles, what a run's mean needs.
#[derive(Deserialize)]
struct AppliedDelay {
    count: u64,
    mean_ms: f64,
}

impl RelayControl {
    /// The control at `addr` (`host:port`), for `link` — or the relay's
    /// only link when none is named.
    pub fn connect(addr: &str, link: Option<&str>) -> Result<Self, RelayError> {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(TIMEOUT))
            .http_status_as_error(false)
            .build()
            .into();
        let mut relay = Self {
            agent,
            base: format!("http://{addr}"),
            link: String::new(),
        };
        let links: Links = relay.json(&relay.get("/links")?, "/links")?;
        relay.link = match link {
            Some(name) if links.links.iter().any(|l| l == name) => name.to_owned(),
            Some(name) => {
                return Err(RelayError::Link {
                    links: links.links,
                    what: format!("no link {name:?}"),
                });
            }
            None => match links.links.as_slice() {
                [only] => only.clone(),
                _ => {
                    return Err(RelayError::Link {
                        links: links.links,
                        what: "name the one between station and vehicle with --relay-link".into(),
                    });
                }
            },
        };
        Ok(relay)
    }

    /// The link it sets.
    pub fn link(&self) -> &str {
        &self.link
    }

    /// Sets `delay` (a loop delay: half of it each way; or `radio`) on both
    /// directions from the next packet on.
    pub fn set_delay(&self, delay: &TaskDelay) -> Result<(), RelayError> {
        let preset = match delay {
            TaskDelay::Constant(ms) => format!("rtt-{ms}"),
            TaskDelay::Named(name) => name.clone(),
        };
        let path = format!("/links/{}/both/profile", self.link);
        let url = self.url(&path);
        let response = self
            .agent
            .put(&url)
            .header("Content-Type", "application/toml")
            .send(format!("preset = {preset:?}\n"))
            .map_err(|e| RelayError::Request {
                url: url.clone(),
                source: Box::new(e),
            })?;
        Self::body(url, response).map(|_| ())
    }

    /// What the relay applied on the link.
    pub fn applied(&self) -> Result<Applied, RelayError> {
        let stats: Stats = self.json(&self.get("/stats")?, "/stats")?;
        let link = stats
            .links
            .into_iter()
            .find(|l| l.name == self.link)
            .ok_or_else(|| RelayError::Link {
                links: vec![],
                what: format!("the stats have no link {:?}", self.link),
            })?;
        Ok(Applied {
            forward: link.forward.profile,
            reverse: link.reverse.profile,
            forward_delayed: (
                link.forward.applied_delay.count,
                link.forward.applied_delay.mean_ms,
            ),
            reverse_delayed: (
                link.reverse.applied_delay.count,
                link.reverse.applied_delay.mean_ms,
            ),
        })
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    fn get(&self, path: &str) -> Result<String, RelayError> {
        let url = self.url(path);
        let response = self
            .agent
            .get(&url)
            .call()
            .map_err(|e| RelayError::Request {
                url: url.clone(),
                source: Box::new(e),
            })?;
        Self::body(url, response)
    }

    /// The body of a successful answer.
    fn body(
        url: String,
        mut response: ureq::http::Response<ureq::Body>,
    ) -> Result<String, RelayError> {
        let status = response.status().as_u16();
        let body = response
            .body_mut()
            .read_to_string()
            .map_err(|e| RelayError::Request {
                url: url.clone(),
                source: Box::new(e),
            })?;
        if status == 200 {
            Ok(body)
        } else {
            Err(RelayError::Status { url, status, body })
        }
    }

    fn json<T: serde::de::DeserializeOwned>(
        &self,
        body: &str,
        path: &str,
    ) -> Result<T, RelayError> {
        serde_json::from_str(body).map_err(|source| RelayError::Json {
            url: self.url(path),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use netem::{ControlServer, LinkConfig, Proto, RawProfile, Relay, RelayConfig};

    use super::*;

    /// The relay and its control interface.
    fn relay(links: &[&str]) -> (Relay, ControlServer) {
        let profile = RawProfile::parse("preset = \"rtt-0\"")
            .unwrap()
            .validate("test")
            .unwrap();
        let relay = Relay::start(RelayConfig {
            links: links
                .iter()
                .map(|name| LinkConfig {
                    name: (*name).into(),
                    proto: Proto::Tcp,
                    listen: "127.0.0.1:0".parse().unwrap(),
                    upstream: "127.0.0.1:9".parse().unwrap(),
                    forward: profile.clone(),
                    reverse: profile.clone(),
                    seed: 1,
                })
                .collect(),
            ..Default::default()
        })
        .unwrap();
        let server =
            ControlServer::start("127.0.0.1:0".parse().unwrap(), relay.handle().clone()).unwrap();
        (relay, server)
    }

    #[test]
    fn a_task_s_delay_is_set_on_both_directions_of_the_only_link() {
        let (_relay, server) = relay(&["radio-link"]);
        let addr = server.addr().to_string();
        let control = RelayControl::connect(&addr, None).unwrap();
        assert_eq!(control.link(), "radio-link");
        control.set_delay(&TaskDelay::Constant(600)).unwrap();
        let applied = control.applied().unwrap();
        assert!(
            applied.forward.contains("300") && applied.reverse.contains("300"),
            "{applied:?}"
        );
        assert_eq!(applied.mean_since(&applied), (None, None), "no packet");
        control
            .set_delay(&TaskDelay::Named("radio".into()))
            .unwrap();
        assert!(control.applied().unwrap().forward.contains("radio"));
        let e = control
            .set_delay(&TaskDelay::Named("carrier-pigeon".into()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("400") && e.contains("carrier-pigeon"), "{e}");
    }

    #[test]
    fn a_run_s_mean_delay_comes_from_the_counts_before_and_after_it() {
        let at = |n, mean| Applied {
            forward: String::new(),
            reverse: String::new(),
            forward_delayed: (n, mean),
            reverse_delayed: (n, 0.0),
        };
        // 10 packets at 100 ms on average, then 20 more: 30 at 200 ms.
        let (forward, reverse) = at(30, 200.0).mean_since(&at(10, 100.0));
        assert!((forward.unwrap() - 250.0).abs() < 1e-9);
        assert_eq!(reverse, Some(0.0));
    }

    #[test]
    fn a_wrong_link_or_address_is_said_by_name() {
        let (relay, server) = relay(&["a", "b"]);
        let addr = server.addr().to_string();
        let e = RelayControl::connect(&addr, None).unwrap_err().to_string();
        assert!(e.contains("--relay-link") && e.contains("\"a\""), "{e}");
        let e = RelayControl::connect(&addr, Some("c"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no link \"c\""), "{e}");
        assert_eq!(RelayControl::connect(&addr, Some("b")).unwrap().link(), "b");
        drop((server, relay));
        let e = RelayControl::connect(&addr, None).unwrap_err().to_string();
        assert!(e.contains("is netem running with --control"), "{e}");
    }
}
