//! The trained cylinder-seek network, driving the simulated robot, ends with a nearby cylinder
//! centred between its front sensors 2 and 3 (issue 4, point 4).
//!
//! 50 deterministic starts around one cylinder in the plain arena: 80–160 mm from the
//! cylinder's centre, on any side of it, heading towards it give or take 25°. Each run drives
//! the network for 5 simulated seconds with the gripper up and open. A run ends **centred** when
//! the cylinder's centre, in the robot's frame, is in front of the body within 12 mm of it
//! (x between 39 and 52 mm from the robot's centre; the body is 27.5 mm and the cylinder
//! 12.5 mm in radius) and between the lines of sensors 2 and 3 (|y| ≤ 6 mm): close enough for
//! the gripper to reach it.

use brain::body::binary_inputs;
use brain::cylinder_seek;
use brain::{GripperCommand, Mlp};
use sim::{Cylinder, Pose, Scenario, World};
use std::f64::consts::PI;

const STARTS: usize = 50;
const STEPS: usize = 750;
const CYLINDER: [f64; 2] = [0.5, 0.5];

/// Measured: 46 of 50 with the default training (1313 iterations). The four misses start with
/// the cylinder 47–57 mm to the side of the robot's straight path, beyond what the side sensors
/// (13 mm binarised range) can reach while the blind "nothing near → forward" drive passes it.
/// The floor leaves a margin of two for physics changes that do not change the behaviour.
const FLOOR: usize = 44;

fn scenario() -> Scenario {
    let mut scenario = Scenario::square("cylinder-seek", 1.0, 1.0);
    scenario.cylinders.push(Cylinder {
        x: CYLINDER[0],
        y: CYLINDER[1],
        radius: sim::scenario::CYLINDER_RADIUS,
    });
    scenario
}

/// The i-th start: an additive recurrence (the R3 low-discrepancy sequence) over distance,
/// side and heading error, so the 50 starts cover the ranges evenly without an RNG.
fn start_pose(i: usize) -> Pose {
    const ALPHA: [f64; 3] = [
        0.819_172_513_396_164_4,
        0.671_043_606_703_789_2,
        0.549_700_477_901_970_4,
    ];
    let u = ALPHA.map(|a| (0.5 + a * (i as f64 + 1.0)).fract());
    let distance = 0.08 + 0.08 * u[0];
    let side = 2.0 * PI * u[1];
    let heading_error = (2.0 * u[2] - 1.0) * 25.0_f64.to_radians();
    let x = CYLINDER[0] + distance * side.cos();
    let y = CYLINDER[1] + distance * side.sin();
    let towards = (CYLINDER[1] - y).atan2(CYLINDER[0] - x);
    Pose::new(x, y, towards + heading_error)
}

/// The cylinder's centre in the robot frame (x forward, y left), metres.
fn cylinder_in_robot_frame(world: &World) -> [f64; 2] {
    let pose = world.pose();
    let cylinder = world.cylinder(0).position;
    let dx = cylinder[0] - pose.x;
    let dy = cylinder[1] - pose.y;
    let (sin, cos) = pose.heading.sin_cos();
    [cos * dx + sin * dy, -sin * dx + cos * dy]
}

fn is_centred(local: [f64; 2]) -> bool {
    (0.039..=0.052).contains(&local[0]) && local[1].abs() <= 0.006
}

fn drive(mlp: &Mlp, start: Pose, seed: u64) -> [f64; 2] {
    let mut world = World::with_start_pose(&scenario(), start, seed);
    for _ in 0..STEPS {
        let command = mlp.motor_command(&binary_inputs(&world.ir_readings()));
        world.step(command, GripperCommand::default());
    }
    cylinder_in_robot_frame(&world)
}

#[test]
fn the_trained_network_centres_a_nearby_cylinder_from_most_starts() {
    let report = cylinder_seek::train_default();
    assert!(report.converged);
    let mut centred = 0;
    for i in 0..STARTS {
        let local = drive(&report.mlp, start_pose(i), i as u64);
        let ok = is_centred(local);
        centred += usize::from(ok);
        println!(
            "start {i:2}: cylinder at x {:6.1} mm, y {:6.1} mm {}",
            local[0] * 1000.0,
            local[1] * 1000.0,
            if ok { "centred" } else { "NOT centred" }
        );
    }
    println!(
        "cylinder-seek ({} training iterations): {centred} of {STARTS} starts end centred",
        report.iterations
    );
    assert!(
        centred >= FLOOR,
        "{centred} of {STARTS} centred, floor {FLOOR}"
    );
}

#[test]
fn the_starts_face_a_cylinder_nearby() {
    for i in 0..STARTS {
        let pose = start_pose(i);
        let distance = (pose.x - CYLINDER[0]).hypot(pose.y - CYLINDER[1]);
        assert!((0.08..=0.16).contains(&distance), "{i}: {distance}");
    }
}
