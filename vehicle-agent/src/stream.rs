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

use crate::camera::{CameraModel, EncoderSettings, H264Encoder, Renderer};
use crate::preview::vehicle_from_camera;
use crate::sim::scene;

/// The image size, pixels.
pub const WIDTH: u32 = 800;
/// The image size, pixels.
pub const HEIGHT: u32 = 600;

/// A running camera stream.
#[derive(Debug)]
pub struct CameraStream {
    requests: Option<SyncSender<(VehicleStamp, Isometry3<f64>)>>,
    frames: Receiver<Result<VideoFrame, String>>,
    key_frame: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl CameraStream {
    /// Starts the thread for `network`'s scene; fails if the renderer or
    /// the encoder cannot start (no Vulkan device, …).
    pub fn start(network: &RoadNetwork, camera_id: Id, bitrate_bps: u32) -> Result<Self, String> {
        let model = CameraModel::driver_view(WIDTH, HEIGHT, 90f64.to_radians());
        let scene = scene::build(network);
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
                let setup = (|| {
                    let mut renderer = Renderer::new(model.clone()).map_err(|e| e.to_string())?;
                    renderer.set_scene(&scene).map_err(|e| e.to_string())?;
                    let encoder = H264Encoder::new(
                        WIDTH,
                        HEIGHT,
                        EncoderSettings {
                            bitrate_bps,
                            ..EncoderSettings::default()
                        },
                    )
                    .map_err(|e| e.to_string())?;
                    Ok::<_, String>((renderer, encoder))
                })();
                let (mut renderer, mut encoder) = match setup {
                    Ok(parts) => {
                        let _ = ready_tx.send(Ok(()));
                        parts
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                let mount = vehicle_from_camera();
                let (roll, pitch, yaw) = mount.rotation.euler_angles();
                for (seq, (stamp, world_from_vehicle)) in (1..).zip(inbox) {
                    if wanted.swap(false, Ordering::Relaxed) {
                        encoder.request_key_frame();
                    }
                    let frame = renderer
                        .render(&(world_from_vehicle * mount))
                        .map_err(|e| e.to_string())
                        .and_then(|image| encoder.encode(image).map_err(|e| e.to_string()))
                        .map(|encoded| VideoFrame {
                            camera_id: camera_id.clone(),
                            seq,
                            capture_stamp: stamp,
                            codec: VideoCodec::H264,
                            key_frame: encoded.key_frame,
                            width: WIDTH,
                            height: HEIGHT,
                            intrinsics: CameraIntrinsics {
                                fx: model.fx,
                                fy: model.fy,
                                cx: model.cx,
                                cy: model.cy,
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
                        });
                    if outbox.send(frame).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| format!("cannot start the camera thread: {e}"))?;
        match ready.recv() {
            Ok(Ok(())) => Ok(Self {
                requests: Some(requests),
                frames,
                key_frame,
                thread: Some(thread),
            }),
            Ok(Err(e)) => Err(format!("camera: {e}")),
            Err(_) => Err("camera: the thread ended while starting".into()),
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
    pub fn try_frame(&self) -> Option<Result<VideoFrame, String>> {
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
