//! Robustness: random controllers never drive the robot or a cylinder through a wall, the
//! physics never diverges in the built-in arenas, and bad input gives a typed error or a
//! diverged report — never a panic.

use crate::common;

use brain::body::{GripperCommand, binary_inputs};
use brain::mlp::{Mlp, WEIGHT_COUNT};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::robot::ROBOT_RADIUS;
use sim::trial::{MAX_CONTROL_STEPS, run_trial_in};
use sim::{
    Pose, Scenario, ScenarioError, Termination, TrialBehaviour, TrialError, TrialOptions, World,
    run_trial,
};

fn random_genomes(count: usize, seed: u64) -> Vec<Mlp> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            // Wide weights: saturated, fast, erratic drivers.
            let weights: Vec<f64> = (0..WEIGHT_COUNT)
                .map(|_| rng.random_range(-8.0..8.0))
                .collect();
            Mlp::from_weights(&weights).unwrap()
        })
        .collect()
}

#[test]
fn random_drivers_never_pass_through_walls_or_push_cylinders_out() {
    let mut deepest: f64 = 0.0;
    let mut collisions = 0;
    for scenario in [Scenario::wall_seek(), Scenario::foraging()] {
        for (k, mlp) in random_genomes(12, 5).iter().enumerate() {
            let mut world = World::new(&scenario, k as u64);
            for _ in 0..3000 {
                let motors = mlp.motor_command(&binary_inputs(&world.ir_readings()));
                collisions += usize::from(world.step(motors, GripperCommand::default()).collided);
                let pose = world.pose();
                let gap = scenario.wall_distance([pose.x, pose.y]) - ROBOT_RADIUS;
                deepest = deepest.min(gap);
                assert!(gap > -0.002, "robot {pose:?} is {gap} m into a wall");
            }
            assert!(!world.diverged());
            for cylinder in world.cylinders() {
                let gap = scenario.wall_distance(cylinder.position) - cylinder.radius;
                assert!(gap > -0.002, "cylinder {cylinder:?} is {gap} m into a wall");
            }
        }
    }
    println!(
        "deepest wall penetration {:.2} mm, {collisions} steps in contact",
        -deepest * 1e3
    );
    assert!(collisions > 0, "random drivers do hit walls");
}

#[test]
fn a_robot_outside_the_arena_ends_the_trial_as_diverged() {
    let world = World::with_start_pose(&Scenario::corner_seek(), Pose::new(5.0, 5.0, 0.0), 1);
    assert!(world.diverged());
    let report = run_trial_in(
        TrialBehaviour::CornerSeek,
        &common::avoider(),
        world,
        &TrialOptions::default(),
    );
    assert_eq!(report.termination, Termination::Diverged { step: 0 });
    assert_eq!(report.steps, 1);
    assert!(report.fitness.is_finite());
}

#[test]
fn bad_trial_input_is_a_typed_error() {
    let mut options = TrialOptions {
        control_steps: MAX_CONTROL_STEPS + 1,
        ..TrialOptions::default()
    };
    let mlp = common::avoider();
    assert_eq!(
        run_trial(TrialBehaviour::WallSeek, &mlp, 0, &options),
        Err(TrialError::TooManySteps(MAX_CONTROL_STEPS + 1))
    );
    let mut broken = Scenario::corner_seek();
    broken.height = -1.0;
    options.control_steps = 10;
    options.scenario = Some(broken);
    assert!(matches!(
        run_trial(TrialBehaviour::WallSeek, &mlp, 0, &options),
        Err(TrialError::Scenario(ScenarioError::Invalid(_)))
    ));
    assert!(
        World::try_with_start_pose(&Scenario::corner_seek(), Pose::new(f64::NAN, 0.5, 0.0), 0)
            .is_err()
    );
}

#[test]
fn a_zero_step_trial_scores_zero() {
    let options = TrialOptions {
        control_steps: 0,
        ..TrialOptions::default()
    };
    let report = run_trial(TrialBehaviour::CornerSeek, &common::avoider(), 3, &options).unwrap();
    assert_eq!(
        (report.fitness, report.steps, report.wall_time_fraction),
        (0.0, 0, 0.0)
    );
    assert_eq!(report.termination, Termination::Completed);
}
