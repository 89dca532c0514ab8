//! Trials end to end: tgh ("close to a wall"), collision counting and the trace.

use brain::mlp::{Mlp, WEIGHT_COUNT};
use sim::robot::ROBOT_RADIUS;
use sim::trial::run_trial_in;
use sim::{Pose, Scenario, Termination, TrialBehaviour, TrialOptions, World};

/// Both wheels at ≈ +19.7 units whatever the sensors say: only the bias-like hidden units
/// (no input weights, constant 0.5) feed the outputs.
fn straight_ahead() -> Mlp {
    let mut w = [0.0; WEIGHT_COUNT];
    for h in 0..5 {
        w[30 + h] = 2.0;
        w[35 + h] = 2.0;
    }
    Mlp::from_weights(&w).unwrap()
}

fn steps(control_steps: u32) -> TrialOptions {
    TrialOptions {
        control_steps,
        record_trace: true,
        ..TrialOptions::default()
    }
}

#[test]
fn driving_along_a_wall_is_close_all_the_time_and_the_open_floor_never() {
    let scenario = Scenario::corner_seek();
    // 10 mm from the bottom wall, heading along it: sensor 5 looks at the wall from 13.5 mm.
    let along = World::with_start_pose(&scenario, Pose::new(0.1, ROBOT_RADIUS + 0.01, 0.0), 3);
    let report = run_trial_in(
        TrialBehaviour::CornerSeek,
        &straight_ahead(),
        along,
        &steps(600),
    );
    assert_eq!(report.termination, Termination::Completed);
    assert_eq!(report.wall_time_fraction, 1.0);
    assert_eq!(report.collisions, 0);
    // Straight at full speed, but the wall is seen: f1 per step is about 1 − 747/1023.
    let per_step = report.wall_seek_fitness / 600.0;
    assert!(per_step > 0.2 && per_step < 0.35, "{per_step}");
    assert_eq!(report.fitness, report.wall_seek_fitness);

    let middle = World::with_start_pose(&scenario, Pose::new(0.3, 0.5, 0.0), 3);
    let report = run_trial_in(
        TrialBehaviour::CornerSeek,
        &straight_ahead(),
        middle,
        &steps(300),
    );
    assert_eq!(report.wall_time_fraction, 0.0);
    assert_eq!(report.fitness, 0.0);
    assert!(
        report.wall_seek_fitness > 290.0,
        "open floor, full speed ahead"
    );
}

#[test]
fn running_into_a_wall_is_one_collision_lasting_many_steps() {
    let scenario = Scenario::corner_seek();
    let world = World::with_start_pose(&scenario, Pose::new(0.8, 0.5, 0.0), 3);
    let report = run_trial_in(
        TrialBehaviour::WallSeek,
        &straight_ahead(),
        world,
        &steps(600),
    );
    assert_eq!(report.collisions, 1);
    // 0.17 m to go at 0.158 m/s: contact after about 160 steps, then pressed there.
    assert!(report.collision_steps > 400, "{}", report.collision_steps);
    let trace = report.trace.unwrap();
    assert_eq!(trace.len(), 600);
    assert!(!trace[0].in_collision && trace[599].in_collision);
    assert!(trace.windows(2).all(|w| w[1].time > w[0].time));
    // Pressed against the wall, the front readings take all fitness away.
    let last = trace[599];
    assert!(last.ir[2] > 900 && last.ir[3] > 900, "{:?}", last.ir);
    assert!((report.final_pose.x - (1.0 - ROBOT_RADIUS)).abs() < 0.002);
}
