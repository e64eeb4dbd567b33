//! Configuration: the TOML profile file and the command-line flags, both turned into
//! a validated [`Config`] (the relay's [`RelayConfig`] and the control interface's
//! address) at this one boundary.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use clap::{Parser, Subcommand, ValueEnum};
use serde::Deserialize;

use crate::mahimahi::GenSpec;
use crate::profile::{PRESETS, ProfileError, RawDelay, RawLoss, RawProfile, RawRateStep};
use crate::relay::{LinkConfig, Priority, Proto, RelayConfig};

/// What the `netem` binary runs: a relay and, optionally, its HTTP control interface.
#[derive(Debug, Clone, Default)]
pub struct Config {
    /// The relay.
    pub relay: RelayConfig,
    /// Loopback address of the HTTP control interface, if any.
    pub control: Option<SocketAddr>,
}

/// Errors building the configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The profile file could not be read.
    #[error("profile file {path}: {error}")]
    Read {
        /// File.
        path: String,
        /// Cause.
        error: std::io::Error,
    },
    /// The profile file is not valid TOML for this schema.
    #[error("profile file {path}: {message}")]
    Syntax {
        /// File.
        path: String,
        /// Parser message (names the unknown field/variant and the expected ones).
        message: String,
    },
    /// A value is out of range or unknown.
    #[error("{origin}: {error}")]
    Invalid {
        /// File or `command line`.
        origin: String,
        /// Field and allowed values.
        error: ProfileError,
    },
    /// Nothing to relay.
    #[error(
        "no links: give --link [NAME@]PROTO/LISTEN=UPSTREAM or a --profile file with [[link]] tables"
    )]
    NoLinks,
}

/// The profile file.
#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawFile {
    control: Option<String>,
    log: Option<PathBuf>,
    priority: Option<Priority>,
    seed: Option<u64>,
    defaults: Option<RawProfile>,
    #[serde(default)]
    link: Vec<RawLink>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLink {
    name: Option<String>,
    proto: String,
    listen: String,
    upstream: String,
    seed: Option<u64>,
    both: Option<RawProfile>,
    forward: Option<RawProfile>,
    reverse: Option<RawProfile>,
}

/// Jitter distribution of `--jitter-ms`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Distribution {
    /// `delay ± jitter`, uniform.
    Uniform,
    /// Normal, sd = jitter.
    Normal,
    /// Pareto-normal, sd = jitter, heavy right tail.
    ParetoNormal,
}

/// Command line of the `netem` binary.
#[derive(Debug, Parser)]
#[command(
    name = "netem",
    version,
    about = "User-space netem: a TCP/UDP relay adding radio-like delay, jitter, loss, rate limits and outages",
    long_about = "User-space netem: a TCP/UDP relay adding radio-like delay, jitter, loss, rate limits and outages, \
per direction, seeded and reproducible.\n\n\
All delays in flags and profiles are ONE-WAY per direction. Preset names give the ROUND TRIP: \
rtt-400 = 200 ms each way; radio = 180-550 ms round trip = 90-275 ms each way.\n\n\
Live control (when --control is given): HTTP/1.1 on a loopback address:\n  \
GET  /stats                                   per link/direction packets, bytes, drops, applied-delay p50/p95/p99\n  \
GET  /links\n  \
PUT  /links/<link>/<forward|reverse|both>/profile   body: profile TOML (or JSON); the next packet uses it\n  \
POST /links/<link>/<forward|reverse|both>/outage?duration_ms=N\n  \
PUT  /links/<link>/<forward|reverse|both>/rate?kbit=N      capacity from now, rest of the profile kept\n  \
PUT  /links/<link>/<forward|reverse|both>/rate             body: rate_kbit = N | rate_steps = [...] | rate_trace = \"FILE\"\n\
e.g. curl -X PUT --data 'preset = \"rtt-800\"' http://127.0.0.1:9901/links/link0/both/profile\n\n\
forward = client (connects to LISTEN) -> UPSTREAM; reverse = UPSTREAM -> client.",
    after_help = "Examples:\n  \
netem --link tcp/127.0.0.1:7447=127.0.0.1:17447 --preset radio --control 127.0.0.1:9901\n  \
netem --link udp/127.0.0.1:7447=127.0.0.1:17447 --delay-ms 100 --jitter-ms 20 --distribution normal --loss-pct 1\n  \
netem --profile lab.toml --log delays.csv\n  \
netem --link tcp/127.0.0.1:7447=127.0.0.1:17447 --rate-trace netem/traces/cellular-example.up\n  \
netem trace-gen --seed 1 --seconds 180 --out cellular.up"
)]
pub struct Args {
    /// A tool instead of the relay.
    #[command(subcommand)]
    pub command: Option<Command>,
    /// TOML profile file with `[[link]]` tables (see the crate docs for the schema).
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// A link: `[NAME@]tcp|udp/LISTEN=UPSTREAM`, e.g. `zenoh@tcp/127.0.0.1:7447=127.0.0.1:17447`. Repeatable.
    #[arg(long = "link", value_name = "SPEC")]
    pub links: Vec<String>,
    /// Preset for both directions: lan, radio, rtt-0, rtt-200, rtt-400, rtt-600, rtt-800, rtt-1000 (named by round trip).
    #[arg(long)]
    pub preset: Option<String>,
    /// One-way delay (ms), per direction.
    #[arg(long, value_name = "MS")]
    pub delay_ms: Option<f64>,
    /// Jitter (ms): half-width for uniform, standard deviation for normal / pareto-normal.
    #[arg(long, value_name = "MS")]
    pub jitter_ms: Option<f64>,
    /// Jitter distribution.
    #[arg(long, value_enum, default_value_t = Distribution::Normal)]
    pub distribution: Distribution,
    /// Correlation of successive jitter draws, 0 ≤ c < 1.
    #[arg(long, default_value_t = 0.0)]
    pub correlation: f64,
    /// Replay a delay/loss trace CSV (`t_ms,delay_ms[,loss]`), looping.
    #[arg(long, value_name = "CSV")]
    pub trace: Option<PathBuf>,
    /// Bernoulli loss in percent (UDP only; TCP cannot lose bytes).
    #[arg(long, value_name = "PCT")]
    pub loss_pct: Option<f64>,
    /// Duplication in percent (UDP only).
    #[arg(long, value_name = "PCT")]
    pub duplicate_pct: Option<f64>,
    /// Rate limit in kbit/s per direction.
    #[arg(long, value_name = "KBIT")]
    pub rate_kbit: Option<f64>,
    /// Rate steps per direction, `AT_S:KBIT,…` (the first at 0; the last holds), e.g.
    /// `0:4000,20:800,40:4000`.
    #[arg(long, value_name = "STEPS")]
    pub rate_steps: Option<String>,
    /// Capacity from a Mahimahi packet-delivery trace (one ms timestamp per line, each
    /// 1500 bytes), looping; per direction.
    #[arg(long, value_name = "FILE")]
    pub rate_trace: Option<PathBuf>,
    /// Queue in front of the rate limit (bytes); full → tail drop (UDP) / back-pressure (TCP).
    #[arg(long, value_name = "BYTES")]
    pub queue_bytes: Option<u64>,
    /// Let UDP datagrams overtake each other (off: release order = arrival order).
    #[arg(long)]
    pub reorder: bool,
    /// Seed of all random processes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Loopback address for the HTTP control interface, e.g. 127.0.0.1:9901.
    #[arg(long, value_name = "ADDR")]
    pub control: Option<String>,
    /// Write a per-packet CSV log of the delay applied.
    #[arg(long, value_name = "FILE")]
    pub log: Option<PathBuf>,
    /// Scheduling of the relay's threads: `realtime` (SCHED_FIFO) releases on time
    /// when the cores are busy; `auto` uses it where permitted [default: auto, or the file's].
    #[arg(long, value_enum, value_name = "POLICY")]
    pub priority: Option<Priority>,
    /// Validate the configuration, print it and exit.
    #[arg(long)]
    pub check: bool,
}

/// Tools of the `netem` binary besides the relay.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Write a seeded, cellular-like Mahimahi packet-delivery trace: each second's
    /// capacity a log-normal AR(1) draw between the bounds, the same for a seed on any
    /// machine (see `netem/traces/README.md`).
    TraceGen(TraceGenArgs),
}

/// Flags of `netem trace-gen`.
#[derive(Debug, clap::Args)]
pub struct TraceGenArgs {
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Length and loop period, seconds.
    #[arg(long, default_value_t = 180)]
    pub seconds: u32,
    /// Lowest capacity, kbit/s.
    #[arg(long, default_value_t = 500.0)]
    pub min_kbit: f64,
    /// Highest capacity, kbit/s.
    #[arg(long, default_value_t = 5000.0)]
    pub max_kbit: f64,
    /// Correlation of successive seconds' log-capacity, 0 ≤ c < 1.
    #[arg(long, default_value_t = 0.7)]
    pub correlation: f64,
    /// Output file (default: standard output).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

impl TraceGenArgs {
    /// The generator's parameters.
    pub fn spec(&self) -> GenSpec {
        GenSpec {
            seed: self.seed,
            seconds: self.seconds,
            min_kbit: self.min_kbit,
            max_kbit: self.max_kbit,
            correlation: self.correlation,
        }
    }
}

fn invalid(origin: &str, field: impl Into<String>, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        origin: origin.to_string(),
        error: ProfileError {
            field: field.into(),
            message: message.into(),
        },
    }
}

fn parse_addr(origin: &str, field: &str, s: &str) -> Result<SocketAddr, ConfigError> {
    s.parse().map_err(|_| {
        invalid(
            origin,
            field,
            format!("{s:?} is not an address; expected IP:PORT, e.g. 127.0.0.1:7447"),
        )
    })
}

fn parse_proto(origin: &str, field: &str, s: &str) -> Result<Proto, ConfigError> {
    match s {
        "tcp" => Ok(Proto::Tcp),
        "udp" => Ok(Proto::Udp),
        _ => Err(invalid(origin, field, format!("{s:?}; allowed: tcp, udp"))),
    }
}

fn parse_control(origin: &str, s: &str) -> Result<SocketAddr, ConfigError> {
    let a = parse_addr(origin, "control", s)?;
    if !a.ip().is_loopback() {
        return Err(invalid(
            origin,
            "control",
            format!("{a} is not a loopback address; allowed: 127.0.0.0/8 or ::1"),
        ));
    }
    Ok(a)
}

/// Resolve relative trace paths (delay and rate traces) against the profile file's folder.
fn anchor_paths(p: &mut Option<RawProfile>, base: &Path) {
    let Some(p) = p else { return };
    let anchor = |path: &mut PathBuf| {
        if path.is_relative() {
            *path = base.join(&*path);
        }
    };
    if let Some(RawDelay::Trace { path, .. }) = &mut p.delay {
        anchor(path);
    }
    if let Some(path) = &mut p.rate_trace {
        anchor(path);
    }
}

/// Parse `--rate-steps AT_S:KBIT,…`.
fn parse_rate_steps(s: &str) -> Result<Vec<RawRateStep>, ConfigError> {
    s.split(',')
        .map(|step| {
            let pair = step.split_once(':').and_then(|(a, k)| {
                Some(RawRateStep {
                    at_s: a.trim().parse().ok()?,
                    kbit: k.trim().parse().ok()?,
                })
            });
            pair.ok_or_else(|| {
                invalid(
                    COMMAND_LINE,
                    "--rate-steps",
                    format!("{step:?} is not AT_S:KBIT; expected e.g. 0:4000,20:800,40:4000"),
                )
            })
        })
        .collect()
}

/// Origin named in errors about flags.
const COMMAND_LINE: &str = "command line";

impl Args {
    /// The impairment given by flags (None if no impairment flag was used).
    fn flag_profile(&self) -> Result<Option<RawProfile>, ConfigError> {
        let p = RawProfile {
            preset: self.preset.clone(),
            delay: self.flag_delay()?,
            loss: self.loss_pct.map(|l| RawLoss::Bernoulli { p: l / 100.0 }),
            duplicate: self.duplicate_pct.map(|d| d / 100.0),
            rate_kbit: self.rate_kbit,
            rate_steps: self
                .rate_steps
                .as_deref()
                .map(parse_rate_steps)
                .transpose()?,
            rate_trace: self.rate_trace.clone(),
            queue_bytes: self.queue_bytes,
            reorder: self.reorder.then_some(true),
            ..Default::default()
        };
        // Every field set above comes from an impairment flag.
        let any = p != RawProfile::default();
        Ok(any.then_some(p))
    }

    /// The delay given by `--trace` or `--delay-ms`/`--jitter-ms` (None if neither).
    fn flag_delay(&self) -> Result<Option<RawDelay>, ConfigError> {
        let o = COMMAND_LINE;
        match (self.delay_ms, self.jitter_ms) {
            (None, Some(_)) => Err(invalid(o, "--jitter-ms", "needs --delay-ms")),
            (Some(_), _) if self.trace.is_some() => {
                Err(invalid(o, "--delay-ms", "cannot be combined with --trace"))
            }
            (Some(d), None) => Ok(Some(RawDelay::Constant { ms: d })),
            (Some(d), Some(j)) => Ok(Some(self.jittered_delay(d, j))),
            (None, None) => Ok(self.trace.as_ref().map(|path| RawDelay::Trace {
                path: path.clone(),
                looping: true,
                period_ms: None,
            })),
        }
    }

    /// A delay of mean `d` and jitter `j` ms in the `--distribution` chosen.
    fn jittered_delay(&self, d: f64, j: f64) -> RawDelay {
        let c = self.correlation;
        match self.distribution {
            Distribution::Uniform => RawDelay::Uniform {
                min_ms: d - j,
                max_ms: d + j,
                correlation: c,
            },
            Distribution::Normal => RawDelay::Normal {
                mean_ms: d,
                jitter_ms: j,
                correlation: c,
            },
            Distribution::ParetoNormal => RawDelay::ParetoNormal {
                mean_ms: d,
                jitter_ms: j,
                correlation: c,
            },
        }
    }

    /// Turn flags (and the profile file they name) into a validated configuration.
    pub fn to_config(&self) -> Result<Config, ConfigError> {
        let mut cfg = match &self.profile {
            Some(path) => load_file(path, self.seed)?,
            None => Config::default(),
        };
        let o = COMMAND_LINE;
        let flags = self.flag_profile()?;
        if let Some(p) = &flags
            && self.links.is_empty()
        {
            override_links(&mut cfg.relay, p)?;
        }
        let profile = flags.unwrap_or_default();
        let base = cfg.relay.links.len();
        for (i, spec) in self.links.iter().enumerate() {
            let link = self.flag_link(spec, base + i, &profile)?;
            cfg.relay.links.push(link);
        }
        if let Some(c) = &self.control {
            cfg.control = Some(parse_control(o, c)?);
        }
        if self.log.is_some() {
            cfg.relay.log = self.log.clone();
        }
        if let Some(p) = self.priority {
            cfg.relay.priority = p;
        }
        check_names(o, &cfg.relay)?;
        if cfg.relay.links.is_empty() {
            return Err(ConfigError::NoLinks);
        }
        Ok(cfg)
    }

    /// The link of a `--link [NAME@]tcp|udp/LISTEN=UPSTREAM` flag, the `index`-th link.
    fn flag_link(
        &self,
        spec: &str,
        index: usize,
        profile: &RawProfile,
    ) -> Result<LinkConfig, ConfigError> {
        let o = COMMAND_LINE;
        let field = format!("--link {spec}");
        let (name, rest) = match spec.split_once('@') {
            Some((n, r)) => (n.to_string(), r),
            None => (format!("link{index}"), spec),
        };
        let Some((proto, addrs)) = rest.split_once('/') else {
            return Err(invalid(o, field, "expected [NAME@]tcp|udp/LISTEN=UPSTREAM"));
        };
        let Some((listen, upstream)) = addrs.split_once('=') else {
            return Err(invalid(o, field, "expected [NAME@]tcp|udp/LISTEN=UPSTREAM"));
        };
        let valid = profile.validate("").map_err(|error| ConfigError::Invalid {
            origin: o.into(),
            error,
        })?;
        Ok(LinkConfig {
            name,
            proto: parse_proto(o, &field, proto)?,
            listen: parse_addr(o, &field, listen)?,
            upstream: parse_addr(o, &field, upstream)?,
            forward: valid.clone(),
            reverse: valid,
            seed: self.seed.wrapping_add(1000 * index as u64),
        })
    }
}

/// Replace both directions' profiles of every link of the file with the flags' one.
fn override_links(cfg: &mut RelayConfig, p: &RawProfile) -> Result<(), ConfigError> {
    for (i, l) in cfg.links.iter_mut().enumerate() {
        l.forward =
            p.validate(&format!("link[{i}] (flags)"))
                .map_err(|error| ConfigError::Invalid {
                    origin: COMMAND_LINE.into(),
                    error,
                })?;
        l.reverse = l.forward.clone();
    }
    Ok(())
}

fn check_names(origin: &str, cfg: &RelayConfig) -> Result<(), ConfigError> {
    for (i, l) in cfg.links.iter().enumerate() {
        if l.name.is_empty()
            || !l
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(invalid(
                origin,
                format!("link[{i}].name"),
                format!("{:?}; allowed: letters, digits, - and _", l.name),
            ));
        }
        if cfg.links[..i].iter().any(|o| o.name == l.name) {
            return Err(invalid(
                origin,
                format!("link[{i}].name"),
                format!("{:?} is used twice; names must be unique", l.name),
            ));
        }
    }
    Ok(())
}

/// Load and validate a profile file.
pub fn load_file(path: &Path, default_seed: u64) -> Result<Config, ConfigError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
        path: p.clone(),
        error,
    })?;
    let base = path.parent().unwrap_or(Path::new("."));
    parse_file(&text, &p, base, default_seed)
}

/// Parse and validate profile-file text; `base` anchors relative trace paths.
pub fn parse_file(
    text: &str,
    origin: &str,
    base: &Path,
    default_seed: u64,
) -> Result<Config, ConfigError> {
    let raw: RawFile = toml::from_str(text).map_err(|e| ConfigError::Syntax {
        path: origin.to_string(),
        message: e.message().to_string() + &crate::profile::location(text, &e),
    })?;
    let seed = raw.seed.unwrap_or(default_seed);
    let mut defaults = raw.defaults;
    anchor_paths(&mut defaults, base);
    let defaults = defaults.unwrap_or_default();
    let mut links = Vec::new();
    for (i, mut l) in raw.link.into_iter().enumerate() {
        let at = format!("link[{i}]");
        anchor_paths(&mut l.both, base);
        anchor_paths(&mut l.forward, base);
        anchor_paths(&mut l.reverse, base);
        let both = defaults.overlay(&l.both.unwrap_or_default());
        let v = |dir: &str, p: &Option<RawProfile>| {
            both.overlay(p.as_ref().unwrap_or(&RawProfile::default()))
                .validate(&format!("{at}.{dir}"))
                .map_err(|error| ConfigError::Invalid {
                    origin: origin.to_string(),
                    error,
                })
        };
        links.push(LinkConfig {
            name: l.name.clone().unwrap_or_else(|| format!("link{i}")),
            proto: parse_proto(origin, &format!("{at}.proto"), &l.proto)?,
            listen: parse_addr(origin, &format!("{at}.listen"), &l.listen)?,
            upstream: parse_addr(origin, &format!("{at}.upstream"), &l.upstream)?,
            forward: v("forward", &l.forward)?,
            reverse: v("reverse", &l.reverse)?,
            seed: l.seed.unwrap_or(seed.wrapping_add(1000 * i as u64)),
        });
    }
    let control = raw
        .control
        .as_deref()
        .map(|c| parse_control(origin, c))
        .transpose()?;
    let relay = RelayConfig {
        links,
        log: raw
            .log
            .map(|l| if l.is_relative() { base.join(l) } else { l }),
        priority: raw.priority.unwrap_or_default(),
    };
    check_names(origin, &relay)?;
    let _ = PRESETS;
    Ok(Config { relay, control })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::delay::DelaySpec;
    use crate::rate::{Capacity, RateSpec};
    use std::time::Duration;

    const FILE: &str = r#"
control = "127.0.0.1:0"
seed = 9
[defaults]
preset = "rtt-400"

[[link]]
name = "zenoh"
proto = "tcp"
listen = "127.0.0.1:7447"
upstream = "127.0.0.1:17447"
[link.reverse]
preset = "radio"

[[link]]
proto = "udp"
listen = "127.0.0.1:7448"
upstream = "127.0.0.1:17448"
both = { delay = { kind = "constant", ms = 5 }, loss = { kind = "bernoulli", p = 0.01 } }
"#;

    #[test]
    fn the_secure_mode_example_is_the_readme_flags_relay() {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/secure/netem.toml");
        let config = |args: &[&str]| {
            let args = Args::try_parse_from([&["netem"], args].concat()).unwrap();
            format!("{:?}", args.to_config().unwrap())
        };
        assert_eq!(
            config(&["--profile", file]),
            config(&[
                "--link",
                "radio@tcp/10.0.0.2:7448=10.0.0.1:7447",
                "--preset",
                "radio",
                "--control",
                "127.0.0.1:9901"
            ]),
        );
    }

    #[test]
    fn profile_file_layers_defaults_both_and_direction() {
        let cfg = parse_file(FILE, "lab.toml", Path::new("."), 1).unwrap();
        assert_eq!(cfg.relay.links.len(), 2);
        let z = &cfg.relay.links[0];
        assert_eq!((z.name.as_str(), z.proto), ("zenoh", Proto::Tcp));
        assert_eq!(
            z.forward.delay,
            DelaySpec::Constant {
                delay: Duration::from_millis(200)
            }
        );
        assert!(matches!(z.reverse.delay, DelaySpec::Radio(_)));
        assert_eq!(z.seed, 9);
        let u = &cfg.relay.links[1];
        assert_eq!(u.name, "link1");
        assert_eq!(
            u.forward.delay,
            DelaySpec::Constant {
                delay: Duration::from_millis(5)
            }
        );
        assert_eq!(u.reverse.loss, crate::loss::LossSpec::Bernoulli { p: 0.01 });
        assert_eq!(cfg.relay.priority, Priority::Auto);
        let rt = FILE.replacen("seed = 9", "seed = 9\npriority = \"realtime\"", 1);
        let cfg = parse_file(&rt, "lab.toml", Path::new("."), 1).unwrap();
        assert_eq!(cfg.relay.priority, Priority::Realtime);
    }

    #[test]
    fn bad_profile_files_name_the_field_and_allowed_values() {
        let replace = |a: &str, b: &str| {
            parse_file(&FILE.replacen(a, b, 1), "lab.toml", Path::new("."), 1)
                .unwrap_err()
                .to_string()
        };
        let e = replace("proto = \"tcp\"", "proto = \"sctp\"");
        assert!(e.contains("link[0].proto") && e.contains("tcp, udp"), "{e}");
        let e = replace("preset = \"radio\"", "preset = \"sattelite\"");
        assert!(
            e.contains("link[0].reverse.preset") && e.contains("rtt-1000"),
            "{e}"
        );
        let e = replace("listen = \"127.0.0.1:7447\"", "listen = \"localhost\"");
        assert!(e.contains("link[0].listen") && e.contains("IP:PORT"), "{e}");
        let e = replace("control = \"127.0.0.1:0\"", "control = \"0.0.0.0:9901\"");
        assert!(e.contains("control") && e.contains("loopback"), "{e}");
        let e = replace("p = 0.01", "p = 1.01");
        assert!(
            e.contains("link[1].forward.loss.p") && e.contains("0 ≤ p ≤ 1"),
            "{e}"
        );
        let e = replace("seed = 9", "seed = 9\npriority = \"fast\"");
        assert!(
            e.contains("fast") && e.contains("realtime") && e.contains("normal"),
            "{e}"
        );
        let e = replace("seed = 9", "sede = 9");
        assert!(
            e.contains("sede") && e.contains("defaults") && e.contains("line 3"),
            "{e}"
        );
        let e = replace("kind = \"constant\"", "kind = \"fixed\"");
        assert!(
            e.contains("fixed") && e.contains("constant") && e.contains("pareto-normal"),
            "{e}"
        );
        let e = replace("name = \"zenoh\"", "name = \"link1\"");
        assert!(e.contains("used twice"), "{e}");
    }

    #[test]
    fn rate_traces_are_found_beside_the_profile_file_and_steps_layer() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("cell.up"), "1\n2\n").unwrap();
        let text = r#"
[defaults]
rate_steps = [{ at_s = 0, kbit = 4000 }, { at_s = 20, kbit = 800 }]
[[link]]
proto = "tcp"
listen = "127.0.0.1:0"
upstream = "127.0.0.1:1"
reverse = { rate_trace = "cell.up" }
"#;
        let cfg = parse_file(text, "lab.toml", dir.path(), 1).unwrap();
        let l = &cfg.relay.links[0];
        let cap = |p: &crate::Profile| p.rate.as_ref().unwrap().capacity.clone();
        assert!(matches!(cap(&l.forward), Capacity::Steps(_)));
        let Capacity::Trace(t) = cap(&l.reverse) else {
            panic!("reverse is not a trace")
        };
        assert_eq!(t.name(), dir.path().join("cell.up").display().to_string());
        let e = parse_file(
            &text.replace("cell.up", "missing.up"),
            "lab.toml",
            dir.path(),
            1,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("link[0].reverse.rate_trace") && e.contains("missing.up"),
            "{e}"
        );
    }

    #[test]
    fn rate_flags_give_steps_or_a_trace() {
        let parse = |extra: &[&str]| {
            let mut v = vec!["netem", "--link", "tcp/127.0.0.1:0=127.0.0.1:9"];
            v.extend_from_slice(extra);
            Args::try_parse_from(v).unwrap().to_config()
        };
        let cfg = parse(&["--rate-steps", "0:4000, 20:800,40:4000"]).unwrap();
        let Some(RateSpec {
            capacity: Capacity::Steps(steps),
            ..
        }) = &cfg.relay.links[0].reverse.rate
        else {
            panic!("no steps")
        };
        assert_eq!(steps.len(), 3);
        assert_eq!(steps[1].at, Duration::from_secs(20));
        let e = parse(&["--rate-steps", "0:4000,20"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--rate-steps") && e.contains("AT_S:KBIT"), "{e}");
        let e = parse(&["--rate-steps", "0:4000", "--rate-kbit", "5"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot be combined with rate_kbit"), "{e}");
        let e = parse(&["--rate-trace", "/nonexistent/t.up"])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("rate_trace") && e.contains("/nonexistent/t.up"),
            "{e}"
        );
    }

    #[test]
    fn flags_build_links_and_reject_bad_input() {
        let a = Args::try_parse_from([
            "netem",
            "--link",
            "z@udp/127.0.0.1:0=127.0.0.1:9",
            "--delay-ms",
            "100",
            "--jitter-ms",
            "10",
            "--distribution",
            "uniform",
            "--loss-pct",
            "2",
            "--control",
            "127.0.0.1:0",
        ])
        .unwrap();
        let cfg = a.to_config().unwrap();
        assert_eq!(cfg.relay.links[0].name, "z");
        assert_eq!(
            cfg.relay.links[0].forward.delay,
            DelaySpec::Uniform {
                min: Duration::from_millis(90),
                max: Duration::from_millis(110),
                correlation: 0.0
            }
        );
        assert_eq!(
            cfg.relay.links[0].reverse.loss,
            crate::loss::LossSpec::Bernoulli { p: 0.02 }
        );
        let err = |args: &[&str]| {
            let mut v = vec!["netem"];
            v.extend_from_slice(args);
            Args::try_parse_from(v)
                .unwrap()
                .to_config()
                .unwrap_err()
                .to_string()
        };
        assert!(err(&[]).contains("no links"));
        assert!(
            err(&["--link", "tcp:1.2.3.4:5"]).contains("PROTO")
                || err(&["--link", "tcp:1.2.3.4:5"]).contains("tcp|udp")
        );
        assert!(err(&["--link", "sctp/127.0.0.1:1=127.0.0.1:2"]).contains("tcp, udp"));
        assert!(
            err(&["--link", "tcp/127.0.0.1:1=127.0.0.1:2", "--preset", "x"]).contains("rtt-400")
        );
        assert!(
            err(&["--link", "tcp/127.0.0.1:1=127.0.0.1:2", "--jitter-ms", "3"])
                .contains("--delay-ms")
        );
        assert!(
            err(&[
                "--link",
                "tcp/127.0.0.1:1=127.0.0.1:2",
                "--correlation",
                "2",
                "--delay-ms",
                "1",
                "--jitter-ms",
                "1"
            ])
            .contains("correlation")
        );
        let e = Args::try_parse_from(["netem", "--distribution", "gauss"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("pareto-normal"), "{e}");
    }
}
