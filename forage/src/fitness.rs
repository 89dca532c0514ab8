//! The salience-tuning fitness of one foraging run, and the summary numbers a worker reports.
//!
//! Not the wall-seek or corner-seek fitness (those live in `sim`).
//!
//! \[choice\] the fitness, from the four numbers of [`ForagingSummary`] and the run's duration `T`:
//!
//! ```text
//! F = D + speed − switching − idleness
//!   speed     = 0.5 · (1 − t_last / T)     if D > 0, else 0      ∈ [0, 0.5)
//!   switching = 0.25 · s / (s + T / 1 s)                         ∈ [0, 0.25)
//!   idleness  = 0.25 · none_fraction                             ∈ [0, 0.25]
//! ```
//!
//! with `D` the cylinders deposited in corners, `t_last` the time of the last deposit, `s` the
//! number of behaviour switches (bouts − 1) and `none_fraction` the share of steps with no action.
//!
//! Why: a deposit is the task, so each one is worth a whole point and no amount of speed or
//! tidiness can make up for one fewer cylinder (speed < 0.5 and the penalties < 0.5, so together
//! they move F by less than 1). Among runs with the same count, the one that finishes earlier is
//! better (the speed term), then the one that dithers less (the switching term, which grows with
//! the switching *rate*, half-saturated at one switch per second, so it stays bounded however
//! long the run), then the one that is less often idle (the paper's "None"). The fitness depends on the summary alone, so
//! the coordinator can recompute it from what a worker reports.

use serde::{Deserialize, Serialize};

/// The numbers a foraging trial reports back (the wire's `ForagingSummary`), plus the duration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ForagingSummary {
    /// Cylinders deposited in corners.
    pub cylinders_deposited: u32,
    /// Seconds from the start to the last deposit (the duration when nothing was deposited).
    pub last_deposit_seconds: f64,
    /// Number of behaviour switches (bouts − 1, "None" counting as a behaviour).
    pub behaviour_switches: u32,
    /// Share of steps in which no channel was selected.
    pub none_fraction: f64,
    /// The run's simulated duration in seconds.
    pub duration_seconds: f64,
}

/// Weight of the switching penalty (its supremum).
pub const SWITCHING_PENALTY: f64 = 0.25;
/// Weight of the idleness penalty (at `none_fraction = 1`).
pub const IDLENESS_PENALTY: f64 = 0.25;
/// Weight of the speed bonus (its supremum, a deposit at t = 0).
pub const SPEED_BONUS: f64 = 0.5;

/// The salience-tuning fitness of a run (see the module docs for the formula and its reasons).
pub fn fitness_of_summary(summary: &ForagingSummary) -> f64 {
    let duration = summary.duration_seconds.max(f64::MIN_POSITIVE);
    let deposited = f64::from(summary.cylinders_deposited);
    let speed = if summary.cylinders_deposited > 0 {
        SPEED_BONUS * (1.0 - summary.last_deposit_seconds / duration).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let switches = f64::from(summary.behaviour_switches);
    let switching = SWITCHING_PENALTY * switches / (switches + duration);
    let idleness = IDLENESS_PENALTY * summary.none_fraction.clamp(0.0, 1.0);
    deposited + speed - switching - idleness
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(deposited: u32, last: f64, switches: u32, none: f64) -> ForagingSummary {
        ForagingSummary {
            cylinders_deposited: deposited,
            last_deposit_seconds: last,
            behaviour_switches: switches,
            none_fraction: none,
            duration_seconds: 100.0,
        }
    }

    #[test]
    fn formula_on_a_hand_computed_case() {
        // 3 + 0.5·(1 − 40/100) − 0.25·100/200 − 0.25·0.2 = 3 + 0.3 − 0.125 − 0.05
        let f = fitness_of_summary(&summary(3, 40.0, 100, 0.2));
        assert!((f - 3.125).abs() < 1e-12);
        // Nothing deposited, never switched, never idle: zero.
        assert_eq!(fitness_of_summary(&summary(0, 100.0, 0, 0.0)), 0.0);
    }

    #[test]
    fn one_more_deposit_beats_any_speed_or_tidiness() {
        let slow_messy = summary(3, 99.9, 10_000, 1.0);
        let fast_clean = summary(2, 1.0, 0, 0.0);
        assert!(fitness_of_summary(&slow_messy) > fitness_of_summary(&fast_clean));
    }

    #[test]
    fn earlier_fewer_switches_and_less_idle_are_each_better() {
        let base = fitness_of_summary(&summary(2, 50.0, 40, 0.1));
        assert!(fitness_of_summary(&summary(2, 30.0, 40, 0.1)) > base);
        assert!(fitness_of_summary(&summary(2, 50.0, 20, 0.1)) > base);
        assert!(fitness_of_summary(&summary(2, 50.0, 40, 0.05)) > base);
    }
}
