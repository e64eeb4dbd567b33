//! Where the predicted trajectories land in the video: each point, given in
//! the guidance anchor's vehicle frame on the ground, is carried to the
//! world by the anchor's pose, into the vehicle frame of the moment the
//! frame was captured, into the camera by the mount the frame was sent
//! with, and projected with its intrinsics. The camera frame is the
//! vehicle's convention (x forward, y left, z up): a point `(x, y, z)` with
//! `x > 0` lands at `u = cx − fx·y/x`, `v = cy − fy·z/x` (pixels from the
//! top-left corner), as the renderer draws it (`camera::CameraModel`).

use nalgebra::{Isometry2, Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector2};
use protocol::{CameraIntrinsics, Pose2, Pose3};

/// Points nearer than this along the optical axis are not drawn, m.
const NEAR: f64 = 0.5;

/// A frame's camera, placed where the vehicle was when it was captured.
#[derive(Debug, Clone, Copy)]
pub struct FrameCamera {
    /// The camera model.
    pub intrinsics: CameraIntrinsics,
    /// The image's width and height, pixels.
    pub size: [f64; 2],
    /// Where the camera sits on the vehicle.
    pub vehicle_from_camera: Pose3,
    /// Where the vehicle was at the capture.
    pub world_from_vehicle: Pose2,
}

fn planar(pose: Pose2) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(pose.x, pose.y), pose.yaw)
}

fn mount(pose: Pose3) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(pose.x, pose.y, pose.z),
        UnitQuaternion::from_euler_angles(pose.roll, pose.pitch, pose.yaw),
    )
}

impl FrameCamera {
    /// The pixel where the ground point `p`, in the vehicle frame of the
    /// pose `anchor`, lands; None behind or too near the camera.
    pub fn project(&self, anchor: Pose2, p: Point2<f64>) -> Option<[f64; 2]> {
        let world = planar(anchor) * p;
        let vehicle = planar(self.world_from_vehicle).inverse() * world;
        let camera =
            mount(self.vehicle_from_camera).inverse() * Point3::new(vehicle.x, vehicle.y, 0.0);
        if camera.x < NEAR {
            return None;
        }
        let k = &self.intrinsics;
        Some([
            k.cx - k.fx * camera.y / camera.x,
            k.cy - k.fy * camera.z / camera.x,
        ])
    }

    /// A path's pixels, split where it goes behind the camera; points far
    /// outside the image are kept (the painter clips them).
    pub fn polylines(&self, anchor: Pose2, path: &[Point2<f64>]) -> Vec<Vec<[f64; 2]>> {
        let mut lines = vec![Vec::new()];
        for &p in path {
            match self.project(anchor, p) {
                Some(px) => lines.last_mut().map_or((), |line| line.push(px)),
                None if lines.last().is_some_and(|l| !l.is_empty()) => lines.push(Vec::new()),
                None => {}
            }
        }
        lines.retain(|l| l.len() >= 2);
        lines
    }

    /// Whether a pixel is inside the image.
    pub fn contains(&self, px: [f64; 2]) -> bool {
        (0.0..self.size[0]).contains(&px[0]) && (0.0..self.size[1]).contains(&px[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(at: Pose2) -> FrameCamera {
        FrameCamera {
            intrinsics: CameraIntrinsics {
                fx: 400.0,
                fy: 400.0,
                cx: 400.0,
                cy: 300.0,
            },
            size: [800.0, 600.0],
            vehicle_from_camera: Pose3 {
                x: 1.5,
                y: 0.0,
                z: 1.35,
                roll: 0.0,
                pitch: 0.0,
                yaw: 0.0,
            },
            world_from_vehicle: at,
        }
    }

    const ORIGIN: Pose2 = Pose2 {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    };

    #[test]
    fn a_point_straight_ahead_lands_below_the_centre() {
        let cam = camera(ORIGIN);
        // 10 m ahead of the camera on the ground: 1.35 m below the axis.
        let px = cam.project(ORIGIN, Point2::new(11.5, 0.0)).unwrap();
        assert!((px[0] - 400.0).abs() < 1e-9);
        assert!((px[1] - (300.0 + 400.0 * 1.35 / 10.0)).abs() < 1e-9);
        // 2 m to the left: left of the centre.
        let left = cam.project(ORIGIN, Point2::new(11.5, 2.0)).unwrap();
        assert!((left[0] - (400.0 - 80.0)).abs() < 1e-9);
        assert!(
            cam.project(ORIGIN, Point2::new(1.0, 0.0)).is_none(),
            "behind the lens"
        );
    }

    #[test]
    fn the_anchor_and_the_capture_pose_are_both_taken_into_account() {
        // The car moved 5 m forward between the anchor and the capture:
        // the same path point is 5 m nearer.
        let cam = camera(Pose2 {
            x: 5.0,
            y: 0.0,
            yaw: 0.0,
        });
        let moved = cam.project(ORIGIN, Point2::new(16.5, 0.0)).unwrap();
        let still = camera(ORIGIN)
            .project(ORIGIN, Point2::new(11.5, 0.0))
            .unwrap();
        assert!((moved[0] - still[0]).abs() < 1e-9 && (moved[1] - still[1]).abs() < 1e-9);
        // Turned 90° left at the capture: a point ahead of the anchor is to
        // the right of the view, out of it.
        let turned = camera(Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: std::f64::consts::FRAC_PI_2,
        });
        assert!(turned.project(ORIGIN, Point2::new(11.5, 0.0)).is_none());
        let ahead = turned.project(ORIGIN, Point2::new(0.0, 11.5)).unwrap();
        assert!((ahead[0] - 400.0).abs() < 1e-6, "{ahead:?}");
    }

    #[test]
    fn a_path_through_the_camera_is_split() {
        let cam = camera(ORIGIN);
        let path: Vec<Point2<f64>> = [20.0, 10.0, 0.0, -10.0, 10.0, 20.0]
            .iter()
            .map(|&x| Point2::new(x, 0.0))
            .collect();
        let lines = cam.polylines(ORIGIN, &path);
        assert_eq!(lines.len(), 2);
        assert!(lines.iter().all(|l| l.len() == 2));
    }
}
