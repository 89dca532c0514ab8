//! Trials run side by side in a [`sim::WorldBatch`] against the same trials run alone with full
//! stepping: over 1000 random trials (random genomes with small and large weights, the
//! hand-designed avoider and wall follower, both arenas, random seeds) in batches of 1 to 16,
//! every report is the lone trial's, bit for bit: fitness, wall time, collisions, final pose.

use crate::common;

use brain::mlp::Mlp;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::{
    Scenario, Stepping, TrialBehaviour, TrialError, TrialOptions, WorldBatch, run_trial,
    run_trials_batched,
};

const TRIALS: usize = 1000;

/// The report's numbers as bits, so NaN-free equality is bit equality.
fn bits(report: &sim::TrialReport) -> Vec<u64> {
    let pose = |pose: sim::Pose| [pose.x.to_bits(), pose.y.to_bits(), pose.heading.to_bits()];
    let mut bits = vec![
        report.fitness.to_bits(),
        report.wall_seek_fitness.to_bits(),
        report.wall_time_fraction.to_bits(),
        u64::from(report.steps),
        u64::from(report.collisions),
        u64::from(report.collision_steps),
    ];
    bits.extend(pose(report.start_pose));
    bits.extend(pose(report.final_pose));
    bits
}

#[test]
fn batched_trials_are_the_lone_trials_bit_for_bit_over_1000_random_trials() {
    let mut rng = ChaCha8Rng::seed_from_u64(1818);
    let options = TrialOptions::default();
    assert_eq!(options.stepping, Stepping::Full);
    let mut done = 0;
    let mut batch_index = 0;
    let mut contact_steps = 0u64;
    while done < TRIALS {
        // Batches of 1..=16, the arenas in turn, so each size and controller kind meets each.
        let size = (1 + batch_index * 7 % 16).min(TRIALS - done);
        let behaviour = if batch_index % 2 == 0 {
            TrialBehaviour::WallSeek
        } else {
            TrialBehaviour::CornerSeek
        };
        let controllers: Vec<Mlp> = (0..size)
            .map(|k| common::random_trial_controller(done + k, &mut rng))
            .collect();
        let seeds: Vec<u64> = (0..size).map(|_| rng.random()).collect();
        let trials: Vec<(&Mlp, u64)> = controllers.iter().zip(seeds.iter().copied()).collect();
        let batched = run_trials_batched(behaviour, &trials, &options).expect("a batch");
        assert_eq!(batched.len(), size);
        for (k, report) in batched.iter().enumerate() {
            let alone = run_trial(behaviour, &controllers[k], seeds[k], &options).expect("a trial");
            assert_eq!(
                bits(report),
                bits(&alone),
                "trial {} (batch {batch_index} of {size}, {behaviour:?}, seed {})",
                done + k,
                seeds[k]
            );
            assert_eq!(report.termination, alone.termination);
            contact_steps += u64::from(alone.collision_steps);
        }
        done += size;
        batch_index += 1;
    }
    // The trials meet walls: the equality covers contacts, not only free motion.
    assert!(contact_steps > 100_000, "{contact_steps} steps in contact");
}

#[test]
fn a_traced_batch_trial_has_the_lone_trials_trace() {
    let options = TrialOptions {
        record_trace: true,
        control_steps: 600,
        ..TrialOptions::default()
    };
    let follower = common::wall_follower();
    let avoider = common::avoider();
    let trials = [(&follower, 5), (&avoider, 6), (&follower, 7)];
    let batched =
        run_trials_batched(TrialBehaviour::CornerSeek, &trials, &options).expect("a batch");
    for (report, (controller, seed)) in batched.iter().zip(trials) {
        let alone =
            run_trial(TrialBehaviour::CornerSeek, controller, seed, &options).expect("a trial");
        assert_eq!(report.trace, alone.trace);
        assert_eq!(report.trace.as_ref().map(Vec::len), Some(600));
    }
}

#[test]
fn a_batch_refuses_cylinders_fast_stepping_overlong_trials_and_too_many_robots() {
    let follower = common::wall_follower();
    let trials = [(&follower, 1), (&follower, 2)];
    let with_cylinders = TrialOptions {
        scenario: Some(Scenario::foraging()),
        ..TrialOptions::default()
    };
    let error = run_trials_batched(TrialBehaviour::CornerSeek, &trials, &with_cylinders)
        .expect_err("a batch has no cylinders");
    assert!(error.to_string().contains("4 cylinders"), "{error}");
    let fast = TrialOptions {
        stepping: Stepping::Fast,
        ..TrialOptions::default()
    };
    assert_eq!(
        run_trials_batched(TrialBehaviour::WallSeek, &trials, &fast),
        Err(TrialError::BatchStepping(Stepping::Fast))
    );
    let overlong = TrialOptions {
        control_steps: sim::trial::MAX_CONTROL_STEPS + 1,
        ..TrialOptions::default()
    };
    assert!(matches!(
        run_trials_batched(TrialBehaviour::WallSeek, &trials, &overlong),
        Err(TrialError::TooManySteps(_))
    ));
    assert_eq!(
        run_trials_batched(TrialBehaviour::WallSeek, &[], &TrialOptions::default()),
        Ok(Vec::new())
    );
    let seeds: Vec<u64> = (0..=WorldBatch::MAX_ROBOTS as u64).collect();
    let error = WorldBatch::try_new(&Scenario::corner_seek(), &seeds)
        .err()
        .expect("one collision group per robot");
    assert!(error.to_string().contains("at most 32 robots"), "{error}");
    // More trials than one batch holds are run in several, each the lone trial's.
    let options = TrialOptions {
        control_steps: 60,
        ..TrialOptions::default()
    };
    let many: Vec<(&Mlp, u64)> = seeds.iter().map(|&seed| (&follower, seed)).collect();
    let reports = run_trials_batched(TrialBehaviour::CornerSeek, &many, &options).expect("runs");
    assert_eq!(reports.len(), many.len());
    let last = run_trial(TrialBehaviour::CornerSeek, &follower, 32, &options).expect("runs");
    assert_eq!(reports[32], last);
}
