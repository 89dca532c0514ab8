//! The trained cylinder-seek network, driving the simulated robot, centres a nearby cylinder
//! in the gripper's reach, where cylinder-detect hands over to the pickup (issue 4, point 4).
//!
//! Each run drives the network for 5 simulated seconds in the plain 1 m arena with one cylinder
//! in the middle and the gripper up and open. A run ends **centred** at the first step where
//! forage's perception sees the cylinder pattern (cylinder-detect: both central sensors 2 and 3
//! see it about equally, the flanks much less — the signal that hands over to cylinder-pickup in
//! the foraging loop) while the cylinder is in the gripper's reach: its centre within
//! `sim::robot::GRIPPER_TOLERANCE` (12 mm) of the gripper point `GRIPPER_REACH` (42 mm) ahead of
//! the robot's centre, where the pickup can grasp it.
//!
//! \[choice\] **near** = the cylinder is in view of the network: at the start at least one of
//! its six inputs (front sensors 0–5, binarised at 750) sees it. The binarised sensors see about
//! 13 mm, so a cylinder further away gives the network no input at all and it drives its blind
//! "nothing near" curve (radius ≈ 0.28 m, see `brain::cylinder_seek`), which is how it searches
//! the arena, not how it centres. The 50 starts come from a low-discrepancy sequence over the
//! distance (42–58 mm between the centres; 40 mm is contact), the robot's position round the
//! cylinder (any side) and the cylinder's bearing from the robot's heading (±110°, so every
//! front sensor, left and right, gets its share); candidates in which no input sees the cylinder
//! are skipped. The count is over all 50.
//!
//! The network gives up, by design, a cylinder seen first on the left side sensor (0) alone: in
//! the foraging arena that reading is a wall alongside after a spin away from it, and it must
//! spin right (see `brain::cylinder_seek`). The test checks that those are the only misses.
//!
//! Also measured: the blind approach from further away, the first definition of "near" (80–160
//! mm between the centres, heading towards the cylinder ±25°), where the curve of the forward
//! drive makes the robot pass some cylinders without seeing them.

use brain::body::binary_inputs;
use brain::cylinder_seek;
use brain::{GripperCommand, Mlp};
use forage::perception::Perception;
use sim::robot::{GRIPPER_REACH, GRIPPER_TOLERANCE};
use sim::{Cylinder, Pose, Scenario, World};
use std::f64::consts::PI;

const STARTS: usize = 50;
const STEPS: usize = 750;
const CYLINDER: [f64; 2] = [0.5, 0.5];

/// Measured with the default training (997 iterations): 41 of the 50 starts in view end
/// centred; the 9 misses are the starts where only sensor 0 sees the cylinder. The floor is the
/// issue's aim (80 %).
const CENTRED_FLOOR: usize = 40;

/// Measured with the default training: 33 of the 50 blind starts 80–160 mm away end centred
/// (the others pass the cylinder on the curve, or see it first on sensor 0). The floor leaves a
/// margin of three for physics changes that do not change the behaviour.
const BLIND_CENTRED_FLOOR: usize = 30;

/// The range of distances between the centres of robot and cylinder tried for starts in view.
const IN_VIEW_DISTANCE: [f64; 2] = [0.042, 0.058];
/// The largest bearing of the cylinder from the robot's heading tried for starts in view.
const IN_VIEW_MAX_BEARING_DEGREES: f64 = 110.0;

fn scenario() -> Scenario {
    let mut scenario = Scenario::square("cylinder-seek", 1.0, 1.0);
    scenario.cylinders.push(Cylinder {
        x: CYLINDER[0],
        y: CYLINDER[1],
        radius: sim::scenario::CYLINDER_RADIUS,
    });
    scenario
}

/// The i-th point of the R3 low-discrepancy sequence (an additive recurrence), so the starts
/// cover the ranges evenly without an RNG.
fn r3(i: usize) -> [f64; 3] {
    const ALPHA: [f64; 3] = [
        0.819_172_513_396_164_4,
        0.671_043_606_703_789_2,
        0.549_700_477_901_970_4,
    ];
    ALPHA.map(|a| (0.5 + a * (i as f64 + 1.0)).fract())
}

/// A pose `distance` from the cylinder's centre, at angle `side` round it, with the cylinder at
/// `bearing` (radians, positive to the left) from the heading.
fn pose_near_cylinder(distance: f64, side: f64, bearing: f64) -> Pose {
    let x = CYLINDER[0] + distance * side.cos();
    let y = CYLINDER[1] + distance * side.sin();
    let towards = (CYLINDER[1] - y).atan2(CYLINDER[0] - x);
    Pose::new(x, y, towards - bearing)
}

/// A start in view: its pose, the world seed of its run, and the network's inputs at the start.
struct Start {
    pose: Pose,
    seed: u64,
    inputs: [f64; 6],
}

/// The 50 starts with the cylinder in view of the network (see the module docs).
fn starts_in_view() -> Vec<Start> {
    let mut starts = Vec::with_capacity(STARTS);
    let mut i = 0;
    while starts.len() < STARTS {
        let u = r3(i);
        i += 1;
        let [near, far] = IN_VIEW_DISTANCE;
        let distance = near + (far - near) * u[0];
        let bearing = (2.0 * u[2] - 1.0) * IN_VIEW_MAX_BEARING_DEGREES.to_radians();
        let pose = pose_near_cylinder(distance, 2.0 * PI * u[1], bearing);
        let seed = starts.len() as u64;
        let inputs = binary_inputs(&World::with_start_pose(&scenario(), pose, seed).ir_readings());
        if inputs.iter().any(|&x| x > 0.0) {
            starts.push(Start { pose, seed, inputs });
        }
    }
    starts
}

/// The i-th blind start: 80–160 mm from the cylinder's centre, on any side of it, heading
/// towards it give or take 25°.
fn blind_start(i: usize) -> Pose {
    let u = r3(i);
    let distance = 0.08 + 0.08 * u[0];
    let heading_error = (2.0 * u[2] - 1.0) * 25.0_f64.to_radians();
    pose_near_cylinder(distance, 2.0 * PI * u[1], -heading_error)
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

fn in_reach(local: [f64; 2]) -> bool {
    (local[0] - GRIPPER_REACH).hypot(local[1]) <= GRIPPER_TOLERANCE
}

/// Drives the network from the start; the cylinder's position in the robot frame when
/// cylinder-detect fired with it in the gripper's reach, if it did.
fn centred_at(mlp: &Mlp, start: Pose, seed: u64) -> Option<[f64; 2]> {
    let perception = Perception::default();
    let mut world = World::with_start_pose(&scenario(), start, seed);
    for _ in 0..STEPS {
        let readings = world.ir_readings();
        let local = cylinder_in_robot_frame(&world);
        if perception.cylinder_pattern(&readings) && in_reach(local) {
            return Some(local);
        }
        world.step(
            mlp.motor_command(&binary_inputs(&readings)),
            GripperCommand::default(),
        );
    }
    None
}

fn pattern(inputs: &[f64; 6]) -> String {
    inputs
        .iter()
        .map(|&x| if x > 0.0 { '1' } else { '0' })
        .collect()
}

#[test]
fn the_trained_network_centres_a_cylinder_in_view_from_most_starts() {
    let report = cylinder_seek::train_default();
    assert!(report.converged);
    let mut centred = 0;
    let mut unexpected_misses = Vec::new();
    for (i, start) in starts_in_view().iter().enumerate() {
        let seen = pattern(&start.inputs);
        match centred_at(&report.mlp, start.pose, start.seed) {
            Some(local) => {
                centred += 1;
                println!(
                    "start {i:2} (sees {seen}): centred, cylinder at x {:5.1} mm, y {:5.1} mm",
                    local[0] * 1000.0,
                    local[1] * 1000.0
                );
            }
            None => {
                println!("start {i:2} (sees {seen}): not centred");
                if seen != "100000" {
                    unexpected_misses.push(i);
                }
            }
        }
    }
    println!(
        "cylinder-seek ({} training iterations): {centred} of {STARTS} starts with the cylinder \
         in view end centred",
        report.iterations
    );
    assert!(
        centred >= CENTRED_FLOOR,
        "{centred} of {STARTS} centred, floor {CENTRED_FLOOR}"
    );
    assert!(
        unexpected_misses.is_empty(),
        "starts not centred although a sensor other than 0 alone saw the cylinder: \
         {unexpected_misses:?}"
    );
}

#[test]
fn the_starts_in_view_cover_every_front_sensor_and_side() {
    let starts = starts_in_view();
    assert_eq!(starts.len(), STARTS);
    // Every front sensor sees the cylinder at the start of a few runs.
    for sensor in 0..6 {
        let runs = starts.iter().filter(|s| s.inputs[sensor] > 0.0).count();
        assert!(
            runs >= 3,
            "sensor {sensor} sees the cylinder in {runs} starts"
        );
    }
    // The cylinder is on the left, ahead and on the right in comparable shares.
    let left = starts
        .iter()
        .filter(|s| s.inputs[0] + s.inputs[1] > 0.0)
        .count();
    let right = starts
        .iter()
        .filter(|s| s.inputs[4] + s.inputs[5] > 0.0)
        .count();
    let ahead = STARTS - left - right;
    for (name, n) in [("left", left), ("right", right), ("ahead", ahead)] {
        assert!((10..=25).contains(&n), "{name}: {n} starts");
    }
    // The robot starts on every side of the cylinder.
    for quadrant in 0..4 {
        let n = starts
            .iter()
            .filter(|s| {
                let angle = (s.pose.y - CYLINDER[1]).atan2(s.pose.x - CYLINDER[0]);
                let q = ((angle + PI) / (PI / 2.0)).floor() as usize;
                q.min(3) == quadrant
            })
            .count();
        assert!(n >= 8, "quadrant {quadrant}: {n} starts");
    }
    for s in &starts {
        let distance = (s.pose.x - CYLINDER[0]).hypot(s.pose.y - CYLINDER[1]);
        assert!((IN_VIEW_DISTANCE[0]..=IN_VIEW_DISTANCE[1]).contains(&distance));
    }
}

#[test]
fn from_further_away_the_blind_approach_centres_most_cylinders_ahead() {
    let report = cylinder_seek::train_default();
    let centred = (0..STARTS)
        .filter(|&i| centred_at(&report.mlp, blind_start(i), i as u64).is_some())
        .count();
    println!("blind starts 80-160 mm away: {centred} of {STARTS} end centred");
    assert!(
        centred >= BLIND_CENTRED_FLOOR,
        "{centred} of {STARTS}, floor {BLIND_CENTRED_FLOOR}"
    );
    for i in 0..STARTS {
        let pose = blind_start(i);
        let distance = (pose.x - CYLINDER[0]).hypot(pose.y - CYLINDER[1]);
        assert!((0.08..=0.16).contains(&distance), "{i}: {distance}");
    }
}
