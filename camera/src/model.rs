//! The pinhole camera model shared by the renderer and by anyone who needs to know where a
//! world point lands in the image (tests, overlays, labelling).

use nalgebra::{Matrix4, Point2, Point3};

use super::CameraError;

/// Largest image side the module accepts (every wgpu device supports 8192; H.264 at the
/// levels OpenH264 implements tops out at 3840 anyway).
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// Pinhole camera.
///
/// The camera frame is x forward, y left, z up (the vehicle's convention). Pixel
/// coordinates `(u, v)` have u to the right, v down, origin at the top-left corner of the
/// image; pixel `(i, j)` covers `[i, i + 1) × [j, j + 1)`, so its centre is at
/// `(i + 0.5, j + 0.5)`.
///
/// A point `(x, y, z)` in the camera frame with `x > 0` projects to
/// `u = cx − fx·y/x`, `v = cy − fy·z/x`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along u, in pixels.
    pub fx: f64,
    /// Focal length along v, in pixels.
    pub fy: f64,
    /// Principal point, u coordinate in pixels.
    pub cx: f64,
    /// Principal point, v coordinate in pixels.
    pub cy: f64,
    /// Near clip distance along the optical axis, metres.
    pub near: f64,
    /// Far clip distance along the optical axis, metres.
    pub far: f64,
}

impl Default for CameraModel {
    /// The paper's driver camera: 800 × 600, 90° horizontal field of view.
    fn default() -> Self {
        Self::driver_view(800, 600, 90f64.to_radians())
    }
}

impl CameraModel {
    /// Square pixels, principal point at the image centre, near 0.1 m, far 1000 m.
    #[must_use]
    pub fn driver_view(width: u32, height: u32, horizontal_fov_rad: f64) -> Self {
        let half_width = f64::from(width) / 2.0;
        let fx = half_width / (horizontal_fov_rad / 2.0).tan();
        Self {
            width,
            height,
            fx,
            fy: fx,
            cx: half_width,
            cy: f64::from(height) / 2.0,
            near: 0.1,
            far: 1000.0,
        }
    }

    /// Horizontal field of view in radians.
    #[must_use]
    pub fn horizontal_fov_rad(&self) -> f64 {
        2.0 * (f64::from(self.width) / 2.0 / self.fx).atan()
    }

    /// Pixel coordinates of a point given in the camera frame, or `None` when the point is
    /// nearer than `near` (which includes behind the camera), farther than `far`, or
    /// outside the image.
    #[must_use]
    pub fn project(&self, point_in_camera: Point3<f64>) -> Option<Point2<f64>> {
        let depth = point_in_camera.x;
        if !(depth >= self.near && depth <= self.far) {
            return None;
        }
        let u = self.cx - self.fx * point_in_camera.y / depth;
        let v = self.cy - self.fy * point_in_camera.z / depth;
        let inside =
            (0.0..f64::from(self.width)).contains(&u) && (0.0..f64::from(self.height)).contains(&v);
        inside.then_some(Point2::new(u, v))
    }

    /// Checks sizes, intrinsics and clip planes.
    ///
    /// # Errors
    /// [`CameraError::InvalidSize`] or [`CameraError::InvalidModel`].
    pub fn validate(&self) -> Result<(), CameraError> {
        check_size(self.width, self.height)?;
        let finite = [self.fx, self.fy, self.cx, self.cy, self.near, self.far]
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return Err(CameraError::InvalidModel(format!(
                "non-finite parameter in {self:?}"
            )));
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(CameraError::InvalidModel(format!(
                "focal lengths must be positive (fx = {}, fy = {})",
                self.fx, self.fy
            )));
        }
        if !(self.near > 0.0 && self.near < self.far) {
            return Err(CameraError::InvalidModel(format!(
                "need 0 < near < far (near = {}, far = {})",
                self.near, self.far
            )));
        }
        Ok(())
    }

    /// The matrix from camera-frame homogeneous points to wgpu clip space
    /// (x right, y up, depth in `[0, 1]`), with *reversed* depth: `near` maps to 1 and
    /// `far` to 0, which keeps 32-bit float depth precise over the whole range.
    #[must_use]
    pub fn clip_from_camera(&self) -> Matrix4<f64> {
        let w = f64::from(self.width);
        let h = f64::from(self.height);
        let (n, f) = (self.near, self.far);
        // Columns act on (x forward, y left, z up, 1); clip.w = x (the depth).
        #[rustfmt::skip]
        let m = Matrix4::new(
            2.0 * self.cx / w - 1.0, -2.0 * self.fx / w, 0.0,                0.0,
            1.0 - 2.0 * self.cy / h, 0.0,                2.0 * self.fy / h,  0.0,
            -n / (f - n),            0.0,                0.0,                n * f / (f - n),
            1.0,                     0.0,                0.0,                0.0,
        );
        m
    }
}

/// Rejects sizes the GPU or the codec cannot take.
pub(crate) fn check_size(width: u32, height: u32) -> Result<(), CameraError> {
    let reason = if width == 0 || height == 0 {
        "width and height must be non-zero"
    } else if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        "width and height must be at most 8192"
    } else {
        return Ok(());
    };
    Err(CameraError::InvalidSize {
        width,
        height,
        reason,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector4;

    #[test]
    fn driver_view_defaults_match_the_paper_camera() {
        let model = CameraModel::default();
        assert_eq!((model.width, model.height), (800, 600));
        assert!((model.fx - 400.0).abs() < 1e-9);
        assert!((model.horizontal_fov_rad() - 90f64.to_radians()).abs() < 1e-12);
        model.validate().unwrap();
    }

    #[test]
    fn project_puts_the_axis_at_the_principal_point_and_left_up_at_top_left() {
        let model = CameraModel::default();
        let centre = model.project(Point3::new(10.0, 0.0, 0.0)).unwrap();
        assert_eq!((centre.x, centre.y), (400.0, 300.0));
        // Left of the axis is smaller u, above it is smaller v.
        let left_up = model.project(Point3::new(10.0, 2.0, 1.0)).unwrap();
        assert!((left_up.x - (400.0 - 80.0)).abs() < 1e-9);
        assert!((left_up.y - (300.0 - 40.0)).abs() < 1e-9);
    }

    #[test]
    fn project_rejects_behind_near_far_and_outside() {
        let model = CameraModel::default();
        assert!(model.project(Point3::new(-5.0, 0.0, 0.0)).is_none());
        assert!(model.project(Point3::new(0.05, 0.0, 0.0)).is_none());
        assert!(model.project(Point3::new(2000.0, 0.0, 0.0)).is_none());
        // 90° hfov: |y| > x is outside.
        assert!(model.project(Point3::new(10.0, 10.5, 0.0)).is_none());
        assert!(model.project(Point3::new(10.0, 0.0, 7.6)).is_none());
        assert!(model.project(Point3::new(f64::NAN, 0.0, 0.0)).is_none());
    }

    #[test]
    fn clip_matrix_agrees_with_project_and_reverses_depth() {
        let model = CameraModel::driver_view(640, 480, 70f64.to_radians());
        let m = model.clip_from_camera();
        for p in [
            Point3::new(5.0, 1.0, -0.5),
            Point3::new(40.0, -3.0, 2.0),
            Point3::new(1.0, 0.2, 0.3),
        ] {
            let clip = m * Vector4::new(p.x, p.y, p.z, 1.0);
            let (ndc_x, ndc_y) = (clip.x / clip.w, clip.y / clip.w);
            let u = (ndc_x + 1.0) / 2.0 * 640.0;
            let v = (1.0 - ndc_y) / 2.0 * 480.0;
            let expected = model.project(p).unwrap();
            assert!(
                (u - expected.x).abs() < 1e-9 && (v - expected.y).abs() < 1e-9,
                "{p:?}"
            );
        }
        let depth = |x: f64| {
            let c = m * Vector4::new(x, 0.0, 0.0, 1.0);
            c.z / c.w
        };
        assert!((depth(model.near) - 1.0).abs() < 1e-12);
        assert!(depth(model.far).abs() < 1e-12);
        assert!(depth(10.0) > depth(20.0));
    }

    #[test]
    fn validate_rejects_bad_models() {
        assert!(matches!(
            CameraModel::driver_view(0, 600, 1.5).validate(),
            Err(CameraError::InvalidSize { .. })
        ));
        assert!(matches!(
            CameraModel::driver_view(800, 0, 1.5).validate(),
            Err(CameraError::InvalidSize { .. })
        ));
        let d = CameraModel::default();
        for bad in [
            CameraModel {
                near: 0.0,
                ..d.clone()
            },
            CameraModel {
                fx: f64::INFINITY,
                ..d.clone()
            },
            CameraModel { far: 0.05, ..d },
        ] {
            assert!(
                matches!(bad.validate(), Err(CameraError::InvalidModel(_))),
                "{bad:?}"
            );
        }
    }
}
