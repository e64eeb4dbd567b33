//! Offscreen wgpu renderer with CPU read-back.
//!
//! One render pass per frame: the scene's triangles (depth-tested, reversed Z, flat sun
//! shading, distance fog), then a sky gradient drawn only where the depth buffer is still
//! clear. The color target is copied into a persistent `MAP_READ` buffer that is mapped,
//! converted RGBA → RGB into a persistent [`RgbImage`], and unmapped again every frame; no
//! per-frame GPU allocation.

use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use nalgebra::{Isometry3, Matrix4};
use wgpu::util::DeviceExt;

use super::CameraError;
use super::image::RgbImage;
use super::model::CameraModel;
use super::scene::{Scene, Vertex};

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// How long one frame may take on the GPU before [`CameraError::Poll`].
const FRAME_TIMEOUT: Duration = Duration::from_secs(10);

/// Colors and lighting of the rendered world. Colors are linear RGB in `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSettings {
    /// Sky straight up.
    pub sky_zenith: [f32; 3],
    /// Sky at the horizon.
    pub sky_horizon: [f32; 3],
    /// Background below the horizon where no geometry was drawn.
    pub below_horizon: [f32; 3],
    /// Unit-less direction towards the sun in the world frame (normalised internally).
    pub sun_direction: [f32; 3],
    /// Share of ambient light in `[0, 1]`; 1 renders pure vertex colors.
    pub ambient: f32,
    /// Fog color (usually the horizon color).
    pub fog_color: [f32; 3],
    /// Fog density per metre (`1 − exp(−density · distance)` is the fog share); 0 disables fog.
    pub fog_density: f32,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            sky_zenith: [0.25, 0.45, 0.85],
            sky_horizon: [0.75, 0.85, 0.95],
            below_horizon: [0.35, 0.35, 0.33],
            sun_direction: [-0.4, 0.3, 1.0],
            ambient: 0.55,
            fog_color: [0.75, 0.85, 0.95],
            fog_density: 0.002,
        }
    }
}

/// GPU-side copy of the per-frame uniforms; layout matches `Frame` in `shader.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct FrameUniforms {
    clip_from_world: [f32; 16],
    world_from_camera: [f32; 16],
    intrinsics: [f32; 4],
    sun: [f32; 4],
    sky_zenith: [f32; 4],
    sky_horizon: [f32; 4],
    below_horizon: [f32; 4],
    fog: [f32; 4],
    viewport: [f32; 4],
}

fn rgb_w(rgb: [f32; 3], w: f32) -> [f32; 4] {
    [rgb[0], rgb[1], rgb[2], w]
}

fn to_f32_columns(m: &Matrix4<f64>) -> [f32; 16] {
    let m = m.cast::<f32>();
    let mut out = [0.0; 16];
    out.copy_from_slice(m.as_slice());
    out
}

/// Uploaded scene geometry.
#[derive(Debug)]
struct SceneBuffers {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
}

/// Offscreen renderer of the driver-view camera.
///
/// Works on any wgpu adapter, including Mesa's software Vulkan (lavapipe) on machines
/// without a GPU. Not thread-safe to share (`&mut self` per frame), but `Send`.
#[derive(Debug)]
pub struct Renderer {
    model: CameraModel,
    settings: RenderSettings,
    adapter_info: wgpu::AdapterInfo,
    device: wgpu::Device,
    queue: wgpu::Queue,
    gpu: GpuObjects,
    scene: Option<SceneBuffers>,
    image: RgbImage,
    /// Set by wgpu's device-lost callback.
    lost: Arc<Mutex<Option<String>>>,
    /// Errors raised outside any error scope (wgpu would panic on them by default).
    uncaptured: Arc<Mutex<Option<String>>>,
}

fn take_flag(flag: &Mutex<Option<String>>) -> Option<String> {
    match flag.lock() {
        Ok(mut guard) => guard.take(),
        Err(poisoned) => poisoned.into_inner().take(),
    }
}

fn peek_flag(flag: &Mutex<Option<String>>) -> Option<String> {
    match flag.lock() {
        Ok(guard) => guard.clone(),
        Err(poisoned) => poisoned.into_inner().clone(),
    }
}

fn set_flag(flag: &Mutex<Option<String>>, message: String) {
    let mut guard = match flag.lock() {
        Ok(guard) => guard,
        Err(poisoned) => poisoned.into_inner(),
    };
    guard.get_or_insert(message);
}

/// Requests an adapter: Vulkan/Metal/DX12 first (a GPU or lavapipe; this also keeps the GL
/// backend from probing for a display), then every backend, then explicitly a fallback
/// (software) adapter. `WGPU_BACKEND` etc. override the backend choice.
fn request_adapter() -> Result<wgpu::Adapter, CameraError> {
    let mut tried = Vec::new();
    let attempts = [
        (wgpu::Backends::PRIMARY, false),
        (wgpu::Backends::all(), false),
        (wgpu::Backends::all(), true),
    ];
    for (backends, force_fallback_adapter) in attempts {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = backends;
        let instance = wgpu::Instance::new(desc.with_env());
        let options = wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter,
            compatible_surface: None,
            apply_limit_buckets: false,
        };
        match pollster::block_on(instance.request_adapter(&options)) {
            Ok(adapter) => return Ok(adapter),
            Err(e) => tried.push(format!(
                "{backends:?} (fallback {force_fallback_adapter}): {e}"
            )),
        }
    }
    Err(CameraError::NoAdapter(tried.join("; ")))
}

impl Renderer {
    /// Creates the device, the pipelines and the render targets for `model`, with the
    /// default [`RenderSettings`].
    ///
    /// # Errors
    /// [`CameraError::InvalidSize`]/[`CameraError::InvalidModel`] for a bad model,
    /// [`CameraError::NoAdapter`], [`CameraError::RequestDevice`], [`CameraError::Gpu`].
    pub fn new(model: CameraModel) -> Result<Self, CameraError> {
        Self::with_settings(model, RenderSettings::default())
    }

    /// Like [`Renderer::new`] with explicit colors and lighting.
    ///
    /// # Errors
    /// As [`Renderer::new`].
    pub fn with_settings(
        model: CameraModel,
        settings: RenderSettings,
    ) -> Result<Self, CameraError> {
        model.validate()?;
        let adapter = request_adapter()?;
        let adapter_info = adapter.get_info();
        let limits = adapter.limits();
        if model.width > limits.max_texture_dimension_2d
            || model.height > limits.max_texture_dimension_2d
        {
            return Err(CameraError::InvalidSize {
                width: model.width,
                height: model.height,
                reason: "larger than the adapter's maximum texture size",
            });
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("camera"),
            required_features: wgpu::Features::empty(),
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|e| CameraError::RequestDevice {
            adapter: adapter_info.name.clone(),
            reason: e.to_string(),
        })?;

        let lost = Arc::new(Mutex::new(None));
        let uncaptured = Arc::new(Mutex::new(None));
        {
            let lost = Arc::clone(&lost);
            device.set_device_lost_callback(move |reason, message| {
                set_flag(&lost, format!("{reason:?}: {message}"));
            });
            let uncaptured = Arc::clone(&uncaptured);
            device.on_uncaptured_error(Arc::new(move |error: wgpu::Error| {
                set_flag(&uncaptured, error.to_string());
            }));
        }

        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let built = build_gpu_objects(&device, &model);
        if let Some(error) = pollster::block_on(scope.pop()) {
            return Err(CameraError::Gpu(error.to_string()));
        }
        let (width, height) = (model.width, model.height);

        Ok(Self {
            model,
            settings,
            adapter_info,
            device,
            queue,
            gpu: built,
            scene: None,
            image: RgbImage::new(width, height),
            lost,
            uncaptured,
        })
    }

    /// The camera model this renderer was built for.
    #[must_use]
    pub fn model(&self) -> &CameraModel {
        &self.model
    }

    /// Colors and lighting in use.
    #[must_use]
    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }

    /// Changes colors and lighting from the next frame on.
    pub fn set_settings(&mut self, settings: RenderSettings) {
        self.settings = settings;
    }

    /// The adapter in use (name, backend, device type: `Cpu` for lavapipe).
    #[must_use]
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.adapter_info
    }

    /// The last rendered image (black before the first [`Renderer::render`]).
    #[must_use]
    pub fn image(&self) -> &RgbImage {
        &self.image
    }

    fn check_device(&self) -> Result<(), CameraError> {
        // "Lost" stays set: a lost device never comes back.
        if let Some(message) = peek_flag(&self.lost) {
            return Err(CameraError::DeviceLost(message));
        }
        if let Some(message) = take_flag(&self.uncaptured) {
            return Err(CameraError::Gpu(message));
        }
        Ok(())
    }

    /// Uploads the static geometry (replacing any previous scene). Call once; per-frame
    /// cost is then independent of the upload.
    ///
    /// # Errors
    /// [`CameraError::InvalidScene`] when indices are out of range or not a triangle list,
    /// or the buffers exceed the device limits; [`CameraError::Gpu`] when the upload fails.
    pub fn set_scene(&mut self, scene: &Scene) -> Result<(), CameraError> {
        self.check_device()?;
        if !scene.indices.len().is_multiple_of(3) {
            return Err(CameraError::InvalidScene(format!(
                "{} indices is not a whole number of triangles",
                scene.indices.len()
            )));
        }
        let vertex_count = scene.vertices.len();
        if let Some((at, &index)) = scene
            .indices
            .iter()
            .enumerate()
            .find(|&(_, &i)| i as usize >= vertex_count)
        {
            return Err(CameraError::InvalidScene(format!(
                "index {index} at position {at} is out of range for {vertex_count} vertices"
            )));
        }
        if let Some(at) = scene
            .vertices
            .iter()
            .position(|v| !v.position.iter().all(|c| c.is_finite()))
        {
            return Err(CameraError::InvalidScene(format!(
                "vertex {at} has a non-finite position"
            )));
        }
        if scene.indices.is_empty() {
            self.scene = None;
            return Ok(());
        }
        let index_count = u32::try_from(scene.indices.len())
            .map_err(|_| CameraError::InvalidScene("more than u32::MAX indices".into()))?;
        let max_buffer = self.device.limits().max_buffer_size;
        let vertex_bytes = (vertex_count * size_of::<Vertex>()) as u64;
        let index_bytes = (scene.indices.len() * size_of::<u32>()) as u64;
        if vertex_bytes > max_buffer || index_bytes > max_buffer {
            return Err(CameraError::InvalidScene(format!(
                "scene needs {vertex_bytes} B of vertices and {index_bytes} B of indices; the device allows {max_buffer} B per buffer"
            )));
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let vertices = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("camera scene vertices"),
                contents: bytemuck::cast_slice(&scene.vertices),
                usage: wgpu::BufferUsages::VERTEX,
            });
        // Triangles go to the GPU last-to-first. With the strict depth test this makes the
        // later of two exactly coplanar triangles win (painter's order for decals), and as
        // scenes usually add markings after the road after the ground, the early depth test
        // rejects most hidden fragments before shading them.
        let reversed: Vec<u32> = scene
            .indices
            .chunks_exact(3)
            .rev()
            .flatten()
            .copied()
            .collect();
        let indices = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("camera scene indices"),
                contents: bytemuck::cast_slice(&reversed),
                usage: wgpu::BufferUsages::INDEX,
            });
        if let Some(error) = pollster::block_on(scope.pop()) {
            return Err(CameraError::Gpu(error.to_string()));
        }
        self.scene = Some(SceneBuffers {
            vertices,
            indices,
            index_count,
        });
        Ok(())
    }

    fn frame_uniforms(&self, world_from_camera: &Isometry3<f64>) -> FrameUniforms {
        let world_from_camera_h = world_from_camera.to_homogeneous();
        let clip_from_world =
            self.model.clip_from_camera() * world_from_camera.inverse().to_homogeneous();
        let s = &self.settings;
        let sun = nalgebra::Vector3::from(s.sun_direction);
        let sun = sun.try_normalize(1e-9).unwrap_or_else(nalgebra::Vector3::z);
        let intrinsics = [
            self.model.fx as f32,
            self.model.fy as f32,
            self.model.cx as f32,
            self.model.cy as f32,
        ];
        FrameUniforms {
            clip_from_world: to_f32_columns(&clip_from_world),
            world_from_camera: to_f32_columns(&world_from_camera_h),
            intrinsics,
            sun: [sun.x, sun.y, sun.z, s.ambient.clamp(0.0, 1.0)],
            sky_zenith: rgb_w(s.sky_zenith, 1.0),
            sky_horizon: rgb_w(s.sky_horizon, 1.0),
            below_horizon: rgb_w(s.below_horizon, 1.0),
            fog: rgb_w(s.fog_color, s.fog_density.max(0.0)),
            viewport: [self.model.width as f32, self.model.height as f32, 0.0, 0.0],
        }
    }

    /// Renders the scene seen from `world_from_camera` (camera frame: x forward, y left,
    /// z up) and reads it back.
    ///
    /// # Errors
    /// [`CameraError::DeviceLost`], [`CameraError::Gpu`], [`CameraError::Poll`],
    /// [`CameraError::MapFailed`], [`CameraError::InvalidModel`] for a non-finite pose.
    pub fn render(&mut self, world_from_camera: &Isometry3<f64>) -> Result<&RgbImage, CameraError> {
        self.check_device()?;
        check_pose(world_from_camera)?;
        let uniforms = self.frame_uniforms(world_from_camera);

        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        self.queue
            .write_buffer(&self.gpu.uniforms, 0, bytemuck::bytes_of(&uniforms));
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("camera frame"),
            });
        self.draw(&mut encoder);
        self.copy_to_readback(&mut encoder);
        let submission = self.queue.submit([encoder.finish()]);
        if let Some(error) = pollster::block_on(scope.pop()) {
            return Err(CameraError::Gpu(error.to_string()));
        }
        self.read_back(submission)?;
        self.check_device()?;
        Ok(&self.image)
    }

    /// Records the frame's pass: the scene, then the sky where it drew nothing.
    fn draw(&self, encoder: &mut wgpu::CommandEncoder) {
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("camera pass"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &self.gpu.color_view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    // Every pixel is overwritten by the scene or the sky.
                    load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &self.gpu.depth_view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(0.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &self.gpu.bind_group, &[]);
        if let Some(scene) = &self.scene {
            pass.set_pipeline(&self.gpu.scene_pipeline);
            pass.set_vertex_buffer(0, scene.vertices.slice(..));
            pass.set_index_buffer(scene.indices.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..scene.index_count, 0, 0..1);
        }
        pass.set_pipeline(&self.gpu.sky_pipeline);
        pass.draw(0..3, 0..1);
    }

    /// Records the copy of the colour target into the read-back buffer.
    fn copy_to_readback(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.gpu.color,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.gpu.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.gpu.padded_row_bytes),
                    rows_per_image: Some(self.model.height),
                },
            },
            wgpu::Extent3d {
                width: self.model.width,
                height: self.model.height,
                depth_or_array_layers: 1,
            },
        );
    }

    /// Waits for `submission`, maps the read-back buffer and copies it into
    /// the image; the buffer is unmapped again whatever happens.
    fn read_back(&mut self, submission: wgpu::SubmissionIndex) -> Result<(), CameraError> {
        let (sender, receiver) = mpsc::channel();
        self.gpu
            .readback
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |result| {
                // The receiver only goes away if render() already returned an error.
                let _ = sender.send(result);
            });
        let waited = self.device.poll(wgpu::PollType::Wait {
            submission_index: Some(submission),
            timeout: Some(FRAME_TIMEOUT),
        });
        if let Err(e) = waited {
            // Cancel the pending map so that the next frame starts clean.
            self.gpu.readback.unmap();
            // A lost device is the better explanation when there is one.
            self.check_device()?;
            return Err(CameraError::Poll(e.to_string()));
        }
        match receiver.try_recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                self.gpu.readback.unmap();
                return Err(CameraError::MapFailed(e.to_string()));
            }
            Err(_) => {
                self.gpu.readback.unmap();
                self.check_device()?;
                return Err(CameraError::MapFailed(
                    "the map callback did not run after the wait".into(),
                ));
            }
        }
        let copied = self.copy_out();
        self.gpu.readback.unmap();
        copied
    }

    /// RGBA rows with padded stride → tightly packed RGB.
    fn copy_out(&mut self) -> Result<(), CameraError> {
        let view = self
            .gpu
            .readback
            .slice(..)
            .get_mapped_range()
            .map_err(|e| CameraError::MapFailed(e.to_string()))?;
        let width = self.model.width as usize;
        let src_rows = view.chunks_exact(self.gpu.padded_row_bytes as usize);
        let dst_rows = self.image.data.chunks_exact_mut(width * 3);
        for (src, dst) in src_rows.zip(dst_rows) {
            rgba_to_rgb(&src[..width * 4], dst);
        }
        Ok(())
    }
}

/// A camera pose must be finite to render from.
fn check_pose(world_from_camera: &Isometry3<f64>) -> Result<(), CameraError> {
    let finite = world_from_camera
        .translation
        .vector
        .iter()
        .chain(world_from_camera.rotation.coords.iter())
        .all(|v| v.is_finite());
    if finite {
        Ok(())
    } else {
        Err(CameraError::InvalidModel(format!(
            "non-finite camera pose {world_from_camera:?}"
        )))
    }
}

/// Drops every fourth byte.
fn rgba_to_rgb(src: &[u8], dst: &mut [u8]) {
    for (s, d) in src.chunks_exact(4).zip(dst.chunks_exact_mut(3)) {
        d.copy_from_slice(&s[..3]);
    }
}

/// The pipelines, targets and buffers of one camera model.
#[derive(Debug)]
struct GpuObjects {
    scene_pipeline: wgpu::RenderPipeline,
    sky_pipeline: wgpu::RenderPipeline,
    uniforms: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    color: wgpu::Texture,
    color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    padded_row_bytes: u32,
}

fn build_gpu_objects(device: &wgpu::Device, model: &CameraModel) -> GpuObjects {
    let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("camera shader"),
        source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
    });
    let (uniforms, bind_group_layout, bind_group) = uniform_binding(device);
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("camera"),
        bind_group_layouts: &[Some(&bind_group_layout)],
        immediate_size: 0,
    });
    let targets = Targets::new(device, model);
    GpuObjects {
        scene_pipeline: scene_pipeline(device, &layout, &shader),
        sky_pipeline: sky_pipeline(device, &layout, &shader),
        uniforms,
        bind_group,
        color_view: targets
            .color
            .create_view(&wgpu::TextureViewDescriptor::default()),
        color: targets.color,
        depth_view: targets
            .depth
            .create_view(&wgpu::TextureViewDescriptor::default()),
        readback: targets.readback,
        padded_row_bytes: targets.padded_row_bytes,
    }
}

/// The frame's uniform buffer, its layout and its bind group.
fn uniform_binding(
    device: &wgpu::Device,
) -> (wgpu::Buffer, wgpu::BindGroupLayout, wgpu::BindGroup) {
    let uniforms = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("camera uniforms"),
        size: size_of::<FrameUniforms>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("camera uniforms"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("camera uniforms"),
        layout: &layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: uniforms.as_entire_binding(),
        }],
    });
    (uniforms, layout, bind_group)
}

/// The one colour target both pipelines draw into.
const COLOR_TARGET: [Option<wgpu::ColorTargetState>; 1] = [Some(wgpu::ColorTargetState {
    format: COLOR_FORMAT,
    blend: None,
    write_mask: wgpu::ColorWrites::ALL,
})];

/// The scene's triangles, depth-tested with reversed Z.
fn scene_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    shader: &wgpu::ShaderModule,
) -> wgpu::RenderPipeline {
    let vertex_attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("camera scene"),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs_scene"),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &vertex_attributes,
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            // Reversed Z: nearer is larger.
            depth_compare: Some(wgpu::CompareFunction::Greater),
            stencil: wgpu::StencilState::default(),
            bias: wgpu::DepthBiasState::default(),
        }),
        multisample: wgpu::MultisampleState::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some("fs_scene"),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            targets: &COLOR_TARGET,
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// The sky: one full-screen triangle wherever the scene drew nothing.
fn sky_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    shader: &wgpu::ShaderModule,
) -> wgpu::RenderPipeline {
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("camera sky"),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs_sky"),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            buffers: &[],
        },
        primitive: wgpu::PrimitiveState::default(),
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(false),
            // Only where the depth buffer still holds the clear value (nothing drawn).
            depth_compare: Some(wgpu::CompareFunction::Equal),
            stencil: wgpu::StencilState::default(),
            bias: wgpu::DepthBiasState::default(),
        }),
        multisample: wgpu::MultisampleState::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some("fs_sky"),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            targets: &COLOR_TARGET,
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// What a frame is drawn into and read back through.
struct Targets {
    color: wgpu::Texture,
    depth: wgpu::Texture,
    readback: wgpu::Buffer,
    /// A row of the read-back, padded to wgpu's copy alignment.
    padded_row_bytes: u32,
}

impl Targets {
    fn new(device: &wgpu::Device, model: &CameraModel) -> Self {
        let size = wgpu::Extent3d {
            width: model.width,
            height: model.height,
            depth_or_array_layers: 1,
        };
        let texture = |label, format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let padded_row_bytes =
            (model.width * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        Self {
            color: texture(
                "camera color",
                COLOR_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            ),
            depth: texture(
                "camera depth",
                DEPTH_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ),
            readback: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("camera read-back"),
                size: u64::from(padded_row_bytes) * u64::from(model.height),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            padded_row_bytes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_destroyed_device_is_a_typed_error_not_a_panic() {
        let mut renderer = Renderer::new(CameraModel::driver_view(32, 24, 1.5)).unwrap();
        renderer.render(&Isometry3::identity()).unwrap();
        renderer.device.destroy();
        let typed = |e: &CameraError| {
            matches!(
                e,
                CameraError::DeviceLost(_)
                    | CameraError::Gpu(_)
                    | CameraError::MapFailed(_)
                    | CameraError::Poll(_)
            )
        };
        let error = renderer.render(&Isometry3::identity()).unwrap_err();
        assert!(typed(&error), "{error}");
        // And it stays an error.
        let again = renderer.render(&Isometry3::identity()).unwrap_err();
        assert!(typed(&again), "{again}");
        eprintln!("after destroy: {error}; then: {again}");
    }

    #[test]
    fn rgba_to_rgb_drops_alpha() {
        let mut out = [0u8; 6];
        rgba_to_rgb(&[1, 2, 3, 255, 4, 5, 6, 0], &mut out);
        assert_eq!(out, [1, 2, 3, 4, 5, 6]);
    }
}
