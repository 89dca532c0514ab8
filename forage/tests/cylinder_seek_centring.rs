//! The trained cylinder-seek network, driving the simulated robot, brings a cylinder that
//! reaches its front sensors to the pickup's hand-over: cylinder-detect fires with the cylinder
//! in the gripper's reach (issue 4, point 4).
//!
//! 50 deterministic starts around one cylinder in the plain arena: 80–160 mm from the
//! cylinder's centre, on any side of it, heading towards it give or take 25°. Each run drives
//! the network for 5 simulated seconds with the gripper up and open. A run ends **centred** at
//! the first step where forage's perception sees the cylinder pattern (cylinder-detect, the
//! signal that hands over to cylinder-pickup in the foraging loop) while the cylinder is in the
//! gripper's reach: its centre within `sim::robot::GRIPPER_TOLERANCE` (12 mm) of the gripper
//! point `GRIPPER_REACH` (42 mm) ahead of the robot's centre, where the pickup can grasp it.
//!
//! \[choice\] the criterion. The network creeps forward on the centred pattern rather than
//! stopping (a stop there also stops it for good at a wall met head-on, see
//! `brain::cylinder_seek`), so it is judged at the hand-over, not at the end of the run (while
//! it pushes a cylinder, the cylinder settles about 7.5 mm to one side, outside the earlier
//! window of |y| ≤ 6 mm between the lines of sensors 2 and 3 but in the gripper's reach); and it
//! spins right at anything on a side or diagonal sensor (in the foraging arena those are walls,
//! mostly), so a cylinder that first comes within binary range on the robot's left is given up
//! by design. The 80 % floor is therefore on the runs in which the cylinder reaches the front
//! sensors 2 or 3 (binary) at all, the network's job; the number of those runs is pinned
//! separately, so a change to the blind approach shows too.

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

/// Measured with the default training (1015 iterations): the cylinder reaches sensor 2 or 3 in
/// 26 of the 50 runs, and 23 of those 26 (88 %) end centred. The three misses push the
/// cylinder off the axis onto a diagonal sensor, which spins the robot away; the other 24 runs
/// pass the cylinder on the left or lose it to the spin. The floor leaves a margin of three for
/// physics changes that do not change the behaviour.
const SEEN_FLOOR: usize = 23;
/// Centred runs among those in which the cylinder reaches the front sensors, at least.
const CENTRED_SHARE_FLOOR: f64 = 0.8;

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

fn in_reach(local: [f64; 2]) -> bool {
    (local[0] - GRIPPER_REACH).hypot(local[1]) <= GRIPPER_TOLERANCE
}

/// How one run went.
struct Run {
    /// The cylinder reached sensor 2 or 3 (binary) at some step.
    seen: bool,
    /// The cylinder's position in the robot frame when cylinder-detect fired with it in the
    /// gripper's reach, if it did.
    centred_at: Option<[f64; 2]>,
}

fn drive(mlp: &Mlp, start: Pose, seed: u64) -> Run {
    let perception = Perception::default();
    let mut world = World::with_start_pose(&scenario(), start, seed);
    let mut seen = false;
    for _ in 0..STEPS {
        let readings = world.ir_readings();
        let inputs = binary_inputs(&readings);
        seen |= inputs[2] > 0.0 || inputs[3] > 0.0;
        let local = cylinder_in_robot_frame(&world);
        if perception.cylinder_pattern(&readings) && in_reach(local) {
            return Run {
                seen,
                centred_at: Some(local),
            };
        }
        world.step(mlp.motor_command(&inputs), GripperCommand::default());
    }
    Run {
        seen,
        centred_at: None,
    }
}

#[test]
fn the_trained_network_centres_a_cylinder_that_reaches_its_front_sensors() {
    let report = cylinder_seek::train_default();
    assert!(report.converged);
    let (mut seen, mut centred) = (0, 0);
    for i in 0..STARTS {
        let run = drive(&report.mlp, start_pose(i), i as u64);
        seen += usize::from(run.seen);
        centred += usize::from(run.centred_at.is_some());
        match run.centred_at {
            Some(local) => println!(
                "start {i:2}: centred, cylinder at x {:5.1} mm, y {:5.1} mm",
                local[0] * 1000.0,
                local[1] * 1000.0
            ),
            None => println!(
                "start {i:2}: not centred{}",
                if run.seen { " (seen ahead)" } else { "" }
            ),
        }
    }
    println!(
        "cylinder-seek ({} training iterations): {seen} of {STARTS} starts bring the cylinder \
         to the front sensors, {centred} of them end centred",
        report.iterations
    );
    assert!(
        seen >= SEEN_FLOOR,
        "{seen} of {STARTS} seen, floor {SEEN_FLOOR}"
    );
    assert!(
        centred as f64 >= CENTRED_SHARE_FLOOR * seen as f64,
        "{centred} of {seen} centred, floor {CENTRED_SHARE_FLOOR}"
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
