//! The default experiment the coordinator creates on an empty database, the hand-picked salience
//! weights, the salience stage's initial population, and the hook that trains cylinder-seek.
//!
//! The default experiment is the paper's pipeline, in this order of run ids:
//! 1. **wall-seek**, evolved ([`crate::params::experiment_defaults`]: three islands of 100
//!    genomes, 2 trials each, genes from (−4, 4), per-gene mutation 0.03, at most 30
//!    generations, finished early when the best fitness reaches 2000), its output chosen by a
//!    selection round of 10 candidates on 10 held-out fitness trials;
//! 2. **cylinder-seek**, trained by backpropagation on the server when the experiment is created
//!    and stored as a finished run holding one genome (its fitness is left empty: it was never
//!    evaluated in a trial);
//! 3. **corner-seek**, WAITING until 1 and 2 have finished; then evolved (three islands of 100
//!    genomes, 2 trials, genes from (−4, 4), per-gene mutation 0.2, 25 generations), its output
//!    chosen among 100 candidates in 10 held-out foraging trials each (180 s, with 1's output,
//!    2 and the hand-picked salience weights), then among the best 10 in 30 more;
//! 4. **salience**, WAITING until 1–3 have finished; then it starts, each job a foraging trial
//!    of 180 s carrying the outputs of 1–3 and one salience genome (30 genomes, 3 seeds each,
//!    8 generations), its output chosen among 6 candidates (the hand-picked table always one of
//!    them) on 20 held-out foraging trials, then among the best 3 on 40 more.

use evo::Behaviour;
use serde::Deserialize;

use crate::params::{RunOverrides, RunParams, experiment_defaults};

/// SPEC §8's hand-picked salience weights, row-major `w[channel * 5 + input]` (the brain
/// crate's table).
pub fn hand_picked_salience() -> [f64; 25] {
    brain::salience::SalienceWeights::hand_picked().to_genome()
}

/// Half-width of the uniform noise added to the hand-picked weights in the seeded third of the
/// salience stage's first generation.
pub const SALIENCE_SEED_NOISE: f64 = 0.3;

/// The salience stage's first generation [choice], as the run engine draws it
/// (`evo::run::SeededStart`): genome 0 is the hand-picked table itself (so the tuned weights can
/// only be kept or beaten, up to trial noise); genomes 1 to n/3 are the table plus uniform noise
/// in (−0.3, 0.3) per weight; the rest are uniform in (−initial_range, initial_range), (−2, 2)
/// by default, covering the table's whole range.
pub fn salience_start() -> evo::run::SeededStart {
    evo::run::SeededStart {
        centre: hand_picked_salience().to_vec(),
        noise: SALIENCE_SEED_NOISE,
    }
}

/// Trains the cylinder-seek network (SPEC §6) and returns its 40 weights.
pub fn train_cylinder_seek() -> Result<Vec<f64>, String> {
    brain_cylinder_seek_weights()
}

/// The one place that calls the brain crate's trainer (deterministic: same weights every time).
fn brain_cylinder_seek_weights() -> Result<Vec<f64>, String> {
    let report = brain::cylinder_seek::train_default();
    if !report.converged {
        return Err(format!(
            "cylinder-seek training did not converge (final error {})",
            report.final_error()
        ));
    }
    tracing::info!(
        "cylinder-seek trained by backpropagation in {} iterations (total error {:.4})",
        report.iterations,
        report.final_error()
    );
    Ok(report.mlp.weights().to_vec())
}

/// The default experiment's settings, as a config file's `[experiment]` table gives them.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Set to true to start on an empty database without creating the default experiment.
    #[serde(default)]
    pub skip: bool,
    /// Set to true to evolve wall-seek and corner-seek with the paper's GA unchanged (genes in
    /// (−1, 1), no per-gene mutation) instead of [`crate::params::experiment_defaults`].
    #[serde(default)]
    pub paper_ga: bool,
    #[serde(default)]
    pub wall_seek: RunOverrides,
    #[serde(default)]
    pub corner_seek: RunOverrides,
    #[serde(default)]
    pub salience: RunOverrides,
}

impl ExperimentConfig {
    /// The parameters of the experiment's runs: wall-seek, corner-seek, cylinder-seek, salience.
    pub fn runs(&self) -> [RunParams; 4] {
        [
            self.wall_seek
                .apply_to(experiment_defaults(Behaviour::WallSeek, self.paper_ga)),
            self.corner_seek
                .apply_to(experiment_defaults(Behaviour::CornerSeek, self.paper_ga)),
            RunParams::defaults(Behaviour::CylinderSeek),
            self.salience
                .apply_to(experiment_defaults(Behaviour::Salience, self.paper_ga)),
        ]
    }
}
