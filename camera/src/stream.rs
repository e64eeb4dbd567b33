//! The camera stream of the networked vehicle: a thread renders the driver's
//! view (800 × 600) and encodes it (H.264), one frame per request. Requests
//! carry the car's pose at capture; one made while a frame is still being
//! rendered is dropped, so frames never queue up behind each other.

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
    requests: Option<SyncSender<(VehicleStamp, Isometry3<f64>)>>,
    frames: Receiver<Result<VideoFrame, CameraError>>,
    key_frame: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl CameraStream {
    /// Starts the thread for `network`'s scene; fails if the renderer or
    /// the encoder cannot start (no Vulkan device, …).
    pub fn start(network: &RoadNetwork, settings: StreamSettings) -> Result<Self, StreamError> {
        let scene = road_scene::build(network);
        let (requests, inbox) = mpsc::sync_channel::<(VehicleStamp, Isometry3<f64>)>(0);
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
    /// `stamp`; false (dropped) while the previous one is still being made.
    pub fn capture(&self, stamp: VehicleStamp, world_from_vehicle: Isometry3<f64>) -> bool {
        match &self.requests {
            Some(requests) => match requests.try_send((stamp, world_from_vehicle)) {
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

/// The camera thread's renderer and encoder, and what every frame says of
/// the camera.
struct Camera {
    renderer: Renderer,
    encoder: H264Encoder,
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
            model,
            settings,
        })
    }

    /// Renders and encodes one frame per request until the stream is dropped.
    fn serve(
        mut self,
        inbox: &Receiver<(VehicleStamp, Isometry3<f64>)>,
        outbox: &mpsc::Sender<Result<VideoFrame, CameraError>>,
        key_frame_wanted: &AtomicBool,
    ) {
        for (seq, (stamp, world_from_vehicle)) in (1..).zip(inbox) {
            if key_frame_wanted.swap(false, Ordering::Relaxed) {
                self.encoder.request_key_frame();
            }
            if outbox
                .send(self.frame(seq, stamp, &world_from_vehicle))
                .is_err()
            {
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
        let encoded = self.encoder.encode(image)?;
        let (roll, pitch, yaw) = mount.rotation.euler_angles();
        Ok(VideoFrame {
            camera_id: self.settings.camera_id.clone(),
            seq,
            capture_stamp: stamp,
            codec: VideoCodec::H264,
            key_frame: encoded.key_frame,
            width: WIDTH,
            height: HEIGHT,
            intrinsics: CameraIntrinsics {
                fx: self.model.fx,
                fy: self.model.fy,
                cx: self.model.cx,
                cy: self.model.cy,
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
