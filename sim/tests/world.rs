//! The world's physics and sensors from the outside: driving, walls, cylinders, IR, gripper.

use brain::body::{ArmPosition, FingerPosition, GripperCommand, MotorCommand};
use sim::robot::{GRIPPER_REACH, IR_RANGE, ROBOT_RADIUS, SENSOR_MOUNTS};
use sim::{Cylinder, Pose, Scenario, World};

const FORWARD: MotorCommand = MotorCommand {
    left: 20.0,
    right: 20.0,
};
const IDLE: GripperCommand = GripperCommand {
    arm: ArmPosition::Up,
    fingers: FingerPosition::Open,
};

fn plain() -> Scenario {
    Scenario::corner_seek()
}

#[test]
fn full_speed_forward_covers_160_mm_per_second_in_a_straight_line() {
    let mut world = World::with_start_pose(&plain(), Pose::new(0.2, 0.5, 0.0), 1);
    for _ in 0..150 {
        world.step(FORWARD, IDLE);
    }
    let pose = world.pose();
    assert!((pose.x - 0.36).abs() < 0.002, "x = {}", pose.x);
    assert!((pose.y - 0.5).abs() < 1e-4 && pose.heading.abs() < 1e-4);
    assert!((world.time() - 1.0).abs() < 1e-12);
    assert_eq!(world.steps(), 150);
}

#[test]
fn opposite_wheels_turn_on_the_spot_at_the_drive_rate() {
    let mut world = World::with_start_pose(&plain(), Pose::new(0.5, 0.5, 0.0), 1);
    // ω = 2 · 0.08 m/s / 0.053 m ≈ 3.019 rad/s; 50 steps = 1/3 s ≈ 1.006 rad.
    for _ in 0..50 {
        world.step(
            MotorCommand {
                left: -10.0,
                right: 10.0,
            },
            IDLE,
        );
    }
    let pose = world.pose();
    assert!((pose.heading - 0.16 / 0.053 / 3.0).abs() < 0.01, "{pose:?}");
    assert!((pose.x - 0.5).abs() < 1e-3 && (pose.y - 0.5).abs() < 1e-3);
}

#[test]
fn the_robot_stops_at_a_wall_and_never_passes_through_it() {
    let mut world = World::with_start_pose(&plain(), Pose::new(0.8, 0.5, 0.0), 1);
    let mut collided = false;
    for _ in 0..1500 {
        collided |= world.step(FORWARD, IDLE).collided;
        assert!(
            world.pose().x <= 1.0 - ROBOT_RADIUS + 0.002,
            "{:?}",
            world.pose()
        );
    }
    assert!(collided && world.in_collision());
    assert!(world.pose().x > 1.0 - ROBOT_RADIUS - 0.002);
    assert!(!world.diverged());
    // Pressed against the wall, the front sensors read close to their maximum.
    let readings = world.ir_readings();
    assert!(readings[2] > 900 && readings[3] > 900, "{readings:?}");
    // Backing off ends the collision.
    for _ in 0..30 {
        world.step(
            MotorCommand {
                left: -20.0,
                right: -20.0,
            },
            IDLE,
        );
    }
    assert!(!world.in_collision());
}

#[test]
fn open_floor_reads_zero_so_rays_never_see_the_robot_itself() {
    let world = World::with_start_pose(&plain(), Pose::new(0.5, 0.5, 0.3), 1);
    assert_eq!(world.ir_readings(), [0; 8]);
    assert!(!world.in_collision());
}

#[test]
fn readings_follow_the_linear_curve_within_the_noise() {
    // Facing the right wall (x = 1) with the front sensors 20 mm from it.
    let sensor_x = SENSOR_MOUNTS[2].x;
    let gap = 0.02;
    // The ±10° sensors see the wall at gap / cos(10°) along their axis; the cone's nearest ray
    // (at −5° or +5°... the rays are at heading ±15°) gives the smallest distance.
    let pose = Pose::new(1.0 - gap - sensor_x, 0.5, 0.0);
    let mut readings = Vec::new();
    for seed in 0..20 {
        let world = World::with_start_pose(&plain(), pose, seed);
        readings.push(world.ir_readings());
    }
    for r in &readings {
        // Rays at −5°, 10°, 25° off the x axis for sensor 2: nearest is −5°.
        let expected = 1023.0 * (1.0 - gap / 5f64.to_radians().cos() / IR_RANGE);
        for sensor in [2, 3] {
            assert!(
                (f64::from(r[sensor]) - expected).abs() < 45.0,
                "{r:?} vs {expected}"
            );
        }
        // Side and back sensors see nothing.
        assert_eq!([r[0], r[5], r[6], r[7]], [0, 0, 0, 0]);
    }
    // The noise differs between seeds.
    assert!(readings.iter().any(|r| r[2] != readings[0][2]));
}

#[test]
fn the_robot_pushes_cylinders() {
    let mut scenario = plain();
    scenario.cylinders.push(Cylinder {
        x: 0.5,
        y: 0.5,
        radius: 0.0125,
    });
    let mut world = World::with_start_pose(&scenario, Pose::new(0.3, 0.5, 0.0), 1);
    let mut saw_it = false;
    for _ in 0..300 {
        world.step(FORWARD, IDLE);
        saw_it |= world.ir_readings()[2] > 500;
    }
    assert!(saw_it, "the front sensors see the cylinder");
    let cylinder = world.cylinders()[0];
    assert!(
        cylinder.position[0] > 0.55,
        "pushed to {:?}",
        cylinder.position
    );
    assert!(cylinder.position[0] > world.pose().x + ROBOT_RADIUS);
}

#[test]
fn closing_the_gripper_on_a_cylinder_holds_it_and_opening_releases_it_in_front() {
    let mut scenario = plain();
    scenario.cylinders.push(Cylinder {
        x: 0.5 + GRIPPER_REACH,
        y: 0.5,
        radius: 0.0125,
    });
    let mut world = World::with_start_pose(&scenario, Pose::new(0.5, 0.5, 0.0), 1);
    let down_open = GripperCommand {
        arm: ArmPosition::Down,
        fingers: FingerPosition::Open,
    };
    let mut events = Vec::new();
    // Lower the arm (1 s), then close (0.5 s), then raise, drive, then open.
    for _ in 0..160 {
        events.push(world.step(MotorCommand::STOP, down_open));
    }
    assert!(world.gripper().arm_down() && world.gripper().object_present);
    assert!(events.iter().all(|e| e.picked_up.is_none()));
    let down_closed = GripperCommand {
        arm: ArmPosition::Down,
        fingers: FingerPosition::Closed,
    };
    let picked: Vec<usize> = (0..100)
        .filter_map(|_| world.step(MotorCommand::STOP, down_closed).picked_up)
        .collect();
    assert_eq!(picked, vec![0]);
    assert_eq!(world.gripper().held, Some(0));
    let up_closed = GripperCommand {
        arm: ArmPosition::Up,
        fingers: FingerPosition::Closed,
    };
    for _ in 0..300 {
        let step = world.step(FORWARD, up_closed);
        assert!(step.released.is_none());
    }
    let gripper = world.gripper();
    assert!(gripper.object_present && gripper.held == Some(0) && gripper.arm == 0.0);
    let cylinder = world.cylinders()[0];
    assert!(cylinder.held);
    let point = world.gripper_point();
    assert!(
        (cylinder.position[0] - point[0]).abs() < 1e-5,
        "carried at the gripper point"
    );
    assert!(
        world.pose().x > 0.75,
        "the held cylinder does not block the robot"
    );
    let up_open = GripperCommand {
        arm: ArmPosition::Up,
        fingers: FingerPosition::Open,
    };
    let released: Vec<(usize, [f64; 2])> = (0..100)
        .filter_map(|_| world.step(MotorCommand::STOP, up_open).released)
        .collect();
    assert_eq!(released.len(), 1);
    let (index, at) = released[0];
    assert_eq!(index, 0);
    assert!(
        (at[0] - (world.pose().x + GRIPPER_REACH)).abs() < 0.002,
        "{at:?}"
    );
    assert!(!world.cylinders()[0].held && world.gripper().held.is_none());
    assert!(!world.gripper().object_present, "arm up and nothing held");
}

#[test]
fn closing_the_fingers_with_nothing_in_reach_holds_nothing() {
    let mut world = World::with_start_pose(&Scenario::foraging(), Pose::new(0.2, 0.2, 0.0), 1);
    let grab = GripperCommand {
        arm: ArmPosition::Down,
        fingers: FingerPosition::Closed,
    };
    for _ in 0..300 {
        assert_eq!(world.step(MotorCommand::STOP, grab).picked_up, None);
    }
    assert_eq!(world.gripper().held, None);
    assert!(!world.gripper().object_present);
}

#[test]
fn releasing_against_a_wall_puts_the_cylinder_down_off_the_wall() {
    let mut scenario = plain();
    scenario.cylinders.push(Cylinder {
        x: 0.5 + GRIPPER_REACH,
        y: 0.5,
        radius: 0.0125,
    });
    let mut world = World::with_start_pose(&scenario, Pose::new(0.5, 0.5, 0.0), 1);
    let lower = GripperCommand {
        arm: ArmPosition::Down,
        fingers: FingerPosition::Open,
    };
    let grab = GripperCommand {
        arm: ArmPosition::Down,
        fingers: FingerPosition::Closed,
    };
    for _ in 0..160 {
        world.step(MotorCommand::STOP, lower);
    }
    for _ in 0..100 {
        world.step(MotorCommand::STOP, grab);
    }
    assert_eq!(world.gripper().held, Some(0));
    // Drive into the right wall, then open.
    for _ in 0..800 {
        world.step(FORWARD, grab);
    }
    let open = GripperCommand {
        arm: ArmPosition::Down,
        fingers: FingerPosition::Open,
    };
    let mut release = None;
    for _ in 0..100 {
        release = release.or(world.step(MotorCommand::STOP, open).released);
    }
    let (_, at) = release.expect("released");
    assert!(at[0] <= 1.0 - 0.0125, "{at:?}");
    for _ in 0..100 {
        world.step(MotorCommand::STOP, open);
    }
    let cylinder = world.cylinders()[0];
    assert!(cylinder.position[0] <= 1.0 - 0.0125 + 0.001, "{cylinder:?}");
    assert!(!world.diverged());
}

#[test]
fn a_cylinder_pushed_into_a_wall_stops_the_robot_without_overlaps() {
    let mut scenario = plain();
    scenario.cylinders.push(Cylinder {
        x: 0.9,
        y: 0.5,
        radius: 0.0125,
    });
    let mut world = World::with_start_pose(&scenario, Pose::new(0.8, 0.5, 0.0), 1);
    let mut worst: f64 = 0.0;
    for _ in 0..900 {
        world.step(FORWARD, IDLE);
        let pose = world.pose();
        let cylinder = world.cylinders()[0];
        let gap = (cylinder.position[0] - pose.x).hypot(cylinder.position[1] - pose.y)
            - ROBOT_RADIUS
            - cylinder.radius;
        worst = worst.min(gap);
        assert!(
            cylinder.position[0] + cylinder.radius < 1.002,
            "{cylinder:?}"
        );
    }
    println!("worst robot-cylinder overlap {:.2} mm", -worst * 1e3);
    assert!(worst > -0.001, "robot and cylinder overlap by {worst}");
    assert!(world.in_collision());
    assert!(
        world.pose().x < 1.0 - 0.025 - ROBOT_RADIUS + 0.002,
        "{:?}",
        world.pose()
    );
}

#[test]
fn worlds_and_reports_can_move_between_threads() {
    fn assert_send<T: Send>() {}
    assert_send::<World>();
    assert_send::<sim::TrialReport>();
    let handle = std::thread::spawn(|| {
        let mut world = World::new(&Scenario::foraging(), 9);
        world.step(FORWARD, IDLE);
        world
    });
    let world = handle.join().unwrap();
    assert_eq!(world.steps(), 1);
}
