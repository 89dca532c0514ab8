//! The physics world: the robot, walls and cylinders of a [`Scenario`] in rapier2d, stepped one
//! control step at a time. This is the only module that names rapier types; none leak out of it.
//!
//! Choices (SPEC §1–§2 \[choice\]), and why:
//! - **Top-down 2D, no gravity.** The floor's rolling friction on the cylinders is modelled by
//!   linear and angular damping ([`CYLINDER_DAMPING`]), so a pushed cylinder comes to rest.
//! - **Driving**: every control step the robot's dynamic body gets the linear and angular velocity
//!   of its differential drive (`v = (l + r)/2`, `ω = (r − l)/53 mm`, in the robot's heading). The
//!   contact solver then keeps it out of walls and lets it push cylinders (80 g robot against
//!   15 g cylinders). Setting velocities rather than forces is stable and deterministic, and it
//!   reproduces the Khepera's wheel-speed control without a wheel–floor friction model.
//! - **One physics step per control step** (dt = 1/150 s): at the top speed of 160 mm/s the robot
//!   moves 1.07 mm per step, far less than any wall's thickness, so no substeps or CCD are needed.
//!   rapier's `length_unit` is 0.1 m (the scale of the objects), which sets its contact tolerances,
//!   and contacts are stiffened to 120 Hz (rapier's defaults, 30/60 Hz, let a robot pushing a
//!   cylinder into a wall overlap it by 6 mm; at 120 Hz the overlap stays under 1 mm).
//! - **Collision** ([`World::in_collision`]): the robot's body is within
//!   [`CONTACT_TOLERANCE`] (0.5 mm) of a wall or a free cylinder, computed exactly from the final
//!   positions of the step.
//! - **IR sensing**: the walls' bounding boxes are computed once (walls never move); each step
//!   the walls and free cylinders whose boxes meet the robot's sensing box are collected, and each
//!   ray is cast with parry's ray-shape test against only those of them whose box meets the ray's
//!   own box, from its origin to its end 50 mm on, widened by [`RAY_BOX_MARGIN`] (none at all
//!   in open floor; about half the casts of testing each sensor's 50 mm square instead). No
//!   query pipeline is involved, so the readings do not depend on whether rapier's pipeline
//!   stepped. Readings are computed once per step and cached.
//! - **Fast stepping** ([`Stepping::Fast`], opt-in; [`Stepping::Full`] is the default): while the robot's body is more than
//!   [`FREE_STEP_CLEARANCE`] (2 mm, rapier's prediction distance) beyond its own travel in the step from every wall and free
//!   cylinder, has no contact left from the last engine step, every free cylinder is asleep, and
//!   the gripper neither grips nor releases, nothing can touch anything in the step and rapier's
//!   pipeline would only integrate the robot's velocity. The step then skips the pipeline and
//!   moves the robot by that same integration (per solver substep: the rotation advanced linearly
//!   and renormalised, the translation by the velocity), bit for bit. Otherwise, and always with
//!   [`Stepping::Full`], the pipeline steps; every contact and every ray-shape test is rapier's
//!   and parry's either way. The two are not always bit-identical over a trial: the broad phase
//!   and narrow phase keep state between steps (the tree, which pairs exist and in what order)
//!   that skipped steps leave as it was: the broad phase makes and drops the robot's pairs with
//!   walls 3–6 mm away, where its enlarged bounding box was last refitted, which depends on the
//!   steps it saw. The pair set then differs for a few steps, a later contact can come out
//!   different in the last bits, and a trajectory with many contacts drifts from there.
//!   `tests/fast_stepping.rs` bounds the difference. The clearance test itself costs nothing:
//!   the wall and cylinder distances the collision test measured at the end of the last step
//!   (the sines and cosines of the walls' rotations computed once) are the ones it needs.
//! - **Gripper physics**: arm and fingers move at their rates (see `robot`). When closing fingers
//!   pass [`FINGER_GRIP_THRESHOLD`] with the arm down and a free cylinder in reach, the cylinder is
//!   held: its body is disabled (no collisions, invisible to the IR) and carried at the gripper
//!   point. When the fingers open past the threshold it is released at the gripper point (pulled
//!   back toward the robot if that point is too close to a wall) and becomes dynamic again.
//! - **Divergence**: a non-finite robot or cylinder position, or a robot centre more than
//!   [`ESCAPE_MARGIN`] outside the floor, marks the world diverged; it then stops moving, and trials end with a reason.

use brain::body::{GripperCommand, IR_SENSOR_COUNT, IrReadings, MotorCommand};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier2d::parry::bounding_volume::BoundingVolume;
use rapier2d::prelude::{
    Aabb, ColliderBuilder, ColliderHandle, Group, IntegrationParameters, InteractionGroups,
    InteractionTestMode, PhysicsWorld, Ray, RigidBodyBuilder, RigidBodyHandle, Rotation, Vector,
};
use serde::{Deserialize, Serialize};

use crate::robot::{
    FINGER_GRIP_THRESHOLD, GRIPPER_REACH, GRIPPER_TOLERANCE, GripperState, IR_RANGE, Pose,
    RAYS_PER_SENSOR, ROBOT_MASS, ROBOT_RADIUS, SENSOR_MOUNTS, body_velocity, noisy_reading,
    ray_offsets,
};
use crate::scenario::{Scenario, ScenarioError, Wall};

/// One control step: 1/150 s (a 20 s trial is 3000 steps).
pub const CONTROL_STEP_SECONDS: f64 = 1.0 / 150.0;
/// The robot counts as touching a wall or cylinder when its body is this close to it.
pub const CONTACT_TOLERANCE: f64 = 0.0005;
/// A robot centre this far outside the floor means the simulation has diverged.
pub const ESCAPE_MARGIN: f64 = 0.01;
/// Mass of a cylinder, kg.
pub const CYLINDER_MASS: f64 = 0.015;
/// Linear and angular damping of cylinders (their friction with the floor), 1/s.
pub const CYLINDER_DAMPING: f64 = 5.0;
/// rapier's length unit: the scale of the simulated objects, in metres.
const LENGTH_UNIT: f32 = 0.1;
/// Contact stiffness (rapier's default is 30 Hz between dynamic bodies, 60 Hz against fixed ones):
/// stiff enough that a robot pushing a cylinder against a wall overlaps it by < 1 mm, not 6 mm.
const CONTACT_NATURAL_FREQUENCY: f32 = 120.0;
const RAY_COUNT: usize = IR_SENSOR_COUNT * RAYS_PER_SENSOR;
/// A step may skip the engine only while the robot's body is this much farther than its own
/// travel in the step from every wall and free cylinder: rapier's prediction distance at this
/// length unit (0.02 × 0.1 m), within which its narrow phase makes contact points, so no contact
/// point can exist during the step. Measured over
/// 1000 random trials (`tests/fast_stepping.rs`): at 2 mm 94 % of the trials are bit-identical
/// to full stepping and the worst differs by 0.18 % of its fitness; at 0.5 mm the engine steps
/// as often, but only 70 % are identical and the worst differs by 8.5 %.
pub const FREE_STEP_CLEARANCE: f64 = 0.002;
/// How much a ray's bounding box (from its origin to its end at [`IR_RANGE`]) is widened before
/// the shapes it cannot meet are left out of its ray casts: 0.1 mm, over a thousand times f32's
/// rounding at the arena's scale, so a cast left out could only have missed, and the readings
/// are bit for bit those of casting against every shape in range.
const RAY_BOX_MARGIN: f32 = 1e-4;

/// How [`World::step`] advances the physics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stepping {
    /// rapier's pipeline steps only when something may touch the robot or a cylinder moves
    /// within the step; otherwise the robot's disc moves by the same integration rapier's solver
    /// applies to a body with no contacts (exact kinematics of the differential drive).
    Fast,
    /// rapier's pipeline steps every control step: the default, the stepping every result in
    /// the documentation was measured with (fast stepping changes about 5 % of trials slightly,
    /// `sim/tests/fast_stepping.rs`).
    #[default]
    Full,
}

/// What happened during one control step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepEvents {
    /// The index of the cylinder the gripper took hold of.
    pub picked_up: Option<usize>,
    /// The index of the cylinder let go, and where it was put down.
    pub released: Option<(usize, [f64; 2])>,
    /// The robot touches a wall or a cylinder at the end of the step.
    pub collided: bool,
}

/// A cylinder's current state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CylinderState {
    /// Centre, metres (the gripper point while held).
    pub position: [f64; 2],
    /// Metres.
    pub radius: f64,
    /// True while the gripper holds it.
    pub held: bool,
}

/// A collider and its bounding box (computed once for walls, which never move).
#[derive(Clone, Copy, Debug)]
struct ColliderBox {
    collider: ColliderHandle,
    aabb: Aabb,
}

/// A wall as the per-step distance test needs it: the sine and cosine of its rotation are
/// computed once (walls never move), not in every test.
#[derive(Clone, Copy, Debug)]
struct WallFrame {
    centre: [f64; 2],
    half_extents: [f64; 2],
    sin: f64,
    cos: f64,
}

impl WallFrame {
    fn new(wall: &Wall) -> WallFrame {
        let (sin, cos) = wall.angle.sin_cos();
        WallFrame {
            centre: wall.centre,
            half_extents: wall.half_extents,
            sin,
            cos,
        }
    }

    /// [`Wall::signed_distance`], bit for bit: the same arithmetic, with `hypot(a, 0)` taken as
    /// `|a|` (which IEEE 754 makes exact), the case beside a straight stretch of wall.
    fn signed_distance(&self, point: [f64; 2]) -> f64 {
        let dx = point[0] - self.centre[0];
        let dy = point[1] - self.centre[1];
        let local_x = (self.cos * dx + self.sin * dy).abs() - self.half_extents[0];
        let local_y = (-self.sin * dx + self.cos * dy).abs() - self.half_extents[1];
        let (outside_x, outside_y) = (local_x.max(0.0), local_y.max(0.0));
        let outside = if outside_y == 0.0 {
            outside_x.abs()
        } else if outside_x == 0.0 {
            outside_y.abs()
        } else {
            outside_x.hypot(outside_y)
        };
        let inside = local_x.max(local_y).min(0.0);
        outside + inside
    }
}

/// A ray in the robot frame.
#[derive(Clone, Copy, Debug)]
struct LocalRay {
    origin: [f32; 2],
    direction: [f32; 2],
}

/// What every robot in a world shares: the arena's walls in one rapier world, and the sensor
/// rays in the robot frame.
struct Arena {
    scenario: Scenario,
    physics: PhysicsWorld,
    walls: Vec<ColliderBox>,
    wall_frames: Vec<WallFrame>,
    rays: [LocalRay; RAY_COUNT],
}

/// One robot: its body and its own copy of the scenario's cylinders in the arena's rapier world
/// (in its own collision group), its sensors, gripper and noise.
struct Robot {
    body: RigidBodyHandle,
    collider: ColliderHandle,
    cylinder_bodies: Vec<RigidBodyHandle>,
    cylinder_colliders: Vec<ColliderHandle>,
    nearby: Vec<ColliderBox>,
    /// The robot's pose at the end of the last step (or at the start).
    pose_now: Pose,
    /// The robot centre's distance to the nearest wall surface at `pose_now`.
    wall_distance_now: f64,
    /// Each cylinder centre's distance to the robot centre at `pose_now` (infinite while held).
    cylinder_distances_now: Vec<f64>,
    rng: ChaCha8Rng,
    gripper: GripperState,
    readings: IrReadings,
    in_collision: bool,
    diverged: bool,
    steps: u64,
}

/// Walls are in every collision group and meet everything; robot `k` of a [`WorldBatch`] and
/// its cylinders are in group `k` alone (a [`World`]'s robot in the first), so each robot meets
/// the walls and its own cylinders and passes through every other robot and cylinder.
const WALL_GROUPS: InteractionGroups =
    InteractionGroups::new(Group::ALL, Group::ALL, InteractionTestMode::And);

/// The collision groups of robot `k` and its cylinders (`k` < [`WorldBatch::MAX_ROBOTS`]).
fn robot_groups(k: usize) -> InteractionGroups {
    let group = Group::from_bits_truncate(1 << k);
    InteractionGroups::new(group, group, InteractionTestMode::And)
}

impl Arena {
    fn new(scenario: &Scenario) -> Arena {
        let mut physics = PhysicsWorld {
            gravity: Vector::ZERO,
            integration_parameters: integration_parameters(),
            ..PhysicsWorld::default()
        };
        let walls = scenario
            .walls
            .iter()
            .map(|wall| {
                let collider = ColliderBuilder::cuboid(
                    wall.half_extents[0] as f32,
                    wall.half_extents[1] as f32,
                )
                .translation(Vector::new(wall.centre[0] as f32, wall.centre[1] as f32))
                .rotation(wall.angle as f32)
                .friction(0.0)
                .restitution(0.0)
                .collision_groups(WALL_GROUPS);
                // Each wall on a fixed body of its own, at the origin (the collider keeps its
                // pose exactly): rapier then orders a robot's contacts that begin in the same
                // step by wall, where walls without a body would be ordered by the contact's
                // slot in the narrow phase, which the other robots of a batch shift.
                let (_, collider) = physics.insert(RigidBodyBuilder::fixed(), collider);
                ColliderBox {
                    collider,
                    aabb: physics.colliders[collider].compute_aabb(),
                }
            })
            .collect();
        let offsets = ray_offsets();
        let rays = std::array::from_fn(|k| {
            let mount = SENSOR_MOUNTS[k / RAYS_PER_SENSOR];
            let angle = mount.heading + offsets[k % RAYS_PER_SENSOR];
            LocalRay {
                origin: [mount.x as f32, mount.y as f32],
                direction: [angle.cos() as f32, angle.sin() as f32],
            }
        });
        Arena {
            scenario: scenario.clone(),
            physics,
            walls,
            wall_frames: scenario.walls.iter().map(WallFrame::new).collect(),
            rays,
        }
    }

    /// Puts the scenario's cylinders and a robot's body at `pose` in collision group `k`; their
    /// state is measured by [`Arena::settle`].
    fn add_robot(&mut self, k: usize, pose: Pose, rng: ChaCha8Rng) -> Robot {
        let groups = robot_groups(k);
        let physics = &mut self.physics;
        let (cylinder_bodies, cylinder_colliders) = self
            .scenario
            .cylinders
            .iter()
            .map(|cylinder| {
                let body = RigidBodyBuilder::dynamic()
                    .translation(Vector::new(cylinder.x as f32, cylinder.y as f32))
                    .linear_damping(CYLINDER_DAMPING as f32)
                    .angular_damping(CYLINDER_DAMPING as f32);
                let collider = ColliderBuilder::ball(cylinder.radius as f32)
                    .mass(CYLINDER_MASS as f32)
                    .friction(0.2)
                    .restitution(0.0)
                    .collision_groups(groups);
                physics.insert(body, collider)
            })
            .unzip();
        let body = RigidBodyBuilder::dynamic()
            .translation(Vector::new(pose.x as f32, pose.y as f32))
            .rotation(pose.heading as f32)
            .can_sleep(false);
        let shape = ColliderBuilder::ball(ROBOT_RADIUS as f32)
            .mass(ROBOT_MASS as f32)
            .friction(0.2)
            .restitution(0.0)
            .collision_groups(groups);
        let (body, collider) = self.physics.insert(body, shape);
        Robot {
            body,
            collider,
            cylinder_bodies,
            cylinder_colliders,
            nearby: Vec::new(),
            pose_now: pose,
            wall_distance_now: f64::INFINITY,
            cylinder_distances_now: vec![f64::INFINITY; self.scenario.cylinders.len()],
            rng,
            gripper: GripperState::default(),
            readings: [0; IR_SENSOR_COUNT],
            in_collision: false,
            diverged: false,
            steps: 0,
        }
    }

    /// Lets the broad phase see every collider (a step of zero length), then measures each
    /// robot's collisions and first readings.
    fn settle(&mut self, robots: &mut [Robot]) {
        self.physics.integration_parameters.dt = 0.0;
        self.physics.step();
        self.physics.integration_parameters.dt = CONTROL_STEP_SECONDS as f32;
        for robot in robots {
            robot.update_state(self);
        }
    }
}

impl Robot {
    fn cylinder(&self, arena: &Arena, index: usize) -> CylinderState {
        let translation = arena.physics.bodies[self.cylinder_bodies[index]].translation();
        CylinderState {
            position: [f64::from(translation.x), f64::from(translation.y)],
            radius: arena.scenario.cylinders[index].radius,
            held: self.gripper.held == Some(index),
        }
    }

    fn pose(&self, arena: &Arena) -> Pose {
        let body = &arena.physics.bodies[self.body];
        let translation = body.translation();
        Pose {
            x: f64::from(translation.x),
            y: f64::from(translation.y),
            heading: f64::from(body.rotation().angle()),
        }
    }

    fn gripper_point(&self, arena: &Arena) -> [f64; 2] {
        self.pose(arena).to_world(GRIPPER_REACH, 0.0)
    }

    /// The first half of a control step, before the physics moves anything: moves the gripper,
    /// grips or releases, and gives the body its differential drive's velocity. Returns the
    /// step's events so far and the forward speed (m/s).
    fn begin_step(
        &mut self,
        arena: &mut Arena,
        motors: MotorCommand,
        gripper: GripperCommand,
    ) -> (StepEvents, f32) {
        let mut events = StepEvents::default();
        let previous_fingers = self.gripper.fingers;
        self.gripper
            .actuate(gripper.arm, gripper.fingers, CONTROL_STEP_SECONDS);
        match self.gripper.held {
            None => {
                let closing = previous_fingers < FINGER_GRIP_THRESHOLD
                    && self.gripper.fingers >= FINGER_GRIP_THRESHOLD;
                if closing
                    && self.gripper.arm_down()
                    && let Some(index) = self.cylinder_in_reach(arena)
                {
                    self.hold(arena, index);
                    events.picked_up = Some(index);
                }
            }
            Some(index) => {
                if self.gripper.fingers < FINGER_GRIP_THRESHOLD {
                    events.released = Some((index, self.release(arena, index)));
                }
            }
        }

        let (speed, turn_rate) = body_velocity(motors);
        // The heading of the robot's rotation, as `pose_now` holds it (f32 → f64 → f32 is exact).
        let heading = self.pose_now.heading as f32;
        let body = &mut arena.physics.bodies[self.body];
        let (sin, cos) = heading.sin_cos();
        let speed = speed as f32;
        body.set_linvel(Vector::new(cos * speed, sin * speed), true);
        body.set_angvel(turn_rate as f32, true);
        (events, speed)
    }

    /// The second half of a control step, after the physics moved: carries a held cylinder to
    /// the gripper point and measures collisions and readings.
    fn end_step(&mut self, arena: &mut Arena, mut events: StepEvents) -> StepEvents {
        if let Some(index) = self.gripper.held {
            let point = self.gripper_point(arena);
            let body = &mut arena.physics.bodies[self.cylinder_bodies[index]];
            body.set_translation(Vector::new(point[0] as f32, point[1] as f32), false);
        }
        self.update_state(arena);
        events.collided = self.in_collision;
        events
    }

    fn cylinder_in_reach(&self, arena: &Arena) -> Option<usize> {
        let point = self.gripper_point(arena);
        let mut best: Option<(usize, f64)> = None;
        for index in 0..self.cylinder_bodies.len() {
            if self.gripper.held == Some(index) {
                continue;
            }
            let position = self.cylinder(arena, index).position;
            let distance = (position[0] - point[0]).hypot(position[1] - point[1]);
            if distance <= GRIPPER_TOLERANCE && best.is_none_or(|(_, d)| distance < d) {
                best = Some((index, distance));
            }
        }
        best.map(|(index, _)| index)
    }

    fn hold(&mut self, arena: &mut Arena, index: usize) {
        let point = self.gripper_point(arena);
        let body = &mut arena.physics.bodies[self.cylinder_bodies[index]];
        body.set_enabled(false);
        body.set_linvel(Vector::ZERO, false);
        body.set_angvel(0.0, false);
        body.set_translation(Vector::new(point[0] as f32, point[1] as f32), false);
        self.gripper.held = Some(index);
    }

    fn release(&mut self, arena: &mut Arena, index: usize) -> [f64; 2] {
        let pose = self.pose(arena);
        let radius = arena.scenario.cylinders[index].radius;
        // The gripper point, or the farthest point short of it that keeps the cylinder off walls.
        let mut point = [pose.x, pose.y];
        let mut reach = GRIPPER_REACH;
        while reach > 0.0 {
            let candidate = pose.to_world(reach, 0.0);
            if arena.scenario.wall_distance(candidate) >= radius + CONTACT_TOLERANCE {
                point = candidate;
                break;
            }
            reach -= 0.001;
        }
        let body = &mut arena.physics.bodies[self.cylinder_bodies[index]];
        body.set_translation(Vector::new(point[0] as f32, point[1] as f32), true);
        body.set_linvel(Vector::ZERO, true);
        body.set_angvel(0.0, true);
        body.set_enabled(true);
        self.gripper.held = None;
        point
    }

    /// Recomputes divergence, collision, IR readings and the object-present sensor.
    fn update_state(&mut self, arena: &Arena) {
        let pose = self.pose(arena);
        self.pose_now = pose;
        let scenario = &arena.scenario;
        let inside = pose.x >= -ESCAPE_MARGIN
            && pose.x <= scenario.width + ESCAPE_MARGIN
            && pose.y >= -ESCAPE_MARGIN
            && pose.y <= scenario.height + ESCAPE_MARGIN;
        let cylinders_finite = self.cylinder_bodies.iter().all(|&handle| {
            let translation = arena.physics.bodies[handle].translation();
            translation.x.is_finite() && translation.y.is_finite()
        });
        if !pose.is_finite() || !inside || !cylinders_finite {
            self.diverged = true;
            return;
        }
        self.measure_distances(arena, pose);
        self.in_collision = self.touching(arena);
        self.sense(arena, pose);
        self.gripper.object_present = self.gripper.held.is_some()
            || (self.gripper.arm_down() && self.cylinder_in_reach(arena).is_some());
    }

    /// The distances from the robot's centre at `pose` to the nearest wall and to each free
    /// cylinder's centre, kept for [`Robot::touching`] now and [`Robot::moves_freely`] at
    /// the start of the next step (the robot has not moved in between).
    fn measure_distances(&mut self, arena: &Arena, pose: Pose) {
        self.wall_distance_now = arena
            .wall_frames
            .iter()
            .map(|wall| wall.signed_distance([pose.x, pose.y]))
            .fold(f64::INFINITY, f64::min);
        for (index, &handle) in self.cylinder_bodies.iter().enumerate() {
            self.cylinder_distances_now[index] = if self.gripper.held == Some(index) {
                f64::INFINITY
            } else {
                let centre = arena.physics.bodies[handle].translation();
                (f64::from(centre.x) - pose.x).hypot(f64::from(centre.y) - pose.y)
            };
        }
    }

    fn touching(&self, arena: &Arena) -> bool {
        let reach = ROBOT_RADIUS + CONTACT_TOLERANCE;
        if self.wall_distance_now <= reach {
            return true;
        }
        self.cylinder_distances_now
            .iter()
            .zip(&arena.scenario.cylinders)
            .any(|(&distance, cylinder)| distance <= reach + cylinder.radius)
    }

    fn sense(&mut self, arena: &Arena, pose: Pose) {
        let centre = Vector::new(pose.x as f32, pose.y as f32);
        let reach = (ROBOT_RADIUS + IR_RANGE) as f32 + 0.005;
        let sensing_box = Aabb::new(centre - Vector::splat(reach), centre + Vector::splat(reach));
        // The walls and free cylinders within sensing range: usually none or one or two walls.
        let mut nearby = std::mem::take(&mut self.nearby);
        nearby.clear();
        nearby.extend(
            arena
                .walls
                .iter()
                .filter(|wall| wall.aabb.intersects(&sensing_box))
                .copied(),
        );
        for (index, &collider) in self.cylinder_colliders.iter().enumerate() {
            if self.gripper.held == Some(index) {
                continue;
            }
            let aabb = arena.physics.colliders[collider].compute_aabb();
            if aabb.intersects(&sensing_box) {
                nearby.push(ColliderBox { collider, aabb });
            }
        }
        if nearby.is_empty() {
            self.readings = [0; IR_SENSOR_COUNT];
            self.nearby = nearby;
            return;
        }
        let (sin, cos) = (pose.heading as f32).sin_cos();
        let rotate = |v: [f32; 2]| Vector::new(cos * v[0] - sin * v[1], sin * v[0] + cos * v[1]);
        let range = IR_RANGE as f32;
        let margin = Vector::splat(RAY_BOX_MARGIN);
        let mut nearest = [f32::INFINITY; IR_SENSOR_COUNT];
        for (sensor, rays) in arena.rays.chunks_exact(RAYS_PER_SENSOR).enumerate() {
            let origin = centre + rotate(rays[0].origin);
            for ray in rays {
                let direction = rotate(ray.direction);
                let world_ray = Ray::new(origin, direction);
                // Only a shape whose box meets the ray's own box can be hit within range.
                let end = origin + direction * range;
                let ray_box = Aabb::new(origin.min(end) - margin, origin.max(end) + margin);
                let hit = nearby
                    .iter()
                    .filter(|shape| shape.aabb.intersects(&ray_box))
                    .filter_map(|shape| {
                        let collider = &arena.physics.colliders[shape.collider];
                        collider
                            .shape()
                            .cast_ray(collider.position(), &world_ray, range, true)
                    })
                    .reduce(f32::min);
                if let Some(distance) = hit {
                    nearest[sensor] = nearest[sensor].min(distance);
                }
            }
        }
        self.nearby = nearby;
        for (reading, distance) in self.readings.iter_mut().zip(nearest) {
            *reading = if distance.is_finite() {
                noisy_reading(Some(f64::from(distance)), standard_normal(&mut self.rng))
            } else {
                0
            };
        }
    }

    /// True when nothing can touch the robot's body during a step at `speed` (m/s), no free
    /// cylinder is awake, and the robot has no contact from the last engine step (whose impulses
    /// the next engine step would start from): rapier's step would then only integrate the
    /// robot's velocity.
    fn moves_freely(&self, arena: &Arena, speed: f64) -> bool {
        let clearance = ROBOT_RADIUS + speed.abs() * CONTROL_STEP_SECONDS + FREE_STEP_CLEARANCE;
        if self.wall_distance_now <= clearance
            || arena
                .physics
                .narrow_phase
                .contact_pairs_with(self.collider)
                .any(|pair| pair.has_any_active_contact())
        {
            return false;
        }
        self.cylinder_bodies
            .iter()
            .enumerate()
            .all(|(index, &handle)| {
                self.gripper.held == Some(index)
                    || (arena.physics.bodies[handle].is_sleeping()
                        && self.cylinder_distances_now[index]
                            - arena.scenario.cylinders[index].radius
                            > clearance)
            })
    }

    /// Moves the robot by its velocity over one step the way rapier's solver moves a body with
    /// no contacts: per solver substep, the rotation advanced linearly and renormalised, the
    /// translation advanced by the linear velocity. Bit for bit what the engine computes.
    fn move_freely(&self, arena: &mut Arena) {
        let parameters = &arena.physics.integration_parameters;
        let substeps = parameters.num_solver_iterations;
        let dt = parameters.dt / substeps as f32;
        let body = &mut arena.physics.bodies[self.body];
        let linear = body.linvel();
        let angular = body.angvel();
        let mut position = *body.position();
        for _ in 0..substeps {
            let turn = angular * dt;
            let (cos, sin) = (position.rotation.cos(), position.rotation.sin());
            position.rotation =
                Rotation::from_cos_sin_unchecked(cos - turn * sin, sin + turn * cos).normalize();
            position.translation += linear * dt;
        }
        body.set_position(position, false);
    }
}

/// The simulated arena with the robot in it.
pub struct World {
    arena: Arena,
    robot: Robot,
    stepping: Stepping,
    engine_steps: u64,
}

impl World {
    /// A world with the robot at a start pose drawn from the seed.
    ///
    /// # Panics
    /// If the scenario is invalid or has no free start pose; use [`World::try_new`] for scenarios
    /// that come from users. The built-in scenarios never panic.
    pub fn new(scenario: &Scenario, seed: u64) -> World {
        match World::try_new(scenario, seed) {
            Ok(world) => world,
            Err(error) => panic!(
                "cannot place the robot in scenario {}: {error}",
                scenario.name
            ),
        }
    }

    /// A world with the robot at a start pose drawn from the seed, or why there is none.
    pub fn try_new(scenario: &Scenario, seed: u64) -> Result<World, ScenarioError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pose = scenario.draw_start_pose(&mut rng)?;
        Ok(World::build(scenario, pose, rng))
    }

    /// A world with the robot at the given pose (the seed drives the sensor noise only).
    ///
    /// # Panics
    /// If the scenario is invalid; see [`World::try_with_start_pose`].
    pub fn with_start_pose(scenario: &Scenario, pose: Pose, seed: u64) -> World {
        match World::try_with_start_pose(scenario, pose, seed) {
            Ok(world) => world,
            Err(error) => panic!("invalid scenario {}: {error}", scenario.name),
        }
    }

    /// A world with the robot at the given pose, or why the scenario or pose is unusable.
    pub fn try_with_start_pose(
        scenario: &Scenario,
        pose: Pose,
        seed: u64,
    ) -> Result<World, ScenarioError> {
        scenario.validate()?;
        if !pose.is_finite() {
            return Err(ScenarioError::Invalid(format!(
                "start pose {pose:?} is not finite"
            )));
        }
        Ok(World::build(
            scenario,
            pose,
            ChaCha8Rng::seed_from_u64(seed),
        ))
    }

    fn build(scenario: &Scenario, pose: Pose, rng: ChaCha8Rng) -> World {
        let mut arena = Arena::new(scenario);
        let mut robot = arena.add_robot(0, pose, rng);
        arena.settle(std::slice::from_mut(&mut robot));
        World {
            arena,
            robot,
            stepping: Stepping::default(),
            engine_steps: 0,
        }
    }

    /// Advances one control step: moves the gripper, grips or releases, drives the wheels, steps
    /// the physics, then updates collisions and the IR readings.
    pub fn step(&mut self, motors: MotorCommand, gripper: GripperCommand) -> StepEvents {
        self.robot.steps += 1;
        if self.robot.diverged {
            return StepEvents {
                collided: self.robot.in_collision,
                ..StepEvents::default()
            };
        }
        let (events, speed) = self.robot.begin_step(&mut self.arena, motors, gripper);
        let gripped_or_released = events.picked_up.is_some() || events.released.is_some();
        if self.stepping == Stepping::Fast
            && !gripped_or_released
            && self.robot.moves_freely(&self.arena, f64::from(speed))
        {
            self.robot.move_freely(&mut self.arena);
        } else {
            self.arena.physics.step();
            self.engine_steps += 1;
        }
        self.robot.end_step(&mut self.arena, events)
    }

    /// Sets how the following steps advance the physics ([`Stepping::Full`] unless set).
    pub fn set_stepping(&mut self, stepping: Stepping) {
        self.stepping = stepping;
    }

    /// How the steps advance the physics.
    pub fn stepping(&self) -> Stepping {
        self.stepping
    }

    /// Control steps for which rapier's pipeline stepped (all of them with [`Stepping::Full`]).
    pub fn engine_steps(&self) -> u64 {
        self.engine_steps
    }

    /// The IR readings at the end of the last step (or at the start).
    pub fn ir_readings(&self) -> IrReadings {
        self.robot.readings
    }

    /// The robot's pose.
    pub fn pose(&self) -> Pose {
        self.robot.pose(&self.arena)
    }

    /// The gripper's arm, fingers, object-present sensor and held cylinder.
    pub fn gripper(&self) -> GripperState {
        self.robot.gripper
    }

    /// Every cylinder in scenario order.
    pub fn cylinders(&self) -> Vec<CylinderState> {
        (0..self.robot.cylinder_bodies.len())
            .map(|index| self.cylinder(index))
            .collect()
    }

    /// One cylinder's state.
    ///
    /// # Panics
    /// If `index` is not below the scenario's cylinder count.
    pub fn cylinder(&self, index: usize) -> CylinderState {
        self.robot.cylinder(&self.arena, index)
    }

    /// True when the robot touches a wall or a free cylinder now.
    pub fn in_collision(&self) -> bool {
        self.robot.in_collision
    }

    /// Simulated time, seconds.
    pub fn time(&self) -> f64 {
        self.robot.steps as f64 * CONTROL_STEP_SECONDS
    }

    /// Control steps taken.
    pub fn steps(&self) -> u64 {
        self.robot.steps
    }

    /// The arena.
    pub fn scenario(&self) -> &Scenario {
        &self.arena.scenario
    }

    /// True once the simulation has gone non-finite or the robot has left the arena.
    pub fn diverged(&self) -> bool {
        self.robot.diverged
    }

    /// The centre between the fingers, in world coordinates.
    pub fn gripper_point(&self) -> [f64; 2] {
        self.robot.gripper_point(&self.arena)
    }
}

/// Several robots in one arena without cylinders, each on its own trial: they share the walls
/// and one rapier world; robot `k` is in collision group `k` alone, so it meets the walls and
/// passes through the other robots, and its IR rays are cast only against the walls. Each robot
/// then moves exactly as it would alone with [`Stepping::Full`], while rapier's fixed work per
/// step is shared. Every control step steps the pipeline once for all of them.
///
/// Bit for bit: each robot's trajectory, readings and collisions are those of a [`World`] with
/// the same scenario and seed stepped in full (`tests/batch.rs` checks it over 1000 random
/// trials in batches of 1 to 16). Arenas with cylinders are refused: each robot could have its
/// own cylinders in its own group, but a robot that pushes and grips them then comes out
/// different in the last bits depending on the other robots' contacts (measured on foraging
/// runs: one in twelve drifted after 50 s), so a batch would not be the lone trials.
pub struct WorldBatch {
    arena: Arena,
    robots: Vec<Robot>,
    /// Robots whose trial has ended: their bodies are disabled and no longer move.
    retired: Vec<bool>,
}

impl WorldBatch {
    /// The most robots in one batch: one collision group each.
    pub const MAX_ROBOTS: usize = 32;

    /// One robot per seed, each at the start pose its seed draws, as [`World::try_new`] places
    /// it. Fails if the scenario is invalid or has cylinders, a seed has no free start pose, or
    /// there are more than [`WorldBatch::MAX_ROBOTS`] seeds.
    pub fn try_new(scenario: &Scenario, seeds: &[u64]) -> Result<WorldBatch, ScenarioError> {
        if !scenario.cylinders.is_empty() {
            return Err(ScenarioError::Invalid(format!(
                "scenario {} has {} cylinders; a batch of robots needs an arena without any",
                scenario.name,
                scenario.cylinders.len()
            )));
        }
        if seeds.len() > WorldBatch::MAX_ROBOTS {
            return Err(ScenarioError::Invalid(format!(
                "a batch holds at most {} robots, {} were asked for",
                WorldBatch::MAX_ROBOTS,
                seeds.len()
            )));
        }
        let mut arena = Arena::new(scenario);
        let mut robots = Vec::with_capacity(seeds.len());
        for (k, &seed) in seeds.iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let pose = scenario.draw_start_pose(&mut rng)?;
            robots.push(arena.add_robot(k, pose, rng));
        }
        arena.settle(&mut robots);
        Ok(WorldBatch {
            arena,
            retired: vec![false; robots.len()],
            robots,
        })
    }

    /// The number of robots.
    pub fn len(&self) -> usize {
        self.robots.len()
    }

    /// True for a batch of no robots.
    pub fn is_empty(&self) -> bool {
        self.robots.is_empty()
    }

    /// Advances one control step: robot `k` drives with `motors[k]`, as [`World::step`] with
    /// the gripper at rest (there is nothing to grip); a robot given `None` has ended its trial
    /// and is retired (its body stops, for good). A diverged robot is retired too, as a
    /// [`World`] stops a diverged robot.
    ///
    /// # Panics
    /// If `motors` does not have one entry per robot.
    pub fn step(&mut self, motors: &[Option<MotorCommand>]) {
        assert_eq!(motors.len(), self.robots.len(), "one command per robot");
        let mut any_moving = false;
        for (index, (robot, command)) in self.robots.iter_mut().zip(motors).enumerate() {
            if self.retired[index] {
                continue;
            }
            match command {
                Some(motors) if !robot.diverged => {
                    robot.steps += 1;
                    robot.begin_step(&mut self.arena, *motors, GripperCommand::default());
                    any_moving = true;
                }
                _ => {
                    self.retired[index] = true;
                    self.arena.physics.bodies[robot.body].set_enabled(false);
                }
            }
        }
        if !any_moving {
            return;
        }
        self.arena.physics.step();
        for (robot, &retired) in self.robots.iter_mut().zip(&self.retired) {
            if !retired {
                robot.end_step(&mut self.arena, StepEvents::default());
            }
        }
    }

    /// Robot `k`'s IR readings at the end of the last step (or at the start).
    pub fn ir_readings(&self, k: usize) -> IrReadings {
        self.robots[k].readings
    }

    /// Robot `k`'s pose.
    pub fn pose(&self, k: usize) -> Pose {
        self.robots[k].pose(&self.arena)
    }

    /// True when robot `k` touches a wall now.
    pub fn in_collision(&self, k: usize) -> bool {
        self.robots[k].in_collision
    }

    /// True once robot `k` has gone non-finite or left the arena.
    pub fn diverged(&self, k: usize) -> bool {
        self.robots[k].diverged
    }

    /// Control steps robot `k` has taken.
    pub fn steps(&self, k: usize) -> u64 {
        self.robots[k].steps
    }

    /// The arena.
    pub fn scenario(&self) -> &Scenario {
        &self.arena.scenario
    }
}

/// One step per control step, at the objects' length scale, with stiff contacts.
pub(crate) fn integration_parameters() -> IntegrationParameters {
    let mut parameters = IntegrationParameters {
        dt: CONTROL_STEP_SECONDS as f32,
        length_unit: LENGTH_UNIT,
        ..IntegrationParameters::default()
    };
    parameters.contact_softness.natural_frequency = CONTACT_NATURAL_FREQUENCY;
    parameters.static_contact_softness.natural_frequency = CONTACT_NATURAL_FREQUENCY;
    parameters
}

/// A standard normal draw (Box–Muller, one value per pair of uniforms).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
