//! `operator-station` without `--headless`: the window a person drives
//! with (eframe and egui on wgpu, so it runs on Mesa's software Vulkan
//! where there is no GPU). The session runs on its own thread
//! ([`crate::session::person`]); the window shows what the session put into
//! the shared screen, the newest decoded picture, and hands back the keys
//! held and the buttons pressed. It never holds up a command: the session
//! reads the input right before each one.
//!
//! Layout: the controls along the top (claim, release, DC/PTGC, the
//! emergency stop and its deliberate release), the video with the predicted
//! trajectories drawn in by the camera's projection ([`overlay`]), the HUD
//! and the mini-map on the right with the fleet's list under them (a line
//! per vehicle, as `operator-station fleet` prints it), delay and speed over
//! the last 30 s below.
//! A study's participant ([`WindowOptions::study`]) sees the same without
//! the framework, the delay and the metrics: only Start and the emergency
//! stop along the top, the study's words over the video.
//!
//! `--screenshot FILE --seconds N` writes the window as a PNG after N
//! seconds, with `FILE.json` beside it saying what was drawn: the video's
//! place in the window, the frame's camera, the pose it was captured at and
//! the guidance overlaid — enough for a test to project the trajectory on
//! its own and look for it in the pixels — and the frame-time and latency
//! figures so far.

mod draw;
pub mod overlay;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use eframe::egui;
use protocol::{ControlMode, Pose2, SafetyState};
use serde::Serialize;
use station_core::metrics::percentile;

use crate::input::keyboard::Keys;
use crate::lock;
use crate::session::geometry::RoadGeometry;
use crate::session::person::{KeysAt, Request, Screen, WindowLink};
use crate::video::{Picture, VideoCounts};

/// A frame older than this on the screen is shown as stale.
pub const STALE_AFTER: Duration = Duration::from_millis(500);
/// The window's background (the clear colour; panels paint none).
const BACKGROUND: egui::Color32 = egui::Color32::from_gray(24);
/// Frame times kept for the figures.
const FRAMES_KEPT: usize = 4000;

/// Why the window could not run.
#[derive(Debug, thiserror::Error)]
pub enum WindowError {
    /// eframe could not open the window or its renderer.
    #[error("the window: {0}")]
    Eframe(String),
}

/// What the window is asked to do beyond driving.
#[derive(Debug, Clone)]
pub struct WindowOptions {
    /// Write screenshots here (a PNG, and FILE.json beside it).
    pub screenshot: Option<PathBuf>,
    /// After these many seconds each; the window closes after the last.
    pub seconds: Vec<f64>,
    /// The window's title.
    pub title: String,
    /// A study's participant drives: no control buttons, and neither the
    /// framework nor the delay is shown; the study's words and its start
    /// button are.
    pub study: bool,
}

/// Runs the window until it is closed (or its screenshots are written);
/// sets `stop` then, so the session ends.
pub(crate) fn run(
    options: WindowOptions,
    road: &RoadGeometry,
    link: WindowLink,
    stop: Arc<AtomicBool>,
) -> Result<WindowReport, WindowError> {
    let report = Arc::new(Mutex::new(WindowReport::default()));
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title(&options.title)
            .with_inner_size([1280.0, 800.0]),
        renderer: eframe::Renderer::Wgpu,
        dithering: false,
        // Frames are drawn when something new is to be shown, at once: not
        // held for a vertical blank (which software rendering only delays).
        wgpu_options: eframe::egui_wgpu::WgpuConfiguration {
            surface: eframe::egui_wgpu::SurfaceConfig {
                present_mode: eframe::wgpu::PresentMode::AutoNoVsync,
                ..eframe::egui_wgpu::SurfaceConfig::HIGH_THROUGHPUT
            },
            ..Default::default()
        },
        ..Default::default()
    };
    let app_report = report.clone();
    let app_stop = stop.clone();
    let map = draw::MiniMap::new(road);
    let result = eframe::run_native(
        &options.title.clone(),
        native,
        Box::new(move |cc| {
            // The video thread wakes the window when a picture is decoded.
            let ctx = cc.egui_ctx.clone();
            link.pictures.wake_with(move || ctx.request_repaint());
            // Panels show the clear colour rather than paint a background:
            // software rendering pays for every pixel painted.
            cc.egui_ctx.all_styles_mut(|style| {
                style.visuals.panel_fill = egui::Color32::TRANSPARENT;
            });
            Ok(Box::new(StationApp::new(
                options, link, map, app_report, app_stop,
            )))
        }),
    );
    stop.store(true, Ordering::Relaxed);
    result.map_err(|e| WindowError::Eframe(e.to_string()))?;
    let report = lock(&report).clone();
    Ok(report)
}

/// The window's own figures: frame times and how long a frame took from
/// its arrival at the station to the screen.
#[derive(Debug, Clone, Default, Serialize)]
pub struct WindowReport {
    /// Frames drawn.
    pub frames: usize,
    /// CPU time of each frame (the UI, tessellation and rendering), ms.
    pub frame_cpu_ms: Percentiles,
    /// Time between frames, ms.
    pub frame_interval_ms: Percentiles,
    /// From a video sample's arrival to the UI frame that takes its picture
    /// (decoding included; the rasterising of that frame comes on top), ms.
    pub video_to_screen_ms: Percentiles,
    /// From an input change to its command on the wire, ms.
    pub input_to_command_ms: Percentiles,
    /// Screenshots written.
    pub screenshots: Vec<PathBuf>,
}

/// Median, 95th percentile and maximum of some durations.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Percentiles {
    /// How many.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

impl Percentiles {
    fn of<'a>(values: impl IntoIterator<Item = &'a f64>) -> Self {
        let values: Vec<f64> = values.into_iter().copied().collect();
        let at = |q| percentile(&values, q).unwrap_or(0.0);
        Self {
            count: values.len(),
            p50: at(0.5),
            p95: at(0.95),
            max: at(1.0),
        }
    }
}

/// What a screenshot's sidecar says was drawn.
#[derive(Debug, Clone, Serialize)]
struct Drawn {
    /// Window pixels per egui point.
    pixels_per_point: f32,
    /// The video's rectangle in the screenshot, pixels: x0, y0, x1, y1.
    video_rect: Option<[f32; 4]>,
    /// The picture on the screen and where it was captured.
    picture: Option<DrawnPicture>,
    /// The guidance drawn.
    guidance: Option<DrawnGuidance>,
    /// The fleet's list in the panel.
    fleet: Vec<String>,
    /// The window's figures so far.
    report: WindowReport,
}

#[derive(Debug, Clone, Serialize)]
struct DrawnPicture {
    seq: u64,
    width: usize,
    height: usize,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    /// x, y, z, roll, pitch, yaw of the camera on the vehicle.
    vehicle_from_camera: [f64; 6],
    /// x, y, yaw of the vehicle at the capture.
    world_from_vehicle: Option<[f64; 3]>,
    stale: bool,
}

#[derive(Debug, Clone, Serialize)]
struct DrawnGuidance {
    /// x, y, yaw of the anchor.
    anchor: [f64; 3],
    /// The followed mode's points in the anchor's frame.
    chosen: Vec<[f64; 2]>,
    /// The preview point w_td in the anchor's frame.
    preview: [f64; 2],
    probabilities: Vec<f64>,
}

/// The screenshots to take.
#[derive(Debug)]
struct Shots {
    path: Option<PathBuf>,
    at: Vec<f64>,
    next: usize,
    /// The image asked for and not yet delivered, and what was drawn then.
    pending: Option<(Delivery, Drawn)>,
}

/// Where egui delivers a screenshot.
type Delivery = Arc<Mutex<Option<Arc<egui::ColorImage>>>>;

impl Shots {
    fn file(&self, index: usize) -> Option<PathBuf> {
        let path = self.path.as_ref()?;
        if self.at.len() <= 1 {
            return Some(path.clone());
        }
        let stem = path
            .file_stem()
            .map_or("screenshot".into(), |s| s.to_string_lossy());
        let ext = path
            .extension()
            .map_or("png".into(), |e| e.to_string_lossy());
        Some(path.with_file_name(format!("{stem}-{}.{ext}", index + 1)))
    }
}

/// The picture on the screen, without its pixels (those are in the
/// texture).
pub(crate) struct OnScreen {
    pub(crate) picture: Picture,
    pub(crate) texture: egui::TextureHandle,
}

impl std::fmt::Debug for OnScreen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnScreen")
            .field("picture", &self.picture)
            .finish_non_exhaustive()
    }
}

/// The video as this station receives it: frames shown and payload per
/// second, measured over the last second (the vehicle's own account of its
/// rate is [`protocol::VideoRate`]).
#[derive(Debug)]
pub(crate) struct VideoReceived {
    since: Instant,
    frames: u64,
    bytes: u64,
    /// Frames shown per second.
    pub(crate) fps: f64,
    /// Video payload, kbit/s.
    pub(crate) kbit_s: f64,
}

impl VideoReceived {
    fn update(&mut self, counts: Option<&VideoCounts>) {
        let Some(counts) = counts else {
            return;
        };
        let elapsed = self.since.elapsed().as_secs_f64();
        if elapsed < 1.0 {
            return;
        }
        let frames = VideoCounts::get(&counts.shown);
        let bytes = VideoCounts::get(&counts.bytes);
        // A study's next run is a new session, whose counts start from 0.
        self.fps = frames.saturating_sub(self.frames) as f64 / elapsed;
        self.kbit_s = bytes.saturating_sub(self.bytes) as f64 * 8.0 / 1e3 / elapsed;
        (self.frames, self.bytes, self.since) = (frames, bytes, Instant::now());
    }
}

struct StationApp {
    link: WindowLink,
    /// A study's participant drives (see [`WindowOptions::study`]).
    study: bool,
    map: draw::MiniMap,
    report: Arc<Mutex<WindowReport>>,
    stop: Arc<AtomicBool>,
    started: Instant,
    /// What is drawn: a copy of the session's screen (frozen while a
    /// screenshot is taken, so the image and its sidecar agree).
    screen: Screen,
    on_screen: Option<OnScreen>,
    shots: Shots,
    frame_cpu_ms: VecDeque<f64>,
    frame_interval_ms: VecDeque<f64>,
    video_to_screen_ms: VecDeque<f64>,
    last_frame: Option<Instant>,
    /// Frames drawn.
    frames: usize,
    keys: Keys,
    confirm_release: bool,
    video_received: VideoReceived,
}

impl std::fmt::Debug for StationApp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StationApp").finish_non_exhaustive()
    }
}

fn push_kept(values: &mut VecDeque<f64>, value: f64) {
    if values.len() == FRAMES_KEPT {
        values.pop_front();
    }
    values.push_back(value);
}

impl StationApp {
    fn new(
        options: WindowOptions,
        link: WindowLink,
        map: draw::MiniMap,
        report: Arc<Mutex<WindowReport>>,
        stop: Arc<AtomicBool>,
    ) -> Self {
        let shots = Shots {
            path: options.screenshot.clone(),
            at: options.seconds.clone(),
            next: 0,
            pending: None,
        };
        Self {
            link,
            study: options.study,
            map,
            report,
            stop,
            started: Instant::now(),
            screen: Screen::default(),
            on_screen: None,
            shots,
            frame_cpu_ms: VecDeque::new(),
            frame_interval_ms: VecDeque::new(),
            video_to_screen_ms: VecDeque::new(),
            last_frame: None,
            frames: 0,
            keys: Keys::default(),
            confirm_release: false,
            video_received: VideoReceived {
                since: Instant::now(),
                frames: 0,
                bytes: 0,
                fps: 0.0,
                kbit_s: 0.0,
            },
        }
    }

    fn frozen(&self) -> bool {
        self.shots.pending.is_some()
    }

    /// Takes the session's screen and the newest picture, unless frozen.
    fn take_news(&mut self, ctx: &egui::Context) {
        if self.frozen() {
            return;
        }
        self.screen = lock(&self.link.screen).clone();
        self.video_received.update(self.screen.video.as_deref());
        let Some(picture) = self.link.pictures.take() else {
            return;
        };
        let image = egui::ColorImage::from_rgba_unmultiplied(
            [picture.width, picture.height],
            &picture.rgba,
        );
        let texture = match self.on_screen.take() {
            Some(mut shown) => {
                shown.texture.set(image, egui::TextureOptions::NEAREST);
                shown.texture
            }
            None => ctx.load_texture("video", image, egui::TextureOptions::NEAREST),
        };
        push_kept(
            &mut self.video_to_screen_ms,
            picture.arrived.elapsed().as_secs_f64() * 1e3,
        );
        let picture = Picture {
            rgba: Vec::new(),
            ..picture
        };
        self.on_screen = Some(OnScreen { picture, texture });
    }

    /// The keys held; the emergency stop engages on the key's press.
    fn read_keys(&mut self, ctx: &egui::Context) {
        use egui::Key;
        let keys = ctx.input(|i| Keys {
            left: i.key_down(Key::ArrowLeft) || i.key_down(Key::A),
            right: i.key_down(Key::ArrowRight) || i.key_down(Key::D),
            up: i.key_down(Key::ArrowUp) || i.key_down(Key::W),
            down: i.key_down(Key::ArrowDown) || i.key_down(Key::S),
            e_stop: i.key_down(Key::Space),
            reverse: i.key_down(Key::R),
        });
        let (claim, toggle, enter) = ctx.input(|i| {
            (
                i.key_pressed(Key::C),
                i.key_pressed(Key::M),
                i.key_pressed(Key::Enter),
            )
        });
        if keys.e_stop && !self.keys.e_stop {
            self.link.request(Request::EngageEStop);
        }
        if self.study {
            if enter {
                self.start_run();
            }
        } else {
            self.control_keys(claim, toggle);
        }
        if keys != self.keys {
            self.keys = keys;
            *lock(&self.link.keys) = KeysAt {
                keys,
                changed: Some(Instant::now()),
            };
        }
    }

    /// C claims control, M switches the framework.
    fn control_keys(&self, claim: bool, toggle: bool) {
        if claim {
            self.link.request(Request::Claim);
        }
        if toggle {
            let mode = match self.screen.mode_wanted {
                Some(ControlMode::Dc) => ControlMode::Ptgc,
                _ => ControlMode::Dc,
            };
            self.link.request(Request::SetMode(mode));
        }
    }

    /// The participant starts the run the study waits for.
    fn start_run(&self) {
        if self.screen.study.as_ref().is_some_and(|p| p.waiting) {
            self.link.start.store(true, Ordering::Relaxed);
        }
    }

    /// The controls along the top: in a study only the start and the
    /// emergency stop.
    fn controls(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            if self.study {
                let waiting = self.screen.study.as_ref().is_some_and(|p| p.waiting);
                if ui
                    .add_enabled(waiting, egui::Button::new("Start (Enter)"))
                    .clicked()
                {
                    self.start_run();
                }
            } else {
                self.control_buttons(ui);
            }
            ui.separator();
            self.emergency_stop(ui);
        });
    }

    /// Claim, release and the framework.
    fn control_buttons(&mut self, ui: &mut egui::Ui) {
        let held = self.screen.held;
        if ui
            .add_enabled(!held, egui::Button::new("Claim control (C)"))
            .clicked()
        {
            self.link.request(Request::Claim);
        }
        if ui
            .add_enabled(
                held || self.screen.wants_control,
                egui::Button::new("Release control"),
            )
            .clicked()
        {
            self.link.request(Request::Release);
        }
        ui.separator();
        ui.label("Mode (M):");
        let wanted = self.screen.mode_wanted;
        for mode in [ControlMode::Dc, ControlMode::Ptgc] {
            let label = match mode {
                ControlMode::Dc => "DC",
                ControlMode::Ptgc => "PTGC",
            };
            if ui.selectable_label(wanted == Some(mode), label).clicked() {
                self.link.request(Request::SetMode(mode));
            }
        }
    }

    /// The emergency stop and its confirmed release.
    fn emergency_stop(&mut self, ui: &mut egui::Ui) {
        let stop = egui::Button::new(
            egui::RichText::new("EMERGENCY STOP (Space)")
                .strong()
                .color(egui::Color32::WHITE),
        )
        .fill(egui::Color32::from_rgb(200, 0, 0));
        if ui.add(stop).clicked() {
            self.link.request(Request::EngageEStop);
        }
        let latched = self
            .screen
            .state
            .as_ref()
            .is_some_and(|s| s.safety == SafetyState::EStop);
        if self.confirm_release {
            ui.label("Release the emergency stop?");
            if ui.button("Yes, release").clicked() {
                self.link.request(Request::ReleaseEStop);
                self.confirm_release = false;
            }
            if ui.button("No").clicked() {
                self.confirm_release = false;
            }
        } else if ui
            .add_enabled(latched, egui::Button::new("Release emergency stop…"))
            .clicked()
        {
            self.confirm_release = true;
        }
    }

    /// Asks for the next screenshot when its time has come, and writes
    /// the one delivered.
    fn screenshots(&mut self, ctx: &egui::Context, video_rect: Option<egui::Rect>) {
        if let Some((slot, _)) = &self.shots.pending {
            let image = lock(slot).take();
            if let Some(image) = image {
                let Some((_, drawn)) = self.shots.pending.take() else {
                    return;
                };
                let index = self.shots.next;
                self.shots.next += 1;
                if let Some(path) = self.shots.file(index) {
                    match write_screenshot(&path, &image, &drawn) {
                        Ok(()) => {
                            tracing::info!("screenshot written to {}", path.display());
                            lock(&self.report).screenshots.push(path);
                        }
                        Err(e) => tracing::error!("screenshot {}: {e}", path.display()),
                    }
                }
                if self.shots.next == self.shots.at.len() {
                    ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                }
            }
            return;
        }
        let due = self
            .shots
            .at
            .get(self.shots.next)
            .is_some_and(|&at| self.started.elapsed().as_secs_f64() >= at);
        if self.shots.path.is_some() && due {
            let drawn = self.drawn(ctx, video_rect);
            let slot: Delivery = Arc::default();
            let deliver = slot.clone();
            let wake = ctx.clone();
            ctx.send_viewport_cmd(egui::ViewportCommand::Screenshot(
                egui::ScreenshotCallback::new(move |image| {
                    *lock(&deliver) = Some(image);
                    wake.request_repaint();
                }),
            ));
            self.shots.pending = Some((slot, drawn));
        }
    }

    fn figures(&self) -> WindowReport {
        WindowReport {
            frames: self.frames,
            frame_cpu_ms: Percentiles::of(&self.frame_cpu_ms),
            frame_interval_ms: Percentiles::of(&self.frame_interval_ms),
            video_to_screen_ms: Percentiles::of(&self.video_to_screen_ms),
            input_to_command_ms: Percentiles::of(&self.screen.input_to_command_ms),
            screenshots: lock(&self.report).screenshots.clone(),
        }
    }

    /// What this frame draws, for a screenshot's sidecar.
    fn drawn(&self, ctx: &egui::Context, video_rect: Option<egui::Rect>) -> Drawn {
        let ppp = ctx.pixels_per_point();
        let picture = self.on_screen.as_ref().map(|shown| {
            let p = &shown.picture;
            let m = p.vehicle_from_camera;
            DrawnPicture {
                seq: p.seq,
                width: p.width,
                height: p.height,
                fx: p.intrinsics.fx,
                fy: p.intrinsics.fy,
                cx: p.intrinsics.cx,
                cy: p.intrinsics.cy,
                vehicle_from_camera: [m.x, m.y, m.z, m.roll, m.pitch, m.yaw],
                world_from_vehicle: draw::capture_pose(&self.screen, p)
                    .map(|pose| [pose.x, pose.y, pose.yaw]),
                stale: p.arrived.elapsed() > STALE_AFTER,
            }
        });
        let guidance = self.screen.guidance.as_ref().and_then(|(g, anchor)| {
            let anchor: Pose2 = (*anchor)?;
            Some(DrawnGuidance {
                anchor: [anchor.x, anchor.y, anchor.yaw],
                chosen: g.trajectories[g.chosen]
                    .points
                    .iter()
                    .map(|p| [p.x, p.y])
                    .collect(),
                preview: [g.preview_point.x, g.preview_point.y],
                probabilities: g.trajectories.iter().map(|t| t.probability).collect(),
            })
        });
        Drawn {
            pixels_per_point: ppp,
            video_rect: video_rect
                .map(|r| [r.min.x * ppp, r.min.y * ppp, r.max.x * ppp, r.max.y * ppp]),
            picture,
            guidance,
            fleet: self.screen.fleet.clone(),
            report: self.figures(),
        }
    }
}

fn write_screenshot(path: &Path, image: &egui::ColorImage, drawn: &Drawn) -> std::io::Result<()> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let [width, height] = image.size;
    let mut encoder = png::Encoder::new(file, width as u32, height as u32);
    encoder.set_color(png::ColorType::Rgba);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
    writer
        .write_image_data(image.as_raw())
        .map_err(std::io::Error::other)?;
    writer.finish().map_err(std::io::Error::other)?;
    let mut sidecar = path.as_os_str().to_owned();
    sidecar.push(".json");
    let json = serde_json::to_string_pretty(drawn).map_err(std::io::Error::other)?;
    std::fs::write(PathBuf::from(sidecar), json)
}

impl eframe::App for StationApp {
    fn on_exit(&mut self) {
        *lock(&self.report) = self.figures();
    }

    fn clear_color(&self, _visuals: &egui::Visuals) -> [f32; 4] {
        BACKGROUND.to_normalized_gamma_f32()
    }

    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        self.frames += 1;
        if let Some(cpu) = frame.info().cpu_usage {
            push_kept(&mut self.frame_cpu_ms, f64::from(cpu) * 1e3);
        }
        if let Some(last) = self.last_frame.replace(Instant::now()) {
            push_kept(
                &mut self.frame_interval_ms,
                last.elapsed().as_secs_f64() * 1e3,
            );
        }
        self.take_news(&ctx);
        self.read_keys(&ctx);
        // Space is the emergency stop, never a click on a focused button.
        if let Some(focused) = ctx.memory(|m| m.focused()) {
            ctx.memory_mut(|m| m.surrender_focus(focused));
        }
        egui::Panel::top("controls").show(ui, |ui| self.controls(ui));
        egui::Panel::right("hud").exact_size(330.0).show(ui, |ui| {
            if self.study {
                draw::participant_hud(ui, &self.screen);
            } else {
                draw::hud(ui, &self.screen, &self.on_screen, &self.video_received);
            }
            self.map.show(ui, &self.screen);
        });
        egui::Panel::bottom("plots")
            .exact_size(170.0)
            .show(ui, |ui| draw::plots(ui, &self.screen, self.study));
        if let Some(prompt) = &self.screen.study {
            draw::study_prompt(&ctx, prompt);
        }
        // No panel background under the video: software rendering pays for
        // every pixel painted.
        let video_rect = egui::CentralPanel::no_frame()
            .show(ui, |ui| {
                draw::video(ui, &self.screen, self.on_screen.as_ref())
            })
            .inner;
        self.screenshots(&ctx, video_rect);
        if self.stop.load(Ordering::Relaxed) {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
        // Pictures wake the window; the session's figures, the staleness
        // and the keys move on even when none comes.
        ctx.request_repaint_after(Duration::from_millis(20));
    }
}
