//! The motivational sub-systems: fear and hunger, each a scalar in [0, 1] (SPEC §8).
//!
//! Not perception and not selection: only the two drives' dynamics over time.
//!
//! \[choice\] dynamics, per control step of `dt` seconds:
//! - **fear** starts at [`MotivationParameters::fear_initial`] (high) and decays exponentially
//!   with the time spent exploring the arena: `fear ← fear · exp(−dt / τ_fear)` on every step in
//!   which the robot explores. The foraging loop counts every step as exploring: the whole run is
//!   time spent in the arena. (Counting only steps with a behaviour selected would freeze fear
//!   during "None" stalls — cylinder-seek and corner-seek tied at a corner, observed for 13 s —
//!   and prolong them.) Exponential decay keeps fear in (0, 1] without clamping and makes the
//!   initial avoidance bout last a few time constants' worth of fear advantage.
//! - **hunger** starts at [`MotivationParameters::hunger_initial`] (low), rises linearly at
//!   [`MotivationParameters::hunger_rate_per_second`] (saturating at 1), and drops by the fixed
//!   [`MotivationParameters::hunger_drop_per_deposit`] (not below 0) each time a cylinder is
//!   deposited in a corner. Linear growth is the paper's "gradually increases with time".
//!
//! Why these defaults: with the hand-picked salience weights, in the open arena with nothing
//! held, wall-seek's salience is `0.9·fear` and cylinder-seek's `0.6 + 0.9·hunger`. Starting at
//! fear 1 and hunger 0.05, wall-seek wins first (0.9 > 0.645): the avoidance bout. At the wall,
//! corner-seek bids `0.8·fear` against cylinder-seek's 0.645, so it takes over only while fear is
//! above ≈ 0.81: fear's time constant of 40 s keeps it there for the first ≈ 8 s, the time the
//! robot needs to reach a wall from the middle among the cylinders (≈ 3–7 s observed; with 30 s
//! two of 20 runs would arrive too late and skip corner-seek), and hands the arena to foraging at
//! the first corner after that. Hunger's slow rise (0.004 /s, +0.72 over a 180 s
//! run) and a drop of 0.05 per deposit keep cylinder-seek ahead of the fear-driven behaviours for
//! the rest of the run, while keeping hunger visibly varying in the ethogram.

use serde::{Deserialize, Serialize};

/// The \[choice\] rates and initial levels of fear and hunger.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotivationParameters {
    /// Fear at t = 0, in [0, 1].
    pub fear_initial: f64,
    /// Time constant (seconds of exploration) of fear's exponential decay.
    pub fear_time_constant_seconds: f64,
    /// Hunger at t = 0, in [0, 1].
    pub hunger_initial: f64,
    /// Hunger's linear rise per second.
    pub hunger_rate_per_second: f64,
    /// The fixed amount by which hunger drops on each deposit in a corner.
    pub hunger_drop_per_deposit: f64,
}

impl Default for MotivationParameters {
    fn default() -> Self {
        MotivationParameters {
            fear_initial: 1.0,
            fear_time_constant_seconds: 40.0,
            hunger_initial: 0.05,
            hunger_rate_per_second: 0.004,
            hunger_drop_per_deposit: 0.05,
        }
    }
}

/// The current levels of the two drives.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Motivation {
    parameters: MotivationParameters,
    fear: f64,
    hunger: f64,
}

impl Motivation {
    /// The drives at t = 0 (initial levels clamped into [0, 1]).
    pub fn new(parameters: MotivationParameters) -> Motivation {
        Motivation {
            parameters,
            fear: parameters.fear_initial.clamp(0.0, 1.0),
            hunger: parameters.hunger_initial.clamp(0.0, 1.0),
        }
    }

    /// Fear in [0, 1].
    pub fn fear(&self) -> f64 {
        self.fear
    }

    /// Hunger in [0, 1].
    pub fn hunger(&self) -> f64 {
        self.hunger
    }

    /// The parameters these drives follow.
    pub fn parameters(&self) -> &MotivationParameters {
        &self.parameters
    }

    /// Advances both drives by `dt` seconds; fear decays only if the robot was `exploring`.
    pub fn step(&mut self, dt: f64, exploring: bool) {
        if exploring && self.parameters.fear_time_constant_seconds > 0.0 {
            self.fear *= (-dt / self.parameters.fear_time_constant_seconds).exp();
        }
        self.hunger = (self.hunger + self.parameters.hunger_rate_per_second * dt).clamp(0.0, 1.0);
    }

    /// A cylinder was deposited in a corner: hunger drops by the fixed amount.
    pub fn deposit(&mut self) {
        self.hunger = (self.hunger - self.parameters.hunger_drop_per_deposit).clamp(0.0, 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 150.0;

    #[test]
    fn fear_starts_high_hunger_low() {
        let motivation = Motivation::new(MotivationParameters::default());
        assert_eq!(motivation.fear(), 1.0);
        assert_eq!(motivation.hunger(), 0.05);
        assert!(motivation.fear() > motivation.hunger());
    }

    #[test]
    fn fear_decays_with_exploration_only_and_hunger_rises_with_time() {
        let parameters = MotivationParameters::default();
        let mut explored = Motivation::new(parameters);
        let mut idle = Motivation::new(parameters);
        for _ in 0..150 * 40 {
            explored.step(DT, true);
            idle.step(DT, false);
        }
        // One time constant of exploration: fear = 1/e.
        assert!((explored.fear() - (-1.0f64).exp()).abs() < 1e-9);
        assert_eq!(idle.fear(), 1.0);
        // 40 s at 0.004 /s.
        assert!((explored.hunger() - (0.05 + 0.16)).abs() < 1e-9);
        assert_eq!(explored.hunger(), idle.hunger());
    }

    #[test]
    fn motivations_stay_in_the_unit_interval() {
        let mut motivation = Motivation::new(MotivationParameters {
            hunger_rate_per_second: 0.5,
            ..MotivationParameters::default()
        });
        for _ in 0..150 * 10 {
            motivation.step(DT, true);
        }
        assert_eq!(motivation.hunger(), 1.0);
        assert!(motivation.fear() > 0.0 && motivation.fear() < 1.0);
        for _ in 0..100 {
            motivation.deposit();
        }
        assert_eq!(motivation.hunger(), 0.0);
    }

    #[test]
    fn a_deposit_drops_hunger_by_the_fixed_amount() {
        let mut motivation = Motivation::new(MotivationParameters::default());
        for _ in 0..150 * 50 {
            motivation.step(DT, true);
        }
        let before = motivation.hunger();
        motivation.deposit();
        assert!((before - motivation.hunger() - 0.05).abs() < 1e-12);
    }
}
