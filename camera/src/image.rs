//! The CPU-side camera image.

use std::path::Path;

use super::CameraError;

/// An RGB8 image, row-major from the top-left corner, `width * height * 3` bytes.
#[derive(Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `R, G, B` bytes, row after row, no padding.
    pub data: Vec<u8>,
}

impl std::fmt::Debug for RgbImage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Half a million bytes of pixels help nobody in a log.
        f.debug_struct("RgbImage")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("data_len", &self.data.len())
            .finish()
    }
}

impl RgbImage {
    /// A black image of the given size.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            data: vec![0; byte_len(width, height)],
        }
    }

    /// The image `divisor` times smaller each way, each pixel the mean of the
    /// `divisor × divisor` block it covers (rows and columns that do not fill
    /// a block are left out); a divisor of 0 or 1 copies it.
    #[must_use]
    pub fn downscaled(&self, divisor: u32) -> Self {
        if divisor <= 1 {
            return self.clone();
        }
        let (w, h) = (self.width / divisor, self.height / divisor);
        let d = divisor as usize;
        let stride = self.width as usize * 3;
        let mut out = Self::new(w, h);
        let area = (d * d) as u32;
        for y in 0..h as usize {
            for x in 0..w as usize {
                let mut sum = [0u32; 3];
                for row in 0..d {
                    let start = (y * d + row) * stride + x * d * 3;
                    for px in self.data[start..start + d * 3].chunks_exact(3) {
                        for (s, v) in sum.iter_mut().zip(px) {
                            *s += u32::from(*v);
                        }
                    }
                }
                let i = (y * w as usize + x) * 3;
                for (o, s) in out.data[i..i + 3].iter_mut().zip(sum) {
                    *o = ((s + area / 2) / area) as u8;
                }
            }
        }
        out
    }

    /// Whether `data` has exactly `width * height * 3` bytes.
    #[must_use]
    pub fn is_consistent(&self) -> bool {
        self.data.len() == byte_len(self.width, self.height)
    }

    /// The pixel at column `x`, row `y` (from the top), or `None` outside the image.
    #[must_use]
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.data.get(i..i + 3).map(|p| [p[0], p[1], p[2]])
    }

    /// Peak signal-to-noise ratio against another image of the same size, in dB over all
    /// three channels (`f64::INFINITY` for identical images).
    ///
    /// # Errors
    /// [`CameraError::SizeMismatch`] when the sizes differ.
    pub fn psnr_db(&self, other: &Self) -> Result<f64, CameraError> {
        if self.width != other.width
            || self.height != other.height
            || !self.is_consistent()
            || !other.is_consistent()
        {
            return Err(CameraError::SizeMismatch {
                expected_width: self.width,
                expected_height: self.height,
                got_width: other.width,
                got_height: other.height,
                got_len: other.data.len(),
            });
        }
        let sum_sq: u64 = self
            .data
            .iter()
            .zip(&other.data)
            .map(|(&a, &b)| {
                let d = u64::from(a.abs_diff(b));
                d * d
            })
            .sum();
        if sum_sq == 0 {
            return Ok(f64::INFINITY);
        }
        let mse = sum_sq as f64 / self.data.len() as f64;
        Ok(10.0 * (255.0 * 255.0 / mse).log10())
    }

    /// Writes the image as an 8-bit RGB PNG.
    ///
    /// # Errors
    /// [`CameraError::Io`] when the file cannot be created, [`CameraError::Png`] when
    /// encoding fails, [`CameraError::SizeMismatch`] when `data` has the wrong length.
    pub fn write_png(&self, path: impl AsRef<Path>) -> Result<(), CameraError> {
        if !self.is_consistent() || self.width == 0 || self.height == 0 {
            return Err(CameraError::SizeMismatch {
                expected_width: self.width,
                expected_height: self.height,
                got_width: self.width,
                got_height: self.height,
                got_len: self.data.len(),
            });
        }
        let file = std::fs::File::create(path)?;
        let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let png_error = |e: png::EncodingError| CameraError::Png(e.to_string());
        let mut writer = encoder.write_header().map_err(png_error)?;
        writer.write_image_data(&self.data).map_err(png_error)?;
        writer.finish().map_err(png_error)
    }
}

pub(crate) fn byte_len(width: u32, height: u32) -> usize {
    width as usize * height as usize * 3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downscaling_averages_blocks() {
        let mut a = RgbImage::new(5, 4);
        // The top-left 2 × 2 block: 0, 10, 20, 30 in red.
        for (i, (x, y)) in [(0, 0), (1, 0), (0, 1), (1, 1)].into_iter().enumerate() {
            a.data[(y * 5 + x) * 3] = (i * 10) as u8;
        }
        a.data[(3 * 5 + 3) * 3 + 2] = 200; // blue in the bottom-right block
        let b = a.downscaled(2);
        assert_eq!((b.width, b.height), (2, 2));
        assert_eq!(b.pixel(0, 0), Some([15, 0, 0]));
        assert_eq!(b.pixel(1, 1), Some([0, 0, 50]));
        assert_eq!(a.downscaled(1), a);
    }

    #[test]
    fn pixel_and_psnr() {
        let mut a = RgbImage::new(4, 2);
        a.data[(4 + 2) * 3..(4 + 2) * 3 + 3].copy_from_slice(&[1, 2, 3]);
        assert_eq!(a.pixel(2, 1), Some([1, 2, 3]));
        assert_eq!(a.pixel(4, 0), None);
        assert_eq!(a.psnr_db(&a).unwrap(), f64::INFINITY);
        let mut b = a.clone();
        b.data[0] = 255;
        let psnr = a.psnr_db(&b).unwrap();
        assert!(psnr > 10.0 && psnr < 20.0, "{psnr}");
        assert!(matches!(
            a.psnr_db(&RgbImage::new(2, 4)),
            Err(CameraError::SizeMismatch { .. })
        ));
    }

    #[test]
    fn png_round_trip_header() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.png");
        let mut image = RgbImage::new(3, 2);
        image
            .data
            .iter_mut()
            .enumerate()
            .for_each(|(i, b)| *b = i as u8);
        image.write_png(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let bad = RgbImage {
            width: 3,
            height: 2,
            data: vec![0; 5],
        };
        assert!(matches!(
            bad.write_png(&path),
            Err(CameraError::SizeMismatch { .. })
        ));
        assert!(matches!(
            image.write_png(dir.path().join("no/such/dir.png")),
            Err(CameraError::Io(_))
        ));
    }
}
