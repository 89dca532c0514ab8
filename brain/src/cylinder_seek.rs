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
//! sensors 2 and 3; off the axis it fires 2 or 3 alone, then 1–2 or 3–4, then 1 or 4, then 0 or
//! 5 as it moves round to the side. A wall (or several objects) fires a wider run of sensors.
//! Targets are the two motor outputs in (0, 1) (speed = (2·o − 1)·20 units; 0.5 = stop):
//!
//! | # | sensors 0–5 | situation | left, right |
//! |---|---|---|---|
//! | 1 | 000000 | nothing near | forward 0.85, 0.85 |
//! | 2 | 001100 | cylinder centred between 2 and 3 | stop 0.5, 0.5 |
//! | 3 | 001000 | cylinder just left of centre | creep left 0.42, 0.58 |
//! | 4 | 000100 | cylinder just right of centre | creep right 0.58, 0.42 |
//! | 5 | 011000 | cylinder front-left | turn left 0.35, 0.65 |
//! | 6 | 000110 | cylinder front-right | turn right 0.65, 0.35 |
//! | 7 | 010000 | cylinder at 45° left | turn left 0.3, 0.7 |
//! | 8 | 000010 | cylinder at 45° right | turn right 0.7, 0.3 |
//! | 9 | 100000 | object on the left side | turn left 0.25, 0.75 |
//! | 10 | 000001 | object on the right side | turn right 0.75, 0.25 |
//! | 11 | 011100 | close cylinder, left of centre | creep left 0.45, 0.55 |
//! | 12 | 001110 | close cylinder, right of centre | creep right 0.55, 0.45 |
//! | 13 | 011110 | wall ahead (wide pattern) | spin right 0.8, 0.2 |
//! | 14 | 111000 | wall front-left | turn away right 0.8, 0.2 |
//! | 15 | 000111 | wall front-right | turn away left 0.2, 0.8 |
//!
//! Why these: the turns are in place (opposite wheel speeds), slow near the centre and faster
//! the further round the cylinder is, so the robot rotates the cylinder onto its axis without
//! pushing it away; the centred pattern is an exact stop (the no-bias network can represent it:
//! a hidden → output sum of 0); "nothing near" drives forward, because the binarised sensors
//! only see within ~13 mm and the robot must close the distance blind; wide patterns turn away,
//! so cylinder-seek does not pin the robot against a wall. Targets stay within [0.2, 0.85],
//! away from the sigmoid's flat tails, which keeps the set learnable to E < 0.02.

use crate::backprop::{BackpropError, Pattern, TrainingOptions, TrainingReport, train};

/// Number of training patterns.
pub const PATTERN_COUNT: usize = 15;

/// The seed of the default run's initial weights.
pub const DEFAULT_SEED: u64 = 1818;
/// The default run's learning rate.
pub const DEFAULT_LEARNING_RATE: f64 = 0.5;
/// The default run's iteration cap.
pub const DEFAULT_MAX_ITERATIONS: usize = 200_000;
/// Iterations the default run takes to converge (the paper needed 1818).
pub const DEFAULT_ITERATIONS: usize = 1313;
/// The paper's stop criterion: total error below 0.02.
pub const TARGET_ERROR: f64 = 0.02;

/// What each pattern stands for, in [`patterns`] order.
pub const SITUATIONS: [&str; PATTERN_COUNT] = [
    "nothing near: forward",
    "cylinder centred between sensors 2 and 3: stop",
    "cylinder just left of centre: creep left",
    "cylinder just right of centre: creep right",
    "cylinder front-left: turn left",
    "cylinder front-right: turn right",
    "cylinder at 45 degrees left: turn left",
    "cylinder at 45 degrees right: turn right",
    "object on the left side: turn left",
    "object on the right side: turn right",
    "close cylinder left of centre: creep left",
    "close cylinder right of centre: creep right",
    "wall ahead: spin right",
    "wall front-left: turn away right",
    "wall front-right: turn away left",
];

const TABLE: [([u8; 6], [f64; 2]); PATTERN_COUNT] = [
    ([0, 0, 0, 0, 0, 0], [0.85, 0.85]),
    ([0, 0, 1, 1, 0, 0], [0.5, 0.5]),
    ([0, 0, 1, 0, 0, 0], [0.42, 0.58]),
    ([0, 0, 0, 1, 0, 0], [0.58, 0.42]),
    ([0, 1, 1, 0, 0, 0], [0.35, 0.65]),
    ([0, 0, 0, 1, 1, 0], [0.65, 0.35]),
    ([0, 1, 0, 0, 0, 0], [0.3, 0.7]),
    ([0, 0, 0, 0, 1, 0], [0.7, 0.3]),
    ([1, 0, 0, 0, 0, 0], [0.25, 0.75]),
    ([0, 0, 0, 0, 0, 1], [0.75, 0.25]),
    ([0, 1, 1, 1, 0, 0], [0.45, 0.55]),
    ([0, 0, 1, 1, 1, 0], [0.55, 0.45]),
    ([0, 1, 1, 1, 1, 0], [0.8, 0.2]),
    ([1, 1, 1, 0, 0, 0], [0.8, 0.2]),
    ([0, 0, 0, 1, 1, 1], [0.2, 0.8]),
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
    fn the_default_training_converges() {
        let report = train_default();
        assert!(report.converged, "final error {}", report.final_error());
        assert!(report.final_error() < TARGET_ERROR);
        eprintln!(
            "cylinder-seek converged after {} iterations",
            report.iterations
        );
    }

    #[test]
    fn the_trained_network_does_what_the_patterns_say() {
        let mlp = train_default().mlp;
        let command = |bits: [f64; 6]| mlp.motor_command(&bits);
        let forward = command([0.0; 6]);
        assert!(forward.left > 10.0 && forward.right > 10.0, "{forward:?}");
        let stop = command([0.0, 0.0, 1.0, 1.0, 0.0, 0.0]);
        assert!(stop.left.abs() < 1.5 && stop.right.abs() < 1.5, "{stop:?}");
        let left = command([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(left.left < 0.0 && left.right > 0.0, "{left:?}");
        let right = command([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        assert!(right.left > 0.0 && right.right < 0.0, "{right:?}");
        assert!(forward.left <= MAX_SPEED_UNITS);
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
