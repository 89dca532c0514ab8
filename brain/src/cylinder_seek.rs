//! Cylinder-seek: the 6-5-2 network trained by backpropagation on 15 patterns (SPEC §6) to drive
//! up to a cylinder and stop with it centred between the two front sensors (2 and 3).
//!
//! This holds the training set and the default training run; the training algorithm is in
//! [`crate::backprop`], and driving the robot is the caller's (the network's inputs are the
//! binarised sensors 0–5 of [`crate::body::binary_inputs`]).
//!
//! # The 15 patterns \[choice\]
//!
//! Inputs are sensors 0–5 binarised at 750, i.e. an object within about 13 mm of a sensor. With
//! the SPEC §1 layout (sensors 2 and 3 at (25, ±6) mm pointing ±10°, 1 and 4 at ±45°, 0 and 5 at
//! ±90°), a 25 mm cylinder on the robot's axis within about 10 mm of the body fires exactly
//! sensors 2 and 3; a little off the axis it fires 2 or 3 alone. Everything else the binarised
//! sensors see in the foraging arena is mostly walls: a wall met head-on fires 2 and 3 too (the
//! same binary pattern as a centred cylinder), one met obliquely or followed fires a side or
//! diagonal sensor, a corner several. Targets are the two motor outputs in (0, 1)
//! (speed = (2·o − 1)·20 units; 0.5 = stop):
//!
//! | # | sensors 0–5 | situation | left, right |
//! |---|---|---|---|
//! | 1 | 000000 | nothing near | forward curving right 0.84, 0.73 |
//! | 2 | 001100 | cylinder centred between 2 and 3 (or a wall head-on) | creep forward 0.54, 0.54 |
//! | 3 | 001000 | cylinder just left of centre | gentle left 0.62, 0.71 |
//! | 4 | 000100 | cylinder just right of centre | gentle right 0.71, 0.62 |
//! | 5 | 100000 | something on the left side (a wall, mostly) | spin right 0.9, 0.1 |
//! | 6 | 010000 | cylinder at 45° left | turn left, nearly in place 0.3, 0.8 |
//! | 7 | 000010 | something at 45° right | spin right 0.9, 0.1 |
//! | 8 | 000001 | something on the right side | spin right 0.9, 0.1 |
//! | 9 | 011000 | cylinder front-left (or a wall met at about 30°) | turn left moving forward 0.4, 0.8 |
//! | 10 | 000110 | object front-right | spin right 0.9, 0.1 |
//! | 11 | 011110 | wall ahead (wide pattern) | spin right 0.9, 0.1 |
//! | 12 | 111000 | wall front-left, corner | spin right 0.9, 0.1 |
//! | 13 | 000111 | wall front-right, corner | spin right 0.9, 0.1 |
//! | 14 | 011100 | wall ahead, left of the axis | spin right 0.9, 0.1 |
//! | 15 | 001110 | wall ahead, right of the axis | spin right 0.9, 0.1 |
//!
//! # The rule behind them
//!
//! The paper trains cylinder-seek on "the situations met when positioning in front of a
//! cylinder". The binarised sensors see about 13 mm, so most of the time the network sees
//! nothing, and everything else it sees in the arena is mostly walls; perception (which reads the
//! raw values) hands over to cylinder-pickup as soon as a cylinder is in reach. The patterns
//! follow three rules:
//!
//! 1. **Seek by sweeping.** With nothing near, drive forward on an arc of about a quarter of the
//!    arena's side, so that the path, bounced off the walls by rule 3, crosses the middle where
//!    the cylinders lie instead of running along the walls (targets 0.84 / 0.73; the trained
//!    network drives ≈ 12.3 / 10.1 units, a radius of ≈ 0.28 m).
//! 2. **Turn towards what is in front.** One central sensor: turn gently towards it; both central
//!    sensors (a centred cylinder): creep forward, never stop — a wall met head-on gives the same
//!    pattern, and a pattern that stops the robot holds it there for good; the left diagonal
//!    sensor, alone or with sensor 2: turn left towards it (nearly in place alone, moving forward
//!    with sensor 2, so that a wall met at that angle soon lights sensor 0 too and rule 3 takes
//!    over).
//! 3. **Turn away from everything else, always the same way.** A network without memory that
//!    turns opposite ways on two neighbouring patterns can be held between them by a wall, so
//!    every other pattern — a side sensor, the right diagonal, the wide patterns of a wall or a
//!    corner — spins right (which turns towards what the right diagonal sees, and away from a
//!    wall alongside on the left). The price: a cylinder seen first by the left side sensor alone
//!    is given up.
//!
//! # The one number the rules leave open \[choice\]
//!
//! Rule 1 fixes the shape of the blind sweep but not its radius. It is chosen by a
//! cylinder-seek-only benchmark, without any foraging run, basal ganglia or other behaviour
//! (`cargo run --release -p evolve-bench --bin cylinder_seek_search -- --starts 100`): the
//! network, trained with each candidate "nothing near" target, drives alone in the foraging
//! arena from 100 starts (half as a foraging trial draws them, half in a corner facing out, as
//! after a deposit) until cylinder-detect fires with a cylinder in the gripper's reach. With the
//! left target at 0.84, right targets 0.72 and 0.73 find a cylinder from 96 of the 100 starts
//! (median 13 s); 0.74–0.76 from 82–85; 0.70 and below, or 0.78 and above (straighter paths
//! that run along the walls), from 28 or fewer. The default is 0.73.
//!
//! On the 49 untrained inputs the spin right follows from the large weights the side sensors
//! get (tested on all 64 in this module); inputs with readings on both sides at once (e.g. 1 and
//! 4) turn right more weakly while moving forward. Spin targets stay at 0.9 / 0.1 (±16 units)
//! rather than nearer the sigmoid's tails, which keeps the set learnable to E < 0.02 in about a
//! thousand iterations.
//!
//! Measured with the default training (`forage/tests/cylinder_seek_centring.rs`): from 50 starts
//! with a cylinder in view of the front sensors (on any side of the robot), 41 end centred in the
//! gripper's reach (82 %); the 9 others are the starts where only sensor 0 sees it.
//!
//! # The default run \[choice\]
//!
//! Learning rate 0.5, no momentum, initial weights uniform in (−0.5, 0.5), seed
//! [`DEFAULT_SEED`] = 1. The patterns fix the signs; the residual error the stop criterion
//! allows moves the speeds by a unit or two.

use crate::backprop::{BackpropError, Pattern, TrainingOptions, TrainingReport, train};

/// Number of training patterns.
pub const PATTERN_COUNT: usize = 15;

/// The seed of the default run's initial weights.
pub const DEFAULT_SEED: u64 = 1;
/// The default run's learning rate.
pub const DEFAULT_LEARNING_RATE: f64 = 0.5;
/// The default run's iteration cap.
pub const DEFAULT_MAX_ITERATIONS: usize = 200_000;
/// Iterations the default run takes to converge (the paper needed 1818).
pub const DEFAULT_ITERATIONS: usize = 997;
/// The paper's stop criterion: total error below 0.02.
pub const TARGET_ERROR: f64 = 0.02;

/// What each pattern stands for, in [`patterns`] order.
pub const SITUATIONS: [&str; PATTERN_COUNT] = [
    "nothing near: forward, curving right",
    "cylinder centred between sensors 2 and 3 (or a wall head-on): creep forward",
    "cylinder just left of centre: gentle left",
    "cylinder just right of centre: gentle right",
    "something on the left side: spin right",
    "cylinder at 45 degrees left: turn left, nearly in place",
    "something at 45 degrees right: spin right",
    "something on the right side: spin right",
    "cylinder front-left (or a wall met at about 30 degrees): turn left moving forward",
    "object front-right: spin right",
    "wall ahead: spin right",
    "wall front-left (corner): spin right",
    "wall front-right (corner): spin right",
    "wall ahead, left of the axis: spin right",
    "wall ahead, right of the axis: spin right",
];

const SPIN_RIGHT: [f64; 2] = [0.9, 0.1];

const TABLE: [([u8; 6], [f64; 2]); PATTERN_COUNT] = [
    ([0, 0, 0, 0, 0, 0], [0.84, 0.73]),
    ([0, 0, 1, 1, 0, 0], [0.54, 0.54]),
    ([0, 0, 1, 0, 0, 0], [0.62, 0.71]),
    ([0, 0, 0, 1, 0, 0], [0.71, 0.62]),
    ([1, 0, 0, 0, 0, 0], SPIN_RIGHT),
    ([0, 1, 0, 0, 0, 0], [0.3, 0.8]),
    ([0, 0, 0, 0, 1, 0], SPIN_RIGHT),
    ([0, 0, 0, 0, 0, 1], SPIN_RIGHT),
    ([0, 1, 1, 0, 0, 0], [0.4, 0.8]),
    ([0, 0, 0, 1, 1, 0], SPIN_RIGHT),
    ([0, 1, 1, 1, 1, 0], SPIN_RIGHT),
    ([1, 1, 1, 0, 0, 0], SPIN_RIGHT),
    ([0, 0, 0, 1, 1, 1], SPIN_RIGHT),
    ([0, 1, 1, 1, 0, 0], SPIN_RIGHT),
    ([0, 0, 1, 1, 1, 0], SPIN_RIGHT),
];

/// The 15 training patterns (see the module docs).
pub fn patterns() -> [Pattern; PATTERN_COUNT] {
    TABLE.map(|(bits, targets)| Pattern {
        inputs: bits.map(f64::from),
        targets,
    })
}

/// The default training options: seed [`DEFAULT_SEED`], learning rate
/// [`DEFAULT_LEARNING_RATE`], no momentum, target [`TARGET_ERROR`], initial weights uniform in
/// (−0.5, 0.5).
pub fn default_options() -> TrainingOptions {
    TrainingOptions {
        learning_rate: DEFAULT_LEARNING_RATE,
        momentum: 0.0,
        target_error: TARGET_ERROR,
        max_iterations: DEFAULT_MAX_ITERATIONS,
        seed: DEFAULT_SEED,
        initial_range: 0.5,
    }
}

/// Trains on [`patterns`] with the given options.
pub fn train_with(options: &TrainingOptions) -> Result<TrainingReport, BackpropError> {
    train(&patterns(), options)
}

/// The default training run: [`patterns`] with [`default_options`]. Deterministic; converges
/// below [`TARGET_ERROR`] after [`DEFAULT_ITERATIONS`] iterations (pinned by a test).
pub fn train_default() -> TrainingReport {
    match train_with(&default_options()) {
        Ok(report) => report,
        // The patterns and options are constants checked by the tests.
        Err(error) => unreachable!("the default cylinder-seek training is valid: {error}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::MAX_SPEED_UNITS;

    #[test]
    fn the_default_training_converges_after_the_pinned_iterations() {
        let report = train_default();
        assert!(report.converged, "final error {}", report.final_error());
        assert!(report.final_error() < TARGET_ERROR);
        assert_eq!(report.iterations, DEFAULT_ITERATIONS);
    }

    fn bits(index: usize) -> [f64; 6] {
        std::array::from_fn(|k| ((index >> (5 - k)) & 1) as f64)
    }

    #[test]
    fn the_trained_network_does_what_the_patterns_say_on_all_64_inputs() {
        let mlp = train_default().mlp;
        for index in 0..64 {
            let x = bits(index);
            let c = mlp.motor_command(&x);
            let side = x[0] + x[1] + x[4] + x[5] > 0.0;
            // Sensor 1 alone or with sensor 2: a cylinder front-left.
            let front_left = x[1] > 0.0 && x[0] + x[3] + x[4] + x[5] == 0.0;
            let ok = match (side, x[2] > 0.0, x[3] > 0.0) {
                // Front-left: turn left.
                _ if front_left => c.right > c.left + 10.0 && c.left < 0.0 && c.right > 8.0,
                // Anything else on a side or diagonal sensor: turn right.
                (true, _, _) => c.left > c.right + 2.0 && c.left > 0.0,
                // Nothing near: forward, curving right.
                (false, false, false) => c.left > c.right + 1.0 && c.right > 8.0,
                // Centred: creep forward.
                (false, true, true) => {
                    c.left > 0.5 && c.left < 5.0 && c.right > 0.5 && c.right < 5.0
                }
                // One central sensor: gentle turn towards it, still forward.
                (false, true, false) => c.right > c.left + 1.0 && c.left > 0.0,
                (false, false, true) => c.left > c.right + 1.0 && c.right > 0.0,
            };
            assert!(ok, "{x:?}: {c:?}");
            assert!(c.left.abs() <= MAX_SPEED_UNITS && c.right.abs() <= MAX_SPEED_UNITS);
        }
    }

    #[test]
    fn every_spin_right_pattern_spins_the_trained_network_right() {
        let mlp = train_default().mlp;
        for (bits, targets) in TABLE {
            if targets == SPIN_RIGHT {
                let c = mlp.motor_command(&bits.map(f64::from));
                assert!(c.left > 12.0 && c.right < -12.0, "{bits:?}: {c:?}");
            }
        }
    }

    #[test]
    fn the_forward_drive_turns_with_a_radius_of_about_a_quarter_metre() {
        // Half the wheel base (SPEC §1: 53 mm between the wheels).
        const HALF_AXLE_MM: f64 = 26.5;
        let forward = train_default().mlp.motor_command(&[0.0; 6]);
        let radius = HALF_AXLE_MM * (forward.left + forward.right) / (forward.left - forward.right);
        assert!(
            (200.0..=350.0).contains(&radius),
            "{radius} mm: {forward:?}"
        );
    }

    #[test]
    fn the_patterns_are_fifteen_distinct_binary_inputs_with_targets_in_range() {
        let patterns = patterns();
        for (i, a) in patterns.iter().enumerate() {
            assert!(a.inputs.iter().all(|&x| x == 0.0 || x == 1.0));
            assert!(a.targets.iter().all(|&t| t > 0.0 && t < 1.0));
            for b in &patterns[i + 1..] {
                assert_ne!(a.inputs, b.inputs);
            }
        }
        assert_eq!(SITUATIONS.len(), patterns.len());
    }
}
