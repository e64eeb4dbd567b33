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

use super::lidar::LidarPoint;

/// The box and the raster.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BevConfig {
    /// Length and width of the box, m.
    pub size_m: f64,
    /// Height of the box, m.
    pub height_m: f64,
    /// Bottom of the box in the vehicle frame, m.
    pub z_min_m: f64,
    /// How far ahead of the vehicle origin the box's centre lies, m.
    pub ahead_m: f64,
    /// Cell size, m.
    pub resolution_m: f64,
    /// Half-width of the window the local ground height is taken over, m.
    pub ground_window_m: f64,
    /// Height above the local ground that makes a point non-ground, m.
    pub ground_threshold_m: f64,
}

impl Default for BevConfig {
    /// The paper's: 32 m × 32 m × 5 m at 0.125 m → 256 × 256.
    fn default() -> Self {
        Self {
            size_m: 32.0,
            height_m: 5.0,
            z_min_m: -1.0,
            ahead_m: 0.0,
            resolution_m: 0.125,
            ground_window_m: 1.5,
            ground_threshold_m: 0.1,
        }
    }
}

impl BevConfig {
    /// Cells along each side.
    pub fn cells(&self) -> usize {
        (self.size_m / self.resolution_m).round() as usize
    }

    /// The cell of a point in the vehicle frame, if it lies in the box.
    pub fn cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let half = self.size_m / 2.0;
        let row = (half - (x - self.ahead_m)) / self.resolution_m;
        let col = (half - y) / self.resolution_m;
        let n = self.cells() as f64;
        ((0.0..n).contains(&row) && (0.0..n).contains(&col)).then_some((row as usize, col as usize))
    }
}

/// A two-channel binary BEV image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Bev {
    /// Cells along each side.
    pub size: usize,
    /// 1 where a ground point fell, else 0.
    pub ground: Vec<u8>,
    /// 1 where a non-ground point fell, else 0.
    pub non_ground: Vec<u8>,
}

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

impl Bev {
    /// An empty image.
    pub fn empty() -> Self {
        Self {
            size: 0,
            ground: Vec::new(),
            non_ground: Vec::new(),
        }
    }

    /// Writes the image as a PNG: non-ground red, ground green.
    pub fn write_png(&self, path: &Path) -> Result<(), std::io::Error> {
        let file = std::io::BufWriter::new(std::fs::File::create(path)?);
        let mut encoder = png::Encoder::new(file, self.size as u32, self.size as u32);
        encoder.set_color(png::ColorType::Rgb);
        let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
        let rgb: Vec<u8> = self
            .ground
            .iter()
            .zip(&self.non_ground)
            .flat_map(|(&g, &ng)| [ng * 255, g * 200, 0])
            .collect();
        writer.write_image_data(&rgb).map_err(std::io::Error::other)
    }
}
