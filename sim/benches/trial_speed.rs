//! Speed of a 20-second fitness trial against a bare rapier2d loop with the same bodies and rays
//! (issue 2, point 9). Run with `cargo bench -p sim`; prints milliseconds per trial and the ratio.
//! A benchmark, not a test: it asserts nothing.

use std::time::Instant;

use brain::mlp::{Mlp, WEIGHT_COUNT};
use sim::{Scenario, TrialBehaviour, TrialOptions, bench::bare_rapier_loop, run_trial};

/// The obstacle avoider of the landscape tests (see `tests/common`).
fn avoider() -> Mlp {
    let mut w = [0.0; WEIGHT_COUNT];
    w[..4].fill(10.0);
    w[10..12].fill(10.0);
    w[31] = -20.0;
    w[32..35].fill(10.0);
    w[35] = -20.0;
    w[37..40].fill(10.0);
    Mlp::from_weights(&w).expect("40 finite weights")
}

fn main() {
    let trials: u64 = std::env::var("SIM_BENCH_TRIALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    let mlp = avoider();
    let options = TrialOptions::default();
    let mut per_trial = Vec::new();
    for behaviour in [TrialBehaviour::WallSeek, TrialBehaviour::CornerSeek] {
        let start = Instant::now();
        let mut total = 0.0;
        for seed in 0..trials {
            total += run_trial(behaviour, &mlp, seed, &options)
                .expect("built-in arena")
                .fitness;
        }
        let ms = start.elapsed().as_secs_f64() * 1000.0 / trials as f64;
        println!(
            "{behaviour:?}: {ms:.3} ms per 3000-step trial (mean fitness {:.1})",
            total / trials as f64
        );
        per_trial.push(ms);
    }
    let scenario = Scenario::wall_seek();
    let start = Instant::now();
    let mut checksum = 0.0;
    for seed in 0..trials {
        checksum += bare_rapier_loop(&scenario, 3000, seed);
    }
    let bare = start.elapsed().as_secs_f64() * 1000.0 / trials as f64;
    println!("bare rapier2d loop: {bare:.3} ms per 3000 steps (checksum {checksum:.1})");
    println!(
        "ratio wall-seek trial / bare loop: {:.2}",
        per_trial[0] / bare
    );
}
