//! Profiles: the raw TOML/JSON shape, presets, and validation into [`Profile`].
//!
//! A direction profile (TOML shown; the same keys work in JSON):
//!
//! ```toml
//! preset = "radio"            # optional base: lan | radio | rtt-0 | rtt-200 | rtt-400 | rtt-600 | rtt-800 | rtt-1000
//! delay = { kind = "normal", mean_ms = 100, jitter_ms = 10, correlation = 0.25 }
//! loss = { kind = "gilbert-elliott", p = 0.01, r = 0.3, loss_good = 0.0, loss_bad = 1.0 }
//! duplicate = 0.0             # UDP only, probability 0..=1
//! rate_kbit = 20000           # optional link rate, or one of these two instead:
//! # rate_steps = [{ at_s = 0, kbit = 4000 }, { at_s = 20, kbit = 800 }, { at_s = 40, kbit = 4000 }]
//! # rate_trace = "cellular-example.up"   # Mahimahi packet-delivery trace, looping
//! queue_bytes = 262144        # queue in front of the rate limit (bytes not yet delivered)
//! limit_bytes = 67108864      # hard cap on bytes held in flight by the relay
//! reorder = false             # UDP only: let datagrams overtake each other
//! outages = [{ at_s = 10, duration_s = 3 }]
//! periodic_outage = { period_s = 60, duration_s = 2, offset_s = 30 }
//! seed = 7                    # optional, otherwise derived from the link seed
//! ```
//!
//! Delay kinds: `constant {ms}`, `uniform {min_ms, max_ms, correlation}`,
//! `normal {mean_ms, jitter_ms, correlation}`, `pareto-normal {mean_ms, jitter_ms,
//! correlation}`, `radio {min_ms, max_ms, median_ms, correlation_time_s,
//! spikes_per_min}`, `trace {path, loop, period_ms}`. Loss kinds: `none`,
//! `bernoulli {p}`, `gilbert-elliott {p, r, loss_good, loss_bad}`.
//!
//! The link capacity is at most one of `rate_kbit` (constant), `rate_steps` (times
//! since the profile was installed; the first at 0, increasing; the last step holds)
//! and `rate_trace` (a Mahimahi trace, see [`crate::mahimahi`]; relative paths in a
//! profile file are relative to that file, like delay traces). See [`crate::rate`]
//! for how each serves the queue. A profile layered over another (`defaults` → `both`
//! → direction) that sets any of the three replaces the other's rate entirely.
//!
//! **All delays in a profile are one-way, per direction.** Preset names give the
//! round trip: `rtt-400` is 200 ms each way; `radio` is 180–550 ms round trip, i.e.
//! each direction 90–275 ms one-way (the paper measured loop latency).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use serde::Deserialize;

use crate::delay::DelaySpec;
use crate::delay::radio::RadioSpec;
use crate::delay::trace::Trace;
use crate::loss::LossSpec;
use crate::mahimahi::DeliveryTrace;
use crate::outage::{Outage, OutageSchedule, PeriodicOutage};
use crate::rate::{Capacity, RateSpec, RateStep};

/// Preset names, as accepted by `preset = "…"` and `--preset`.
pub const PRESETS: &[&str] = &[
    "lan", "radio", "rtt-0", "rtt-200", "rtt-400", "rtt-600", "rtt-800", "rtt-1000",
];

/// Default queue in front of a rate limit.
pub const DEFAULT_QUEUE_BYTES: u64 = 256 * 1024;
/// Default cap on bytes in flight per direction.
pub const DEFAULT_LIMIT_BYTES: u64 = 64 * 1024 * 1024;

/// A profile value that is out of range or unknown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("field `{field}`: {message}")]
pub struct ProfileError {
    /// Dotted path of the field, e.g. `link[0].forward.delay.correlation`.
    pub field: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl ProfileError {
    fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Raw direction profile as written in TOML or JSON.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RawProfile {
    /// Base preset.
    pub preset: Option<String>,
    /// Delay process.
    pub delay: Option<RawDelay>,
    /// Loss model.
    pub loss: Option<RawLoss>,
    /// Duplication probability (UDP).
    pub duplicate: Option<f64>,
    /// Link rate in kbit/s.
    pub rate_kbit: Option<f64>,
    /// Link rate steps (instead of `rate_kbit`).
    pub rate_steps: Option<Vec<RawRateStep>>,
    /// Mahimahi packet-delivery trace (instead of `rate_kbit`).
    pub rate_trace: Option<PathBuf>,
    /// Queue in front of the rate limit.
    pub queue_bytes: Option<u64>,
    /// Hard cap on bytes held in flight.
    pub limit_bytes: Option<u64>,
    /// Allow UDP reordering.
    pub reorder: Option<bool>,
    /// One-shot outages.
    pub outages: Option<Vec<RawOutage>>,
    /// Repeating outage.
    pub periodic_outage: Option<RawPeriodicOutage>,
    /// Seed override.
    pub seed: Option<u64>,
}

/// Raw delay process.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
#[allow(missing_docs, reason = "fields are documented in the module docs")]
pub enum RawDelay {
    Constant {
        ms: f64,
    },
    Uniform {
        min_ms: f64,
        max_ms: f64,
        #[serde(default)]
        correlation: f64,
    },
    Normal {
        mean_ms: f64,
        jitter_ms: f64,
        #[serde(default)]
        correlation: f64,
    },
    ParetoNormal {
        mean_ms: f64,
        jitter_ms: f64,
        #[serde(default)]
        correlation: f64,
    },
    Radio {
        min_ms: Option<f64>,
        max_ms: Option<f64>,
        median_ms: Option<f64>,
        correlation_time_s: Option<f64>,
        spikes_per_min: Option<f64>,
    },
    Trace {
        path: PathBuf,
        #[serde(default = "yes", rename = "loop")]
        looping: bool,
        period_ms: Option<f64>,
    },
}

fn yes() -> bool {
    true
}

/// Raw loss model.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
#[allow(missing_docs, reason = "fields are documented in the module docs")]
pub enum RawLoss {
    None,
    Bernoulli {
        p: f64,
    },
    GilbertElliott {
        p: f64,
        r: f64,
        #[serde(default)]
        loss_good: f64,
        #[serde(default = "one")]
        loss_bad: f64,
    },
}

fn one() -> f64 {
    1.0
}

/// Raw one-shot outage.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs, reason = "fields are documented in the module docs")]
pub struct RawOutage {
    pub at_s: f64,
    pub duration_s: f64,
}

/// Raw rate step: `kbit` from `at_s` on.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs, reason = "fields are documented in the module docs")]
pub struct RawRateStep {
    pub at_s: f64,
    pub kbit: f64,
}

/// Raw repeating outage.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs, reason = "fields are documented in the module docs")]
pub struct RawPeriodicOutage {
    pub period_s: f64,
    pub duration_s: f64,
    #[serde(default)]
    pub offset_s: f64,
}

impl RawProfile {
    /// Fields set in `over` replace those in `self`.
    pub fn overlay(&self, over: &RawProfile) -> RawProfile {
        RawProfile {
            preset: over.preset.clone().or_else(|| self.preset.clone()),
            delay: over.delay.clone().or_else(|| self.delay.clone()),
            loss: over.loss.clone().or_else(|| self.loss.clone()),
            duplicate: over.duplicate.or(self.duplicate),
            // The capacity is one setting: whichever layer sets it sets all of it.
            rate_kbit: self.rate_layer(over).rate_kbit,
            rate_steps: self.rate_layer(over).rate_steps.clone(),
            rate_trace: self.rate_layer(over).rate_trace.clone(),
            queue_bytes: over.queue_bytes.or(self.queue_bytes),
            limit_bytes: over.limit_bytes.or(self.limit_bytes),
            reorder: over.reorder.or(self.reorder),
            outages: over.outages.clone().or_else(|| self.outages.clone()),
            periodic_outage: over
                .periodic_outage
                .clone()
                .or_else(|| self.periodic_outage.clone()),
            seed: over.seed.or(self.seed),
        }
    }

    /// Whichever of `self` and `over` gives the capacity (`over` when it sets any of it).
    fn rate_layer<'a>(&'a self, over: &'a RawProfile) -> &'a RawProfile {
        let sets = |p: &RawProfile| {
            p.rate_kbit.is_some() || p.rate_steps.is_some() || p.rate_trace.is_some()
        };
        if sets(over) { over } else { self }
    }

    /// Parse a direction profile from TOML, or JSON when the text starts with `{`.
    pub fn parse(text: &str) -> Result<Self, ProfileError> {
        parse_toml_or_json(text)
    }
}

/// Parse TOML, or JSON when the text starts with `{`.
fn parse_toml_or_json<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, ProfileError> {
    if text.trim_start().starts_with('{') {
        serde_json::from_str(text).map_err(|e| ProfileError::new("(json)", e.to_string()))
    } else {
        toml::from_str(text)
            .map_err(|e| ProfileError::new("(toml)", e.message().to_string() + &location(text, &e)))
    }
}

/// A rate change through the control interface: the capacity keys of a profile
/// (exactly one of them) and optionally the queue; step times count from the change.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RawRate {
    /// Constant rate in kbit/s.
    pub rate_kbit: Option<f64>,
    /// Rate steps.
    pub rate_steps: Option<Vec<RawRateStep>>,
    /// Mahimahi packet-delivery trace.
    pub rate_trace: Option<PathBuf>,
    /// Queue in front of the rate limit; unset keeps the direction's current one.
    pub queue_bytes: Option<u64>,
}

impl RawRate {
    /// Parse from TOML, or JSON when the text starts with `{`.
    pub fn parse(text: &str) -> Result<Self, ProfileError> {
        parse_toml_or_json(text)
    }

    /// Validate; `current_queue` is used when `queue_bytes` is unset.
    pub fn validate(&self, at: &str, current_queue: Option<u64>) -> Result<RateSpec, ProfileError> {
        let at = FieldPath(at.to_string());
        let capacity = validate_capacity(
            self.rate_kbit,
            self.rate_steps.as_deref(),
            self.rate_trace.as_deref(),
            &at,
        )?
        .ok_or_else(|| {
            ProfileError::new(
                at.of("rate_kbit"),
                "no rate given; give one of rate_kbit, rate_steps, rate_trace",
            )
        })?;
        Ok(RateSpec {
            capacity,
            queue_bytes: validate_queue(self.queue_bytes.or(current_queue), &at)?,
        })
    }
}

/// Where in `text` the TOML error `e` is, as ` (line N)` to append to its
/// message (empty where the parser gives no place).
pub fn location(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            format!(" (line {line})")
        }
        None => String::new(),
    }
}

/// A validated direction profile.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// Delay process.
    pub delay: DelaySpec,
    /// Loss model (UDP; ignored on TCP, which cannot lose bytes).
    pub loss: LossSpec,
    /// Duplication probability (UDP).
    pub duplicate: f64,
    /// Optional rate limit.
    pub rate: Option<RateSpec>,
    /// Cap on bytes held in flight.
    pub limit_bytes: u64,
    /// Allow UDP reordering.
    pub reorder: bool,
    /// Outages.
    pub outages: OutageSchedule,
    /// Seed override.
    pub seed: Option<u64>,
}

impl Profile {
    /// No impairment at all.
    pub fn passthrough() -> Self {
        Self {
            delay: DelaySpec::constant_ms(0.0),
            loss: LossSpec::None,
            duplicate: 0.0,
            rate: None,
            limit_bytes: DEFAULT_LIMIT_BYTES,
            reorder: false,
            outages: OutageSchedule::default(),
            seed: None,
        }
    }

    /// Short description for stats.
    pub fn describe(&self) -> String {
        let mut s = self.delay.describe();
        if self.loss != LossSpec::None {
            s += &format!(", loss {:.4}", self.loss.stationary_loss());
        }
        if let Some(r) = &self.rate {
            s += &format!(", rate {} queue {} B", r.capacity.describe(), r.queue_bytes);
        }
        s
    }
}

/// The raw profile of a preset (one-way values per direction).
pub fn preset(name: &str) -> Option<RawProfile> {
    let delay = match name {
        "lan" => RawDelay::Normal {
            mean_ms: 0.25,
            jitter_ms: 0.05,
            correlation: 0.0,
        },
        "radio" => {
            let r = RadioSpec::paper_one_way();
            RawDelay::Radio {
                min_ms: Some(r.min_ms),
                max_ms: Some(r.max_ms),
                median_ms: Some(r.median_ms),
                correlation_time_s: Some(r.correlation_time_s),
                spikes_per_min: Some(r.spikes_per_min),
            }
        }
        _ => {
            let rtt: f64 = name.strip_prefix("rtt-")?.parse().ok()?;
            if !PRESETS.contains(&name) {
                return None;
            }
            RawDelay::Constant { ms: rtt / 2.0 }
        }
    };
    Some(RawProfile {
        delay: Some(delay),
        ..RawProfile::default()
    })
}

fn check(field: &str, v: f64, ok: bool, allowed: &str) -> Result<f64, ProfileError> {
    if v.is_finite() && ok {
        Ok(v)
    } else {
        Err(ProfileError::new(
            field,
            format!("{v} is out of range; allowed: {allowed}"),
        ))
    }
}

fn ms(field: &str, v: f64) -> Result<Duration, ProfileError> {
    check(
        field,
        v,
        (0.0..=3_600_000.0).contains(&v),
        "0 ≤ ms ≤ 3600000",
    )
    .map(|v| Duration::from_secs_f64(v / 1e3))
}

fn corr(field: &str, v: f64) -> Result<f64, ProfileError> {
    check(field, v, (0.0..1.0).contains(&v), "0 ≤ correlation < 1")
}

fn prob(field: &str, v: f64) -> Result<f64, ProfileError> {
    check(
        field,
        v,
        (0.0..=1.0).contains(&v),
        "a probability 0 ≤ p ≤ 1",
    )
}

fn secs(field: &str, v: f64, allow_zero: bool) -> Result<Duration, ProfileError> {
    let ok = if allow_zero { v >= 0.0 } else { v > 0.0 } && v <= 1e7;
    check(
        field,
        v,
        ok,
        if allow_zero {
            "0 ≤ seconds ≤ 1e7"
        } else {
            "0 < seconds ≤ 1e7"
        },
    )
    .map(Duration::from_secs_f64)
}

/// Dotted path of a field under a prefix, as named in errors.
#[derive(Debug, Clone)]
struct FieldPath(String);

impl FieldPath {
    /// The path of `name` under this prefix.
    fn of(&self, name: &str) -> String {
        if self.0.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.0)
        }
    }

    /// The prefix of the fields inside `name`.
    fn sub(&self, name: &str) -> Self {
        Self(self.of(name))
    }
}

impl RawProfile {
    /// Validate; `at` is the field path prefix used in errors (e.g. `link[0].forward`).
    pub fn validate(&self, at: &str) -> Result<Profile, ProfileError> {
        let at = FieldPath(at.to_string());
        let raw = self.on_preset(&at)?;
        let rate = validate_rate(&raw, &at)?;
        let delay = validate_delay(
            raw.delay.unwrap_or(RawDelay::Constant { ms: 0.0 }),
            &at.sub("delay"),
        )?;
        let loss = validate_loss(raw.loss.unwrap_or(RawLoss::None), &at.sub("loss"))?;
        let duplicate = prob(&at.of("duplicate"), raw.duplicate.unwrap_or(0.0))?;
        let limit_bytes = validate_limit(raw.limit_bytes, &at)?;
        let once = validate_outages(raw.outages.as_deref().unwrap_or_default(), &at)?;
        let periodic = validate_periodic_outage(raw.periodic_outage.as_ref(), &at)?;
        Ok(Profile {
            delay,
            loss,
            duplicate,
            rate,
            limit_bytes,
            reorder: raw.reorder.unwrap_or(false),
            outages: OutageSchedule { once, periodic },
            seed: raw.seed,
        })
    }

    /// This profile's fields on top of its preset (if any), without the preset name.
    fn on_preset(&self, at: &FieldPath) -> Result<RawProfile, ProfileError> {
        let base = match &self.preset {
            Some(p) => preset(p).ok_or_else(|| {
                ProfileError::new(
                    at.of("preset"),
                    format!("unknown preset {p:?}; allowed: {}", PRESETS.join(", ")),
                )
            })?,
            None => RawProfile::default(),
        };
        Ok(base.overlay(&RawProfile {
            preset: None,
            ..self.clone()
        }))
    }
}

/// Validate a delay process; `d` is the path of the `delay` table.
fn validate_delay(raw: RawDelay, d: &FieldPath) -> Result<DelaySpec, ProfileError> {
    Ok(match raw {
        RawDelay::Constant { ms: v } => DelaySpec::Constant {
            delay: ms(&d.of("ms"), v)?,
        },
        RawDelay::Uniform {
            min_ms,
            max_ms,
            correlation,
        } => validate_uniform(min_ms, max_ms, correlation, d)?,
        RawDelay::Normal {
            mean_ms,
            jitter_ms,
            correlation,
        } => DelaySpec::Normal {
            mean: ms(&d.of("mean_ms"), mean_ms)?,
            jitter: ms(&d.of("jitter_ms"), jitter_ms)?,
            correlation: corr(&d.of("correlation"), correlation)?,
        },
        RawDelay::ParetoNormal {
            mean_ms,
            jitter_ms,
            correlation,
        } => DelaySpec::ParetoNormal {
            mean: ms(&d.of("mean_ms"), mean_ms)?,
            jitter: ms(&d.of("jitter_ms"), jitter_ms)?,
            correlation: corr(&d.of("correlation"), correlation)?,
        },
        RawDelay::Radio {
            min_ms,
            max_ms,
            median_ms,
            correlation_time_s,
            spikes_per_min,
        } => DelaySpec::Radio(validate_radio(
            min_ms,
            max_ms,
            median_ms,
            correlation_time_s,
            spikes_per_min,
            d,
        )?),
        RawDelay::Trace {
            path,
            looping,
            period_ms,
        } => DelaySpec::Trace(
            Trace::load(&path, looping, period_ms)
                .map_err(|e| ProfileError::new(d.of("path"), e.to_string()))?,
        ),
    })
}

/// Validate a uniform delay: both bounds in range, `max_ms ≥ min_ms`.
fn validate_uniform(
    min_ms: f64,
    max_ms: f64,
    correlation: f64,
    d: &FieldPath,
) -> Result<DelaySpec, ProfileError> {
    let min = ms(&d.of("min_ms"), min_ms)?;
    let max = ms(&d.of("max_ms"), max_ms)?;
    if max < min {
        return Err(ProfileError::new(
            d.of("max_ms"),
            format!("{max_ms} must be ≥ min_ms ({min_ms})"),
        ));
    }
    Ok(DelaySpec::Uniform {
        min,
        max,
        correlation: corr(&d.of("correlation"), correlation)?,
    })
}

/// Validate a radio delay, filling unset fields from the paper's one-way defaults.
fn validate_radio(
    min_ms: Option<f64>,
    max_ms: Option<f64>,
    median_ms: Option<f64>,
    correlation_time_s: Option<f64>,
    spikes_per_min: Option<f64>,
    d: &FieldPath,
) -> Result<RadioSpec, ProfileError> {
    let def = RadioSpec::paper_one_way();
    let min = min_ms.unwrap_or(def.min_ms);
    let max = max_ms.unwrap_or(def.max_ms);
    ms(&d.of("min_ms"), min)?;
    ms(&d.of("max_ms"), max)?;
    if max <= min {
        return Err(ProfileError::new(
            d.of("max_ms"),
            format!("{max} must be > min_ms ({min})"),
        ));
    }
    let median = median_ms.unwrap_or(min + 0.325 * (max - min));
    check(
        &d.of("median_ms"),
        median,
        median > min && median < max,
        "min_ms < median_ms < max_ms",
    )?;
    let tau = correlation_time_s.unwrap_or(def.correlation_time_s);
    check(
        &d.of("correlation_time_s"),
        tau,
        (0.05..=3600.0).contains(&tau),
        "0.05 ≤ seconds ≤ 3600",
    )?;
    let spikes = spikes_per_min.unwrap_or(def.spikes_per_min);
    check(
        &d.of("spikes_per_min"),
        spikes,
        (0.0..=600.0).contains(&spikes),
        "0 ≤ spikes_per_min ≤ 600",
    )?;
    Ok(RadioSpec {
        min_ms: min,
        max_ms: max,
        median_ms: median,
        correlation_time_s: tau,
        spikes_per_min: spikes,
    })
}

/// Validate a loss model; `l` is the path of the `loss` table.
fn validate_loss(raw: RawLoss, l: &FieldPath) -> Result<LossSpec, ProfileError> {
    Ok(match raw {
        RawLoss::None => LossSpec::None,
        RawLoss::Bernoulli { p } => LossSpec::Bernoulli {
            p: prob(&l.of("p"), p)?,
        },
        RawLoss::GilbertElliott {
            p,
            r,
            loss_good,
            loss_bad,
        } => LossSpec::GilbertElliott {
            p: prob(&l.of("p"), p)?,
            r: prob(&l.of("r"), r)?,
            loss_good: prob(&l.of("loss_good"), loss_good)?,
            loss_bad: prob(&l.of("loss_bad"), loss_bad)?,
        },
    })
}

/// Validate the queue (checked even without a rate) and the optional rate limit.
fn validate_rate(raw: &RawProfile, at: &FieldPath) -> Result<Option<RateSpec>, ProfileError> {
    let queue_bytes = validate_queue(raw.queue_bytes, at)?;
    let capacity = validate_capacity(
        raw.rate_kbit,
        raw.rate_steps.as_deref(),
        raw.rate_trace.as_deref(),
        at,
    )?;
    Ok(capacity.map(|capacity| RateSpec {
        capacity,
        queue_bytes,
    }))
}

/// Validate the queue size, defaulting to [`DEFAULT_QUEUE_BYTES`].
fn validate_queue(queue_bytes: Option<u64>, at: &FieldPath) -> Result<u64, ProfileError> {
    let queue_bytes = queue_bytes.unwrap_or(DEFAULT_QUEUE_BYTES);
    if queue_bytes < 1500 {
        return Err(ProfileError::new(
            at.of("queue_bytes"),
            format!("{queue_bytes} is too small; allowed: ≥ 1500"),
        ));
    }
    Ok(queue_bytes)
}

/// A rate in kbit/s, as bits per second.
fn kbit(field: &str, k: f64) -> Result<f64, ProfileError> {
    check(
        field,
        k,
        (1.0..=100_000_000.0).contains(&k),
        "1 ≤ kbit/s ≤ 100000000",
    )
    .map(|k| k * 1e3)
}

/// Validate the capacity: at most one of `rate_kbit`, `rate_steps`, `rate_trace`.
fn validate_capacity(
    rate_kbit: Option<f64>,
    rate_steps: Option<&[RawRateStep]>,
    rate_trace: Option<&std::path::Path>,
    at: &FieldPath,
) -> Result<Option<Capacity>, ProfileError> {
    let given: Vec<&str> = [
        ("rate_kbit", rate_kbit.is_some()),
        ("rate_steps", rate_steps.is_some()),
        ("rate_trace", rate_trace.is_some()),
    ]
    .iter()
    .filter(|(_, set)| *set)
    .map(|(name, _)| *name)
    .collect();
    if let [first, second, ..] = given.as_slice() {
        return Err(ProfileError::new(
            at.of(second),
            format!(
                "cannot be combined with {first}; give one of rate_kbit, rate_steps, rate_trace"
            ),
        ));
    }
    if let Some(k) = rate_kbit {
        return Ok(Some(Capacity::Constant {
            bits_per_s: kbit(&at.of("rate_kbit"), k)?,
        }));
    }
    if let Some(steps) = rate_steps {
        return validate_steps(steps, at).map(|s| Some(Capacity::Steps(s.into())));
    }
    if let Some(path) = rate_trace {
        let trace = DeliveryTrace::load(path)
            .map_err(|e| ProfileError::new(at.of("rate_trace"), e.to_string()))?;
        return Ok(Some(Capacity::Trace(trace)));
    }
    Ok(None)
}

/// Validate rate steps: at least one, the first at 0, times strictly increasing.
fn validate_steps(steps: &[RawRateStep], at: &FieldPath) -> Result<Vec<RateStep>, ProfileError> {
    if steps.is_empty() {
        return Err(ProfileError::new(
            at.of("rate_steps"),
            "no steps; give at least one, e.g. [{ at_s = 0, kbit = 4000 }]",
        ));
    }
    let mut out: Vec<RateStep> = Vec::with_capacity(steps.len());
    for (i, s) in steps.iter().enumerate() {
        let field = |name: &str| at.of(&format!("rate_steps[{i}].{name}"));
        let t = secs(&field("at_s"), s.at_s, true)?;
        match out.last() {
            None if !t.is_zero() => {
                return Err(ProfileError::new(
                    field("at_s"),
                    format!(
                        "{} must be 0: the first step starts when the profile is installed",
                        s.at_s
                    ),
                ));
            }
            Some(prev) if t <= prev.at => {
                return Err(ProfileError::new(
                    field("at_s"),
                    format!(
                        "{} must be > rate_steps[{}].at_s ({}); step times strictly increase",
                        s.at_s,
                        i - 1,
                        steps[i - 1].at_s
                    ),
                ));
            }
            _ => {}
        }
        out.push(RateStep {
            at: t,
            bits_per_s: kbit(&field("kbit"), s.kbit)?,
        });
    }
    Ok(out)
}

/// Validate the cap on bytes in flight, defaulting to [`DEFAULT_LIMIT_BYTES`].
fn validate_limit(limit_bytes: Option<u64>, at: &FieldPath) -> Result<u64, ProfileError> {
    let limit_bytes = limit_bytes.unwrap_or(DEFAULT_LIMIT_BYTES);
    if !(65_536..=1 << 34).contains(&limit_bytes) {
        return Err(ProfileError::new(
            at.of("limit_bytes"),
            format!("{limit_bytes} is out of range; allowed: 65536 ≤ bytes ≤ 17179869184"),
        ));
    }
    Ok(limit_bytes)
}

/// Validate the one-shot outages.
fn validate_outages(outages: &[RawOutage], at: &FieldPath) -> Result<Vec<Outage>, ProfileError> {
    outages
        .iter()
        .enumerate()
        .map(|(i, o)| {
            Ok(Outage {
                at: secs(&at.of(&format!("outages[{i}].at_s")), o.at_s, true)?,
                duration: secs(
                    &at.of(&format!("outages[{i}].duration_s")),
                    o.duration_s,
                    false,
                )?,
            })
        })
        .collect()
}

/// Validate the repeating outage: it must be shorter than its period.
fn validate_periodic_outage(
    raw: Option<&RawPeriodicOutage>,
    at: &FieldPath,
) -> Result<Option<PeriodicOutage>, ProfileError> {
    let Some(p) = raw else {
        return Ok(None);
    };
    let period = secs(&at.of("periodic_outage.period_s"), p.period_s, false)?;
    let duration = secs(&at.of("periodic_outage.duration_s"), p.duration_s, false)?;
    if duration >= period {
        return Err(ProfileError::new(
            at.of("periodic_outage.duration_s"),
            format!("{} must be < period_s ({})", p.duration_s, p.period_s),
        ));
    }
    let offset = secs(&at.of("periodic_outage.offset_s"), p.offset_s, true)?;
    Ok(Some(PeriodicOutage {
        period,
        duration,
        offset,
    }))
}

/// Shared, immutable validated profile.
pub type SharedProfile = Arc<Profile>;

#[cfg(test)]
mod tests;
