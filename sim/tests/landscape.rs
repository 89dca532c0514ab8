//! Fitness-landscape sanity: hand-designed controllers score where they should against random
//! genomes (issue 2, point 7). The controllers are in `common`.

use crate::common;

use brain::mlp::{Mlp, WEIGHT_COUNT};
use common::{avoider, wall_follower};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::{TrialBehaviour, TrialOptions, run_trial};

fn mean_fitness(behaviour: TrialBehaviour, mlp: &Mlp, seeds: std::ops::Range<u64>) -> f64 {
    let options = TrialOptions::default();
    let n = seeds.end - seeds.start;
    seeds
        .map(|seed| run_trial(behaviour, mlp, seed, &options).unwrap().fitness)
        .sum::<f64>()
        / n as f64
}

#[test]
fn an_obstacle_avoider_beats_the_median_random_genome_on_wall_seek_by_far() {
    let mut rng = ChaCha8Rng::seed_from_u64(2007);
    let options = TrialOptions::default();
    let mut random: Vec<f64> = (0..100u64)
        .map(|k| {
            let weights: Vec<f64> = (0..WEIGHT_COUNT)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let mlp = Mlp::from_weights(&weights).unwrap();
            run_trial(TrialBehaviour::WallSeek, &mlp, 1000 + k, &options)
                .unwrap()
                .fitness
        })
        .collect();
    random.sort_by(f64::total_cmp);
    let median = (random[49] + random[50]) / 2.0;
    let avoider = mean_fitness(TrialBehaviour::WallSeek, &avoider(), 0..5);
    println!(
        "wall-seek: avoider {avoider:.1}, median of 100 random genomes {median:.1}, best random \
         {:.1} (max possible 3000)",
        random[99]
    );
    assert!(
        avoider >= 3.0 * median,
        "avoider {avoider} vs median {median}"
    );
    assert!(
        avoider > random[99],
        "the avoider beats every random genome"
    );
}

#[test]
fn a_wall_follower_beats_a_wall_avoider_on_corner_seek() {
    let follower = run_trial(
        TrialBehaviour::CornerSeek,
        &wall_follower(),
        0,
        &TrialOptions::default(),
    )
    .unwrap();
    let follower_fitness = mean_fitness(TrialBehaviour::CornerSeek, &wall_follower(), 0..5);
    let avoider_fitness = mean_fitness(TrialBehaviour::CornerSeek, &avoider(), 0..5);
    println!(
        "corner-seek: wall follower {follower_fitness:.1} (seed 0: tgh {:.3}, f1 {:.1}), \
         avoider {avoider_fitness:.1}",
        follower.wall_time_fraction, follower.wall_seek_fitness
    );
    assert!(
        follower_fitness >= 1.5 * avoider_fitness,
        "follower {follower_fitness} vs avoider {avoider_fitness}"
    );
    // tgh counts the steps with a wall beside the robot (a 90° side sensor) and none ahead: over
    // five trials the follower keeps a wall there for longer than the avoider, which turns away
    // from every wall it meets.
    let mean_tgh = |mlp: &Mlp| {
        (0..5u64)
            .map(|seed| {
                run_trial(
                    TrialBehaviour::CornerSeek,
                    mlp,
                    seed,
                    &TrialOptions::default(),
                )
                .unwrap()
                .wall_time_fraction
            })
            .sum::<f64>()
            / 5.0
    };
    let (follower_tgh, avoider_tgh) = (mean_tgh(&wall_follower()), mean_tgh(&avoider()));
    assert!(
        follower_tgh > 1.2 * avoider_tgh,
        "follower tgh {follower_tgh} vs avoider {avoider_tgh}"
    );
}
