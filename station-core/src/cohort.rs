//! The cohort file: participants' parameters of the simulated operator
//! ([`crate::operator`]), each field with its range, read from TOML and
//! checked with errors that name the field and what is allowed.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// Declares [`Participant`] from its numeric fields, each written once with
/// its docs, range and unit: the struct, [`FIELDS`], the ranges the cohort
/// file is checked against, [`Participant::fields`],
/// [`Participant::FIELD_NAMES`] and [`Participant::field_mut`].
macro_rules! participant {
    ($($(#[doc = $doc:literal])* $field:ident: [$lo:expr, $hi:expr] $unit:literal;)*) => {
        /// One participant's parameters. Every field is checked against the range
        /// [`Cohort::parse`] names.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct Participant {
            /// A name, unique in its cohort.
            pub name: String,
            $($(#[doc = $doc])* pub $field: f64,)*
        }

        /// How many numeric fields a participant has.
        pub const FIELDS: usize = [$(stringify!($field)),*].len();

        /// Each numeric field with its allowed range and unit.
        const RANGES: [(&str, f64, f64, &str); FIELDS] = [$((stringify!($field), $lo, $hi, $unit)),*];

        impl Participant {
            /// The numeric fields, in the order of [`Participant::FIELD_NAMES`].
            pub fn fields(&self) -> [f64; FIELDS] {
                [$(self.$field),*]
            }

            /// The names of the numeric fields, in the order of [`Participant::fields`].
            pub const FIELD_NAMES: [&str; FIELDS] = [$(stringify!($field)),*];

            /// The numeric field called `name`, to change it (calibration).
            pub fn field_mut(&mut self, name: &str) -> Option<&mut f64> {
                match name {
                    $(stringify!($field) => Some(&mut self.$field),)*
                    _ => None,
                }
            }
        }
    };
}

participant! {
    /// τ_r: from seeing to acting, s.
    reaction_time: [0.05, 0.6] "s";
    /// Time constant of the hands' first-order lag, s.
    neuromuscular_lag: [0.02, 0.5] "s";
    /// The near point's distance ahead of the eye, m.
    near_distance: [2.0, 20.0] "m";
    /// The far point's time headway, s (at least 8 m ahead).
    far_time: [0.5, 4.0] "s";
    /// k_far: road-wheel angle per radian of the far point's motion.
    k_far: [0.0, 5.0] "";
    /// k_near: road-wheel angle per radian of the near point's motion.
    k_near: [0.0, 5.0] "";
    /// k_I: road-wheel angle per second per radian of near-point angle.
    k_integral: [0.0, 10.0] "1/s";
    /// σ of the motor noise, rad/√s of road-wheel angle.
    motor_noise: [0.0, 0.5] "rad/√s";
    /// Preferred speed where the road allows, m/s.
    cruise_speed: [2.0, 40.0] "m/s";
    /// Preferred lateral acceleration in turns, m/s².
    lateral_accel: [0.5, 8.0] "m/s²";
    /// Smoothed lane error tolerated before slowing down, m.
    error_tolerance: [0.05, 3.0] "m";
    /// How strongly an error above tolerance lowers the speed.
    caution: [0.0, 10.0] "";
    /// α: how strongly the perceived lag lowers the gains, 1/s: steering
    /// gains are divided by 1 + α·τ_s, the pedal gain by 1 + α·τ_p.
    delay_adaptation: [0.0, 10.0] "1/s";
    /// Pedal per m/s of speed error.
    pedal_gain: [0.01, 2.0] "per m/s";
    /// β: how much of the perceived steering lag τ_s the internal model
    /// predicts ahead.
    prediction: [0.0, 1.5] "";
    /// ε: the internal model's error in the car's yaw response (0: exact,
    /// 0.2: it expects 20 % more turning than the car gives).
    model_error: [-0.9, 2.0] "";
    /// σ_m: how far the internal model's heading estimate wanders, rad per
    /// second of prediction horizon.
    model_noise: [0.0, 1.0] "rad/s";
    /// γ: how much the far point's headway grows per second of τ_s.
    far_time_per_delay: [0.0, 5.0] "";
    /// κ: how strongly the perceived pedal lag lowers the wanted speed,
    /// 1/s: the speed is divided by 1 + κ·τ_p.
    speed_adaptation: [0.0, 10.0] "1/s";
}

impl Participant {
    /// The allowed range of the numeric field called `name`.
    pub fn range(name: &str) -> Option<(f64, f64)> {
        RANGES
            .iter()
            .find(|(field, ..)| *field == name)
            .map(|(_, lo, hi, _)| (*lo, *hi))
    }
}

/// A group of participants, as read from a cohort file (TOML):
///
/// ```toml
/// [[participants]]
/// name = "P1"
/// reaction_time = 0.2          # s
/// neuromuscular_lag = 0.1      # s
/// near_distance = 7.0          # m
/// far_time = 1.6               # s
/// k_far = 0.6
/// k_near = 0.4
/// k_integral = 0.8             # 1/s
/// motor_noise = 0.02           # rad/√s
/// cruise_speed = 13.0          # m/s
/// lateral_accel = 3.0          # m/s²
/// error_tolerance = 0.4        # m
/// caution = 1.5
/// delay_adaptation = 0.5       # 1/s
/// pedal_gain = 0.25            # per m/s
/// prediction = 0.7
/// model_error = 0.1
/// model_noise = 0.05           # rad/s
/// far_time_per_delay = 0.5
/// speed_adaptation = 0.4       # 1/s
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cohort {
    /// The participants, 1 ..= 100.
    pub participants: Vec<Participant>,
}

/// Why a cohort file was refused.
#[derive(Debug, thiserror::Error)]
pub enum CohortError {
    /// The file could not be read.
    #[error("cannot read cohort file {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not TOML of the cohort format (the message names key and line).
    #[error("cohort file {path}: {source}")]
    Parse {
        /// The file.
        path: String,
        /// What the parser says.
        source: Box<toml::de::Error>,
    },
    /// A value is out of its range.
    #[error("{field}: is {value}; allowed: {allowed}")]
    Invalid {
        /// Path of the field, e.g. `participants[3].reaction_time`.
        field: String,
        /// The value given.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// No participant of that name.
    #[error("no participant {name} in the cohort; there are {known}")]
    Unknown {
        /// The name asked for.
        name: String,
        /// The names there are.
        known: String,
    },
}

impl Cohort {
    /// The default cohort: nine participants of varied reaction, gains,
    /// noise, speed and caution (`cohort/default.toml`).
    #[allow(
        clippy::expect_used,
        reason = "the built-in file is checked by a test, so it cannot fail for users"
    )]
    pub fn default_cohort() -> Self {
        Self::parse(include_str!("../cohort/default.toml")).expect("the built-in cohort is valid")
    }

    /// Reads and checks a cohort file.
    pub fn load(path: &Path) -> Result<Self, CohortError> {
        let text = std::fs::read_to_string(path).map_err(|source| CohortError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse_named(&text, &path.display().to_string())
    }

    /// Parses and checks a cohort given as text.
    pub fn parse(text: &str) -> Result<Self, CohortError> {
        Self::parse_named(text, "<text>")
    }

    fn parse_named(text: &str, path: &str) -> Result<Self, CohortError> {
        let cohort: Self = toml::from_str(text).map_err(|source| CohortError::Parse {
            path: path.to_owned(),
            source: Box::new(source),
        })?;
        cohort.validate()?;
        Ok(cohort)
    }

    /// Checks every field's range and that names are unique.
    pub fn validate(&self) -> Result<(), CohortError> {
        let n = self.participants.len();
        if !(1..=100).contains(&n) {
            return Err(CohortError::Invalid {
                field: "participants".to_owned(),
                value: format!("{n} participants"),
                allowed: "1 ..= 100 participants".to_owned(),
            });
        }
        for (i, p) in self.participants.iter().enumerate() {
            let name_ok = !p.name.is_empty()
                && p.name.len() <= 64
                && p.name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
            if !name_ok {
                return Err(CohortError::Invalid {
                    field: format!("participants[{i}].name"),
                    value: format!("{:?}", p.name),
                    allowed: "1 ..= 64 of A–Z, a–z, 0–9, '-', '_'".to_owned(),
                });
            }
            if self.participants[..i].iter().any(|q| q.name == p.name) {
                return Err(CohortError::Invalid {
                    field: format!("participants[{i}].name"),
                    value: format!("{:?}", p.name),
                    allowed: "a name no earlier participant has".to_owned(),
                });
            }
            for ((field, lo, hi, unit), value) in RANGES.iter().zip(p.fields()) {
                if !(value.is_finite() && (*lo..=*hi).contains(&value)) {
                    return Err(CohortError::Invalid {
                        field: format!("participants[{i}].{field}"),
                        value: format!("{value} {unit}").trim_end().to_owned(),
                        allowed: format!("{lo} ..= {hi} {unit}").trim_end().to_owned(),
                    });
                }
            }
        }
        Ok(())
    }

    /// The participant called `name`.
    pub fn participant(&self, name: &str) -> Result<&Participant, CohortError> {
        self.participants
            .iter()
            .find(|p| p.name == name)
            .ok_or_else(|| CohortError::Unknown {
                name: name.to_owned(),
                known: self
                    .participants
                    .iter()
                    .map(|p| p.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]

    use super::*;

    #[test]
    fn the_default_cohort_has_nine_distinct_valid_participants() {
        let cohort = Cohort::default_cohort();
        assert_eq!(cohort.participants.len(), 9);
        cohort.validate().unwrap();
        let reactions: Vec<f64> = cohort
            .participants
            .iter()
            .map(|p| p.reaction_time)
            .collect();
        assert!(
            reactions.iter().any(|r| *r != reactions[0]),
            "{reactions:?}"
        );
        assert_eq!(cohort.participant("P3").unwrap().name, "P3");
    }

    #[test]
    fn bad_cohorts_name_the_field_and_the_allowed_values() {
        let text = include_str!("../cohort/default.toml");
        let broken = text.replacen("reaction_time = 0.2\n", "reaction_time = 1.5\n", 1);
        let e = Cohort::parse(&broken).unwrap_err().to_string();
        assert_eq!(
            e,
            "participants[0].reaction_time: is 1.5 s; allowed: 0.05 ..= 0.6 s"
        );
        let e = Cohort::parse(&text.replacen("k_far", "k_farr", 1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("k_farr"), "{e}");
        let e = Cohort::parse(&text.replacen("name = \"P2\"", "name = \"P1\"", 1))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("participants[1].name"), "{e}");
        let e = Cohort::default_cohort()
            .participant("P10")
            .unwrap_err()
            .to_string();
        assert!(e.contains("P10") && e.contains("P1, P2"), "{e}");
    }
}
