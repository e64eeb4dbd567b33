//! The simulated world: roads as rapier colliders (ground, curbs and
//! sidewalks, roadside objects) and a car driven by steering, throttle and
//! brake at a fixed physics rate.
//!
//! Frames: the world is x east, y north, z up. The vehicle frame has its
//! origin on the ground below the middle of the rear axle, x forward, y left,
//! z up. rapier works in f32 with glam types; this module converts to the
//! project's f64 nalgebra geometry at its boundary ([`VehicleSnapshot`]).
//!
//! Stepping is deterministic: the same network, configuration and controls
//! give the same trajectory bit for bit (single-threaded rapier, no clock,
//! no unordered iteration in anything that feeds back into the physics).

pub mod bev;
pub mod driver;
pub mod ground;
pub mod lidar;
mod raycast;
pub mod rig;
pub mod vehicle;

use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector3};
use rapier3d::control::{DynamicRayCastVehicleController, WheelTuning};
use rapier3d::prelude::*;

use ground::{Ground, GroundMap};
use road::{Centerline, ObjectKind, Road, RoadNetwork};
use vehicle::Actuators;
use vehicle_control::PlanarState;
use vehicle_control::vehicle::{CarState, Controls, VehicleParams};

/// Suspension rest length, m.
const SUSPENSION_REST: f64 = 0.3;
/// Clearance of the body above the ground, m (above any curb).
const BODY_CLEARANCE: f64 = 0.3;
/// Height of the centre of mass, m.
const COM_HEIGHT: f64 = 0.55;
/// Principal moments of inertia (roll, pitch, yaw) of the car, kg·m².
const INERTIA: [f32; 3] = [550.0, 2600.0, 2900.0];
/// Step along the reference line when meshing curbs, m.
const CURB_STEP: f64 = 1.0;
/// Steps of curb in one collider: short pieces keep their bounding boxes
/// tight, so most rays never look inside them.
const CURB_CHUNK: usize = 20;

/// How the world is stepped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Physics steps per second (at least 100).
    pub physics_hz: u32,
    /// The car.
    pub vehicle: VehicleParams,
    /// Which forward lane of the first road the car starts in (0: next to
    /// the reference line), and at what arc length.
    pub start_lane: u32,
    /// Arc length of the start along the first road, m.
    pub start_s: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            physics_hz: 200,
            vehicle: VehicleParams::default(),
            start_lane: 1,
            start_s: 0.0,
        }
    }
}

/// What a static collider is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// The flat ground the roads lie on (carriageway and verge).
    Ground,
    /// A curb and the sidewalk behind it.
    Curb,
    /// A roadside object.
    Object(ObjectKind),
}

impl Surface {
    const KINDS: [ObjectKind; 5] = [
        ObjectKind::Building,
        ObjectKind::Tree,
        ObjectKind::Pole,
        ObjectKind::ParkedCar,
        ObjectKind::Barrier,
    ];

    /// The collider user data that marks this surface (0 is left for the car).
    fn code(self) -> u128 {
        match self {
            Self::Ground => 1,
            Self::Curb => 2,
            Self::Object(kind) => {
                3 + Self::KINDS.iter().position(|k| *k == kind).unwrap_or(0) as u128
            }
        }
    }

    fn from_code(code: u128) -> Option<Self> {
        match code {
            1 => Some(Self::Ground),
            2 => Some(Self::Curb),
            n => Self::KINDS
                .get(usize::try_from(n.checked_sub(3)?).ok()?)
                .map(|k| Self::Object(*k)),
        }
    }
}

/// Something that happened to the car.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimEvent {
    /// The body touched a roadside object.
    Collision {
        /// Simulated time, s.
        time: f64,
        /// What it hit.
        with: ObjectKind,
    },
    /// A wheel went up a curb.
    CurbStrike {
        /// Simulated time, s.
        time: f64,
    },
    /// The car's centre left every carriageway.
    LeftRoad {
        /// Simulated time, s.
        time: f64,
    },
    /// The car's centre is back on a carriageway.
    ReturnedToRoad {
        /// Simulated time, s.
        time: f64,
    },
}

/// The car's state, in the project's f64 geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleSnapshot {
    /// Simulated time, s.
    pub time: f64,
    /// The vehicle frame in the world, 3-D.
    pub world_from_vehicle: Isometry3<f64>,
    /// Position of the rear-axle origin in the plane, m.
    pub position: Point2<f64>,
    /// Heading, rad, counter-clockwise from east.
    pub yaw: f64,
    /// Speed along the vehicle's x axis, m/s.
    pub speed: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Longitudinal acceleration, m/s².
    pub accel: f64,
    /// Road-wheel steering angle, rad.
    pub steer: f64,
}

impl VehicleSnapshot {
    /// The car as the control core takes it: the one place the simulator's
    /// state becomes [`vehicle_control`]'s.
    pub fn car_state(&self) -> CarState {
        CarState {
            world: PlanarState {
                x: self.position.x,
                y: self.position.y,
                yaw: self.yaw,
                speed: self.speed,
            },
            yaw_rate: self.yaw_rate,
            accel: self.accel,
            steer: self.steer,
        }
    }
}

/// The simulated world with one car.
pub struct Sim {
    config: SimConfig,
    network: RoadNetwork,
    centerlines: Vec<Centerline>,
    world: PhysicsWorld,
    ground_map: GroundMap,
    static_scene: raycast::StaticScene,
    chassis: RigidBodyHandle,
    chassis_collider: ColliderHandle,
    /// Where the chassis was placed at the start, for [`Sim::reset_car`].
    start: Pose,
    car: DynamicRayCastVehicleController,
    actuators: Actuators,
    time: f64,
    accel: f64,
    touching: Vec<ColliderHandle>,
    on_curb: bool,
    on_road: bool,
    events: Vec<SimEvent>,
}

impl std::fmt::Debug for Sim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sim")
            .field("network", &self.network.name)
            .field("time", &self.time)
            .finish_non_exhaustive()
    }
}

/// Why a simulation could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The road network breaks a rule of the road format.
    #[error(transparent)]
    Road(#[from] road::RoadError),
    /// The physics rate is too low for the car's dynamics.
    #[error("physics_hz is {0}; allowed: 100 ..= 2000")]
    PhysicsRate(u32),
    /// The start lies outside the first road.
    #[error("start_s is {s}; allowed: 0 ..= {length} (the first road's length)")]
    Start {
        /// The start asked for.
        s: f64,
        /// The road's length.
        length: f64,
    },
    /// The start lane does not exist.
    #[error("start_lane is {lane}; allowed: 0 ..= {max} (the first road's forward lanes)")]
    Lane {
        /// The lane asked for.
        lane: u32,
        /// The last forward lane.
        max: u32,
    },
    /// A curb mesh could not be built.
    #[error("cannot mesh the curbs of road {road}: {reason}")]
    Mesh {
        /// The road.
        road: String,
        /// What parry said.
        reason: String,
    },
}

/// The physics rate, and a start on the first road's length in one of its
/// forward lanes.
fn check_start(
    network: &RoadNetwork,
    centerlines: &[Centerline],
    config: &SimConfig,
) -> Result<(), SimError> {
    if !(100..=2000).contains(&config.physics_hz) {
        return Err(SimError::PhysicsRate(config.physics_hz));
    }
    let length = centerlines[0].length();
    if !(config.start_s.is_finite() && (0.0..=length).contains(&config.start_s)) {
        return Err(SimError::Start {
            s: config.start_s,
            length,
        });
    }
    let lanes = network.roads[0].cross_section.lanes_forward;
    if config.start_lane >= lanes {
        return Err(SimError::Lane {
            lane: config.start_lane,
            max: lanes - 1,
        });
    }
    Ok(())
}

/// Inserts what does not move: the ground (one slab under everything, its
/// top at z = 0; its handle is returned), each road's curbs and objects.
fn insert_static_world(
    world: &mut PhysicsWorld,
    network: &RoadNetwork,
    centerlines: &[Centerline],
    params: &VehicleParams,
) -> Result<ColliderHandle, SimError> {
    let (min, max) = road::bounds(centerlines);
    let margin = 80.0;
    let center = (min + max.coords) / 2.0;
    let half = (max - min) / 2.0 + nalgebra::Vector2::new(margin, margin);
    let ground = ColliderBuilder::cuboid(half.x as f32, half.y as f32, 1.0)
        .translation(vec3(center.x, center.y, -1.0))
        .friction(params.tyre_friction as f32)
        .user_data(Surface::Ground.code());
    let ground = world.insert_collider(ground, None);
    for (index, road) in network.roads.iter().enumerate() {
        for curbs in curb_meshes(road, index, centerlines)? {
            world.insert_collider(curbs.user_data(Surface::Curb.code()), None);
        }
        for object in &road.objects {
            for collider in object_colliders(object, &centerlines[index]) {
                let code = Surface::Object(object.kind).code();
                world.insert_collider(collider.user_data(code), None);
            }
        }
    }
    Ok(ground)
}

/// Inserts the car's body at `start`, heading `heading`: its mass at the
/// centre of mass, its box the body above the clearance.
fn insert_chassis(
    world: &mut PhysicsWorld,
    params: &VehicleParams,
    start: Point2<f64>,
    heading: f64,
) -> (RigidBodyHandle, ColliderHandle) {
    let [body_l, body_w, body_h] = params.body_size;
    let body_half_h = (body_h - BODY_CLEARANCE) / 2.0;
    let chassis_body = RigidBodyBuilder::dynamic()
        .translation(vec3(start.x, start.y, 0.0))
        .rotation(vec3(0.0, 0.0, heading))
        .additional_mass_properties(MassProperties::new(
            vec3(params.wheelbase / 2.0, 0.0, COM_HEIGHT),
            params.mass as f32,
            Vector::from(INERTIA),
        ))
        .can_sleep(false);
    let chassis_shape = ColliderBuilder::cuboid(
        (body_l / 2.0) as f32,
        (body_w / 2.0) as f32,
        body_half_h as f32,
    )
    .translation(vec3(
        params.body_center_ahead_of_rear_axle,
        0.0,
        BODY_CLEARANCE + body_half_h,
    ))
    .density(0.0)
    .active_events(ActiveEvents::COLLISION_EVENTS);
    world.insert(chassis_body, chassis_shape)
}

/// The ray-cast vehicle on `chassis`: four wheels, front then rear, left
/// then right.
fn wheels(chassis: RigidBodyHandle, params: &VehicleParams) -> DynamicRayCastVehicleController {
    let mut car = DynamicRayCastVehicleController::new(chassis);
    car.index_up_axis = 2;
    car.index_forward_axis = 0;
    // Spring and damper rates scale with the body's mass in rapier's model:
    // ~0.1 m static compression, ~1.6 Hz ride, ~30 % of critical damping.
    let tuning = WheelTuning {
        suspension_stiffness: 24.5,
        suspension_compression: 2.0,
        suspension_damping: 2.5,
        max_suspension_travel: 0.25,
        side_friction_stiffness: 1.0,
        friction_slip: params.tyre_friction as f32,
        max_suspension_force: 40_000.0,
    };
    let hard_point_z = SUSPENSION_REST - 0.1 + params.wheel_radius;
    for x in [params.wheelbase, 0.0] {
        for y in [params.track / 2.0, -params.track / 2.0] {
            car.add_wheel(
                vec3(x, y, hard_point_z),
                -Vector::Z,
                -Vector::Y,
                SUSPENSION_REST as f32,
                params.wheel_radius as f32,
                &tuning,
            );
        }
    }
    car
}

fn vec3(x: f64, y: f64, z: f64) -> Vector {
    Vector::new(x as f32, y as f32, z as f32)
}

impl Sim {
    /// Builds the world of `network` and places the car at the configured start.
    pub fn new(network: RoadNetwork, config: SimConfig) -> Result<Self, SimError> {
        network.validate()?;
        let centerlines: Vec<Centerline> = network.roads.iter().map(Centerline::new).collect();
        check_start(&network, &centerlines, &config)?;

        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = 1.0 / config.physics_hz as f32;
        let ground = insert_static_world(&mut world, &network, &centerlines, &config.vehicle)?;

        let start = centerlines[0].point_at(
            config.start_s,
            network.roads[0]
                .cross_section
                .forward_lane_center(config.start_lane),
        );
        let (_, heading) = centerlines[0].pose_at(config.start_s);
        let (chassis, chassis_collider) =
            insert_chassis(&mut world, &config.vehicle, start, heading);
        let start = *world.bodies[chassis].position();
        let car = wheels(chassis, &config.vehicle);

        let ground_map = GroundMap::new(&network.roads, &centerlines);
        let static_scene = raycast::StaticScene::new(&world.colliders, ground);
        let mut sim = Self {
            config,
            network,
            centerlines,
            world,
            ground_map,
            static_scene,
            chassis,
            chassis_collider,
            start,
            car,
            actuators: Actuators::default(),
            time: 0.0,
            accel: 0.0,
            touching: Vec::new(),
            on_curb: false,
            on_road: true,
            events: Vec::new(),
        };
        sim.settle();
        sim.time = 0.0;
        Ok(sim)
    }

    /// Lets the suspension settle with the brakes on, and forgets what
    /// happened meanwhile.
    fn settle(&mut self) {
        let hold = Controls {
            brake: 1.0,
            ..Controls::default()
        };
        for _ in 0..self.config.physics_hz / 2 {
            self.physics_step(hold);
        }
        self.events.clear();
    }

    /// Puts the car back where it started, at rest, with its actuators
    /// released and the suspension settled, as an experimenter puts the
    /// car back at the start between runs. The world and the clock go on:
    /// [`Sim::time`] is unchanged.
    pub fn reset_car(&mut self) {
        let time = self.time;
        let body = &mut self.world.bodies[self.chassis];
        body.set_position(self.start, true);
        body.set_linvel(Vector::ZERO, true);
        body.set_angvel(Vector::ZERO, true);
        self.actuators = Actuators::default();
        self.touching.clear();
        self.on_curb = false;
        self.on_road = true;
        self.accel = 0.0;
        self.settle();
        self.time = time;
    }

    /// The road network.
    pub fn network(&self) -> &RoadNetwork {
        &self.network
    }

    /// The reference lines of the network's roads, in order.
    pub fn centerlines(&self) -> &[Centerline] {
        &self.centerlines
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Simulated time since the start, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// One physics step with `controls`.
    pub fn step(&mut self, controls: Controls) {
        self.physics_step(controls);
    }

    /// Steps for `duration` seconds (rounded to whole physics steps).
    pub fn run_for(&mut self, duration: f64, controls: Controls) {
        let steps = (duration * f64::from(self.config.physics_hz)).round() as u64;
        for _ in 0..steps {
            self.physics_step(controls);
        }
    }

    fn dt(&self) -> f64 {
        1.0 / f64::from(self.config.physics_hz)
    }

    fn physics_step(&mut self, controls: Controls) {
        let dt = self.dt();
        let params = self.config.vehicle;
        let speed_before = self.forward_speed();
        self.actuators.update(&params, controls, speed_before, dt);
        let drive = self.actuators.drive_force(&params, speed_before);
        let brake_impulse = self.actuators.brake * params.max_brake_force / 4.0 * dt;
        for (i, wheel) in self.car.wheels_mut().iter_mut().enumerate() {
            let front = i < 2;
            wheel.steering = if front {
                self.actuators.steer as f32
            } else {
                0.0
            };
            wheel.engine_force = if front { (drive / 2.0) as f32 } else { 0.0 };
            wheel.brake = brake_impulse as f32;
        }
        {
            let body = &mut self.world.bodies[self.chassis];
            body.reset_forces(true);
            let forward = body.position().rotation * Vector::X;
            let resist = vehicle::resistance(&params, speed_before) as f32;
            body.add_force(-forward * resist, true);
        }
        let queries = self.world.broad_phase.as_query_pipeline_mut(
            self.world.narrow_phase.query_dispatcher(),
            &mut self.world.bodies,
            &mut self.world.colliders,
            QueryFilter::exclude_dynamic().exclude_rigid_body(self.chassis),
        );
        self.car.update_vehicle(dt as f32, queries);
        self.world.step();
        self.time += dt;
        self.accel = (self.forward_speed() - speed_before) / dt;
        self.detect_events();
    }

    fn forward_speed(&self) -> f64 {
        let body = &self.world.bodies[self.chassis];
        let forward = body.position().rotation * Vector::X;
        f64::from(body.linvel().dot(forward))
    }

    fn surface(&self, handle: ColliderHandle) -> Option<Surface> {
        Surface::from_code(self.world.colliders.get(handle)?.user_data)
    }

    fn detect_events(&mut self) {
        let time = self.time;
        let mut touching = Vec::new();
        for pair in self.world.contact_pairs_with(self.chassis_collider) {
            if pair.has_any_active_contact() {
                let other = if pair.collider1 == self.chassis_collider {
                    pair.collider2
                } else {
                    pair.collider1
                };
                touching.push(other);
            }
        }
        touching.sort_by_key(|h| h.into_raw_parts());
        for handle in &touching {
            if !self.touching.contains(handle)
                && let Some(Surface::Object(with)) = self.surface(*handle)
            {
                self.events.push(SimEvent::Collision { time, with });
            }
        }
        self.touching = touching;

        let on_curb = self.car.wheels().iter().any(|wheel| {
            wheel
                .raycast_info()
                .ground_object
                .is_some_and(|h| self.surface(h) == Some(Surface::Curb))
        });
        if on_curb && !self.on_curb {
            self.events.push(SimEvent::CurbStrike { time });
        }
        self.on_curb = on_curb;

        let snapshot = self.snapshot();
        let center = snapshot.world_from_vehicle
            * nalgebra::Point3::new(self.config.vehicle.wheelbase / 2.0, 0.0, 0.0);
        let on_road = self.is_on_carriageway(&center.xy());
        if on_road != self.on_road {
            self.events.push(if on_road {
                SimEvent::ReturnedToRoad { time }
            } else {
                SimEvent::LeftRoad { time }
            });
        }
        self.on_road = on_road;
    }

    /// Whether `p` lies on the carriageway of some road.
    pub fn is_on_carriageway(&self, p: &Point2<f64>) -> bool {
        self.network
            .roads
            .iter()
            .zip(&self.centerlines)
            .any(|(road, line)| on_carriageway(road, line, p))
    }

    /// The events since the last call.
    pub fn take_events(&mut self) -> Vec<SimEvent> {
        std::mem::take(&mut self.events)
    }

    /// The car's state now.
    pub fn snapshot(&self) -> VehicleSnapshot {
        let body = &self.world.bodies[self.chassis];
        let pose = body.position();
        let t = pose.translation;
        let q = pose.rotation;
        let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            f64::from(q.w),
            f64::from(q.x),
            f64::from(q.y),
            f64::from(q.z),
        ));
        let world_from_vehicle = Isometry3::from_parts(
            Translation3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z)),
            rotation,
        );
        let forward = rotation * Vector3::x();
        VehicleSnapshot {
            time: self.time,
            world_from_vehicle,
            position: Point2::new(f64::from(t.x), f64::from(t.y)),
            yaw: forward.y.atan2(forward.x),
            speed: self.forward_speed(),
            yaw_rate: f64::from(body.angvel().z),
            accel: self.accel,
            steer: self.actuators.steer,
        }
    }

    /// Casts a ray from `origin` along the unit vector `dir` (world frame)
    /// against the static world (not the car); returns the distance and what
    /// was hit.
    ///
    /// The ground is the plane z = 0, met in closed form; only the stretch of
    /// the ray above it is searched for curbs and objects.
    pub fn cast_ray(
        &self,
        origin: &nalgebra::Point3<f64>,
        dir: &Vector3<f64>,
        max_range: f64,
    ) -> Option<(f64, Surface)> {
        let to_ground = if dir.z < -1e-9 {
            -origin.z / dir.z
        } else {
            f64::INFINITY
        };
        let limit = max_range.min(to_ground);
        let ray = Ray::new(
            vec3(origin.x, origin.y, origin.z),
            vec3(dir.x, dir.y, dir.z),
        );
        match self.static_scene.cast_ray(&ray, limit as f32) {
            Some((toi, surface)) => Some((f64::from(toi), surface)),
            None => (to_ground <= max_range).then_some((to_ground, Surface::Ground)),
        }
    }

    /// What the ground is made of at `p`.
    pub fn ground_at(&self, p: &Point2<f64>) -> Ground {
        self.ground_map.at(p)
    }
}

/// Whether `p` lies between the curbs of `road`.
fn on_carriageway(road: &Road, line: &Centerline, p: &Point2<f64>) -> bool {
    let projection = line.project(p);
    let cs = &road.cross_section;
    alongside(line, projection.s) && (cs.right_edge()..=cs.left_edge()).contains(&projection.offset)
}

/// Whether arc length `s` of a projection lies beside the line rather than
/// beyond one of its ends.
fn alongside(line: &Centerline, s: f64) -> bool {
    line.is_closed() || (s > 0.0 && s < line.length())
}

/// The curbs and sidewalks of road `index` as triangle meshes of
/// [`CURB_CHUNK`] steps each, leaving out the stretches that lie on another
/// road's carriageway (at forks).
fn curb_meshes(
    road: &Road,
    index: usize,
    lines: &[Centerline],
) -> Result<Vec<ColliderBuilder>, SimError> {
    let cs = &road.cross_section;
    if cs.curb_height <= 0.0 {
        return Ok(Vec::new());
    }
    let line = &lines[index];
    let inside_other_road = |p: &Point2<f64>| {
        lines.iter().enumerate().any(|(j, other)| {
            j != index && {
                let projection = other.project(p);
                alongside(other, projection.s)
                    && projection.offset.abs() < cs.left_edge().max(-cs.right_edge()) + 0.5
            }
        })
    };
    let n = (line.length() / CURB_STEP).ceil() as usize;
    let h = cs.curb_height;
    let mut meshes = Vec::new();
    for (edge, outward) in [(cs.right_edge(), -1.0), (cs.left_edge(), 1.0)] {
        let outer = edge + outward * cs.sidewalk_width.max(0.3);
        // Cross-section profile: curb foot, curb top, sidewalk back top, back foot.
        let profile = [(edge, 0.0), (edge, h), (outer, h), (outer, 0.0)];
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        let mut previous: Option<u32> = None;
        for i in 0..=n {
            let s = line.length() * i as f64 / n as f64;
            if inside_other_road(&line.point_at(s, edge)) {
                previous = None;
                continue;
            }
            let base = vertices.len() as u32;
            for (offset, z) in profile {
                let p = line.point_at(s, offset);
                vertices.push(vec3(p.x, p.y, z));
            }
            if let Some(prev) = previous {
                for k in 0..3u32 {
                    triangles.push([prev + k, base + k, base + k + 1]);
                    triangles.push([prev + k, base + k + 1, prev + k + 1]);
                }
            }
            previous = Some(base);
            let chunk_full = triangles.len() >= CURB_CHUNK * 6;
            if chunk_full || i == n {
                if !triangles.is_empty() {
                    let mesh = ColliderBuilder::trimesh(
                        std::mem::take(&mut vertices),
                        std::mem::take(&mut triangles),
                    )
                    .map_err(|e| SimError::Mesh {
                        road: road.id.clone(),
                        reason: e.to_string(),
                    })?;
                    meshes.push(mesh);
                }
                // The next chunk starts where this one ended.
                vertices.clear();
                let base = 0;
                for (offset, z) in profile {
                    let p = line.point_at(s, offset);
                    vertices.push(vec3(p.x, p.y, z));
                }
                previous = Some(base);
            }
        }
    }
    Ok(meshes)
}

/// The colliders of a roadside object: boxes and cylinders standing on the ground.
fn object_colliders(object: &road::RoadsideObject, line: &Centerline) -> Vec<ColliderBuilder> {
    let (length, width, height) = object.size();
    let p = line.point_at(object.s, object.offset);
    let (_, heading) = line.pose_at(object.s);
    let upright = |shape: ColliderBuilder, z: f64| {
        shape
            .translation(vec3(p.x, p.y, z))
            .rotation(vec3(0.0, 0.0, heading))
    };
    // Trunks and poles are square posts: parry casts rays at boxes in closed
    // form, at cylinders by GJK iterations, and a LiDAR frame casts thousands.
    let post = |side: f64, h: f64| {
        upright(
            ColliderBuilder::cuboid((side / 2.0) as f32, (side / 2.0) as f32, (h / 2.0) as f32),
            h / 2.0,
        )
    };
    match object.kind {
        ObjectKind::Tree => {
            let trunk_h = height * 0.4;
            vec![
                post(0.4, trunk_h),
                upright(
                    ColliderBuilder::cuboid(
                        (length / 2.0) as f32,
                        (width / 2.0) as f32,
                        ((height - trunk_h) / 2.0) as f32,
                    ),
                    trunk_h + (height - trunk_h) / 2.0,
                ),
            ]
        }
        ObjectKind::Pole => vec![post(width, height)],
        _ => vec![upright(
            ColliderBuilder::cuboid(
                (length / 2.0) as f32,
                (width / 2.0) as f32,
                (height / 2.0) as f32,
            ),
            height / 2.0,
        )],
    }
}

#[cfg(test)]
mod tests;
