//! The field rules shared by encode and decode.

use crate::{FieldError, Id};

/// Joins a parent path and a field name: `field("command", "throttle")`.
pub(crate) fn field(parent: &str, name: &str) -> String {
    format!("{parent}.{name}")
}

/// `value` must be finite and within `min ..= max`.
pub(crate) fn in_range(path: &str, value: f64, min: f64, max: f64) -> Result<(), FieldError> {
    finite(path, value)?;
    if !(min..=max).contains(&value) {
        return Err(FieldError::OutOfRange {
            field: path.to_owned(),
            value,
            min,
            max,
        });
    }
    Ok(())
}

/// `value` must be finite.
pub(crate) fn finite(path: &str, value: f64) -> Result<(), FieldError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(FieldError::NotFinite {
            field: path.to_owned(),
            value,
        })
    }
}

/// An unsigned integer field must lie within `min ..= max`.
pub(crate) fn int_in_range(path: &str, value: u64, min: u64, max: u64) -> Result<(), FieldError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(FieldError::OutOfRange {
            field: path.to_owned(),
            value: value as f64,
            min: min as f64,
            max: max as f64,
        })
    }
}

/// A list or byte string must hold `1 ..= max` elements.
pub(crate) fn length(path: &str, len: usize, max: usize) -> Result<(), FieldError> {
    if len == 0 {
        return Err(FieldError::Empty {
            field: path.to_owned(),
        });
    }
    at_most(path, len, max)
}

/// A list or string may hold at most `max` elements.
pub(crate) fn at_most(path: &str, len: usize, max: usize) -> Result<(), FieldError> {
    if len > max {
        return Err(FieldError::TooLong {
            field: path.to_owned(),
            len,
            max,
        });
    }
    Ok(())
}

/// A required identifier.
pub(crate) fn id(path: &str, raw: String) -> Result<Id, FieldError> {
    Id::new(raw).map_err(|reason| FieldError::BadIdentifier {
        field: path.to_owned(),
        reason,
    })
}

/// An identifier that may be absent, written as the empty string.
pub(crate) fn optional_id(path: &str, raw: String) -> Result<Option<Id>, FieldError> {
    if raw.is_empty() {
        Ok(None)
    } else {
        id(path, raw).map(Some)
    }
}

/// A protobuf enum field. `known` maps each specified wire value to its
/// domain value and gives `None` for the `…_UNSPECIFIED` zero, which means
/// the field was left out.
pub(crate) fn enum_field<W: TryFrom<i32>, T>(
    path: &str,
    raw: i32,
    known: impl FnOnce(W) -> Option<T>,
) -> Result<T, FieldError> {
    match W::try_from(raw) {
        Ok(value) => known(value).ok_or_else(|| FieldError::Missing {
            field: path.to_owned(),
        }),
        Err(_) => Err(FieldError::UnknownEnum {
            field: path.to_owned(),
            value: raw,
        }),
    }
}

/// A required sub-message.
pub(crate) fn required<T>(path: &str, value: Option<T>) -> Result<T, FieldError> {
    value.ok_or_else(|| FieldError::Missing {
        field: path.to_owned(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_the_field_and_the_bounds() {
        let error = in_range("command.throttle", 1.5, 0.0, 1.0).unwrap_err();
        assert_eq!(
            error.to_string(),
            "command.throttle is 1.5, outside 0 ..= 1"
        );
        let error = in_range("command.brake", f64::NAN, 0.0, 1.0).unwrap_err();
        assert_eq!(
            error.to_string(),
            "command.brake is NaN, not a finite number"
        );
        let error = in_range("x", f64::INFINITY, 0.0, 1.0).unwrap_err();
        assert!(matches!(error, FieldError::NotFinite { .. }));
    }

    #[test]
    fn checks_lengths() {
        assert!(length("l", 1, 1).is_ok());
        assert!(matches!(length("l", 0, 1), Err(FieldError::Empty { .. })));
        assert!(matches!(
            length("l", 2, 1),
            Err(FieldError::TooLong { len: 2, max: 1, .. })
        ));
    }
}
