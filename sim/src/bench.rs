//! A reference loop for speed comparisons: the bodies of a scenario in bare rapier2d, stepped
//! every control step and ray-cast through rapier's query pipeline, with none of this crate's
//! sensor, gripper or trial code.
//!
//! This is not a simulation of record: it exists so a benchmark (the CLI's `bench`) can time
//! [`crate::run_trial`] against the cost of the physics engine alone. It has no clock; the caller
//! times it. The robot drives with a fixed obstacle-avoiding rule so it meets walls like a trial.
//! [`crate::World`] is cheaper even when it steps the pipeline every step
//! ([`crate::Stepping::Full`]): it casts each ray only against the colliders whose boxes meet
//! the ray's own, while this loop casts all 24 rays through the BVH. `evolve-cli bench` prints
//! the figures.
//!
//! [`contact_floor`] is the other reference: the least a rapier2d pipeline step costs while a
//! robot touches a wall (robots sliding along one wall, nothing else in the world, no rays), the
//! floor under any trial in which rapier resolves every contact.

use rapier2d::prelude::{
    ColliderBuilder, PhysicsWorld, QueryFilter, Ray, RigidBodyBuilder, Vector,
};

use crate::robot::{IR_RANGE, ROBOT_MASS, ROBOT_RADIUS, SENSOR_MOUNTS, ray_offsets};
use crate::scenario::Scenario;

/// Steps `steps` control steps of the scenario's bodies in bare rapier2d, casting the robot's 24
/// IR rays (8 sensors × 3) through the query pipeline every step, and returns a checksum of the
/// ray hits and the final position (so the work cannot be optimised away). The seed only offsets
/// the start pose within the scenario's floor.
pub fn bare_rapier_loop(scenario: &Scenario, steps: u32, seed: u64) -> f64 {
    let mut physics = empty_world();
    for wall in &scenario.walls {
        physics.colliders.insert(
            ColliderBuilder::cuboid(wall.half_extents[0] as f32, wall.half_extents[1] as f32)
                .translation(Vector::new(wall.centre[0] as f32, wall.centre[1] as f32))
                .rotation(wall.angle as f32)
                .friction(0.0),
        );
    }
    for cylinder in &scenario.cylinders {
        physics.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(cylinder.x as f32, cylinder.y as f32))
                .linear_damping(5.0)
                .angular_damping(5.0),
            ColliderBuilder::ball(cylinder.radius as f32).mass(0.015),
        );
    }
    // A start pose in the lower-left quarter, spread by the seed, heading along +x.
    let spread = (seed % 1000) as f32 / 1000.0;
    let start = Vector::new(
        0.1 + 0.2 * spread * scenario.width as f32,
        0.1 + 0.2 * (1.0 - spread) * scenario.height as f32,
    );
    let (robot, robot_collider) = physics.insert(
        RigidBodyBuilder::dynamic()
            .translation(start)
            .can_sleep(false),
        robot_collider(),
    );
    let offsets = ray_offsets();
    let mut checksum = 0.0f64;
    let mut front_hit = false;
    for _ in 0..steps {
        let body = &mut physics.bodies[robot];
        let heading = body.rotation().angle();
        let (sin, cos) = heading.sin_cos();
        let (speed, turn) = if front_hit { (0.0, 3.0) } else { (0.16, 0.0) };
        body.set_linvel(Vector::new(cos * speed, sin * speed), true);
        body.set_angvel(turn, true);
        physics.step();

        let body = &physics.bodies[robot];
        let centre = body.translation();
        let (sin, cos) = body.rotation().angle().sin_cos();
        let query = physics
            .query_pipeline_with_filter(QueryFilter::default().exclude_collider(robot_collider));
        front_hit = false;
        for (index, mount) in SENSOR_MOUNTS.iter().enumerate() {
            let (x, y) = (mount.x as f32, mount.y as f32);
            let origin = centre + Vector::new(cos * x - sin * y, sin * x + cos * y);
            for offset in offsets {
                let angle = (mount.heading + offset) as f32 + body.rotation().angle();
                let ray = Ray::new(origin, Vector::new(angle.cos(), angle.sin()));
                if let Some((_, distance)) = query.cast_ray(&ray, IR_RANGE as f32, true) {
                    checksum += f64::from(distance);
                    if (1..=4).contains(&index) && distance < 0.02 {
                        front_hit = true;
                    }
                }
            }
        }
    }
    let end = physics.bodies[robot].translation();
    checksum + f64::from(end.x) + f64::from(end.y)
}

/// Steps `steps` pipeline steps of a world holding one long static wall and `robots` discs (the
/// robot's radius and mass, 0.1 m apart so they never meet) each driven into the wall and along
/// it every step, so every disc is in contact in every step: the cheapest world in which rapier
/// resolves one contact per robot. Returns a checksum of the final positions. Divide its time by
/// `robots × steps` for the floor per robot-step.
pub fn contact_floor(robots: u32, steps: u32) -> f64 {
    let mut physics = empty_world();
    let length = 0.1 * robots as f32 + 2.0;
    physics.colliders.insert(
        ColliderBuilder::cuboid(length / 2.0, 0.01)
            .translation(Vector::new(length / 2.0, 0.0))
            .friction(0.0),
    );
    let discs: Vec<_> = (0..robots)
        .map(|k| {
            physics
                .insert(
                    RigidBodyBuilder::dynamic()
                        .translation(Vector::new(
                            0.1 + 0.1 * k as f32,
                            0.01 + ROBOT_RADIUS as f32,
                        ))
                        .can_sleep(false),
                    robot_collider(),
                )
                .0
        })
        .collect();
    for _ in 0..steps {
        for &disc in &discs {
            // Along the wall at cruising speed, and a little into it.
            physics.bodies[disc].set_linvel(Vector::new(0.1, -0.02), true);
        }
        physics.step();
    }
    discs
        .iter()
        .map(|&disc| {
            let at = physics.bodies[disc].translation();
            f64::from(at.x) + f64::from(at.y)
        })
        .sum()
}

/// A world with no gravity (the arena is seen from above) stepped as [`crate::World`] steps
/// its own: one step per control step, the same length unit and contact stiffness.
fn empty_world() -> PhysicsWorld {
    PhysicsWorld {
        gravity: Vector::ZERO,
        integration_parameters: crate::world::integration_parameters(),
        ..PhysicsWorld::default()
    }
}

/// The robot's disc: its radius and mass, with the friction [`crate::World`] gives it.
fn robot_collider() -> ColliderBuilder {
    ColliderBuilder::ball(ROBOT_RADIUS as f32)
        .mass(ROBOT_MASS as f32)
        .friction(0.2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bare_loop_moves_sees_walls_and_is_repeatable() {
        let scenario = Scenario::wall_seek();
        let a = bare_rapier_loop(&scenario, 600, 3);
        assert!(a.is_finite());
        assert_eq!(a.to_bits(), bare_rapier_loop(&scenario, 600, 3).to_bits());
        // Ray hits add to the checksum beyond the final position alone.
        assert!(a > 2.0, "checksum {a}");
    }

    #[test]
    fn the_floor_discs_slide_along_the_wall_without_passing_it() {
        let steps = 150;
        let checksum = contact_floor(3, steps);
        // Three discs start at x = 0.1, 0.2, 0.3 at the wall's face (y = 0.0375) and slide 1 s
        // at 0.1 m/s: x grows by 0.1 each, and the wall holds y near the face.
        let start = (0.1 + 0.2 + 0.3) + 3.0 * 0.0375;
        let moved = checksum - start;
        assert!((moved - 0.3).abs() < 0.02, "moved {moved}");
        assert_eq!(checksum.to_bits(), contact_floor(3, steps).to_bits());
    }
}
