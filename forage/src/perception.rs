//! The perceptual sub-systems (SPEC §8): wall-detect, cylinder-detect, corner-detect and
//! gripper-status, each +1 (present) or −1 (absent) per control step, computed from the raw IR
//! readings and the gripper's object sensor.
//!
//! Not motivation and not salience: only the four bipolar signals.
//!
//! [choice] rules, on the raw readings r0..r5 of the front sensors (0 = left side, 2 and 3 ahead,
//! 5 = right side; readings 0..1023, 0 beyond 50 mm, linear in distance) with the thresholds of
//! [`PerceptionParameters`]:
//!
//! - **cylinder-detect**: the narrow pattern of a small cylinder centred ahead. Both central
//!   sensors see it (`min(r2, r3) ≥ cylinder_centre_min`), they see it about equally
//!   (`|r2 − r3| ≤ cylinder_balance_max`, i.e. centred between them), and the flanking sensors
//!   see much less (`max(r1, r4) ≤ flank_ratio_max · min(r2, r3)`) while the side sensors see
//!   nothing near (`max(r0, r5) < side_max_for_cylinder`). A wall ahead is wide: it lights the
//!   ±45° sensors almost as much as the central ones, so it fails the flank test. While the robot
//!   holds a cylinder, cylinder-detect is −1 (the held object is not "a cylinder to seek").
//! - **wall-detect**: something wide is near: any front sensor reads at least `wall_min` and the
//!   pattern is not the cylinder pattern above (a cylinder is not a wall). A cylinder held in the
//!   gripper sits between the fingers and is not seen as a wall either way.
//! - **corner-detect**: walls on two sides at once: ahead (max(r2, r3) ≥ `corner_min`) together
//!   with one side (max(r0, r1) or max(r4, r5) ≥ `corner_min`), or both sides together; and not
//!   the cylinder pattern.
//! - **gripper-status**: +1 when the gripper holds an object (the object-present sensor with the
//!   fingers closed), −1 otherwise.
//!
//! Why these thresholds: see [`PerceptionParameters::default`].

use brain::IrReadings;
use serde::{Deserialize, Serialize};

/// A bipolar signal value.
pub const PRESENT: f64 = 1.0;
/// A bipolar signal value.
pub const ABSENT: f64 = -1.0;

fn bipolar(present: bool) -> f64 {
    if present { PRESENT } else { ABSENT }
}

/// The [choice] thresholds of the detection rules (raw IR units, 0..1023).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerceptionParameters {
    /// Minimum of r2 and r3 for a cylinder ahead.
    pub cylinder_centre_min: f64,
    /// Maximum |r2 − r3| for the cylinder to count as centred.
    pub cylinder_balance_max: f64,
    /// Maximum of max(r1, r4) relative to min(r2, r3) for the narrow pattern.
    pub flank_ratio_max: f64,
    /// The side sensors (r0, r5) must stay below this for the narrow pattern.
    pub side_max_for_cylinder: f64,
    /// Any front reading at least this (and not a cylinder) is a wall.
    pub wall_min: f64,
    /// Reading on two sides at least this is a corner.
    pub corner_min: f64,
}

impl Default for PerceptionParameters {
    /// Defaults: a cylinder counts from about 25 mm ahead (reading ≥ 500), within 350 units of
    /// balance; a wall from about 30 mm (≥ 400); a corner when two sides read ≥ 300 (≈ 35 mm),
    /// so the robot following one wall notices the next one ahead before touching it.
    fn default() -> Self {
        PerceptionParameters {
            cylinder_centre_min: 500.0,
            cylinder_balance_max: 350.0,
            flank_ratio_max: 0.5,
            side_max_for_cylinder: 300.0,
            wall_min: 400.0,
            corner_min: 300.0,
        }
    }
}

/// The four perceptual signals of one step, each ±1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Percepts {
    pub wall: f64,
    pub cylinder: f64,
    pub corner: f64,
    pub gripper: f64,
}

/// The perceptual sub-systems with their thresholds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Perception {
    pub parameters: PerceptionParameters,
}

impl Perception {
    /// Perception with the given thresholds.
    pub fn new(parameters: PerceptionParameters) -> Perception {
        Perception { parameters }
    }

    /// True for the narrow, centred pattern of a cylinder ahead.
    pub fn cylinder_pattern(&self, readings: &IrReadings) -> bool {
        let p = &self.parameters;
        let r = |i: usize| f64::from(readings[i]);
        let centre = r(2).min(r(3));
        centre >= p.cylinder_centre_min
            && (r(2) - r(3)).abs() <= p.cylinder_balance_max
            && r(1).max(r(4)) <= p.flank_ratio_max * centre
            && r(0).max(r(5)) < p.side_max_for_cylinder
    }

    /// The four signals from the raw readings and whether the gripper holds an object.
    pub fn perceive(&self, readings: &IrReadings, object_held: bool) -> Percepts {
        let p = &self.parameters;
        let r = |i: usize| f64::from(readings[i]);
        let cylinder = self.cylinder_pattern(readings);
        let front_max = readings[..6].iter().copied().max().map_or(0.0, f64::from);
        let wall = !cylinder && front_max >= p.wall_min;
        let ahead = r(2).max(r(3)) >= p.corner_min;
        let left = r(0).max(r(1)) >= p.corner_min;
        let right = r(4).max(r(5)) >= p.corner_min;
        let corner = !cylinder && ((ahead && (left || right)) || (left && right));
        Percepts {
            wall: bipolar(wall),
            cylinder: bipolar(cylinder && !object_held),
            corner: bipolar(corner),
            gripper: bipolar(object_held),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn perceive(readings: IrReadings, held: bool) -> Percepts {
        Perception::default().perceive(&readings, held)
    }

    #[test]
    fn nothing_near_is_all_absent() {
        let p = perceive([0; 8], false);
        assert_eq!(
            p,
            Percepts {
                wall: -1.0,
                cylinder: -1.0,
                corner: -1.0,
                gripper: -1.0
            }
        );
    }

    #[test]
    fn narrow_centred_pattern_is_a_cylinder_not_a_wall() {
        let p = perceive([0, 120, 820, 790, 90, 0, 0, 0], false);
        assert_eq!((p.cylinder, p.wall, p.corner), (1.0, -1.0, -1.0));
        // Off-centre: not centred between 2 and 3.
        let p = perceive([0, 300, 900, 200, 0, 0, 0, 0], false);
        assert_eq!(p.cylinder, -1.0);
    }

    #[test]
    fn wide_pattern_ahead_is_a_wall() {
        let p = perceive([0, 700, 850, 860, 690, 0, 0, 0], false);
        assert_eq!((p.cylinder, p.wall, p.corner), (-1.0, 1.0, 1.0));
        let side_wall = perceive([0, 0, 0, 0, 300, 650, 0, 0], false);
        assert_eq!((side_wall.wall, side_wall.corner), (1.0, -1.0));
    }

    #[test]
    fn walls_ahead_and_on_a_side_or_on_both_sides_are_a_corner() {
        assert_eq!(
            perceive([600, 200, 400, 350, 0, 0, 0, 0], false).corner,
            1.0
        );
        assert_eq!(perceive([500, 0, 0, 0, 0, 500, 0, 0], false).corner, 1.0);
        assert_eq!(perceive([0, 0, 0, 0, 0, 800, 0, 0], false).corner, -1.0);
    }

    #[test]
    fn gripper_status_follows_the_object_sensor_and_a_held_cylinder_is_not_sought() {
        let p = perceive([0, 120, 820, 790, 90, 0, 0, 0], true);
        assert_eq!((p.gripper, p.cylinder), (1.0, -1.0));
        assert_eq!(perceive([0; 8], true).gripper, 1.0);
    }
}
