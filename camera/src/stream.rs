//! The camera stream of the networked vehicle: a thread renders the driver's
//! view (800 × 600) and encodes it (H.264), one frame per request. Requests
//! carry the car's pose at capture and the [`Quality`] the congestion control
//! chose (a smaller picture is the rendered one averaged down); one made
//! while a frame is still being rendered is dropped, so frames never queue up
//! behind each other.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;

use nalgebra::Isometry3;
use protocol::{CameraIntrinsics, Id, Pose3, VehicleStamp, VideoCodec, VideoFrame};
use road::RoadNetwork;

use crate::{CameraError, CameraModel, EncoderSettings, H264Encoder, Renderer, road_scene};

/// The image size, pixels.
pub const WIDTH: u32 = 800;
/// The image size, pixels.
pub const HEIGHT: u32 = 600;

/// How a frame is to be made: its size and the encoder's rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quality {
    /// The picture is [`WIDTH`] × [`HEIGHT`] divided by this (1, 2, 4).
    pub divisor: u32,
    /// The frame rate the frames are requested at, Hz (the encoder's rate
    /// control spends `bitrate_bps / fps` per frame).
    pub fps: f32,
    /// The encoder's target, bit/s.
    pub bitrate_bps: u32,
}

/// A bitrate this much away from the encoder's is applied.
const BITRATE_STEP: f64 = 0.05;

/// What the stream sends and how.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSettings {
    /// The camera's name in the frames and their key expression.
    pub camera_id: Id,
    /// Where the camera sits on the car.
    pub vehicle_from_camera: Isometry3<f64>,
    /// The encoder's target bitrate, bit/s.
    pub bitrate_bps: u32,
}

/// Why the stream did not start.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The renderer or the encoder could not be set up (no Vulkan device, …).
    #[error("camera: {0}")]
    Setup(#[from] CameraError),
    /// The thread could not be spawned.
    #[error("cannot start the camera thread: {0}")]
    Thread(#[from] std::io::Error),
    /// The thread ended before it said whether it was ready.
    #[error("camera: the thread ended while starting")]
    Ended,
}

/// A running camera stream.
#[derive(Debug)]
pub struct CameraStream {
    requests: Option<SyncSender<Request>>,
    frames: Receiver<Result<VideoFrame, CameraError>>,
    key_frame: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl CameraStream {
    /// Starts the thread for `network`'s scene; fails if the renderer or
    /// the encoder cannot start (no Vulkan device, …).
    pub fn start(network: &RoadNetwork, settings: StreamSettings) -> Result<Self, StreamError> {
        let scene = road_scene::build(network);
        let (requests, inbox) = mpsc::sync_channel::<Request>(0);
        let (outbox, frames) = mpsc::channel();
        let (ready_tx, ready) = mpsc::channel();
        let key_frame = Arc::new(AtomicBool::new(false));
        let wanted = key_frame.clone();
        let thread = std::thread::Builder::new()
            .name("camera".into())
            .spawn(move || {
                // Time-shared (and so are the renderer's workers it starts):
                // the control loop and its Zenoh threads come first.
                realtime::Scheduling::Normal.apply();
                match Camera::new(&scene, settings) {
                    Ok(camera) => {
                        let _ = ready_tx.send(Ok(()));
                        camera.serve(&inbox, &outbox, &wanted);
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                    }
                }
            })?;
        match ready.recv() {
            Ok(Ok(())) => Ok(Self {
                requests: Some(requests),
                frames,
                key_frame,
                thread: Some(thread),
            }),
            Ok(Err(e)) => Err(StreamError::Setup(e)),
            Err(_) => Err(StreamError::Ended),
        }
    }

    /// Asks for a frame of the car at `world_from_vehicle`, captured at
    /// `stamp`, made at `quality`; false (dropped) while the previous one is
    /// still being made.
    pub fn capture(
        &self,
        stamp: VehicleStamp,
        world_from_vehicle: Isometry3<f64>,
        quality: Quality,
    ) -> bool {
        let request = Request {
            stamp,
            world_from_vehicle,
            quality,
        };
        match &self.requests {
            Some(requests) => match requests.try_send(request) {
                Ok(()) => true,
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => false,
            },
            None => false,
        }
    }

    /// Makes the next frame a key frame (a station joined or lost frames).
    pub fn request_key_frame(&self) {
        self.key_frame.store(true, Ordering::Relaxed);
    }

    /// A finished frame, if one is ready.
    pub fn try_frame(&self) -> Option<Result<VideoFrame, CameraError>> {
        self.frames.try_recv().ok()
    }
}

impl Drop for CameraStream {
    fn drop(&mut self) {
        self.requests = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// One frame asked for.
#[derive(Debug, Clone, Copy)]
struct Request {
    stamp: VehicleStamp,
    world_from_vehicle: Isometry3<f64>,
    quality: Quality,
}

/// The camera thread's renderer and encoder, and what every frame says of
/// the camera.
struct Camera {
    renderer: Renderer,
    encoder: H264Encoder,
    /// The divisor and frame rate the encoder was built for.
    shape: (u32, f32),
    model: CameraModel,
    settings: StreamSettings,
}

impl Camera {
    fn new(scene: &crate::Scene, settings: StreamSettings) -> Result<Self, CameraError> {
        let model = CameraModel::driver_view(WIDTH, HEIGHT, 90f64.to_radians());
        let mut renderer = Renderer::new(model.clone())?;
        renderer.set_scene(scene)?;
        let encoder = H264Encoder::new(
            WIDTH,
            HEIGHT,
            EncoderSettings {
                bitrate_bps: settings.bitrate_bps,
                ..EncoderSettings::default()
            },
        )?;
        Ok(Self {
            renderer,
            encoder,
            shape: (1, EncoderSettings::default().fps),
            model,
            settings,
        })
    }

    /// The encoder for `quality`: a new one (its first frame a key frame)
    /// for another size or frame rate, the rate control retargeted for a
    /// bitrate that moved by more than 5 %.
    fn prepare(&mut self, quality: Quality) -> Result<(), CameraError> {
        let divisor = quality.divisor.max(1);
        if (divisor, quality.fps) != self.shape {
            self.encoder = H264Encoder::new(
                WIDTH / divisor,
                HEIGHT / divisor,
                EncoderSettings {
                    bitrate_bps: quality.bitrate_bps,
                    fps: quality.fps,
                    ..EncoderSettings::default()
                },
            )?;
            self.shape = (divisor, quality.fps);
        } else {
            let now = f64::from(self.encoder.settings().bitrate_bps);
            if (f64::from(quality.bitrate_bps) - now).abs() > BITRATE_STEP * now {
                self.encoder.set_bitrate(quality.bitrate_bps)?;
            }
        }
        Ok(())
    }

    /// Renders and encodes one frame per request until the stream is dropped.
    fn serve(
        mut self,
        inbox: &Receiver<Request>,
        outbox: &mpsc::Sender<Result<VideoFrame, CameraError>>,
        key_frame_wanted: &AtomicBool,
    ) {
        for (seq, request) in (1..).zip(inbox) {
            let frame = self.prepare(request.quality).and_then(|()| {
                if key_frame_wanted.swap(false, Ordering::Relaxed) {
                    self.encoder.request_key_frame();
                }
                self.frame(seq, request.stamp, &request.world_from_vehicle)
            });
            if outbox.send(frame).is_err() {
                return;
            }
        }
    }

    fn frame(
        &mut self,
        seq: u64,
        stamp: VehicleStamp,
        world_from_vehicle: &Isometry3<f64>,
    ) -> Result<VideoFrame, CameraError> {
        let mount = self.settings.vehicle_from_camera;
        let image = self.renderer.render(&(world_from_vehicle * mount))?;
        let divisor = self.shape.0;
        let encoded = if divisor > 1 {
            self.encoder.encode(&image.downscaled(divisor))?
        } else {
            self.encoder.encode(image)?
        };
        let (roll, pitch, yaw) = mount.rotation.euler_angles();
        // Image coordinates run over pixel edges (the centre of an 800-wide
        // picture is at 400), so the model scales as the picture does.
        let d = f64::from(divisor);
        Ok(VideoFrame {
            camera_id: self.settings.camera_id.clone(),
            seq,
            capture_stamp: stamp,
            codec: VideoCodec::H264,
            key_frame: encoded.key_frame,
            width: WIDTH / divisor,
            height: HEIGHT / divisor,
            intrinsics: CameraIntrinsics {
                fx: self.model.fx / d,
                fy: self.model.fy / d,
                cx: self.model.cx / d,
                cy: self.model.cy / d,
            },
            vehicle_from_camera: Pose3 {
                x: mount.translation.x,
                y: mount.translation.y,
                z: mount.translation.z,
                roll,
                pitch,
                yaw,
            },
            payload: encoded.data,
            part: 0,
            parts: 1,
            rate: None,
        })
    }
}
