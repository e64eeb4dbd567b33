//! Errors of the codec. Every rejection names what was wrong.

/// A value that breaks the protocol's rules, with the path of the field
/// (`command.throttle`, `guidance.trajectories[2].points[0].t_s`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FieldError {
    /// A required field is absent.
    #[error("{field} is missing")]
    Missing {
        /// Path of the field.
        field: String,
    },
    /// A floating-point field is NaN or infinite.
    #[error("{field} is {value}, not a finite number")]
    NotFinite {
        /// Path of the field.
        field: String,
        /// The value received.
        value: f64,
    },
    /// A numeric field lies outside its allowed range.
    #[error("{field} is {value}, outside {min} ..= {max}")]
    OutOfRange {
        /// Path of the field.
        field: String,
        /// The value received.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// A string, byte or list field is longer than allowed.
    #[error("{field} has {len} elements, more than the {max} allowed")]
    TooLong {
        /// Path of the field.
        field: String,
        /// Its length.
        len: usize,
        /// Largest allowed length.
        max: usize,
    },
    /// A list or byte field that must not be empty is empty.
    #[error("{field} is empty")]
    Empty {
        /// Path of the field.
        field: String,
    },
    /// An enum field holds a value this build does not know.
    #[error("{field} has the unknown value {value}")]
    UnknownEnum {
        /// Path of the field.
        field: String,
        /// The raw value received.
        value: i32,
    },
    /// An identifier is not 1..=64 characters of `[A-Za-z0-9_-]`.
    #[error("{field} is not a valid identifier: {reason}")]
    BadIdentifier {
        /// Path of the field.
        field: String,
        /// What is wrong with it.
        reason: crate::IdError,
    },
    /// Fields that are each valid but disagree with each other.
    #[error("{field}: {reason}")]
    Inconsistent {
        /// Path of the field.
        field: String,
        /// What disagrees.
        reason: String,
    },
}

/// Why bytes could not be decoded into a message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// The input exceeds [`crate::MAX_MESSAGE_BYTES`].
    #[error("message is {len} bytes, more than the {max} allowed")]
    TooLarge {
        /// Bytes received.
        len: usize,
        /// Largest allowed size.
        max: usize,
    },
    /// The bytes are not a valid protobuf `Envelope`.
    #[error("malformed envelope: {0}")]
    Malformed(#[from] prost::DecodeError),
    /// The envelope carries no protocol version.
    #[error("envelope has no protocol version")]
    MissingVersion,
    /// The envelope's major version is not this build's.
    #[error(
        "protocol version {major}.{minor} is not supported (this build speaks {}.{})",
        crate::VERSION_MAJOR,
        crate::VERSION_MINOR
    )]
    UnsupportedVersion {
        /// Major version received.
        major: u32,
        /// Minor version received.
        minor: u32,
    },
    /// The envelope holds no message, or one this build does not know.
    #[error("envelope carries no message this build knows")]
    Empty,
    /// The envelope holds a different message than the one asked for.
    #[error("expected a {expected} message, got a {found}")]
    UnexpectedMessage {
        /// The message asked for.
        expected: &'static str,
        /// The message found.
        found: &'static str,
    },
    /// The message breaks a field rule.
    #[error("invalid message: {0}")]
    Invalid(#[from] FieldError),
}
