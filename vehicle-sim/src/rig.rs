//! The sensor rig: where the camera and the LiDAR sit on the car, and how
//! often they capture. The simulator's LiDAR, the camera stream and the
//! preview all take their mounts from here.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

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

/// Where the LiDAR sits on the car: on the roof, above the front seats.
pub fn vehicle_from_lidar() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(1.3, 0.0, 1.9), UnitQuaternion::identity())
}
