//! The paper's bird's-eye-view pseudo-image (§III-A) as the predictor takes
//! it: two binary channels, ground and non-ground, over a box around the
//! vehicle. Whatever has a LiDAR (the simulator, a real vehicle) rasterises
//! its points into it.
//!
//! Layout: row 0 is the far end ahead of the vehicle (+x), column 0 its left
//! (+y); cell `(row, col)` is at index `row * width + col`.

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

impl Bev {
    /// An empty image.
    pub fn empty() -> Self {
        Self {
            size: 0,
            ground: Vec::new(),
            non_ground: Vec::new(),
        }
    }
}
