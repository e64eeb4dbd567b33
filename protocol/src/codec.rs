//! The one encode/decode pair: every sample is a versioned `Envelope`.

use prost::Message as _;

use crate::wire::envelope::Body;
use crate::{
    Announce, Command, ControlReply, ControlRequest, DecodeError, FieldError, Guidance, Heartbeat,
    VehicleState, VideoFrame, VideoReport, wire,
};

/// The protocol's major version: decoders reject any other.
pub const VERSION_MAJOR: u32 = 1;
/// The protocol's minor version: minor versions only add fields.
pub const VERSION_MINOR: u32 = 6;
/// The largest video payload, in bytes.
pub const MAX_VIDEO_PAYLOAD_BYTES: usize = 4 << 20;
/// The largest encoded message, in bytes: a full video payload plus headroom.
pub const MAX_MESSAGE_BYTES: usize = MAX_VIDEO_PAYLOAD_BYTES + (64 << 10);

/// A message of the protocol: validated on encode and on decode.
pub trait Message: Sized {
    /// The message's name in errors and logs.
    const NAME: &'static str;

    /// Checks the message against the protocol's rules and encodes it in a
    /// versioned envelope.
    fn encode(&self) -> Result<Vec<u8>, FieldError>;

    /// Decodes an envelope that must carry this message, and checks it.
    fn decode(bytes: &[u8]) -> Result<Self, DecodeError>;
}

fn body_name(body: &Body) -> &'static str {
    match body {
        Body::Command(_) => Command::NAME,
        Body::VehicleState(_) => VehicleState::NAME,
        Body::VideoFrame(_) => VideoFrame::NAME,
        Body::Guidance(_) => Guidance::NAME,
        Body::ControlRequest(_) => ControlRequest::NAME,
        Body::ControlReply(_) => ControlReply::NAME,
        Body::Heartbeat(_) => Heartbeat::NAME,
        Body::VideoReport(_) => VideoReport::NAME,
        Body::Announce(_) => Announce::NAME,
    }
}

fn encode_body(body: Body) -> Vec<u8> {
    wire::Envelope {
        version: Some(wire::Version {
            major: VERSION_MAJOR,
            minor: VERSION_MINOR,
        }),
        body: Some(body),
    }
    .encode_to_vec()
}

fn decode_body(bytes: &[u8]) -> Result<Body, DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::TooLarge {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    let envelope = wire::Envelope::decode(bytes)?;
    let version = envelope.version.ok_or(DecodeError::MissingVersion)?;
    if version.major != VERSION_MAJOR {
        return Err(DecodeError::UnsupportedVersion {
            major: version.major,
            minor: version.minor,
        });
    }
    envelope.body.ok_or(DecodeError::Empty)
}

macro_rules! message {
    ($ty:ident, $name:literal, $variant:ident, validate: $validate:expr) => {
        impl Message for $ty {
            const NAME: &'static str = $name;

            fn encode(&self) -> Result<Vec<u8>, FieldError> {
                $validate(self)?;
                Ok(encode_body(Body::$variant(self.to_wire())))
            }

            fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
                match decode_body(bytes)? {
                    Body::$variant(raw) => {
                        let message = $ty::from_wire(raw)?;
                        $validate(&message)?;
                        Ok(message)
                    }
                    other => Err(DecodeError::UnexpectedMessage {
                        expected: $name,
                        found: body_name(&other),
                    }),
                }
            }
        }
    };
}

/// For messages whose every rule is structural (checked by `from_wire`).
fn structural<T>(_: &T) -> Result<(), FieldError> {
    Ok(())
}

message!(Command, "Command", Command, validate: Command::validate);
message!(VehicleState, "VehicleState", VehicleState, validate: VehicleState::validate);
message!(VideoFrame, "VideoFrame", VideoFrame, validate: VideoFrame::validate);
message!(Guidance, "Guidance", Guidance, validate: Guidance::validate);
message!(ControlRequest, "ControlRequest", ControlRequest, validate: ControlRequest::validate);
message!(ControlReply, "ControlReply", ControlReply, validate: ControlReply::validate);
message!(Heartbeat, "Heartbeat", Heartbeat, validate: structural);
message!(VideoReport, "VideoReport", VideoReport, validate: VideoReport::validate);
message!(Announce, "Announce", Announce, validate: Announce::validate);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Id, StationStamp};

    fn command() -> Command {
        Command {
            station_id: Id::new("station").unwrap(),
            seq: 1,
            station_stamp: StationStamp::from_nanos(5),
            steering: 0.1,
            throttle: 0.2,
            brake: 0.0,
            echo: None,
            e_stop: false,
            deadman: true,
            lease: None,
            reverse: false,
        }
    }

    fn envelope(major: u32, body: Option<Body>) -> Vec<u8> {
        wire::Envelope {
            version: Some(wire::Version { major, minor: 3 }),
            body,
        }
        .encode_to_vec()
    }

    #[test]
    fn rejects_an_unknown_major_version() {
        let bytes = envelope(2, Some(Body::Command(command().to_wire())));
        assert_eq!(
            Command::decode(&bytes),
            Err(DecodeError::UnsupportedVersion { major: 2, minor: 3 })
        );
        let message = Command::decode(&bytes).unwrap_err().to_string();
        assert_eq!(
            message,
            "protocol version 2.3 is not supported (this build speaks 1.6)"
        );
    }

    #[test]
    fn accepts_a_newer_minor_version() {
        let bytes = envelope(VERSION_MAJOR, Some(Body::Command(command().to_wire())));
        assert_eq!(Command::decode(&bytes), Ok(command()));
    }

    #[test]
    fn rejects_an_envelope_without_version_or_body() {
        let no_version = wire::Envelope {
            version: None,
            body: Some(Body::Command(command().to_wire())),
        }
        .encode_to_vec();
        assert_eq!(
            Command::decode(&no_version),
            Err(DecodeError::MissingVersion)
        );
        assert_eq!(Command::decode(&envelope(1, None)), Err(DecodeError::Empty));
        assert_eq!(Command::decode(&[]), Err(DecodeError::MissingVersion));
    }

    #[test]
    fn rejects_the_wrong_message() {
        let bytes = command().encode().unwrap();
        assert_eq!(
            Heartbeat::decode(&bytes),
            Err(DecodeError::UnexpectedMessage {
                expected: "Heartbeat",
                found: "Command",
            })
        );
    }

    #[test]
    fn rejects_oversized_input_before_parsing() {
        let bytes = vec![0; MAX_MESSAGE_BYTES + 1];
        assert!(matches!(
            Command::decode(&bytes),
            Err(DecodeError::TooLarge { .. })
        ));
    }

    #[test]
    fn rejects_truncated_and_garbage_input() {
        let bytes = command().encode().unwrap();
        let truncated = &bytes[..bytes.len() - 1];
        assert!(matches!(
            Command::decode(truncated),
            Err(DecodeError::Malformed(_))
        ));
        let mut trailing = bytes.clone();
        trailing.push(0xff);
        assert!(matches!(
            Command::decode(&trailing),
            Err(DecodeError::Malformed(_))
        ));
    }

    #[test]
    fn names_missing_and_unknown_enum_values() {
        let state = wire::VehicleState {
            vehicle_id: "car1".to_owned(),
            world_from_vehicle: Some(wire::Pose2::default()),
            mode: 7,
            safety: wire::SafetyState::Nominal.into(),
            ..wire::VehicleState::default()
        };
        let bytes = envelope(1, Some(Body::VehicleState(state.clone())));
        let error = VehicleState::decode(&bytes).unwrap_err().to_string();
        assert_eq!(
            error,
            "invalid message: vehicle_state.mode has the unknown value 7"
        );
        let unset = wire::VehicleState { mode: 0, ..state };
        let bytes = envelope(1, Some(Body::VehicleState(unset)));
        let error = VehicleState::decode(&bytes).unwrap_err().to_string();
        assert_eq!(error, "invalid message: vehicle_state.mode is missing");
    }

    #[test]
    fn validates_on_encode_as_on_decode() {
        let mut bad = command();
        bad.throttle = f64::NAN;
        let error = bad.encode().unwrap_err();
        assert_eq!(
            error.to_string(),
            "command.throttle is NaN, not a finite number"
        );
        let raw = envelope(1, Some(Body::Command(bad.to_wire())));
        let decoded = Command::decode(&raw).unwrap_err();
        assert_eq!(decoded.to_string(), format!("invalid message: {error}"));
    }
}
