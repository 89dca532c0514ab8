//! Foraging with fast stepping (rapier's pipeline skipped while nothing can touch the robot and
//! every free cylinder is asleep) against full stepping (the pipeline every control step), with
//! the reference controller on 12 seeds of 120 s.
//!
//! The tolerance: every run ends the same way, deposits at most one cylinder more or fewer, and
//! the mean foraging fitness over the seeds agrees within 5 %. Measured: seeds 0 and 1 are
//! bit-identical for their first 20 s and differ by 40 s, after the robot's first contacts with
//! cylinders; over 120 s the deposits agree on 11 of the 12 seeds (4 against 3 on the other) and
//! the mean fitness differs by 2.4 %.

use forage::{ForagingConfig, foraging_fitness, run_foraging};
use sim::Stepping;

const SEEDS: u64 = 12;
const MEAN_FITNESS_TOLERANCE: f64 = 0.05;

#[test]
fn fast_stepping_forages_like_full_stepping() {
    let reference = ForagingConfig::reference();
    let run = |seed, duration_seconds, stepping| {
        let mut config = reference.clone();
        config.seed = seed;
        config.duration_seconds = duration_seconds;
        config.stepping = stepping;
        run_foraging(&config)
    };
    // Measured: the first 20 s of seed 0 are bit-identical.
    assert_eq!(run(0, 20.0, Stepping::Fast), run(0, 20.0, Stepping::Full));
    let mut fitness = [0.0; 2];
    for seed in 0..SEEDS {
        let fast = run(seed, 120.0, Stepping::Fast);
        let full = run(seed, 120.0, Stepping::Full);
        println!(
            "seed {seed}: deposited fast {} full {}, fitness fast {:.4} full {:.4}",
            fast.cylinders_deposited,
            full.cylinders_deposited,
            foraging_fitness(&fast),
            foraging_fitness(&full),
        );
        assert_eq!(fast.termination, full.termination, "seed {seed}");
        assert!(
            fast.cylinders_deposited.abs_diff(full.cylinders_deposited) <= 1,
            "seed {seed}: {} against {}",
            fast.cylinders_deposited,
            full.cylinders_deposited
        );
        fitness[0] += foraging_fitness(&fast) / SEEDS as f64;
        fitness[1] += foraging_fitness(&full) / SEEDS as f64;
    }
    println!("mean fitness fast {:.4} full {:.4}", fitness[0], fitness[1]);
    assert!(
        (fitness[0] - fitness[1]).abs() <= MEAN_FITNESS_TOLERANCE * fitness[1].abs(),
        "{fitness:?}"
    );
}
