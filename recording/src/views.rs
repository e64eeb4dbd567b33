//! The protocol's content as Foxglove's well-known messages, for looking at
//! a recording: the vehicle's pose, the predicted trajectories, the LiDAR.
//! Frames: `world` (the simulation's: x east, y north, z up) and `vehicle`
//! (rear axle, x forward, y left, z up).

use foxglove::messages::{
    CameraCalibration, Color, CompressedVideo, FrameTransform, LinePrimitive, PackedElementField,
    Point3, PointCloud, Pose, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
    line_primitive, packed_element_field,
};
use protocol::{Guidance, Pose2, VehicleState, VideoFrame};

/// The camera frame's name (x right, y down, z forward in the image).
pub const CAMERA: &str = "camera";
/// The world frame's name.
pub const WORLD: &str = "world";
/// The vehicle frame's name.
pub const VEHICLE: &str = "vehicle";

fn timestamp(nanos: u64) -> Timestamp {
    Timestamp::new(
        u32::try_from(nanos / 1_000_000_000).unwrap_or(u32::MAX),
        (nanos % 1_000_000_000) as u32,
    )
}

fn yaw_quaternion(yaw: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (yaw / 2.0).sin(),
        w: (yaw / 2.0).cos(),
    }
}

/// world → vehicle at `pose`.
pub fn transform(nanos: u64, pose: &Pose2) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(nanos)),
        parent_frame_id: WORLD.to_owned(),
        child_frame_id: VEHICLE.to_owned(),
        translation: Some(Vector3 {
            x: pose.x,
            y: pose.y,
            z: 0.0,
        }),
        rotation: Some(yaw_quaternion(pose.yaw)),
    }
}

/// The predicted trajectories of `guidance`, drawn from `anchor` (the world
/// pose of the state they start from): the followed one thick and green,
/// the others thin, their opacity their probability.
pub fn guidance(nanos: u64, anchor: &Pose2, guidance: &Guidance) -> SceneUpdate {
    let lines = guidance
        .trajectories
        .iter()
        .enumerate()
        .map(|(i, trajectory)| {
            let chosen = i == guidance.chosen;
            LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                pose: Some(Pose {
                    position: Some(Vector3 {
                        x: anchor.x,
                        y: anchor.y,
                        z: 0.05,
                    }),
                    orientation: Some(yaw_quaternion(anchor.yaw)),
                }),
                thickness: if chosen { 0.3 } else { 0.1 },
                scale_invariant: false,
                points: trajectory
                    .points
                    .iter()
                    .map(|p| Point3 {
                        x: p.x,
                        y: p.y,
                        z: 0.0,
                    })
                    .collect(),
                color: Some(Color {
                    r: if chosen { 0.1 } else { 0.9 },
                    g: 0.8,
                    b: 0.2,
                    a: trajectory.probability.max(0.2),
                }),
                ..Default::default()
            }
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(nanos)),
            frame_id: WORLD.to_owned(),
            id: "guidance".to_owned(),
            frame_locked: false,
            lines,
            ..Default::default()
        }],
    }
}

/// LiDAR points `[x, y, z, intensity]` in the vehicle frame.
pub fn point_cloud(nanos: u64, points: &[[f32; 4]]) -> PointCloud {
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.to_owned(),
        offset,
        r#type: packed_element_field::NumericType::Float32 as i32,
    };
    let data: Vec<u8> = points
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    PointCloud {
        timestamp: Some(timestamp(nanos)),
        frame_id: VEHICLE.to_owned(),
        pose: Some(Pose {
            position: Some(Vector3::default()),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
        point_stride: 16,
        fields: vec![
            field("x", 0),
            field("y", 4),
            field("z", 8),
            field("intensity", 12),
        ],
        data: data.into(),
    }
}

/// A video frame as Foxglove's `CompressedVideo` (H.264, Annex B, one
/// access unit).
pub fn video(nanos: u64, frame: &VideoFrame) -> CompressedVideo {
    CompressedVideo {
        timestamp: Some(timestamp(nanos)),
        frame_id: CAMERA.to_owned(),
        data: frame.payload.clone().into(),
        format: "h264".to_owned(),
    }
}

/// The Hamilton product `a ⊗ b` of quaternions (x, y, z, w).
fn multiply(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

/// The rotation of roll, pitch, yaw (about x, then y, then z of the
/// parent), as (x, y, z, w).
fn euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let half = |a: f64| ((a / 2.0).sin(), (a / 2.0).cos());
    let (sr, cr) = half(roll);
    let (sp, cp) = half(pitch);
    let (sy, cy) = half(yaw);
    multiply(
        multiply([0.0, 0.0, sy, cy], [0.0, sp, 0.0, cp]),
        [sr, 0.0, 0.0, cr],
    )
}

/// The optical frame in the camera's body frame (x forward, y left, z up):
/// x right, y down, z forward.
const OPTICAL: [f64; 4] = [-0.5, 0.5, -0.5, 0.5];

/// vehicle → [`CAMERA`] (the optical frame, as Foxglove's image panel
/// projects with it) for `frame`'s mount.
pub fn camera_mount(nanos: u64, frame: &VideoFrame) -> FrameTransform {
    let m = frame.vehicle_from_camera;
    let [x, y, z, w] = multiply(euler(m.roll, m.pitch, m.yaw), OPTICAL);
    FrameTransform {
        timestamp: Some(timestamp(nanos)),
        parent_frame_id: VEHICLE.to_owned(),
        child_frame_id: CAMERA.to_owned(),
        translation: Some(Vector3 {
            x: m.x,
            y: m.y,
            z: m.z,
        }),
        rotation: Some(Quaternion { x, y, z, w }),
    }
}

/// `frame`'s camera model (a pinhole without distortion), for Foxglove's
/// image panel to draw the 3-D topics (the trajectories) into the picture.
pub fn calibration(nanos: u64, frame: &VideoFrame) -> CameraCalibration {
    let k = frame.intrinsics;
    CameraCalibration {
        timestamp: Some(timestamp(nanos)),
        frame_id: CAMERA.to_owned(),
        width: frame.width,
        height: frame.height,
        distortion_model: "plumb_bob".to_owned(),
        d: vec![0.0; 5],
        k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

/// The JSON schema of [`status`]: name, encoding, data.
pub const STATUS_SCHEMA: crate::SchemaRef<'static> = (
    "ptgc.Status",
    "jsonschema",
    br#"{"title":"ptgc.Status","type":"object","properties":{"stamp_s":{"type":"number"},"speed_kmh":{"type":"number"},"steering_deg":{"type":"number"},"loop_delay_ms":{"type":["number","null"]},"mode":{"type":"string"},"safety":{"type":"string"},"safety_level":{"type":"integer"},"controller":{"type":["string","null"]},"holder_refusals":{"type":"integer"},"envelope_clamps":{"type":"integer"},"plans_refused":{"type":"integer"},"emergency_brakes":{"type":"integer"},"braking":{"type":"string"}}}"#,
);

/// The state's plottable values as JSON ([`STATUS_SCHEMA`]): speed,
/// road-wheel steering, the loop delay the vehicle measured, the framework
/// and the safety state (also as a number, 0 idle … 4 emergency stop, to
/// plot), and what the safety envelope did (its clamps, the plans refused,
/// the emergency brakes, and why the brake holds).
pub fn status(state: &VehicleState) -> String {
    let delay = state.measured_delay.map_or("null".to_owned(), |d| {
        format!("{:.3}", d.as_secs_f64() * 1e3)
    });
    let controller = state
        .controller_id
        .as_ref()
        .map_or("null".to_owned(), |id| format!("\"{id}\""));
    let safety_level = match state.safety {
        protocol::SafetyState::Idle => 0,
        protocol::SafetyState::Nominal => 1,
        protocol::SafetyState::Degraded => 2,
        protocol::SafetyState::MinimalRiskStop => 3,
        protocol::SafetyState::EStop => 4,
    };
    let g = &state.safeguards;
    format!(
        r#"{{"stamp_s":{:.6},"speed_kmh":{:.3},"steering_deg":{:.3},"loop_delay_ms":{delay},"mode":"{:?}","safety":"{:?}","safety_level":{safety_level},"controller":{controller},"holder_refusals":{},"envelope_clamps":{},"plans_refused":{},"emergency_brakes":{},"braking":{}}}"#,
        state.stamp.as_nanos() as f64 * 1e-9,
        state.speed * 3.6,
        state.steering_angle.to_degrees(),
        state.mode,
        state.safety,
        state.holder_refusals,
        g.clamps(),
        g.plans_refused(),
        g.emergency_brakes,
        serde_json::Value::String(g.braking.clone()),
    )
}

/// The JSON schema of [`plan_taken`]: name, encoding, data.
pub const PLAN_TAKEN_SCHEMA: crate::SchemaRef<'static> = (
    "ptgc.PlanTaken",
    "jsonschema",
    br#"{"title":"ptgc.PlanTaken","type":"object","properties":{"anchor_ns":{"type":"integer"},"taken_ns":{"type":"integer"}}}"#,
);

/// A plan taken by the vehicle's core: its anchor's stamp and the core's
/// time when it took it, both ns on the vehicle clock.
pub fn plan_taken(anchor: protocol::VehicleStamp, taken: protocol::VehicleStamp) -> String {
    format!(
        r#"{{"anchor_ns":{},"taken_ns":{}}}"#,
        anchor.as_nanos(),
        taken.as_nanos()
    )
}

/// The JSON schema of [`steps`]: name, encoding, data.
pub const STEPS_SCHEMA: crate::SchemaRef<'static> = (
    "ptgc.Steps",
    "jsonschema",
    br#"{"title":"ptgc.Steps","type":"object","properties":{"first":{"type":"integer"},"now_ns":{"type":"array","items":{"type":"integer"}}}}"#,
);

/// Physics steps `first`, `first + 1`, … and when each ran, ns on the
/// vehicle clock.
pub fn steps(first: u64, now: &[protocol::VehicleStamp]) -> String {
    let times: Vec<String> = now.iter().map(|t| t.as_nanos().to_string()).collect();
    format!(r#"{{"first":{first},"now_ns":[{}]}}"#, times.join(","))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        let p = multiply(
            multiply(q, [v[0], v[1], v[2], 0.0]),
            [-q[0], -q[1], -q[2], q[3]],
        );
        [p[0], p[1], p[2]]
    }

    #[test]
    fn the_optical_frame_looks_forward_with_its_y_down() {
        // Optical z (the view) is the body's x, optical x (right) the
        // body's -y, optical y (down) the body's -z.
        let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
        assert!(close(rotate(OPTICAL, [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0]));
        assert!(close(rotate(OPTICAL, [1.0, 0.0, 0.0]), [0.0, -1.0, 0.0]));
        assert!(close(rotate(OPTICAL, [0.0, 1.0, 0.0]), [0.0, 0.0, -1.0]));
        // A yaw of 90°: forward becomes left.
        let q = euler(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(close(rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]));
    }
}
