//! The paper's bird's-eye-view pseudo-image (§III-A): LiDAR points inside a
//! box around the vehicle rasterised into two binary channels, ground and
//! non-ground.
//!
//! Ground is decided from the points' geometry alone: a cell's local ground
//! height is the lowest point within `ground_window_m`; a point more than
//! `ground_threshold_m` above it is non-ground. Curbs (a step up from the
//! road) and objects come out non-ground, road and sidewalk surfaces ground.
//!
//! Layout: row 0 is the far end ahead of the vehicle (+x), column 0 its left
//! (+y); cell `(row, col)` is at index `row * width + col`.

use std::path::Path;

use vehicle_control::bev::{Bev, BevConfig};

use crate::lidar::LidarPoint;

/// Reusable buffers, so a frame allocates nothing.
#[derive(Debug, Clone)]
pub struct BevRasterizer {
    config: BevConfig,
    lowest: Vec<f32>,
    scratch: Vec<f32>,
    cells: Vec<(u32, f32)>,
}

impl BevRasterizer {
    /// A rasteriser for `config`.
    pub fn new(config: BevConfig) -> Self {
        let n = config.cells();
        Self {
            config,
            lowest: vec![f32::INFINITY; n * n],
            scratch: vec![f32::INFINITY; n * n],
            cells: Vec::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &BevConfig {
        &self.config
    }

    /// Rasterises one LiDAR frame into `bev` (resized as needed).
    pub fn rasterize(&mut self, points: &[LidarPoint], bev: &mut Bev) {
        let c = self.config;
        let n = c.cells();
        bev.size = n;
        bev.ground.clear();
        bev.ground.resize(n * n, 0);
        bev.non_ground.clear();
        bev.non_ground.resize(n * n, 0);
        self.lowest.fill(f32::INFINITY);
        self.cells.clear();
        let (z_lo, z_hi) = (c.z_min_m as f32, (c.z_min_m + c.height_m) as f32);
        for point in points {
            let p = point.point_in_vehicle;
            if !(z_lo..z_hi).contains(&p.z) {
                continue;
            }
            if let Some((row, col)) = c.cell(f64::from(p.x), f64::from(p.y)) {
                let index = row * n + col;
                self.lowest[index] = self.lowest[index].min(p.z);
                self.cells.push((index as u32, p.z));
            }
        }
        // Local ground: a separable minimum filter over the window.
        let r = (c.ground_window_m / c.resolution_m).round() as usize;
        min_filter_rows(&self.lowest, &mut self.scratch, n, r);
        min_filter_cols(&self.scratch, &mut self.lowest, n, r);
        let threshold = c.ground_threshold_m as f32;
        for &(index, z) in &self.cells {
            let index = index as usize;
            if z - self.lowest[index] > threshold {
                bev.non_ground[index] = 1;
            } else {
                bev.ground[index] = 1;
            }
        }
    }
}

fn min_filter_rows(src: &[f32], dst: &mut [f32], n: usize, r: usize) {
    for row in 0..n {
        let line = &src[row * n..(row + 1) * n];
        for col in 0..n {
            let lo = col.saturating_sub(r);
            let hi = (col + r + 1).min(n);
            dst[row * n + col] = line[lo..hi].iter().copied().fold(f32::INFINITY, f32::min);
        }
    }
}

fn min_filter_cols(src: &[f32], dst: &mut [f32], n: usize, r: usize) {
    dst.fill(f32::INFINITY);
    for row in 0..n {
        let lo = row.saturating_sub(r);
        let hi = (row + r + 1).min(n);
        for other in lo..hi {
            let from = &src[other * n..(other + 1) * n];
            let to = &mut dst[row * n..(row + 1) * n];
            for (t, f) in to.iter_mut().zip(from) {
                *t = t.min(*f);
            }
        }
    }
}

/// Writes `bev` as a PNG: non-ground red, ground green.
pub fn write_png(bev: &Bev, path: &Path) -> Result<(), std::io::Error> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut encoder = png::Encoder::new(file, bev.size as u32, bev.size as u32);
    encoder.set_color(png::ColorType::Rgb);
    let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
    let rgb: Vec<u8> = bev
        .ground
        .iter()
        .zip(&bev.non_ground)
        .flat_map(|(&g, &ng)| [ng * 255, g * 200, 0])
        .collect();
    writer.write_image_data(&rgb).map_err(std::io::Error::other)
}
