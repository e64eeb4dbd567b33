//! The window's parts: the video with the trajectories drawn in, the HUD,
//! the mini-map and the plots.

use eframe::egui::{self, Color32, FontId, Pos2, Rect, Sense, Stroke, Vec2, pos2};
use egui_plot::{Line, Plot, PlotPoints};
use nalgebra::Point2;
use protocol::{ControlMode, Guidance, Pose2, VehicleState};

use super::overlay::FrameCamera;
use super::{OnScreen, STALE_AFTER, VideoReceived};
use crate::input::InUse;
use crate::session::geometry::RoadGeometry;
use crate::session::person::{Screen, StudyPrompt};
use crate::video::{Picture, VideoCounts};

/// The followed trajectory.
pub const CHOSEN: Color32 = Color32::from_rgb(255, 0, 255);
/// The other modes.
const OTHER: Color32 = Color32::from_rgba_premultiplied(0, 150, 150, 150);
/// The preview point w_td.
const PREVIEW: Color32 = Color32::from_rgb(255, 220, 0);
/// A capture pose further than this from any state's is not used, ns.
const POSE_MATCH_NS: u64 = 100_000_000;

/// Where the vehicle was when `picture` was captured: the state with the
/// capture's stamp, or the nearest within 100 ms.
pub(super) fn capture_pose(screen: &Screen, picture: &Picture) -> Option<Pose2> {
    let at = picture.capture_stamp.as_nanos();
    screen
        .poses
        .iter()
        .map(|(stamp, pose)| (stamp.as_nanos().abs_diff(at), *pose))
        .filter(|(gap, _)| *gap <= POSE_MATCH_NS)
        .min_by_key(|(gap, _)| *gap)
        .map(|(_, pose)| pose)
}

/// The video, as large as fits, with the trajectories drawn in; the
/// rectangle it fills.
pub(super) fn video(ui: &mut egui::Ui, screen: &Screen, shown: Option<&OnScreen>) -> Option<Rect> {
    let available = ui.available_rect_before_wrap();
    let painter = ui.painter_at(available);
    let Some(shown) = shown else {
        painter.text(
            available.center(),
            egui::Align2::CENTER_CENTER,
            "NO VIDEO YET",
            FontId::proportional(32.0),
            Color32::from_rgb(230, 60, 60),
        );
        return None;
    };
    let p = &shown.picture;
    let aspect = p.width as f32 / p.height as f32;
    let size = if available.width() / available.height() > aspect {
        Vec2::new(available.height() * aspect, available.height())
    } else {
        Vec2::new(available.width(), available.width() / aspect)
    };
    let rect = Rect::from_center_size(available.center(), size);
    let uv = Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0));
    painter.image(shown.texture.id(), rect, uv, Color32::WHITE);
    if let (Some((guidance, Some(anchor))), Some(at)) = (&screen.guidance, capture_pose(screen, p))
    {
        let camera = FrameCamera {
            intrinsics: p.intrinsics,
            size: [p.width as f64, p.height as f64],
            vehicle_from_camera: p.vehicle_from_camera,
            world_from_vehicle: at,
        };
        trajectories(&ui.painter_at(rect), rect, p, &camera, guidance, anchor);
    }
    frame_age(&painter, rect, p);
    Some(rect)
}

/// The guidance's trajectories (the chosen one bold, each with its
/// probability) and its preview point, projected through the frame's
/// camera from `anchor` onto the video in `rect`.
fn trajectories(
    painter: &egui::Painter,
    rect: Rect,
    p: &Picture,
    camera: &FrameCamera,
    guidance: &Guidance,
    anchor: &Pose2,
) {
    let to_screen = |px: [f64; 2]| {
        pos2(
            rect.min.x + (px[0] / p.width as f64) as f32 * rect.width(),
            rect.min.y + (px[1] / p.height as f64) as f32 * rect.height(),
        )
    };
    for (i, mode) in guidance.trajectories.iter().enumerate() {
        let path: Vec<Point2<f64>> = mode.points.iter().map(|q| Point2::new(q.x, q.y)).collect();
        let chosen = i == guidance.chosen;
        let stroke = if chosen {
            Stroke::new(5.0, CHOSEN)
        } else {
            Stroke::new(2.0, OTHER)
        };
        for line in camera.polylines(*anchor, &path) {
            let points: Vec<Pos2> = line.into_iter().map(to_screen).collect();
            if let Some(end) = points.last() {
                painter.text(
                    *end,
                    egui::Align2::LEFT_BOTTOM,
                    format!("{:.0} %", 100.0 * mode.probability),
                    FontId::proportional(13.0),
                    if chosen {
                        CHOSEN
                    } else {
                        Color32::from_rgb(0, 200, 200)
                    },
                );
            }
            painter.add(egui::Shape::line(points, stroke));
        }
    }
    let w = guidance.preview_point;
    if let Some(px) = camera.project(*anchor, Point2::new(w.x, w.y)) {
        painter.circle_stroke(to_screen(px), 8.0, Stroke::new(3.0, PREVIEW));
    }
}

/// The frame's number and age on the video in `rect`, and a warning across
/// it once the frame is older than [`STALE_AFTER`].
fn frame_age(painter: &egui::Painter, rect: Rect, p: &Picture) {
    let age = p.arrived.elapsed();
    let label = format!("frame {} · {} ms old", p.seq, age.as_millis());
    painter.text(
        rect.left_top() + Vec2::new(8.0, 8.0),
        egui::Align2::LEFT_TOP,
        label,
        FontId::monospace(14.0),
        Color32::WHITE,
    );
    if age > STALE_AFTER {
        painter.rect_filled(
            Rect::from_center_size(rect.center(), Vec2::new(rect.width() * 0.8, 60.0)),
            4.0,
            Color32::from_rgba_unmultiplied(120, 0, 0, 200),
        );
        painter.text(
            rect.center(),
            egui::Align2::CENTER_CENTER,
            format!("VIDEO STALE — last frame {:.1} s ago", age.as_secs_f64()),
            FontId::proportional(28.0),
            Color32::WHITE,
        );
    }
}

fn bar(ui: &mut egui::Ui, label: &str, value: f64, color: Color32) {
    ui.horizontal(|ui| {
        ui.label(format!("{label:9}"));
        let (rect, _) = ui.allocate_exact_size(Vec2::new(150.0, 12.0), Sense::hover());
        ui.painter().rect_filled(rect, 2.0, Color32::from_gray(50));
        let filled = Rect::from_min_size(
            rect.min,
            Vec2::new(rect.width() * value.clamp(0.0, 1.0) as f32, rect.height()),
        );
        ui.painter().rect_filled(filled, 2.0, color);
        ui.label(format!("{:3.0} %", 100.0 * value));
    });
}

/// Speed, steering, pedals, delay, link, mode, safety, holder, input, lap,
/// notices.
pub(super) fn hud(
    ui: &mut egui::Ui,
    screen: &Screen,
    shown: &Option<OnScreen>,
    video: &VideoReceived,
) {
    car_and_link(ui, screen, |ui, s| {
        let delay = s.measured_delay.map_or("not measured yet".to_owned(), |d| {
            format!("{:.0} ms", d.as_secs_f64() * 1e3)
        });
        ui.label(big(format!("delay {delay}")));
        let mode = match s.mode {
            ControlMode::Dc => "DC",
            ControlMode::Ptgc => "PTGC",
        };
        ui.label(format!("mode {mode} · safety {:?}", s.safety));
        safeguards(ui, &s.safeguards);
        let holder = match &s.controller_id {
            Some(id) if screen.held => format!("{id} (this station)"),
            Some(id) => id.to_string(),
            None => "nobody".into(),
        };
        ui.label(format!("control: {holder}"));
    });
    ui.separator();
    let frame_age = shown.as_ref().map_or("–".to_owned(), |s| {
        format!("{} ms", s.picture.arrived.elapsed().as_millis())
    });
    let (lost_frames, bad) = screen.video.as_deref().map_or((0, 0), |c| {
        (VideoCounts::get(&c.lost), VideoCounts::get(&c.bad))
    });
    ui.label(format!(
        "video {:4.1} fps · {:5.0} kbit/s · frame age {frame_age}",
        video.fps, video.kbit_s
    ));
    // What the vehicle's congestion control says: its estimate of the link
    // and the rung of the ladder the video is on.
    if let Some(rate) = screen.video.as_deref().and_then(VideoCounts::rate) {
        let size = shown.as_ref().map_or("–".to_owned(), |s| {
            format!("{}×{}", s.picture.width, s.picture.height)
        });
        ui.label(format!("{rate} · {size}"));
    }
    // States shown over the last second of the plot's history.
    let newest = screen.history.back().map_or(0.0, |p| p.t);
    let states_per_s = screen
        .history
        .iter()
        .rev()
        .take_while(|p| p.t > newest - 1.0)
        .count();
    ui.label(format!(
        "states {states_per_s}/s · lost: {} states, {} frames, {} undecodable",
        screen.states_lost, lost_frames, bad
    ));
    ui.separator();
    input_panel(ui, screen);
    let (lap, fraction) = screen.lap;
    ui.label(format!(
        "lap {lap}: {:3.0} % · {} done",
        100.0 * fraction,
        screen.laps.len()
    ));
    if let Some(last) = screen.laps.last() {
        ui.label(format!(
            "last lap: TCT {:.1} s, D2C {:.1} m², SE {:.2}°",
            last.tct, last.d2c, last.se
        ));
    }
    ui.separator();
    for notice in screen.notices.iter().rev().take(3) {
        ui.small(notice);
    }
    fleet(ui, screen);
}

/// The fleet's list: a line per vehicle, as `operator-station fleet`
/// prints it.
fn fleet(ui: &mut egui::Ui, screen: &Screen) {
    ui.separator();
    egui::CollapsingHeader::new(format!("fleet: {} vehicle(s)", screen.fleet.len()))
        .default_open(true)
        .show(ui, |ui| {
            for line in &screen.fleet {
                ui.label(egui::RichText::new(line).monospace().small());
            }
        });
}

/// The study's words to the participant, over the video.
pub(super) fn study_prompt(ctx: &egui::Context, prompt: &StudyPrompt) {
    egui::Window::new("study")
        .title_bar(false)
        .resizable(false)
        .anchor(egui::Align2::CENTER_CENTER, Vec2::ZERO)
        .default_width(520.0)
        .show(ctx, |ui| {
            ui.label(egui::RichText::new(&prompt.text).size(22.0).strong());
        });
}

/// The HUD of a study's participant: speed, steering, safety, the link's
/// loss, the input, the lap's progress — never the framework, the delay or
/// the figures that would tell them.
pub(super) fn participant_hud(ui: &mut egui::Ui, screen: &Screen) {
    car_and_link(ui, screen, |ui, s| {
        ui.label(format!("safety {:?}", s.safety));
        safeguards(ui, &s.safeguards);
    });
    ui.separator();
    input_panel(ui, screen);
    ui.label(format!("lap: {:3.0} %", 100.0 * screen.lap.1));
}

/// What the vehicle's safety envelope did, and the emergency brake large
/// and red while it holds.
fn safeguards(ui: &mut egui::Ui, g: &protocol::Safeguards) {
    ui.label(format!(
        "envelope: {} clamps · {} plans refused · {} emergency brakes",
        g.clamps(),
        g.plans_refused(),
        g.emergency_brakes
    ));
    if !g.braking.is_empty() {
        ui.label(big(g.braking.clone()).color(Color32::RED));
    }
}

/// Text the HUD shows large.
fn big(text: String) -> egui::RichText {
    egui::RichText::new(text).size(26.0).strong()
}

/// The head of both HUDs: speed and steering, then `details` of the state
/// (or that none came yet), and the link's loss.
fn car_and_link(
    ui: &mut egui::Ui,
    screen: &Screen,
    details: impl FnOnce(&mut egui::Ui, &VehicleState),
) {
    match &screen.state {
        Some(s) => {
            ui.label(big(format!("{:5.1} km/h", s.speed * 3.6)));
            ui.label(format!(
                "steering angle {:+5.1}°",
                s.steering_angle.to_degrees()
            ));
            details(ui, s);
        }
        None => {
            ui.label(big("no state yet".into()));
        }
    }
    if let Some(lost) = screen.link_lost_for {
        ui.colored_label(
            Color32::from_rgb(255, 80, 80),
            big(format!("LINK LOST {:.1} s", lost.as_secs_f64())),
        );
    }
}

/// The input going out: the device, steering, the pedals, the dead-man.
fn input_panel(ui: &mut egui::Ui, screen: &Screen) {
    if let Some(input) = &screen.input {
        let device = input.device.as_deref().unwrap_or("none");
        let in_use = match input.in_use {
            InUse::Keyboard => "keyboard",
            InUse::Device => "device",
        };
        ui.label(format!("input: {in_use} (device: {device})"));
        let gear = if input.input.reverse {
            "R (reverse)"
        } else {
            "D"
        };
        ui.label(format!("gear {gear}"));
        let steer = input.input.steering;
        ui.label(format!("steering input {:+4.0} % (+ left)", 100.0 * steer));
        bar(
            ui,
            "throttle",
            input.input.throttle,
            Color32::from_rgb(60, 180, 60),
        );
        bar(
            ui,
            "brake",
            input.input.brake,
            Color32::from_rgb(200, 60, 60),
        );
        if !input.deadman {
            ui.colored_label(Color32::from_rgb(255, 160, 0), "deadman not held");
        }
        if let Some(notice) = &input.notice {
            ui.colored_label(Color32::from_rgb(255, 80, 80), notice);
        }
    }
}

/// The road seen from above with the vehicle and its predicted path.
#[derive(Debug, Clone)]
pub(super) struct MiniMap {
    /// The lane's centre and the carriageway's edges, world frame.
    lines: Vec<Vec<Point2<f64>>>,
    min: Point2<f64>,
    max: Point2<f64>,
}

impl MiniMap {
    pub(super) fn new(road: &RoadGeometry) -> Self {
        let step = (road.line.length() / 400.0).max(1.0);
        let lines: Vec<Vec<Point2<f64>>> = [road.right_edge, road.lane_offset, road.left_edge]
            .iter()
            .map(|&offset| road.line.sample(step, offset))
            .collect();
        let all = lines.iter().flatten();
        let min = all.clone().fold(Point2::new(f64::MAX, f64::MAX), |m, p| {
            Point2::new(m.x.min(p.x), m.y.min(p.y))
        });
        let max = all.fold(Point2::new(f64::MIN, f64::MIN), |m, p| {
            Point2::new(m.x.max(p.x), m.y.max(p.y))
        });
        Self { lines, min, max }
    }

    pub(super) fn show(&self, ui: &mut egui::Ui, screen: &Screen) {
        let side = ui.available_width().min(ui.available_height()).max(50.0);
        let (rect, _) = ui.allocate_exact_size(Vec2::splat(side), Sense::hover());
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 4.0, Color32::from_gray(30));
        let span = (self.max.x - self.min.x)
            .max(self.max.y - self.min.y)
            .max(1.0);
        let scale = f64::from(rect.width() - 16.0) / span;
        let centre = Point2::new(
            (self.min.x + self.max.x) / 2.0,
            (self.min.y + self.max.y) / 2.0,
        );
        let to_map = |p: Point2<f64>| {
            pos2(
                rect.center().x + ((p.x - centre.x) * scale) as f32,
                rect.center().y - ((p.y - centre.y) * scale) as f32,
            )
        };
        for (i, line) in self.lines.iter().enumerate() {
            let color = if i == 1 {
                Color32::from_gray(90)
            } else {
                Color32::from_gray(170)
            };
            let points: Vec<Pos2> = line.iter().map(|&p| to_map(p)).collect();
            painter.add(egui::Shape::line(points, Stroke::new(1.0, color)));
        }
        if let Some((g, Some(anchor))) = &screen.guidance {
            let (c, s) = (anchor.yaw.cos(), anchor.yaw.sin());
            let path: Vec<Pos2> = g.trajectories[g.chosen]
                .points
                .iter()
                .map(|q| {
                    to_map(Point2::new(
                        anchor.x + c * q.x - s * q.y,
                        anchor.y + s * q.x + c * q.y,
                    ))
                })
                .collect();
            painter.add(egui::Shape::line(path, Stroke::new(2.5, CHOSEN)));
        }
        if let Some(state) = &screen.state {
            let p = state.world_from_vehicle;
            let at = to_map(Point2::new(p.x, p.y));
            let heading = Vec2::new(p.yaw.cos() as f32, -(p.yaw.sin() as f32));
            let side = Vec2::new(-heading.y, heading.x);
            let nose = at + heading * 9.0;
            let tail = [
                at - heading * 5.0 + side * 5.0,
                at - heading * 5.0 - side * 5.0,
            ];
            painter.add(egui::Shape::convex_polygon(
                vec![nose, tail[0], tail[1]],
                Color32::from_rgb(255, 255, 255),
                Stroke::NONE,
            ));
        }
    }
}

/// Loop delay (not in a study) and speed over the last 30 s.
pub(super) fn plots(ui: &mut egui::Ui, screen: &Screen, study: bool) {
    let newest = screen.history.back().map_or(0.0, |p| p.t);
    let delay: Vec<[f64; 2]> = screen
        .history
        .iter()
        .filter_map(|p| p.delay_ms.map(|d| [p.t - newest, d]))
        .collect();
    let speed: Vec<[f64; 2]> = screen
        .history
        .iter()
        .map(|p| [p.t - newest, p.speed_kmh])
        .collect();
    let width = ui.available_width() / 2.0 - 8.0;
    let height = ui.available_height();
    let plots = [
        (
            "delay",
            "loop delay, ms",
            delay,
            Color32::from_rgb(255, 160, 0),
        ),
        (
            "speed",
            "speed, km/h",
            speed,
            Color32::from_rgb(80, 160, 255),
        ),
    ];
    ui.horizontal(|ui| {
        for (id, label, points, color) in plots.into_iter().skip(usize::from(study)) {
            ui.allocate_ui(Vec2::new(width, height), |ui| {
                Plot::new(id)
                    .height(height)
                    .include_y(0.0)
                    .include_x(-30.0)
                    .include_x(0.0)
                    .allow_drag(false)
                    .allow_zoom(false)
                    .allow_scroll(false)
                    .show_background(false)
                    .y_axis_label(label)
                    .show(ui, |plot| {
                        plot.line(Line::new(label, PlotPoints::from(points)).color(color));
                    });
            });
        }
    });
}
