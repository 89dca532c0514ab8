//! Supervised training of the 6-5-2 network by backpropagation (batch gradient descent).
//!
//! This trains any set of input → target patterns; the cylinder-seek patterns themselves are in
//! [`crate::cylinder_seek`]. No I/O, no clock: the same patterns and options give the same
//! network bit for bit.
//!
//! # The procedure \[choice\]
//!
//! - **Error**: the total squared error over every pattern and output,
//!   `E = Σ_p Σ_o (t_po − y_po)²` (no ½ factor, so the stop criterion `E < 0.02` is the stricter
//!   reading of the paper's "total error").
//! - **One iteration** = one batch gradient step over all patterns, `w ← w − η·∂E/∂w`, with an
//!   optional classical momentum term. Batch steps make the error curve smooth and the result
//!   independent of pattern order.
//! - **Stop** as soon as `E <` the target (checked before each step), or after the iteration cap.
//! - **Initial weights**: uniform in `(−r, r)` from a seeded ChaCha8 generator, in the network's
//!   genome order.
//!
//! The network has no biases (SPEC §3): an all-zero input gives every hidden unit 0.5, so the
//! outputs for that input depend only on the hidden → output weights.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use crate::mlp::{HIDDEN, INPUTS, Mlp, OUTPUT_WEIGHTS_START, OUTPUTS, WEIGHT_COUNT};

/// One training example: network inputs and the required outputs (each in (0, 1)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pattern {
    pub inputs: [f64; INPUTS],
    pub targets: [f64; OUTPUTS],
}

/// How to train.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainingOptions {
    /// Learning rate η.
    pub learning_rate: f64,
    /// Momentum α in [0, 1): each step adds α times the previous step.
    pub momentum: f64,
    /// Stop when the total error falls below this.
    pub target_error: f64,
    /// Stop after this many gradient steps at the latest.
    pub max_iterations: usize,
    /// Seed of the initial weights.
    pub seed: u64,
    /// Initial weights are uniform in (−range, range).
    pub initial_range: f64,
}

impl Default for TrainingOptions {
    /// η = 0.5, no momentum, target 0.02, at most 100 000 iterations, seed 1, range 0.5.
    fn default() -> TrainingOptions {
        TrainingOptions {
            learning_rate: 0.5,
            momentum: 0.0,
            target_error: 0.02,
            max_iterations: 100_000,
            seed: 1,
            initial_range: 0.5,
        }
    }
}

/// The outcome of a training run.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingReport {
    /// The trained network.
    pub mlp: Mlp,
    /// Total error before the first step (`errors[0]`) and after every step:
    /// `errors.len() == iterations + 1`.
    pub errors: Vec<f64>,
    /// Number of gradient steps taken.
    pub iterations: usize,
    /// True when the final error is below the target.
    pub converged: bool,
}

impl TrainingReport {
    /// The total error of the trained network.
    pub fn final_error(&self) -> f64 {
        self.errors.last().copied().unwrap_or(f64::NAN)
    }
}

/// Why training could not start or went wrong.
#[derive(Debug, Error, PartialEq)]
pub enum BackpropError {
    #[error("no training patterns")]
    NoPatterns,
    #[error("pattern {0} has a non-finite input or target")]
    NonFinitePattern(usize),
    #[error("invalid training option: {0}")]
    InvalidOption(&'static str),
    #[error("the error diverged (not finite) at iteration {0}")]
    Diverged(usize),
}

/// The total squared error of `mlp` over `patterns`: `Σ_p Σ_o (t − y)²`.
pub fn total_error(mlp: &Mlp, patterns: &[Pattern]) -> f64 {
    patterns
        .iter()
        .map(|pattern| {
            let outputs = mlp.forward(&pattern.inputs);
            outputs
                .iter()
                .zip(&pattern.targets)
                .map(|(y, t)| (t - y) * (t - y))
                .sum::<f64>()
        })
        .sum()
}

/// `∂E/∂w` for every weight, in the network's genome order, with `E` as [`total_error`].
pub fn gradient(mlp: &Mlp, patterns: &[Pattern]) -> [f64; WEIGHT_COUNT] {
    let weights = mlp.weights();
    let mut gradient = [0.0; WEIGHT_COUNT];
    for pattern in patterns {
        let activations = mlp.activations(&pattern.inputs);
        let mut output_delta = [0.0; OUTPUTS];
        for (o, delta) in output_delta.iter_mut().enumerate() {
            let y = activations.outputs[o];
            *delta = -2.0 * (pattern.targets[o] - y) * y * (1.0 - y);
        }
        for (h, &hidden) in activations.hidden.iter().enumerate() {
            let mut back = 0.0;
            for (o, &delta) in output_delta.iter().enumerate() {
                let index = OUTPUT_WEIGHTS_START + o * HIDDEN + h;
                gradient[index] += delta * hidden;
                back += delta * weights[index];
            }
            let hidden_delta = back * hidden * (1.0 - hidden);
            for (i, &x) in pattern.inputs.iter().enumerate() {
                gradient[h * INPUTS + i] += hidden_delta * x;
            }
        }
    }
    gradient
}

/// Initial weights uniform in (−range, range) from the seed, in genome order.
pub fn initial_network(seed: u64, range: f64) -> Mlp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let weights: Vec<f64> = (0..WEIGHT_COUNT)
        .map(|_| range * (2.0 * rng.random::<f64>() - 1.0))
        .collect();
    // Finite by construction for a finite range; fall back to zeros otherwise.
    Mlp::from_weights(&weights).unwrap_or_else(|_| zero_network())
}

fn zero_network() -> Mlp {
    match Mlp::from_weights(&[0.0; WEIGHT_COUNT]) {
        Ok(mlp) => mlp,
        Err(_) => unreachable!("zeros are a valid genome"),
    }
}

/// Trains a network from [`initial_network`]`(options.seed, options.initial_range)`.
pub fn train(
    patterns: &[Pattern],
    options: &TrainingOptions,
) -> Result<TrainingReport, BackpropError> {
    check(patterns, options)?;
    let initial = initial_network(options.seed, options.initial_range);
    train_from(initial, patterns, options)
}

/// Trains the given network (`options.seed` and `initial_range` are not used).
pub fn train_from(
    mut mlp: Mlp,
    patterns: &[Pattern],
    options: &TrainingOptions,
) -> Result<TrainingReport, BackpropError> {
    check(patterns, options)?;
    let mut errors = vec![total_error(&mlp, patterns)];
    let mut velocity = [0.0; WEIGHT_COUNT];
    let mut iterations = 0;
    while errors[iterations] >= options.target_error && iterations < options.max_iterations {
        let gradient = gradient(&mlp, patterns);
        for ((w, v), g) in mlp
            .weights_mut()
            .iter_mut()
            .zip(&mut velocity)
            .zip(gradient)
        {
            *v = options.momentum * *v - options.learning_rate * g;
            *w += *v;
        }
        iterations += 1;
        let error = total_error(&mlp, patterns);
        if !error.is_finite() || mlp.weights().iter().any(|w| !w.is_finite()) {
            return Err(BackpropError::Diverged(iterations));
        }
        errors.push(error);
    }
    let converged = errors[iterations] < options.target_error;
    Ok(TrainingReport {
        mlp,
        errors,
        iterations,
        converged,
    })
}

fn check(patterns: &[Pattern], options: &TrainingOptions) -> Result<(), BackpropError> {
    if patterns.is_empty() {
        return Err(BackpropError::NoPatterns);
    }
    if let Some(index) = patterns
        .iter()
        .position(|p| p.inputs.iter().chain(&p.targets).any(|v| !v.is_finite()))
    {
        return Err(BackpropError::NonFinitePattern(index));
    }
    if !(options.learning_rate.is_finite() && options.learning_rate > 0.0) {
        return Err(BackpropError::InvalidOption(
            "the learning rate must be positive",
        ));
    }
    if !(0.0..1.0).contains(&options.momentum) {
        return Err(BackpropError::InvalidOption(
            "the momentum must be in [0, 1)",
        ));
    }
    if !(options.target_error.is_finite() && options.target_error > 0.0) {
        return Err(BackpropError::InvalidOption(
            "the target error must be positive",
        ));
    }
    if !(options.initial_range.is_finite() && options.initial_range >= 0.0) {
        return Err(BackpropError::InvalidOption(
            "the initial range must be finite and ≥ 0",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn xor_like() -> Vec<Pattern> {
        // Learnable without biases: outputs are functions of which sensors fire.
        let mut patterns = Vec::new();
        for (bits, targets) in [
            ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.8, 0.8]),
            ([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.2, 0.8]),
            ([0.0, 0.0, 0.0, 0.0, 0.0, 1.0], [0.8, 0.2]),
            ([0.0, 0.0, 1.0, 1.0, 0.0, 0.0], [0.5, 0.5]),
        ] {
            patterns.push(Pattern {
                inputs: bits,
                targets,
            });
        }
        patterns
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        let mlp = initial_network(7, 1.0);
        let patterns = xor_like();
        let analytic = gradient(&mlp, &patterns);
        let h = 1e-6;
        for (index, &expected) in analytic.iter().enumerate() {
            let mut plus = mlp.clone();
            plus.weights_mut()[index] += h;
            let mut minus = mlp.clone();
            minus.weights_mut()[index] -= h;
            let numeric =
                (total_error(&plus, &patterns) - total_error(&minus, &patterns)) / (2.0 * h);
            assert!(
                (numeric - expected).abs() < 1e-7,
                "weight {index}: {numeric} vs {expected}"
            );
        }
    }

    #[test]
    fn training_reduces_the_error_below_the_target_and_is_deterministic() {
        let patterns = xor_like();
        let options = TrainingOptions {
            learning_rate: 1.0,
            ..TrainingOptions::default()
        };
        let report = train(&patterns, &options).unwrap();
        assert!(report.converged);
        assert_eq!(report.errors.len(), report.iterations + 1);
        assert!(report.final_error() < 0.02);
        assert!(report.errors[0] > report.final_error());
        assert!(
            report.errors[..report.iterations]
                .iter()
                .all(|&e| e >= 0.02)
        );
        assert_eq!(train(&patterns, &options).unwrap(), report);
        let other_seed = TrainingOptions { seed: 2, ..options };
        assert_ne!(train(&patterns, &other_seed).unwrap().mlp, report.mlp);
    }

    #[test]
    fn the_iteration_cap_stops_an_unfinished_run() {
        let options = TrainingOptions {
            max_iterations: 3,
            ..TrainingOptions::default()
        };
        let report = train(&xor_like(), &options).unwrap();
        assert_eq!(report.iterations, 3);
        assert!(!report.converged);
    }

    #[test]
    fn bad_input_is_rejected() {
        let options = TrainingOptions::default();
        assert_eq!(train(&[], &options), Err(BackpropError::NoPatterns));
        let mut patterns = xor_like();
        patterns[2].targets[1] = f64::NAN;
        assert_eq!(
            train(&patterns, &options),
            Err(BackpropError::NonFinitePattern(2))
        );
        let bad_rate = TrainingOptions {
            learning_rate: 0.0,
            ..options
        };
        assert!(matches!(
            train(&xor_like(), &bad_rate),
            Err(BackpropError::InvalidOption(_))
        ));
        let bad_momentum = TrainingOptions {
            momentum: 1.0,
            ..options
        };
        assert!(train(&xor_like(), &bad_momentum).is_err());
    }

    #[test]
    fn initial_weights_are_seeded_and_in_range() {
        let a = initial_network(3, 0.5);
        assert_eq!(a, initial_network(3, 0.5));
        assert_ne!(a, initial_network(4, 0.5));
        assert!(a.weights().iter().all(|w| w.abs() < 0.5));
    }
}
