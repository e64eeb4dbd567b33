//! `vehicle-agent sim`: drives the simulated car along a road with the
//! scripted lane follower and writes what its sensors produce, so a person
//! can look at it — camera PNGs, BEV PNGs, the H.264 stream and the
//! trajectory.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::camera::{CameraError, CameraModel, EncoderSettings, H264Encoder, Renderer};
use crate::sim::bev::{Bev, BevConfig, BevRasterizer};
use crate::sim::driver::LaneFollower;
use crate::sim::lidar::{Lidar, LidarConfig};
use crate::sim::{Sim, SimConfig, SimError, SimEvent, scene};
use road::{RoadError, RoadNetwork};

/// Sensor frames per second (camera and LiDAR), Hz.
pub const SENSOR_HZ: u32 = 20;

/// Where the driver-view camera sits on the car: above the dashboard, a
/// little behind the windscreen, pitched 3° down.
pub fn vehicle_from_camera() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(1.5, 0.0, 1.35),
        UnitQuaternion::from_euler_angles(0.0, 3f64.to_radians(), 0.0),
    )
}

/// What to preview.
#[derive(Debug, Clone, PartialEq)]
pub struct PreviewOptions {
    /// The road file.
    pub road: PathBuf,
    /// Simulated seconds.
    pub seconds: f64,
    /// Output directory (created if missing).
    pub out: PathBuf,
    /// Cruising speed of the scripted driver, m/s.
    pub speed: f64,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Encoder bitrate, bit/s.
    pub bitrate_bps: u32,
}

/// What a preview wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct PreviewSummary {
    /// Sensor frames written (camera and BEV each).
    pub frames: usize,
    /// Bytes of H.264.
    pub h264_bytes: usize,
    /// Distance driven, m.
    pub distance_m: f64,
    /// What happened on the way.
    pub events: Vec<SimEvent>,
}

/// Why a preview failed.
#[derive(Debug, thiserror::Error)]
pub enum PreviewError {
    /// A flag is out of range.
    #[error("{0}")]
    Options(String),
    /// The road file is bad.
    #[error(transparent)]
    Road(#[from] RoadError),
    /// The world could not be built.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Rendering or encoding failed.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// An output file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

fn write_error(path: &Path) -> impl FnOnce(std::io::Error) -> PreviewError + '_ {
    move |source| PreviewError::Write {
        path: path.to_owned(),
        source,
    }
}

/// Runs the preview.
pub fn run(options: &PreviewOptions) -> Result<PreviewSummary, PreviewError> {
    if !(options.seconds.is_finite() && options.seconds > 0.0 && options.seconds <= 3600.0) {
        return Err(PreviewError::Options(format!(
            "--seconds is {}; allowed: more than 0, at most 3600",
            options.seconds
        )));
    }
    if !(options.speed.is_finite() && options.speed > 0.0 && options.speed <= 40.0) {
        return Err(PreviewError::Options(format!(
            "--speed is {} m/s; allowed: more than 0, at most 40",
            options.speed
        )));
    }
    let network = RoadNetwork::load(&options.road)?;
    let camera_dir = options.out.join("camera");
    let bev_dir = options.out.join("bev");
    for dir in [&camera_dir, &bev_dir] {
        std::fs::create_dir_all(dir).map_err(write_error(dir))?;
    }

    let lane_offset = network.roads[0]
        .cross_section
        .forward_lane_center(1.min(network.roads[0].cross_section.lanes_forward - 1));
    let start_lane = if network.roads[0].cross_section.lanes_forward > 1 {
        1
    } else {
        0
    };
    let mut renderer = Renderer::new(CameraModel::driver_view(800, 600, 90f64.to_radians()))?;
    renderer.set_scene(&scene::build(&network))?;
    let mut sim = Sim::new(
        network,
        SimConfig {
            start_lane,
            ..SimConfig::default()
        },
    )?;
    let line = sim.centerlines()[0].clone();
    let params = sim.config().vehicle;
    let driver = LaneFollower {
        lane_offset,
        cruise_speed: options.speed,
        max_lateral_accel: 3.0,
    };
    let mut lidar = Lidar::new(LidarConfig::hdl32e(), options.seed);
    let mut rasterizer = BevRasterizer::new(BevConfig::default());
    let mut bev = Bev::empty();
    let mut encoder = H264Encoder::new(
        800,
        600,
        EncoderSettings {
            bitrate_bps: options.bitrate_bps,
            ..EncoderSettings::default()
        },
    )?;

    let h264_path = options.out.join("camera.h264");
    let mut h264 = std::io::BufWriter::new(
        std::fs::File::create(&h264_path).map_err(write_error(&h264_path))?,
    );
    let csv_path = options.out.join("trajectory.csv");
    let mut csv =
        std::io::BufWriter::new(std::fs::File::create(&csv_path).map_err(write_error(&csv_path))?);
    writeln!(csv, "t_s,x_m,y_m,yaw_rad,speed_mps,steer_rad").map_err(write_error(&csv_path))?;

    let physics_per_frame = sim.config().physics_hz / SENSOR_HZ;
    let frames = (options.seconds * f64::from(SENSOR_HZ)).round() as usize;
    let mut h264_bytes = 0;
    let mut distance_m = 0.0;
    let mut events = Vec::new();
    let mut last = sim.snapshot().position;
    for frame in 0..frames {
        for _ in 0..physics_per_frame {
            let controls = driver.controls(&params, &line, &sim.snapshot());
            sim.step(controls);
        }
        events.extend(sim.take_events());
        let car = sim.snapshot();
        distance_m += (car.position - last).norm();
        last = car.position;
        writeln!(
            csv,
            "{:.3},{:.3},{:.3},{:.4},{:.3},{:.4}",
            car.time, car.position.x, car.position.y, car.yaw, car.speed, car.steer
        )
        .map_err(write_error(&csv_path))?;

        let image = renderer.render(&(car.world_from_vehicle * vehicle_from_camera()))?;
        let png = camera_dir.join(format!("{frame:05}.png"));
        image.write_png(&png)?;
        let encoded = encoder.encode(image)?;
        h264.write_all(&encoded.data)
            .map_err(write_error(&h264_path))?;
        h264_bytes += encoded.data.len();

        rasterizer.rasterize(&lidar.scan(&sim), &mut bev);
        let png = bev_dir.join(format!("{frame:05}.png"));
        bev.write_png(&png).map_err(write_error(&png))?;
    }
    h264.flush().map_err(write_error(&h264_path))?;
    csv.flush().map_err(write_error(&csv_path))?;
    Ok(PreviewSummary {
        frames,
        h264_bytes,
        distance_m,
        events,
    })
}
