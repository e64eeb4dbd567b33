//! Driver-view camera: offscreen wgpu rendering and H.264 encoding.
//!
//! - [`Scene`]: static colored triangles in the world frame, uploaded once with
//!   [`Renderer::set_scene`].
//! - [`CameraModel`]: pinhole intrinsics; [`CameraModel::project`] says where a point in
//!   the camera frame (x forward, y left, z up) lands in the image (u right, v down).
//! - [`Renderer`]: wgpu, headless, works on software Vulkan (lavapipe); renders a frame
//!   for a `world_from_camera` pose and reads it back as an [`RgbImage`].
//! - [`H264Encoder`]: OpenH264, constrained baseline, one Annex-B access unit per frame,
//!   periodic and requested IDRs.
//! - [`road_scene`]: the scene of a road network (asphalt, paint, curbs, sidewalks,
//!   roadside objects), built from the same network as the simulation's colliders.
//! - [`stream`]: the networked vehicle's camera thread, time-shared: one rendered and
//!   encoded [`protocol::VideoFrame`] per request, never queued.
//!
//! All failures are [`CameraError`] (or, for the stream's set-up, [`stream::StreamError`])
//! values; nothing here panics on GPU or codec errors.

mod encode;
mod error;
mod image;
mod model;
mod render;
pub mod road_scene;
mod scene;
pub mod stream;

pub use encode::{EncodedFrame, EncoderSettings, H264Encoder, annex_b_nal_types};
pub use error::CameraError;
pub use image::RgbImage;
pub use model::{CameraModel, MAX_IMAGE_SIDE};
pub use render::{RenderSettings, Renderer};
pub use scene::{Scene, Vertex};
