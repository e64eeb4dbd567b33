//! A spinning 32-line LiDAR like Velodyne's HDL-32E, by ray casts into the
//! world's colliders (parry, through rapier's query pipeline).
//!
//! A frame is one revolution sampled at one instant (no motion skew): 32
//! lines from +10.67° to −30.67° × 200 azimuths = 6400 rays, 20 frames a
//! second = 128 000 points/s. Ranges get Gaussian noise; intensity depends on
//! what was hit, and retro-reflective lane paint returns the most.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use crate::ground::Ground;
use crate::{Sim, Surface};
use road::ObjectKind;

/// How the LiDAR samples the world.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarConfig {
    /// Elevation of each line, degrees.
    pub vertical_deg: Vec<f64>,
    /// Azimuths per revolution.
    pub azimuth_steps: u32,
    /// Longest range, m.
    pub max_range: f64,
    /// Standard deviation of the range noise, m (0: none).
    pub range_noise_std: f64,
    /// Where the sensor sits on the vehicle.
    pub vehicle_from_lidar: Isometry3<f64>,
}

impl LidarConfig {
    /// The HDL-32E's pattern on the roof: 32 lines, 200 azimuths, 100 m, 2 cm noise.
    pub fn hdl32e() -> Self {
        let lines = 32;
        let (top, bottom) = (10.67, -30.67);
        Self {
            vertical_deg: (0..lines)
                .map(|i| top + (bottom - top) * f64::from(i) / f64::from(lines - 1))
                .collect(),
            azimuth_steps: 200,
            max_range: 100.0,
            range_noise_std: 0.02,
            vehicle_from_lidar: crate::rig::vehicle_from_lidar(),
        }
    }

    /// Rays per frame.
    pub fn rays(&self) -> usize {
        self.vertical_deg.len() * self.azimuth_steps as usize
    }
}

/// One return, in the vehicle frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarPoint {
    /// Position in the vehicle frame, m.
    pub point_in_vehicle: Point3<f32>,
    /// Reflectivity, 0 ..= 1.
    pub intensity: f32,
    /// Which line (0: the highest).
    pub ring: u8,
}

/// The sensor, with its noise generator.
#[derive(Debug)]
pub struct Lidar {
    config: LidarConfig,
    /// Unit ray directions in the LiDAR frame, line by line.
    directions: Vec<(u8, Vector3<f64>)>,
    rng: StdRng,
    noise: Option<Normal<f64>>,
}

impl Lidar {
    /// A LiDAR whose noise is drawn from `seed`.
    pub fn new(config: LidarConfig, seed: u64) -> Self {
        let mut directions = Vec::with_capacity(config.rays());
        for step in 0..config.azimuth_steps {
            let azimuth = std::f64::consts::TAU * f64::from(step) / f64::from(config.azimuth_steps);
            for (ring, elevation) in config.vertical_deg.iter().enumerate() {
                let e = elevation.to_radians();
                directions.push((
                    ring as u8,
                    Vector3::new(e.cos() * azimuth.cos(), e.cos() * azimuth.sin(), e.sin()),
                ));
            }
        }
        let noise = (config.range_noise_std > 0.0)
            .then(|| Normal::new(0.0, config.range_noise_std).ok())
            .flatten();
        Self {
            config,
            directions,
            rng: StdRng::seed_from_u64(seed),
            noise,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &LidarConfig {
        &self.config
    }

    /// One frame from the car's pose now.
    pub fn scan(&mut self, sim: &Sim) -> Vec<LidarPoint> {
        let world_from_vehicle = sim.snapshot().world_from_vehicle;
        let world_from_lidar = world_from_vehicle * self.config.vehicle_from_lidar;
        let origin = world_from_lidar * Point3::origin();
        let vehicle_from_world = world_from_vehicle.inverse();
        let mut points = Vec::with_capacity(self.directions.len());
        for &(ring, dir_in_lidar) in &self.directions {
            let dir = world_from_lidar.rotation * dir_in_lidar;
            let Some((range, surface)) = sim.cast_ray(&origin, &dir, self.config.max_range) else {
                continue;
            };
            let hit = origin + dir * range;
            let intensity = match surface {
                Surface::Ground => match sim.ground_at(&hit.xy()) {
                    Ground::Paint => 0.9,
                    Ground::Asphalt => 0.12,
                    Ground::Verge => 0.3,
                },
                Surface::Curb => 0.35,
                Surface::Object(kind) => object_intensity(kind),
            };
            let noisy = match &self.noise {
                Some(noise) => (range + noise.sample(&mut self.rng)).max(0.0),
                None => range,
            };
            let point_in_vehicle = vehicle_from_world * (origin + dir * noisy);
            points.push(LidarPoint {
                point_in_vehicle: point_in_vehicle.cast::<f32>(),
                intensity,
                ring,
            });
        }
        points
    }
}

fn object_intensity(kind: ObjectKind) -> f32 {
    match kind {
        ObjectKind::Building => 0.3,
        ObjectKind::Tree => 0.2,
        ObjectKind::Pole => 0.5,
        ObjectKind::ParkedCar => 0.6,
        ObjectKind::Barrier => 0.8,
    }
}
