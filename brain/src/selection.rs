//! The selection rule: which channel, if any, the basal ganglia output disinhibits.
//!
//! This reads GPi outputs only; it neither runs the model ([`crate::basal_ganglia`]) nor gates
//! the motors (the foraging loop gives the winner alone access to wheels and gripper).
//!
//! # The rule \[choice\]
//!
//! The GPi output is inhibitory: near 0 means selected. With hysteresis, as the authors'
//! Simulink GPR model did:
//! - a channel is **taken up** when its y_GPi falls below θ_on = 0.025;
//! - the selected channel **keeps** the motors while its y_GPi stays below θ_off = 0.1;
//! - if several channels are below θ_on, the lowest wins (ties: the lower index), and a
//!   challenger below θ_on that is lower than the incumbent takes over;
//! - if no channel qualifies, nothing is selected (`None`: the ethogram's "None", wheels
//!   stopped).
//!
//! Why these values: they are the authors' own, and they fit the default salience mapping
//! ([`crate::salience::SalienceInput::DEFAULT`]): a winner fully disinhibited from rest crosses
//! 0.025 within a few tens of steps, and a winner held in the persistence loop's self-limiting
//! band settles at y_GPi of a few hundredths, inside the hysteresis band, while losers sit at 0.2 or more.
//! Without the band the selection would flicker whenever a strong winner's y_GPi hovers around a
//! single threshold.

use serde::{Deserialize, Serialize};

/// Thresholds of the selection rule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SelectionThresholds {
    /// A channel is taken up below this y_GPi (0.025).
    pub on: f64,
    /// The selected channel is dropped at or above this y_GPi (0.1).
    pub off: f64,
}

impl Default for SelectionThresholds {
    fn default() -> SelectionThresholds {
        SelectionThresholds {
            on: 0.025,
            off: 0.1,
        }
    }
}

/// Stateful selection with hysteresis; one call per control step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ActionSelector {
    thresholds: SelectionThresholds,
    selected: Option<usize>,
}

impl ActionSelector {
    /// A selector with nothing selected.
    pub fn new(thresholds: SelectionThresholds) -> ActionSelector {
        ActionSelector {
            thresholds,
            selected: None,
        }
    }

    /// The thresholds in use.
    pub fn thresholds(&self) -> SelectionThresholds {
        self.thresholds
    }

    /// The channel selected by the last call.
    pub fn selected(&self) -> Option<usize> {
        self.selected
    }

    /// Forgets the current selection.
    pub fn reset(&mut self) {
        self.selected = None;
    }

    /// Applies the rule to this step's GPi outputs and returns the selected channel.
    ///
    /// NaN outputs never qualify. An incumbent index beyond `gpi` (a shorter slice than last
    /// time) is dropped.
    pub fn select(&mut self, gpi: &[f64]) -> Option<usize> {
        let SelectionThresholds { on, off } = self.thresholds;
        let lowest_below_on = gpi
            .iter()
            .enumerate()
            .filter(|(_, y)| **y < on)
            .min_by(|(_, a), (_, b)| a.total_cmp(b))
            .map(|(k, &y)| (k, y));
        let incumbent = self
            .selected
            .and_then(|k| gpi.get(k).map(|&y| (k, y)))
            .filter(|(_, y)| *y < off);
        self.selected = match (incumbent, lowest_below_on) {
            (Some((k, y)), Some((challenger, y_challenger))) => {
                if y_challenger < y {
                    Some(challenger)
                } else {
                    Some(k)
                }
            }
            (Some((k, _)), None) => Some(k),
            (None, Some((challenger, _))) => Some(challenger),
            (None, None) => None,
        };
        self.selected
    }
}

/// The stateless rule without hysteresis: the lowest channel below `threshold`, if any.
pub fn select_below(gpi: &[f64], threshold: f64) -> Option<usize> {
    gpi.iter()
        .enumerate()
        .filter(|(_, y)| **y < threshold)
        .min_by(|(_, a), (_, b)| a.total_cmp(b))
        .map(|(k, _)| k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_below_on_selects_nothing() {
        let mut selector = ActionSelector::default();
        assert_eq!(selector.select(&[0.05, 0.2, 0.03, 0.5, 0.9]), None);
        assert_eq!(selector.select(&[]), None);
    }

    #[test]
    fn a_channel_is_taken_up_below_on_and_kept_until_off() {
        let mut selector = ActionSelector::default();
        assert_eq!(selector.select(&[0.3, 0.02, 0.4]), Some(1));
        assert_eq!(selector.select(&[0.3, 0.06, 0.4]), Some(1));
        assert_eq!(selector.select(&[0.3, 0.099, 0.4]), Some(1));
        assert_eq!(selector.select(&[0.3, 0.1, 0.4]), None);
        // Once dropped it needs to fall below θ_on again.
        assert_eq!(selector.select(&[0.3, 0.06, 0.4]), None);
        assert_eq!(selector.select(&[0.3, 0.024, 0.4]), Some(1));
    }

    #[test]
    fn the_lowest_wins_and_a_lower_challenger_takes_over() {
        let mut selector = ActionSelector::default();
        assert_eq!(selector.select(&[0.01, 0.0, 0.02]), Some(1));
        // The incumbent at 0.05 (inside the band) loses to a challenger below θ_on.
        assert_eq!(selector.select(&[0.3, 0.05, 0.01]), Some(2));
        // A challenger below θ_on but above the incumbent does not.
        assert_eq!(selector.select(&[0.02, 0.3, 0.01]), Some(2));
        // Ties go to the lower index.
        selector.reset();
        assert_eq!(selector.select(&[0.5, 0.0, 0.0]), Some(1));
    }

    #[test]
    fn nan_never_qualifies_and_a_vanished_incumbent_is_dropped() {
        let mut selector = ActionSelector::default();
        assert_eq!(selector.select(&[f64::NAN, 0.5]), None);
        assert_eq!(selector.select(&[0.5, 0.5, 0.0]), Some(2));
        assert_eq!(selector.select(&[0.5, 0.5]), None);
        assert_eq!(selector.select(&[0.5, f64::NAN]), None);
    }

    #[test]
    fn custom_thresholds_and_the_stateless_rule() {
        let mut selector = ActionSelector::new(SelectionThresholds { on: 0.1, off: 0.2 });
        assert_eq!(selector.select(&[0.09, 0.5]), Some(0));
        assert_eq!(selector.select(&[0.15, 0.5]), Some(0));
        assert_eq!(select_below(&[0.3, 0.02, 0.01], 0.025), Some(2));
        assert_eq!(select_below(&[0.3, 0.03], 0.025), None);
    }
}
