//! Identifiers of vehicles, stations and cameras.

use std::fmt;

/// The longest identifier, in bytes.
const MAX_LEN: usize = 64;

/// A vehicle, station or camera name: 1..=64 characters of `[A-Za-z0-9_-]`,
/// so it is always one safe chunk of a Zenoh key expression.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Id(String);

/// Why a string is not an [`Id`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IdError {
    /// The string is empty.
    #[error("it is empty")]
    Empty,
    /// The string is longer than 64 bytes.
    #[error("it is {0} bytes long, more than 64")]
    TooLong(usize),
    /// The string holds a character outside `[A-Za-z0-9_-]`.
    #[error("it contains {0:?}; only A-Z, a-z, 0-9, '_' and '-' are allowed")]
    BadChar(char),
}

impl Id {
    /// Checks `name` and wraps it.
    pub fn new(name: impl Into<String>) -> Result<Self, IdError> {
        let name = name.into();
        if name.is_empty() {
            return Err(IdError::Empty);
        }
        if name.len() > MAX_LEN {
            return Err(IdError::TooLong(name.len()));
        }
        if let Some(bad) = name
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
        {
            return Err(IdError::BadChar(bad));
        }
        Ok(Self(name))
    }

    /// The identifier as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for Id {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for Id {
    type Err = IdError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_key_safe_names() {
        assert_eq!(Id::new("car_01-A").unwrap().as_str(), "car_01-A");
        assert!(Id::new("x".repeat(64)).is_ok());
    }

    #[test]
    fn rejects_names_that_would_break_a_key_expression() {
        assert_eq!(Id::new(""), Err(IdError::Empty));
        assert_eq!(Id::new("x".repeat(65)), Err(IdError::TooLong(65)));
        for bad in ["a/b", "car*", "**", "$x", "a b", "é"] {
            assert!(matches!(Id::new(bad), Err(IdError::BadChar(_))), "{bad}");
        }
    }
}
