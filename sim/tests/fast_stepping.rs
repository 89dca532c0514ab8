//! Fast stepping (rapier's pipeline skipped while nothing can touch the robot) against full
//! stepping (the pipeline every control step), over 1000 random trials: random genomes with
//! small and large weights, and the hand-designed avoider and wall follower, in both arenas, on
//! random seeds.
//!
//! The tolerance: every trial ends the same way from the same start; every fitness agrees within
//! 2 % of the full stepping's (within 2.0 when that is below 100); the mean of those relative
//! differences is below 0.05 %; and at least 90 % of the trials are bit-identical. Measured:
//! 948 of 1000 bit-identical, mean relative difference 0.0024 %, the worst 1.29 % (3.0 of a
//! wall-seek fitness of 233.6, a random genome whose many wall contacts let a last-bit
//! difference grow), the next 0.53 %.

use crate::common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::{Stepping, TrialBehaviour, TrialOptions, run_trial};

const TRIALS: usize = 1000;
/// Relative tolerance on a trial's fitness (of at least 100).
const FITNESS_TOLERANCE: f64 = 0.02;
/// Tolerance on the mean relative difference.
const MEAN_TOLERANCE: f64 = 0.0005;
/// Bit-identical trials required.
const MIN_IDENTICAL_SHARE: f64 = 0.9;

#[test]
fn fast_stepping_agrees_with_full_stepping_over_1000_random_trials() {
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let mut identical = 0;
    let mut worst = (0.0f64, 0.0f64);
    let mut mean_difference = 0.0;
    let mut engine_share = 0.0;
    for index in 0..TRIALS {
        // Trials 4k..4k+3 in wall-seek, 4k+4..4k+7 in corner-seek, so each controller kind
        // meets both arenas.
        let behaviour = if index / 4 % 2 == 0 {
            TrialBehaviour::WallSeek
        } else {
            TrialBehaviour::CornerSeek
        };
        let controller = common::random_trial_controller(index, &mut rng);
        let seed = rng.random::<u64>();
        let run = |stepping| {
            let options = TrialOptions {
                stepping,
                ..TrialOptions::default()
            };
            run_trial(behaviour, &controller, seed, &options).expect("a built-in arena")
        };
        let mut fast = run(Stepping::Fast);
        let full = run(Stepping::Full);
        assert_eq!(
            full.engine_steps, full.steps,
            "full stepping steps the engine"
        );
        assert!(fast.engine_steps <= fast.steps);
        engine_share += f64::from(fast.engine_steps) / f64::from(fast.steps) / TRIALS as f64;
        assert_eq!(fast.termination, full.termination, "trial {index}");
        assert_eq!(fast.start_pose, full.start_pose, "trial {index}");
        let difference = (fast.fitness - full.fitness).abs();
        let allowed = FITNESS_TOLERANCE * full.fitness.abs().max(100.0);
        assert!(
            difference <= allowed,
            "trial {index} ({behaviour:?}, seed {seed}): fast {} full {}",
            fast.fitness,
            full.fitness
        );
        let relative = difference / full.fitness.abs().max(100.0);
        mean_difference += relative / TRIALS as f64;
        if relative > worst.0 {
            worst = (relative, difference);
        }
        fast.engine_steps = full.engine_steps;
        if fast == full {
            identical += 1;
        }
    }
    println!(
        "{identical} of {TRIALS} bit-identical; mean relative difference {:.4} %, worst {:.3} % \
         ({:.3}); the fast stepping stepped the engine in {:.1} % of the steps",
        mean_difference * 100.0,
        worst.0 * 100.0,
        worst.1,
        engine_share * 100.0
    );
    assert!(mean_difference <= MEAN_TOLERANCE, "{mean_difference}");
    assert!(
        identical as f64 >= MIN_IDENTICAL_SHARE * TRIALS as f64,
        "{identical} of {TRIALS} bit-identical"
    );
}

#[test]
fn fast_stepping_skips_the_engine_in_open_floor_and_moves_the_robot_exactly() {
    // A robot driving an arc in the middle of the corner-seek arena, far from every wall.
    let mut scenario = sim::Scenario::corner_seek();
    scenario.start = sim::StartRegion::Poses(vec![sim::Pose::new(0.5, 0.5, 0.3)]);
    let mut fast = sim::World::new(&scenario, 5);
    let mut full = sim::World::new(&scenario, 5);
    fast.set_stepping(Stepping::Fast);
    full.set_stepping(Stepping::Full);
    let motors = brain::body::MotorCommand {
        left: 12.0,
        right: 17.0,
    };
    for _ in 0..300 {
        fast.step(motors, brain::body::GripperCommand::default());
        full.step(motors, brain::body::GripperCommand::default());
        assert_eq!(fast.pose(), full.pose());
    }
    assert_eq!(fast.engine_steps(), 0);
    assert_eq!(full.engine_steps(), 300);
    assert!((fast.pose().x - 0.5).abs() + (fast.pose().y - 0.5).abs() > 0.05);
}
