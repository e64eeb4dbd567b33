//! Video: the frames (in parts, with the camera's calibration and pose) and
//! the station's report of the parts that arrived.

use crate::validate::{enum_field, field, finite, id, in_range, int_in_range, length, required};
use crate::{FieldError, Id, StationStamp, VehicleStamp, wire};

use super::{LeaseToken, token_to_wire};

/// Largest video frame edge, in pixels.
const MAX_FRAME_EDGE: u32 = 8192;
/// Largest focal length, in pixels per pixel of [`MAX_FRAME_EDGE`].
const MAX_FOCAL_PER_EDGE: f64 = 100.0;
/// Most rungs of a video rate ladder.
const MAX_RATE_RUNGS: u64 = 64;
/// Farthest the camera may sit from the vehicle frame's origin, per axis, in metres.
const MAX_CAMERA_OFFSET_M: f64 = 100.0;

/// How a video frame's payload is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VideoCodec {
    /// H.264, Annex-B byte stream, one access unit per frame.
    H264,
}

/// A pinhole camera model, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraIntrinsics {
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

/// A pose in 3-D: position in metres, roll/pitch/yaw in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose3 {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// z, m.
    pub z: f64,
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Yaw, rad.
    pub yaw: f64,
}

/// One encoded camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoFrame {
    /// Which camera.
    pub camera_id: Id,
    /// Increases by one per frame of this camera.
    pub seq: u64,
    /// When the image was captured, on the vehicle's clock.
    pub capture_stamp: VehicleStamp,
    /// The payload's encoding.
    pub codec: VideoCodec,
    /// The frame decodes on its own (an IDR frame).
    pub key_frame: bool,
    /// Width, pixels, 1 ..= 8192.
    pub width: u32,
    /// Height, pixels, 1 ..= 8192.
    pub height: u32,
    /// The camera model.
    pub intrinsics: CameraIntrinsics,
    /// Where the camera sits on the vehicle.
    pub vehicle_from_camera: Pose3,
    /// The encoded frame, 1 byte ..= [`crate::MAX_VIDEO_PAYLOAD_BYTES`];
    /// where the frame is sent in parts, this part's bytes.
    pub payload: Vec<u8>,
    /// Which part of the frame this is, `0 ..< parts`.
    pub part: u32,
    /// How many parts the frame is sent in, 1 ..= [`MAX_VIDEO_PARTS`].
    pub parts: u32,
    /// How the vehicle sends its video now, where it says.
    pub rate: Option<VideoRate>,
}

/// The most parts a video frame is sent in.
pub const MAX_VIDEO_PARTS: u32 = 4096;

/// What the vehicle's congestion control decided for its video.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VideoRate {
    /// What it estimates the link delivers, bit/s (0: not yet known).
    pub link_estimate_bps: u32,
    /// The encoder's target, bit/s.
    pub target_bps: u32,
    /// The rung of the ladder in use, 0 the lowest, `< rungs`.
    pub rung: u32,
    /// How many rungs the ladder has.
    pub rungs: u32,
    /// The queueing delay it estimates towards the station, ms.
    pub queue_delay_ms: u32,
}

impl std::fmt::Display for VideoRate {
    /// The one line the station's summary, its window and the vehicle's log
    /// show: `link 1200 kbit/s, target 800 kbit/s, rung 3 of 5, queue 12 ms`
    /// (the rung counted from 1).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "link {:.0} kbit/s, target {:.0} kbit/s, rung {} of {}, queue {} ms",
            f64::from(self.link_estimate_bps) / 1e3,
            f64::from(self.target_bps) / 1e3,
            self.rung + 1,
            self.rungs,
            self.queue_delay_ms
        )
    }
}

impl VideoFrame {
    pub(crate) fn from_wire(raw: wire::VideoFrame) -> Result<Self, FieldError> {
        let codec = enum_field("video_frame.codec", raw.codec, |codec| match codec {
            wire::VideoCodec::H264 => Some(VideoCodec::H264),
            wire::VideoCodec::Unspecified => None,
        })?;
        let k = required("video_frame.intrinsics", raw.intrinsics)?;
        let p = required("video_frame.vehicle_from_camera", raw.vehicle_from_camera)?;
        Ok(Self {
            camera_id: id("video_frame.camera_id", raw.camera_id)?,
            seq: raw.seq,
            capture_stamp: VehicleStamp::from_nanos(raw.capture_stamp_ns),
            codec,
            key_frame: raw.key_frame,
            width: raw.width,
            height: raw.height,
            intrinsics: CameraIntrinsics {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
            },
            vehicle_from_camera: Pose3 {
                x: p.x_m,
                y: p.y_m,
                z: p.z_m,
                roll: p.roll_rad,
                pitch: p.pitch_rad,
                yaw: p.yaw_rad,
            },
            payload: raw.payload,
            part: raw.part,
            // A 1.0 or 1.1 sender sends whole frames.
            parts: raw.parts.max(1),
            rate: raw.rate.map(|r| VideoRate {
                link_estimate_bps: r.link_estimate_bps,
                target_bps: r.target_bps,
                rung: r.rung,
                rungs: r.rungs,
                queue_delay_ms: r.queue_delay_ms,
            }),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        int_in_range(
            "video_frame.parts",
            self.parts.into(),
            1,
            MAX_VIDEO_PARTS.into(),
        )?;
        int_in_range(
            "video_frame.part",
            self.part.into(),
            0,
            u64::from(self.parts) - 1,
        )?;
        if let Some(rate) = &self.rate {
            int_in_range(
                "video_frame.rate.rungs",
                rate.rungs.into(),
                1,
                MAX_RATE_RUNGS,
            )?;
            int_in_range(
                "video_frame.rate.rung",
                rate.rung.into(),
                0,
                u64::from(rate.rungs) - 1,
            )?;
        }
        let edge = u64::from(MAX_FRAME_EDGE);
        int_in_range("video_frame.width", self.width.into(), 1, edge)?;
        int_in_range("video_frame.height", self.height.into(), 1, edge)?;
        let k = &self.intrinsics;
        let max_focal = MAX_FOCAL_PER_EDGE * f64::from(MAX_FRAME_EDGE);
        in_range(
            "video_frame.intrinsics.fx",
            k.fx,
            f64::MIN_POSITIVE,
            max_focal,
        )?;
        in_range(
            "video_frame.intrinsics.fy",
            k.fy,
            f64::MIN_POSITIVE,
            max_focal,
        )?;
        in_range(
            "video_frame.intrinsics.cx",
            k.cx,
            0.0,
            f64::from(self.width),
        )?;
        in_range(
            "video_frame.intrinsics.cy",
            k.cy,
            0.0,
            f64::from(self.height),
        )?;
        let p = &self.vehicle_from_camera;
        for (name, value) in [("x_m", p.x), ("y_m", p.y), ("z_m", p.z)] {
            in_range(
                &field("video_frame.vehicle_from_camera", name),
                value,
                -MAX_CAMERA_OFFSET_M,
                MAX_CAMERA_OFFSET_M,
            )?;
        }
        for (name, value) in [
            ("roll_rad", p.roll),
            ("pitch_rad", p.pitch),
            ("yaw_rad", p.yaw),
        ] {
            finite(&field("video_frame.vehicle_from_camera", name), value)?;
        }
        length(
            "video_frame.payload",
            self.payload.len(),
            crate::MAX_VIDEO_PAYLOAD_BYTES,
        )
    }

    pub(crate) fn to_wire(&self) -> wire::VideoFrame {
        let k = &self.intrinsics;
        let p = &self.vehicle_from_camera;
        wire::VideoFrame {
            camera_id: self.camera_id.to_string(),
            seq: self.seq,
            capture_stamp_ns: self.capture_stamp.as_nanos(),
            codec: match self.codec {
                VideoCodec::H264 => wire::VideoCodec::H264.into(),
            },
            key_frame: self.key_frame,
            width: self.width,
            height: self.height,
            intrinsics: Some(wire::CameraIntrinsics {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
            }),
            vehicle_from_camera: Some(wire::Pose3 {
                x_m: p.x,
                y_m: p.y,
                z_m: p.z,
                roll_rad: p.roll,
                pitch_rad: p.pitch,
                yaw_rad: p.yaw,
            }),
            payload: self.payload.clone(),
            part: self.part,
            parts: self.parts,
            rate: self.rate.map(|r| wire::VideoRate {
                link_estimate_bps: r.link_estimate_bps,
                target_bps: r.target_bps,
                rung: r.rung,
                rungs: r.rungs,
                queue_delay_ms: r.queue_delay_ms,
            }),
        }
    }
}

/// When one part of a video frame reached the station.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PartArrival {
    /// The frame's sequence number.
    pub seq: u64,
    /// The part.
    pub part: u32,
    /// When it arrived, on the station's clock.
    pub arrival: StationStamp,
    /// Its payload length, bytes.
    pub bytes: u32,
}

/// The most arrivals one [`VideoReport`] carries.
pub const MAX_REPORT_ARRIVALS: usize = 1024;

/// Station → vehicle: when the parts of the video arrived, so the vehicle
/// can tell what the link delivers.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoReport {
    /// Who sends it.
    pub station_id: Id,
    /// Which camera's video.
    pub camera_id: Id,
    /// The token of the lease the station holds, if any.
    pub lease: Option<LeaseToken>,
    /// 1 ..= [`MAX_REPORT_ARRIVALS`] parts.
    pub arrivals: Vec<PartArrival>,
}

impl VideoReport {
    pub(crate) fn from_wire(raw: wire::VideoReport) -> Result<Self, FieldError> {
        Ok(Self {
            station_id: id("video_report.station_id", raw.station_id)?,
            camera_id: id("video_report.camera_id", raw.camera_id)?,
            lease: LeaseToken::new(raw.lease_token),
            arrivals: raw
                .arrivals
                .into_iter()
                .map(|a| PartArrival {
                    seq: a.seq,
                    part: a.part,
                    arrival: StationStamp::from_nanos(a.arrival_ns),
                    bytes: a.bytes,
                })
                .collect(),
        })
    }

    /// Checks the message against the protocol's rules, as encode and
    /// decode do.
    pub fn validate(&self) -> Result<(), FieldError> {
        length(
            "video_report.arrivals",
            self.arrivals.len(),
            MAX_REPORT_ARRIVALS,
        )?;
        for (i, a) in self.arrivals.iter().enumerate() {
            let at = format!("video_report.arrivals[{i}]");
            int_in_range(
                &field(&at, "part"),
                a.part.into(),
                0,
                u64::from(MAX_VIDEO_PARTS) - 1,
            )?;
            int_in_range(
                &field(&at, "bytes"),
                a.bytes.into(),
                1,
                crate::MAX_VIDEO_PAYLOAD_BYTES as u64,
            )?;
        }
        Ok(())
    }

    pub(crate) fn to_wire(&self) -> wire::VideoReport {
        wire::VideoReport {
            station_id: self.station_id.to_string(),
            camera_id: self.camera_id.to_string(),
            lease_token: token_to_wire(self.lease),
            arrivals: self
                .arrivals
                .iter()
                .map(|a| wire::PartArrival {
                    seq: a.seq,
                    part: a.part,
                    arrival_ns: a.arrival.as_nanos(),
                    bytes: a.bytes,
                })
                .collect(),
        }
    }
}
