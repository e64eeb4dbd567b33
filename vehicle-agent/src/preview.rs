//! `vehicle-agent sim`: drives the simulated car along a road with the
//! scripted lane follower and writes what its sensors produce, so a person
//! can look at it — camera PNGs, BEV PNGs, the H.264 stream and the
//! trajectory.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use camera::{CameraError, CameraModel, EncoderSettings, H264Encoder, Renderer, road_scene};
use road::{RoadError, RoadNetwork};
use vehicle_control::bev::{Bev, BevConfig};
use vehicle_sim::bev::{BevRasterizer, write_png};
use vehicle_sim::driver::LaneFollower;
use vehicle_sim::lidar::{Lidar, LidarConfig};
use vehicle_sim::rig::{SENSOR_HZ, vehicle_from_camera};
use vehicle_sim::{Sim, SimConfig, SimError, SimEvent, VehicleSnapshot};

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
    check(options)?;
    let network = RoadNetwork::load(&options.road)?;
    let mut out = Outputs::create(&options.out)?;
    let mut sensors = Sensors::new(&network, options)?;
    let (mut sim, driver) = car_in_lane(network, options.speed)?;
    let line = sim.centerlines()[0].clone();
    let params = sim.config().vehicle;
    let physics_per_frame = sim.config().physics_hz / SENSOR_HZ;
    let frames = (options.seconds * f64::from(SENSOR_HZ)).round() as usize;
    let mut summary = PreviewSummary {
        frames,
        h264_bytes: 0,
        distance_m: 0.0,
        events: Vec::new(),
    };
    let mut last = sim.snapshot().position;
    for frame in 0..frames {
        for _ in 0..physics_per_frame {
            let controls = driver.controls(&params, &line, &sim.snapshot());
            sim.step(controls);
        }
        summary.events.extend(sim.take_events());
        let car = sim.snapshot();
        summary.distance_m += (car.position - last).norm();
        last = car.position;
        out.trajectory(&car)?;
        summary.h264_bytes += sensors.camera(frame, &car, &mut out)?;
        sensors.bev(frame, &sim, &out)?;
    }
    out.flush()?;
    Ok(summary)
}

fn check(options: &PreviewOptions) -> Result<(), PreviewError> {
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
    Ok(())
}

/// The car in the second forward lane of the first road (the first where
/// there is only one), and the scripted driver that keeps it there.
fn car_in_lane(network: RoadNetwork, speed: f64) -> Result<(Sim, LaneFollower), PreviewError> {
    let cross = network.roads[0].cross_section;
    let start_lane = 1.min(cross.lanes_forward.saturating_sub(1));
    let driver = LaneFollower {
        lane_offset: cross.forward_lane_center(start_lane),
        cruise_speed: speed,
        max_lateral_accel: 3.0,
    };
    let sim = Sim::new(
        network,
        SimConfig {
            start_lane,
            ..SimConfig::default()
        },
    )?;
    Ok((sim, driver))
}

/// The files a preview writes.
struct Outputs {
    camera_dir: PathBuf,
    bev_dir: PathBuf,
    h264_path: PathBuf,
    h264: std::io::BufWriter<std::fs::File>,
    csv_path: PathBuf,
    csv: std::io::BufWriter<std::fs::File>,
}

impl Outputs {
    fn create(out: &Path) -> Result<Self, PreviewError> {
        let camera_dir = out.join("camera");
        let bev_dir = out.join("bev");
        for dir in [&camera_dir, &bev_dir] {
            std::fs::create_dir_all(dir).map_err(write_error(dir))?;
        }
        let create = |path: &Path| {
            std::fs::File::create(path)
                .map(std::io::BufWriter::new)
                .map_err(write_error(path))
        };
        let h264_path = out.join("camera.h264");
        let csv_path = out.join("trajectory.csv");
        let mut outputs = Self {
            h264: create(&h264_path)?,
            csv: create(&csv_path)?,
            camera_dir,
            bev_dir,
            h264_path,
            csv_path,
        };
        writeln!(outputs.csv, "t_s,x_m,y_m,yaw_rad,speed_mps,steer_rad")
            .map_err(write_error(&outputs.csv_path))?;
        Ok(outputs)
    }

    fn trajectory(&mut self, car: &VehicleSnapshot) -> Result<(), PreviewError> {
        writeln!(
            self.csv,
            "{:.3},{:.3},{:.3},{:.4},{:.3},{:.4}",
            car.time, car.position.x, car.position.y, car.yaw, car.speed, car.steer
        )
        .map_err(write_error(&self.csv_path))
    }

    fn flush(&mut self) -> Result<(), PreviewError> {
        self.h264.flush().map_err(write_error(&self.h264_path))?;
        self.csv.flush().map_err(write_error(&self.csv_path))
    }
}

/// The camera (renderer and encoder) and the LiDAR with its BEV.
struct Sensors {
    renderer: Renderer,
    encoder: H264Encoder,
    lidar: Lidar,
    rasterizer: BevRasterizer,
    bev: Bev,
}

impl Sensors {
    fn new(network: &RoadNetwork, options: &PreviewOptions) -> Result<Self, PreviewError> {
        let mut renderer = Renderer::new(CameraModel::driver_view(800, 600, 90f64.to_radians()))?;
        renderer.set_scene(&road_scene::build(network))?;
        let encoder = H264Encoder::new(
            800,
            600,
            EncoderSettings {
                bitrate_bps: options.bitrate_bps,
                ..EncoderSettings::default()
            },
        )?;
        Ok(Self {
            renderer,
            encoder,
            lidar: Lidar::new(LidarConfig::hdl32e(), options.seed),
            rasterizer: BevRasterizer::new(BevConfig::default()),
            bev: Bev::empty(),
        })
    }

    /// Renders frame `frame` of the car, writes its PNG and its H.264;
    /// the bytes of H.264 written.
    fn camera(
        &mut self,
        frame: usize,
        car: &VehicleSnapshot,
        out: &mut Outputs,
    ) -> Result<usize, PreviewError> {
        let image = self
            .renderer
            .render(&(car.world_from_vehicle * vehicle_from_camera()))?;
        image.write_png(out.camera_dir.join(format!("{frame:05}.png")))?;
        let encoded = self.encoder.encode(image)?;
        out.h264
            .write_all(&encoded.data)
            .map_err(write_error(&out.h264_path))?;
        Ok(encoded.data.len())
    }

    /// Scans the LiDAR and writes frame `frame`'s BEV as a PNG.
    fn bev(&mut self, frame: usize, sim: &Sim, out: &Outputs) -> Result<(), PreviewError> {
        self.rasterizer
            .rasterize(&self.lidar.scan(sim), &mut self.bev);
        let png = out.bev_dir.join(format!("{frame:05}.png"));
        write_png(&self.bev, &png).map_err(write_error(&png))
    }
}
