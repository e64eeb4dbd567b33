//! Static geometry for the camera: a colored triangle soup in the world frame, plus a few
//! builders (quads, ground stripes, boxes) so callers need not write index lists by hand.

use nalgebra::{Point2, Point3, Vector3};

/// One vertex of the scene, in the WORLD frame (x east, y north, z up; metres).
/// `color` is linear RGB in `[0, 1]`, written to the image as is (no sRGB curve).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Vertex {
    /// Position in the world frame, metres.
    pub position: [f32; 3],
    /// Color, RGB in `[0, 1]`.
    pub color: [f32; 3],
}

/// A colored triangle soup in the WORLD frame (x east, y north, z up; metres).
///
/// `indices` is a triangle list (three indices per triangle, any winding: the renderer does
/// not cull back faces). Where two triangles are exactly coplanar and overlap, the later
/// one is visible (so markings can be added after the road without a height offset, though
/// a centimetre of offset is more robust against rounding).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    /// Vertices, world frame.
    pub vertices: Vec<Vertex>,
    /// Triangle list into `vertices`.
    pub indices: Vec<u32>,
}

fn vertex(p: Point3<f64>, color: [f32; 3]) -> Vertex {
    // f32 is what the GPU takes; metres around a few-km world keep mm precision.
    let position = [p.x as f32, p.y as f32, p.z as f32];
    Vertex { position, color }
}

impl Scene {
    /// An empty scene.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of triangles (`indices.len() / 3`).
    #[must_use]
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    fn base(&self) -> u32 {
        // Scenes beyond u32::MAX vertices are rejected by the renderer anyway.
        u32::try_from(self.vertices.len()).unwrap_or(u32::MAX)
    }

    /// Appends one triangle.
    pub fn push_triangle(&mut self, corners: [Point3<f64>; 3], color: [f32; 3]) {
        let base = self.base();
        self.vertices
            .extend(corners.iter().map(|&p| vertex(p, color)));
        self.indices.extend([base, base + 1, base + 2]);
    }

    /// Appends a planar quad given by its corners in order around the edge (two triangles).
    pub fn push_quad(&mut self, corners: [Point3<f64>; 4], color: [f32; 3]) {
        let base = self.base();
        self.vertices
            .extend(corners.iter().map(|&p| vertex(p, color)));
        self.indices
            .extend([base, base + 1, base + 2, base, base + 2, base + 3]);
    }

    /// Appends a horizontal axis-aligned rectangle at height `z` (a ground plane, a road patch).
    pub fn push_ground_rect(
        &mut self,
        min: Point2<f64>,
        max: Point2<f64>,
        z: f64,
        color: [f32; 3],
    ) {
        self.push_quad(
            [
                Point3::new(min.x, min.y, z),
                Point3::new(max.x, min.y, z),
                Point3::new(max.x, max.y, z),
                Point3::new(min.x, max.y, z),
            ],
            color,
        );
    }

    /// Appends a flat stripe of the given width from `start` to `end` at height `z`
    /// (a lane marking). Does nothing for a zero-length stripe.
    pub fn push_stripe(
        &mut self,
        start: Point2<f64>,
        end: Point2<f64>,
        width: f64,
        z: f64,
        color: [f32; 3],
    ) {
        let along = end - start;
        let length = along.norm();
        if length <= 0.0 || !length.is_finite() {
            return;
        }
        let side = nalgebra::Vector2::new(-along.y, along.x) * (width / 2.0 / length);
        let c = |p: Point2<f64>| Point3::new(p.x, p.y, z);
        self.push_quad(
            [
                c(start - side),
                c(end - side),
                c(end + side),
                c(start + side),
            ],
            color,
        );
    }

    /// Appends a box standing on `z = bottom_center.z`, rotated by `yaw` (radians, about z)
    /// around its vertical axis; `size` is the full length (along its own x), width, height.
    pub fn push_box(
        &mut self,
        bottom_center: Point3<f64>,
        size: Vector3<f64>,
        yaw: f64,
        color: [f32; 3],
    ) {
        let (s, c) = yaw.sin_cos();
        let half = size / 2.0;
        let corner = |dx: f64, dy: f64, dz: f64| {
            let (lx, ly) = (dx * half.x, dy * half.y);
            Point3::new(
                bottom_center.x + c * lx - s * ly,
                bottom_center.y + s * lx + c * ly,
                bottom_center.z + dz * size.z,
            )
        };
        let base = self.base();
        for (dx, dy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            self.vertices.push(vertex(corner(dx, dy, 0.0), color));
        }
        for (dx, dy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            self.vertices.push(vertex(corner(dx, dy, 1.0), color));
        }
        // Bottom 0..4, top 4..8; six faces as quads (a, b, c, d).
        let faces: [[u32; 4]; 6] = [
            [0, 1, 2, 3],
            [4, 5, 6, 7],
            [0, 1, 5, 4],
            [1, 2, 6, 5],
            [2, 3, 7, 6],
            [3, 0, 4, 7],
        ];
        for [a, b, c, d] in faces {
            self.indices
                .extend([base + a, base + b, base + c, base + a, base + c, base + d]);
        }
    }

    /// Appends all of `other`.
    pub fn extend_from(&mut self, other: &Self) {
        let base = self.base();
        self.vertices.extend_from_slice(&other.vertices);
        self.indices.extend(other.indices.iter().map(|i| i + base));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builders_produce_consistent_triangle_lists() {
        let mut scene = Scene::new();
        scene.push_ground_rect(
            Point2::new(-1.0, -1.0),
            Point2::new(1.0, 1.0),
            0.0,
            [0.5; 3],
        );
        scene.push_stripe(
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 0.0),
            0.2,
            0.01,
            [1.0; 3],
        );
        scene.push_stripe(
            Point2::new(0.0, 0.0),
            Point2::new(0.0, 0.0),
            0.2,
            0.01,
            [1.0; 3],
        );
        scene.push_box(
            Point3::new(5.0, 0.0, 0.0),
            Vector3::new(2.0, 1.0, 1.5),
            0.3,
            [1.0, 0.0, 0.0],
        );
        scene.push_triangle(
            [
                Point3::origin(),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
            ],
            [0.0; 3],
        );
        assert_eq!(scene.triangle_count(), 2 + 2 + 12 + 1);
        assert_eq!(scene.indices.len() % 3, 0);
        assert!(
            scene
                .indices
                .iter()
                .all(|&i| (i as usize) < scene.vertices.len())
        );
        let copy = scene.clone();
        scene.extend_from(&copy);
        assert_eq!(scene.triangle_count(), 2 * copy.triangle_count());
        assert!(
            scene
                .indices
                .iter()
                .all(|&i| (i as usize) < scene.vertices.len())
        );
        // The box's top is at its height, its footprint is rotated.
        let top_z = scene
            .vertices
            .iter()
            .map(|v| v.position[2])
            .fold(f32::MIN, f32::max);
        assert!((top_z - 1.5).abs() < 1e-6);
    }

    #[test]
    fn stripe_has_the_requested_width() {
        let mut scene = Scene::new();
        scene.push_stripe(
            Point2::new(0.0, 0.0),
            Point2::new(0.0, 5.0),
            0.4,
            0.0,
            [1.0; 3],
        );
        let xs: Vec<f32> = scene.vertices.iter().map(|v| v.position[0]).collect();
        let width = xs.iter().copied().fold(f32::MIN, f32::max)
            - xs.iter().copied().fold(f32::MAX, f32::min);
        assert!((width - 0.4).abs() < 1e-6);
    }
}
