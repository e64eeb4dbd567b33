//! # netem-core — the impairment core of netem, sans-IO
//!
//! What netem does to a link, as functions of `now` and the packets given
//! to it, with no socket, clock or thread: the relay (`netem`) and the
//! lock-step lab (`ptgc-lab`) run the same code. netem's crate docs give
//! the semantics (one-way delays, presets, TCP and UDP).
//!
//! - [`delay`]: delay processes — constant, uniform, normal, pareto-normal
//!   (correlated through a Gaussian copula that keeps the marginal exact),
//!   [`delay::radio`] (time-correlated, bounded, with spikes) and [`delay::trace`] (CSV
//!   replay, looping).
//! - [`loss`]: Bernoulli and Gilbert–Elliott.
//! - [`rate`]: link capacity and a bounded queue; constant, stepped or a
//!   looping [`mahimahi`] packet-delivery trace (`mm-link`'s byte
//!   accounting, and the seeded generator of cellular-like traces).
//! - [`outage`]: one-shot and periodic windows.
//! - [`impair`]: all of them for one direction ([`impair::Impairment`]).
//! - [`profile`]: a direction's profile as TOML or JSON, its presets, and
//!   errors that name the field and the allowed values.

pub mod delay;
pub mod impair;
pub mod loss;
pub mod mahimahi;
pub mod outage;
pub mod profile;
pub mod rate;

pub use profile::{Profile, ProfileError, RawProfile};
