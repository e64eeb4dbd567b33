//! Low-latency H.264 encoding of camera images with OpenH264.
//!
//! Constrained-baseline profile (no B-frames, CAVLC), one slice, bitrate rate control
//! without frame skipping, an IDR every `idr_interval` frames and on request. Each call to
//! [`H264Encoder::encode`] returns exactly one access unit in Annex-B byte-stream format
//! (start codes `00 00 00 01`); an IDR access unit carries SPS and PPS in front, so a
//! decoder can join the stream at any key frame.

use openh264::OpenH264API;
use openh264::Timestamp;
use openh264::encoder::{
    BitRate, Complexity, Encoder, EncoderConfig, FrameRate, FrameType, IntraFramePeriod, Profile,
    QpRange, RateControlMode, UsageType,
};
use openh264::formats::{RgbSliceU8, YUVBuffer};

use super::CameraError;
use super::image::{RgbImage, byte_len};

/// Largest frame OpenH264 encodes (its level 5.2 limit), either orientation.
const MAX_LONG_SIDE: u32 = 3840;
const MAX_SHORT_SIDE: u32 = 2160;

/// Encoder parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderSettings {
    /// Target bitrate in bits per second (rate control: OpenH264's bitrate mode).
    pub bitrate_bps: u32,
    /// Nominal frame rate in Hz; the rate control spends `bitrate_bps / fps` bits per frame.
    pub fps: f32,
    /// An IDR frame every this many frames (counted from the last IDR, whether periodic or
    /// requested); 0 disables periodic IDRs (the first frame and requests still give one).
    pub idr_interval: u32,
    /// OpenH264 worker threads: 1 (default) for one slice and the lowest latency per frame,
    /// 0 lets OpenH264 choose.
    pub threads: u16,
}

impl Default for EncoderSettings {
    /// 2 Mbit/s, 20 fps, an IDR every 40 frames (2 s), one thread.
    fn default() -> Self {
        Self {
            bitrate_bps: 2_000_000,
            fps: 20.0,
            idr_interval: 40,
            threads: 1,
        }
    }
}

impl EncoderSettings {
    fn validate(&self) -> Result<(), CameraError> {
        if self.bitrate_bps == 0 || i32::try_from(self.bitrate_bps).is_err() {
            return Err(CameraError::InvalidSettings(format!(
                "bitrate must be in 1..=2147483647 bit/s, got {}",
                self.bitrate_bps
            )));
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 240.0) {
            return Err(CameraError::InvalidSettings(format!(
                "fps must be in (0, 240], got {}",
                self.fps
            )));
        }
        Ok(())
    }
}

/// One encoded frame: a complete H.264 access unit, Annex-B.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EncodedFrame {
    /// NAL units with start codes. Empty only if the encoder skipped the frame, which the
    /// configuration (frame skipping off) is meant to prevent.
    pub data: Vec<u8>,
    /// Whether this access unit is an IDR (decodable on its own, SPS/PPS included).
    pub key_frame: bool,
}

/// H.264 encoder for images of one fixed size.
pub struct H264Encoder {
    width: u32,
    height: u32,
    settings: EncoderSettings,
    encoder: Encoder,
    yuv: YUVBuffer,
    frames_encoded: u64,
    frames_since_idr: u32,
    key_frame_requested: bool,
}

impl std::fmt::Debug for H264Encoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("H264Encoder")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("settings", &self.settings)
            .field("frames_encoded", &self.frames_encoded)
            .field("frames_since_idr", &self.frames_since_idr)
            .field("key_frame_requested", &self.key_frame_requested)
            .finish_non_exhaustive()
    }
}

fn encoder_error(e: openh264::Error) -> CameraError {
    CameraError::Encoder(e.to_string())
}

impl H264Encoder {
    /// An encoder for `width × height` RGB images.
    ///
    /// # Errors
    /// [`CameraError::InvalidSize`] for zero, odd (4:2:0 needs even sizes) or too large
    /// sizes; [`CameraError::InvalidSettings`]; [`CameraError::Encoder`] if OpenH264 fails.
    pub fn new(width: u32, height: u32, settings: EncoderSettings) -> Result<Self, CameraError> {
        let reason = if width == 0 || height == 0 {
            Some("width and height must be non-zero")
        } else if !width.is_multiple_of(2) || !height.is_multiple_of(2) {
            Some("H.264 4:2:0 needs even width and height")
        } else if width.max(height) > MAX_LONG_SIDE || width.min(height) > MAX_SHORT_SIDE {
            Some("OpenH264 encodes at most 3840x2160")
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(CameraError::InvalidSize {
                width,
                height,
                reason,
            });
        }
        settings.validate()?;
        let config = EncoderConfig::new()
            .usage_type(UsageType::CameraVideoRealTime)
            .profile(Profile::Baseline)
            .complexity(Complexity::Low)
            .rate_control_mode(RateControlMode::Bitrate)
            .bitrate(BitRate::from_bps(settings.bitrate_bps))
            .max_frame_rate(FrameRate::from_hz(settings.fps))
            // Every call must give a frame: a skipped frame is a frozen picture at the station.
            .skip_frames(false)
            // IDRs are placed by this wrapper (periodic and on request), not by OpenH264.
            .intra_frame_period(IntraFramePeriod::from_num_frames(0))
            .scene_change_detect(false)
            .qp(QpRange::new(10, 45))
            .num_threads(settings.threads);
        let encoder =
            Encoder::with_api_config(OpenH264API::from_source(), config).map_err(encoder_error)?;
        Ok(Self {
            width,
            height,
            settings,
            encoder,
            yuv: YUVBuffer::new(width as usize, height as usize),
            frames_encoded: 0,
            frames_since_idr: 0,
            key_frame_requested: false,
        })
    }

    /// The settings this encoder was built with.
    #[must_use]
    pub fn settings(&self) -> &EncoderSettings {
        &self.settings
    }

    /// Frames encoded so far.
    #[must_use]
    pub fn frames_encoded(&self) -> u64 {
        self.frames_encoded
    }

    /// Sets the rate control's target from the next frame on, without a key
    /// frame (the congestion control changes it often).
    ///
    /// # Errors
    /// [`CameraError::InvalidSettings`] for 0 or a bitrate beyond `i32`;
    /// [`CameraError::Encoder`] if OpenH264 refuses it.
    pub fn set_bitrate(&mut self, bitrate_bps: u32) -> Result<(), CameraError> {
        let settings = EncoderSettings {
            bitrate_bps,
            ..self.settings
        };
        settings.validate()?;
        if self.frames_encoded == 0 {
            // OpenH264 is set up lazily on the first frame: rebuild instead.
            *self = Self::new(self.width, self.height, settings)?;
            return Ok(());
        }
        // OpenH264 refuses a target above the layer's maximum (set from the
        // level it chose for the first target), so the maximum moves first on
        // the way up and last on the way down; it is twice the target, room
        // for the rate control's own swings.
        let target = i32::try_from(bitrate_bps).unwrap_or(i32::MAX);
        let steps = [
            (
                openh264_sys2::ENCODER_OPTION_MAX_BITRATE,
                openh264_sys2::SPATIAL_LAYER_0,
                target.saturating_mul(2),
            ),
            (
                openh264_sys2::ENCODER_OPTION_BITRATE,
                openh264_sys2::SPATIAL_LAYER_ALL,
                target,
            ),
        ];
        let up = bitrate_bps > self.settings.bitrate_bps;
        for (option, layer, value) in if up { steps } else { [steps[1], steps[0]] } {
            let mut info = openh264_sys2::SBitrateInfo {
                iLayer: layer,
                iBitrate: value,
            };
            // SAFETY: the encoder is initialised (a frame was encoded), and
            // both options take a pointer to an SBitrateInfo, which lives
            // across the call; OpenH264 copies what it needs.
            #[expect(
                unsafe_code,
                reason = "the openh264 crate has no safe call to change the bitrate of a running encoder"
            )]
            let status = unsafe {
                self.encoder
                    .raw_api()
                    .set_option(option, std::ptr::addr_of_mut!(info).cast())
            };
            if status != 0 {
                return Err(CameraError::Encoder(format!(
                    "OpenH264 refused the bitrate {bitrate_bps} bit/s (option {option}, status {status})"
                )));
            }
        }
        self.settings = settings;
        Ok(())
    }

    /// Makes the next encoded frame an IDR (a station joined or lost packets).
    pub fn request_key_frame(&mut self) {
        self.key_frame_requested = true;
    }

    /// Encodes one image into one access unit.
    ///
    /// # Errors
    /// [`CameraError::SizeMismatch`] when the image is not the encoder's size (or its data
    /// length is wrong); [`CameraError::Encoder`] when OpenH264 fails.
    pub fn encode(&mut self, image: &RgbImage) -> Result<EncodedFrame, CameraError> {
        if image.width != self.width
            || image.height != self.height
            || image.data.len() != byte_len(self.width, self.height)
        {
            return Err(CameraError::SizeMismatch {
                expected_width: self.width,
                expected_height: self.height,
                got_width: image.width,
                got_height: image.height,
                got_len: image.data.len(),
            });
        }
        self.yuv.read_rgb8(RgbSliceU8::new(
            &image.data,
            (self.width as usize, self.height as usize),
        ));

        let periodic =
            self.settings.idr_interval > 0 && self.frames_since_idr >= self.settings.idr_interval;
        // The first frame is an IDR anyway, and OpenH264 is initialised lazily on it.
        if self.frames_encoded > 0 && (self.key_frame_requested || periodic) {
            self.encoder.force_intra_frame();
        }
        // Nominal time stamps keep OpenH264's rate control on the configured frame rate.
        let stamp_ms =
            (self.frames_encoded as f64 * 1000.0 / f64::from(self.settings.fps)).round() as u64;
        let stream = self
            .encoder
            .encode_at(&self.yuv, Timestamp::from_millis(stamp_ms))
            .map_err(encoder_error)?;
        let frame_type = stream.frame_type();
        let data = match frame_type {
            FrameType::Skip => Vec::new(),
            _ => stream.to_vec(),
        };
        let key_frame = matches!(frame_type, FrameType::IDR);
        self.frames_encoded += 1;
        if key_frame {
            self.frames_since_idr = 1;
            self.key_frame_requested = false;
        } else {
            self.frames_since_idr = self.frames_since_idr.saturating_add(1);
        }
        Ok(EncodedFrame { data, key_frame })
    }
}

/// The `nal_unit_type` of every NAL unit in an Annex-B byte stream, in order
/// (5 IDR slice, 1 non-IDR slice, 7 SPS, 8 PPS, 6 SEI, 9 access unit delimiter).
#[must_use]
pub fn annex_b_nal_types(stream: &[u8]) -> Vec<u8> {
    let mut types = Vec::new();
    let mut i = 0;
    while i + 3 <= stream.len() {
        if stream[i] == 0 && stream[i + 1] == 0 && stream[i + 2] == 1 {
            if let Some(&header) = stream.get(i + 3) {
                types.push(header & 0x1f);
            }
            i += 3;
        } else {
            i += 1;
        }
    }
    types
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nal_types_are_found_after_3_and_4_byte_start_codes() {
        let stream = [
            0, 0, 0, 1, 0x67, 9, 9, 0, 0, 1, 0x68, 1, 0, 0, 0, 1, 0x65, 7,
        ];
        assert_eq!(annex_b_nal_types(&stream), vec![7, 8, 5]);
        assert!(annex_b_nal_types(&[0, 0, 1]).is_empty());
    }

    #[test]
    fn bad_sizes_and_settings_are_typed_errors() {
        let d = EncoderSettings::default();
        for (w, h) in [
            (0, 600),
            (800, 0),
            (801, 600),
            (800, 601),
            (4000, 600),
            (2200, 2200),
        ] {
            assert!(
                matches!(
                    H264Encoder::new(w, h, d),
                    Err(CameraError::InvalidSize { .. })
                ),
                "{w}x{h}"
            );
        }
        for settings in [
            EncoderSettings {
                bitrate_bps: 0,
                ..d
            },
            EncoderSettings {
                bitrate_bps: u32::MAX,
                ..d
            },
            EncoderSettings { fps: 0.0, ..d },
            EncoderSettings { fps: f32::NAN, ..d },
        ] {
            assert!(matches!(
                H264Encoder::new(64, 64, settings),
                Err(CameraError::InvalidSettings(_))
            ));
        }
    }

    #[test]
    fn a_new_bitrate_takes_effect_without_a_key_frame() {
        // A moving gradient, so every frame has something to code.
        let image = |i: u32| {
            let mut img = RgbImage::new(160, 120);
            for (k, px) in img.data.chunks_exact_mut(3).enumerate() {
                let (x, y) = (k as u32 % 160, k as u32 / 160);
                px.copy_from_slice(&[
                    ((x * 7 + i * 5) % 256) as u8,
                    ((y * 3 + x * i) % 256) as u8,
                    ((x ^ y) + i) as u8,
                ]);
            }
            img
        };
        let mut encoder = H264Encoder::new(
            160,
            120,
            EncoderSettings {
                bitrate_bps: 100_000,
                idr_interval: 0,
                ..EncoderSettings::default()
            },
        )
        .unwrap();
        let bytes = |encoder: &mut H264Encoder, from: u32| {
            (from..from + 40)
                .map(|i| {
                    let frame = encoder.encode(&image(i)).unwrap();
                    assert!(!frame.key_frame || i == 0, "frame {i} is a key frame");
                    frame.data.len()
                })
                .skip(10)
                .sum::<usize>()
        };
        let _ = bytes(&mut encoder, 0);
        // Up from where it started, past the level's maximum for 100 kbit/s.
        encoder.set_bitrate(1_000_000).unwrap();
        let high = bytes(&mut encoder, 40);
        encoder.set_bitrate(100_000).unwrap();
        assert_eq!(encoder.settings().bitrate_bps, 100_000);
        let low = bytes(&mut encoder, 80);
        assert!(
            low * 3 < high,
            "{low} bytes at 100 kbit/s, {high} at 1 Mbit/s"
        );
        encoder.set_bitrate(3_000_000).unwrap();
        let higher = bytes(&mut encoder, 120);
        assert!(
            higher > high,
            "{higher} bytes at 3 Mbit/s, {high} at 1 Mbit/s"
        );
        assert!(matches!(
            encoder.set_bitrate(0),
            Err(CameraError::InvalidSettings(_))
        ));
    }

    #[test]
    fn mismatched_image_is_a_typed_error() {
        let mut encoder = H264Encoder::new(64, 48, EncoderSettings::default()).unwrap();
        let wrong_size = RgbImage::new(48, 64);
        assert!(matches!(
            encoder.encode(&wrong_size),
            Err(CameraError::SizeMismatch { .. })
        ));
        let wrong_len = RgbImage {
            width: 64,
            height: 48,
            data: vec![0; 10],
        };
        assert!(matches!(
            encoder.encode(&wrong_len),
            Err(CameraError::SizeMismatch { .. })
        ));
        // The encoder is still usable afterwards, and the first frame is an IDR.
        let frame = encoder.encode(&RgbImage::new(64, 48)).unwrap();
        assert!(frame.key_frame);
        assert_eq!(&frame.data[..4], &[0, 0, 0, 1]);
    }
}
