// Driver-view camera: vertex-colored triangles with flat sun shading and distance fog,
// then a sky gradient wherever no triangle was drawn. Reversed depth (near = 1, far = 0).

struct Frame {
    clip_from_world: mat4x4<f32>,
    // Rotation in the upper 3x3; column 3 is the eye position in the world.
    world_from_camera: mat4x4<f32>,
    // fx, fy, cx, cy in pixels.
    intrinsics: vec4<f32>,
    // xyz: unit vector towards the sun (world); w: ambient share of the light.
    sun: vec4<f32>,
    sky_zenith: vec4<f32>,
    sky_horizon: vec4<f32>,
    // Background below the horizon where no geometry was drawn.
    below_horizon: vec4<f32>,
    // rgb: fog color; w: density per metre.
    fog: vec4<f32>,
    // Image width, height in pixels; zw unused.
    viewport: vec4<f32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;

struct SceneOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) color: vec3<f32>,
    @location(1) world: vec3<f32>,
};

@vertex
fn vs_scene(@location(0) position: vec3<f32>, @location(1) color: vec3<f32>) -> SceneOut {
    var out: SceneOut;
    out.clip = frame.clip_from_world * vec4<f32>(position, 1.0);
    out.color = color;
    out.world = position;
    return out;
}

@fragment
fn fs_scene(in: SceneOut) -> @location(0) vec4<f32> {
    let eye = frame.world_from_camera[3].xyz;
    let to_eye = eye - in.world;
    // Flat normal from screen-space derivatives, turned towards the viewer.
    let c = cross(dpdx(in.world), dpdy(in.world));
    let len = length(c);
    var n = vec3<f32>(0.0, 0.0, 1.0);
    if (len > 1e-30) {
        n = c / len;
    }
    if (dot(n, to_eye) < 0.0) {
        n = -n;
    }
    let ambient = frame.sun.w;
    let light = ambient + (1.0 - ambient) * max(dot(n, frame.sun.xyz), 0.0);
    let fog = 1.0 - exp(-frame.fog.w * length(to_eye));
    let rgb = mix(in.color * light, frame.fog.rgb, fog);
    return vec4<f32>(clamp(rgb, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
}

struct SkyOut {
    @builtin(position) clip: vec4<f32>,
    // Un-normalised view ray in the world frame; linear in the pixel coordinates, so the
    // interpolated value is exact.
    @location(0) ray: vec3<f32>,
};

@vertex
fn vs_sky(@builtin(vertex_index) index: u32) -> SkyOut {
    // One triangle covering the screen, at the far plane (depth 0 with reversed Z).
    let x = f32(i32(index & 1u) * 4 - 1);
    let y = f32(i32(index >> 1u) * 4 - 1);
    let k = frame.intrinsics;
    // Framebuffer coordinates (u right, v down) of this corner.
    let u = (x + 1.0) * 0.5 * frame.viewport.x;
    let v = (1.0 - y) * 0.5 * frame.viewport.y;
    let ray_in_camera = vec3<f32>(1.0, -(u - k.z) / k.x, -(v - k.w) / k.y);
    let r = frame.world_from_camera;
    var out: SkyOut;
    out.clip = vec4<f32>(x, y, 0.0, 1.0);
    out.ray = r[0].xyz * ray_in_camera.x + r[1].xyz * ray_in_camera.y + r[2].xyz * ray_in_camera.z;
    return out;
}

@fragment
fn fs_sky(in: SkyOut) -> @location(0) vec4<f32> {
    let elevation = in.ray.z * inverseSqrt(dot(in.ray, in.ray));
    let up = mix(frame.sky_horizon.rgb, frame.sky_zenith.rgb, sqrt(max(elevation, 0.0)));
    return vec4<f32>(select(frame.below_horizon.rgb, up, elevation >= 0.0), 1.0);
}
