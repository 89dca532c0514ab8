//! Hand-designed controllers shared by the integration tests. The weights follow `brain::mlp`'s
//! index order: `w[h * 6 + i]` for input i → hidden h, `w[30 + o * 5 + h]` for hidden h →
//! output o (0 = left, 1 = right).
//!
//! With no biases, a hidden unit with no active input sits at 0.5; hidden units 2–4 get no input
//! weights at all and serve as constant "bias" units of 0.5.

#![allow(dead_code)]

use brain::mlp::{Mlp, WEIGHT_COUNT};

fn input(w: &mut [f64], hidden: usize, input: usize, value: f64) {
    w[hidden * 6 + input] = value;
}

fn output(w: &mut [f64], out: usize, hidden: usize, value: f64) {
    w[30 + out * 5 + hidden] = value;
}

/// Obstacle avoider: hidden 0 fires for sensors 0–3 (left and front), hidden 1 for 4–5 (right).
/// Nothing seen: both wheels at logit +5 (≈ 19.7 units forward). Left or front: the right wheel
/// reverses (turn right, away). Right: the left wheel reverses (turn left).
pub fn avoider() -> Mlp {
    let mut w = [0.0; WEIGHT_COUNT];
    for i in 0..4 {
        input(&mut w, 0, i, 10.0);
    }
    for i in 4..6 {
        input(&mut w, 1, i, 10.0);
    }
    for h in 2..5 {
        output(&mut w, 0, h, 10.0);
        output(&mut w, 1, h, 10.0);
    }
    output(&mut w, 0, 1, -20.0);
    output(&mut w, 1, 0, -20.0);
    Mlp::from_weights(&w).unwrap()
}

/// Right-hand wall follower: hidden 0 fires for the front sensors 2–3, hidden 1 for the right
/// sensors 4–5. Nothing seen: veer right (20, 17 units), toward the wall it lost. Wall on the
/// right: veer left (12, 20). Wall ahead: spin left (−20, 20). Logits solved from those speeds.
pub fn wall_follower() -> Mlp {
    let mut w = [0.0; WEIGHT_COUNT];
    for i in 2..4 {
        input(&mut w, 0, i, 10.0);
    }
    for i in 4..6 {
        input(&mut w, 1, i, 10.0);
    }
    // Left wheel: nothing 5.0, right wall ln(0.8/0.2) = 1.386, front −5.0.
    output(&mut w, 0, 0, -20.0);
    output(&mut w, 0, 1, -7.228);
    // Right wheel: nothing ln(0.925/0.075) = 2.512, right wall and front 5.0.
    output(&mut w, 1, 0, 4.976);
    output(&mut w, 1, 1, 4.976);
    for h in 2..5 {
        output(&mut w, 0, h, 18.614 / 1.5);
        output(&mut w, 1, h, -2.464 / 1.5);
    }
    Mlp::from_weights(&w).unwrap()
}

/// A fixed, arbitrary genome in (−1, 1) that does not depend on any RNG implementation.
pub fn arbitrary() -> Mlp {
    let weights: Vec<f64> = (0..WEIGHT_COUNT)
        .map(|k| ((k * 37) % 19) as f64 / 9.5 - 0.95)
        .collect();
    Mlp::from_weights(&weights).unwrap()
}

/// The controller of random trial `index`, by turns: random genomes in (−1, 1) and (−4, 4) (the
/// GA's first generation of the paper and of the default experiment), the avoider, the wall
/// follower.
pub fn random_trial_controller(index: usize, rng: &mut rand_chacha::ChaCha8Rng) -> Mlp {
    use rand::Rng;
    let random = |range: f64, rng: &mut rand_chacha::ChaCha8Rng| {
        let weights: Vec<f64> = (0..WEIGHT_COUNT)
            .map(|_| rng.random_range(-range..range))
            .collect();
        Mlp::from_weights(&weights).expect("40 finite weights")
    };
    match index % 4 {
        0 => random(1.0, rng),
        1 => random(4.0, rng),
        2 => avoider(),
        _ => wall_follower(),
    }
}
