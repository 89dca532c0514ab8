//! Determinism: the same genome, seed and build give bit-identical results; golden values pin
//! the fitness of fixed genomes so any change to the physics, sensors or fitness shows up here.
//!
//! If a deliberate model change moves these values, re-pin them and say why in the commit.

use crate::common;

use brain::body::{GripperCommand, MotorCommand};
use common::{arbitrary, avoider, wall_follower};
use sim::{Scenario, Stepping, TrialBehaviour, TrialOptions, World, run_trial};

fn traced() -> TrialOptions {
    TrialOptions {
        record_trace: true,
        ..TrialOptions::default()
    }
}

#[test]
fn the_same_seed_gives_identical_traces_and_fitness() {
    for behaviour in [TrialBehaviour::WallSeek, TrialBehaviour::CornerSeek] {
        let a = run_trial(behaviour, &avoider(), 11, &traced()).unwrap();
        let b = run_trial(behaviour, &avoider(), 11, &traced()).unwrap();
        assert_eq!(a.fitness.to_bits(), b.fitness.to_bits());
        assert_eq!(a, b);
        assert_eq!(a.trace.as_ref().map(Vec::len), Some(3000));
    }
}

#[test]
fn different_seeds_give_different_start_poses_and_noise() {
    let poses: Vec<_> = (0..10)
        .map(|seed| World::new(&Scenario::wall_seek(), seed).pose())
        .collect();
    for (i, a) in poses.iter().enumerate() {
        for b in &poses[i + 1..] {
            assert_ne!(a, b);
        }
    }
    // Same start pose, different seeds: the sensor noise differs.
    let mut scenario = Scenario::corner_seek();
    scenario.start = sim::StartRegion::Poses(vec![sim::Pose::new(0.5, 0.5, 0.0)]);
    let readings = |seed| {
        let mut world = World::new(&scenario, seed);
        let mut seen = Vec::new();
        for _ in 0..400 {
            world.step(
                MotorCommand {
                    left: 20.0,
                    right: 20.0,
                },
                GripperCommand::default(),
            );
            seen.push(world.ir_readings());
        }
        seen
    };
    assert_eq!(readings(1), readings(1));
    assert_ne!(readings(1), readings(2));
}

fn golden_lines(stepping: Stepping) -> String {
    let options = TrialOptions {
        stepping,
        ..TrialOptions::default()
    };
    let mut lines = Vec::new();
    for (name, mlp) in [
        ("avoider", avoider()),
        ("follower", wall_follower()),
        ("arbitrary", arbitrary()),
    ] {
        for behaviour in [TrialBehaviour::WallSeek, TrialBehaviour::CornerSeek] {
            for seed in [1u64, 42] {
                let report = run_trial(behaviour, &mlp, seed, &options).unwrap();
                lines.push(format!("{name} {behaviour:?} {seed} {:?}", report.fitness));
            }
        }
    }
    let text = lines.join("\n");
    println!("{stepping:?}:\n{text}");
    text
}

#[test]
fn golden_fitness_values() {
    assert_eq!(golden_lines(Stepping::Fast), GOLDEN.trim());
}

#[test]
fn golden_fitness_values_with_full_stepping() {
    assert_eq!(golden_lines(Stepping::Full), GOLDEN_FULL_STEPPING.trim());
}

/// The fitness trials as they run (fast stepping).
const GOLDEN: &str = "
avoider WallSeek 1 2183.6455552752295
avoider WallSeek 42 2212.37503054915
avoider CornerSeek 1 134.11934179875894
avoider CornerSeek 42 133.92153381794455
follower WallSeek 1 776.2876826569492
follower WallSeek 42 1959.2672393621008
follower CornerSeek 1 231.93927165266052
follower CornerSeek 42 277.96023710294116
arbitrary WallSeek 1 829.2130038557551
arbitrary WallSeek 42 97.07172690190298
arbitrary CornerSeek 1 0.0
arbitrary CornerSeek 42 0.0
";

/// With rapier's pipeline stepped every control step. The two differ only for the arbitrary
/// genome's wall-seek trials (see `tests/fast_stepping.rs`).
const GOLDEN_FULL_STEPPING: &str = "
avoider WallSeek 1 2183.6455552752295
avoider WallSeek 42 2212.37503054915
avoider CornerSeek 1 134.11934179875894
avoider CornerSeek 42 133.92153381794455
follower WallSeek 1 776.2876826569492
follower WallSeek 42 1959.2672393621008
follower CornerSeek 1 231.93927165266052
follower CornerSeek 42 277.96023710294116
arbitrary WallSeek 1 829.2691864272623
arbitrary WallSeek 42 97.07334205056824
arbitrary CornerSeek 1 0.0
arbitrary CornerSeek 42 0.0
";
