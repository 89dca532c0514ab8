//! The perceptual sub-systems (SPEC §8): wall-detect, cylinder-detect, corner-detect and
//! gripper-status, each +1 (present) or −1 (absent) per control step, computed from the raw IR
//! readings and the gripper's object sensor.
//!
//! Not motivation and not salience: only the four bipolar signals.
//!
//! \[choice\] rules, on the raw readings r0..r5 of the front sensors (0 = left side, 2 and 3 ahead,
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
//! - **wall-detect**: something wide is near: at least `wall_sensors_min` (2) front sensors read
//!   at least `wall_min` and the pattern is not the cylinder pattern above (a cylinder is not a
//!   wall). A loose cylinder seen off-centre lights one sensor; a wall followed at the binary
//!   range lights two on its side (probed: r4 ≈ 610, r5 ≈ 800 at 35 mm), one met head-on four. A cylinder held in the
//!   gripper sits between the fingers and is not seen as a wall either way.
//! - **corner-detect**: a wall ahead and another on a side. Ahead means both central sensors
//!   read at least `corner_ahead_min` about equally (`min(r2, r3) ≥ corner_balance_min ·
//!   max(r2, r3)`: a surface square to the heading); a side means a 90° sensor (r0 or r5) reads at
//!   least `corner_side_min`; and the pattern is not the cylinder pattern. The ±45° sensors are not
//!   used: a plain wall met head-on lights both of them (probed: r1 = r4 ≈ 530 at 40 mm), and a
//!   plain wall met obliquely lights the front and a side sensor, but then r2 and r3 differ by a
//!   third or more (probed at 45°: 590 / 850), so the balance test rejects it.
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

/// The \[choice\] thresholds of the detection rules (raw IR units, 0..1023).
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
    /// A front reading at least this counts towards wall-detect.
    pub wall_min: f64,
    /// At least this many front sensors at `wall_min` (and not the cylinder pattern) are a wall.
    pub wall_sensors_min: usize,
    /// Both central sensors at least this: a wall ahead (for corner-detect).
    pub corner_ahead_min: f64,
    /// min(r2, r3) / max(r2, r3) at least this: the wall ahead is square to the heading.
    pub corner_balance_min: f64,
    /// A 90° side sensor (r0 or r5) at least this: a wall alongside (for corner-detect).
    pub corner_side_min: f64,
}

impl Default for PerceptionParameters {
    /// Defaults, from readings probed in the simulated arena (robot centre to object):
    /// - a 25 mm cylinder centred ahead reads r2 ≈ r3 ≈ 914 at 42 mm, 755 at 50 mm, 557 at 60 mm
    ///   and nothing on r1 or r4; the gripper takes a cylinder whose centre is within 12 mm of
    ///   the point 42 mm ahead, so cylinder-detect starts at 730 (≈ 51 mm): a detected cylinder is
    ///   one the pickup can grasp, even after its short reverse (probed: grasped from 50 mm,
    ///   missed from 52 mm with a 3.5 mm reverse). Off-centre by 10 mm, only one central sensor sees it (0 / 930),
    ///   hence the balance limit of 350;
    /// - a wall met head-on lights r1 and r4 at about 70 % of r2 and r3 (300 / 512 at 50 mm), so
    ///   flanks up to 50 % of the centre still count as narrow;
    /// - a wall counts from two readings of 400 (≈ 27 mm gap between body and wall head-on);
    /// - a wall being followed reads ≈ 750–900 on its side sensor, and the next wall ahead reads
    ///   r2 ≈ r3 ≈ 300 at 60 mm: corner-detect then fires before the robot touches it.
    fn default() -> Self {
        PerceptionParameters {
            cylinder_centre_min: 730.0,
            cylinder_balance_max: 350.0,
            flank_ratio_max: 0.5,
            side_max_for_cylinder: 300.0,
            wall_min: 400.0,
            wall_sensors_min: 2,
            corner_ahead_min: 300.0,
            corner_balance_min: 0.8,
            corner_side_min: 600.0,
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
        let near = readings[..6]
            .iter()
            .filter(|&&r| f64::from(r) >= p.wall_min)
            .count();
        let wall = !cylinder && near >= p.wall_sensors_min;
        let (near, far) = (r(2).max(r(3)), r(2).min(r(3)));
        let ahead = far >= p.corner_ahead_min && far >= p.corner_balance_min * near;
        let side = r(0).max(r(5)) >= p.corner_side_min;
        let corner = !cylinder && ahead && side;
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
    fn narrow_centred_pattern_in_reach_is_a_cylinder_not_a_wall() {
        // A cylinder centred ahead at 42 mm and 50 mm.
        for readings in [[0, 0, 914, 907, 0, 0, 0, 0], [0, 0, 755, 749, 0, 0, 0, 0]] {
            let p = perceive(readings, false);
            assert_eq!((p.cylinder, p.wall, p.corner), (1.0, -1.0, -1.0));
        }
        // Too far for the gripper (60 mm): not yet a cylinder to pick up; a wall-like reading.
        assert_eq!(perceive([0, 0, 557, 550, 0, 0, 0, 0], false).cylinder, -1.0);
        // Off-centre by 10 mm: only sensor 3 sees it.
        assert_eq!(perceive([0, 0, 0, 930, 0, 0, 0, 0], false).cylinder, -1.0);
    }

    #[test]
    fn wide_pattern_ahead_is_a_wall_not_a_cylinder() {
        // Head-on wall at 35 mm and 45 mm: the ±45° sensors see it too.
        for readings in [
            [0, 654, 820, 816, 652, 0, 0, 0],
            [0, 418, 615, 610, 415, 0, 0, 0],
        ] {
            let p = perceive(readings, false);
            assert_eq!((p.cylinder, p.wall), (-1.0, 1.0));
        }
        assert_eq!(perceive([0, 0, 0, 0, 0, 0, 0, 0], false).wall, -1.0);
        assert_eq!(perceive([0, 0, 0, 0, 134, 391, 0, 0], false).wall, -1.0);
        // A loose cylinder off-centre (one sensor) is not a wall.
        assert_eq!(perceive([0, 0, 0, 930, 0, 0, 0, 0], false).wall, -1.0);
        assert_eq!(perceive([0, 0, 0, 0, 700, 0, 0, 0], false).wall, -1.0);
    }

    #[test]
    fn a_wall_ahead_with_one_alongside_is_a_corner() {
        // Lower-left corner, robot 40 mm from both walls, facing the wall ahead with the other on
        // the right (heading 270°) or the left (200°), or facing into the corner (225°).
        for readings in [
            [0, 536, 718, 713, 533, 690, 0, 0],
            [744, 662, 628, 733, 678, 214, 0, 0],
            [655, 728, 627, 636, 720, 636, 0, 0],
        ] {
            let p = perceive(readings, true);
            assert_eq!((p.corner, p.wall), (1.0, 1.0), "{readings:?}");
        }
    }

    #[test]
    fn a_plain_wall_head_on_oblique_or_alongside_is_not_a_corner() {
        for readings in [
            [0, 536, 718, 713, 533, 0, 0, 0],
            [0, 772, 923, 918, 770, 0, 0, 0],
            [0, 0, 590, 850, 928, 889, 0, 0],
            [0, 142, 633, 724, 690, 219, 0, 0],
            [0, 0, 0, 0, 725, 903, 0, 0],
        ] {
            let p = perceive(readings, true);
            assert_eq!((p.corner, p.wall), (-1.0, 1.0), "{readings:?}");
        }
    }

    #[test]
    fn gripper_status_follows_the_object_sensor_and_a_held_cylinder_is_not_sought() {
        let p = perceive([0, 0, 914, 907, 0, 0, 0, 0], true);
        assert_eq!((p.gripper, p.cylinder), (1.0, -1.0));
        assert_eq!(perceive([0; 8], true).gripper, 1.0);
    }
}
