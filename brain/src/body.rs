//! The robot's body as the controllers see it: IR readings in, motor and gripper commands out.
//! Shared by the controllers (this crate) and the physics (`sim`), so both speak the same units.

use serde::{Deserialize, Serialize};

/// Number of IR proximity sensors (0–5 face front, 6–7 face back).
pub const IR_SENSOR_COUNT: usize = 8;
/// The highest raw IR reading (closest).
pub const IR_MAX: u16 = 1023;
/// A raw reading above this counts as "obstacle" for the networks' binary inputs (th_c).
pub const IR_BINARY_THRESHOLD: u16 = 750;
/// The controllers' input sensors: 0–5.
pub const NETWORK_INPUT_SENSORS: usize = 6;
/// Motor commands are clamped to ±this many speed units.
pub const MAX_SPEED_UNITS: f64 = 20.0;
/// One speed unit in metres per second (8 mm/s).
pub const METRES_PER_SECOND_PER_UNIT: f64 = 0.008;

/// Raw readings of the 8 IR sensors, 0..=1023, higher = closer.
pub type IrReadings = [u16; IR_SENSOR_COUNT];

/// Binarises sensors 0–5 at [`IR_BINARY_THRESHOLD`]: the networks' inputs.
pub fn binary_inputs(readings: &IrReadings) -> [f64; NETWORK_INPUT_SENSORS] {
    let mut inputs = [0.0; NETWORK_INPUT_SENSORS];
    for (input, &reading) in inputs.iter_mut().zip(readings.iter()) {
        *input = if reading > IR_BINARY_THRESHOLD {
            1.0
        } else {
            0.0
        };
    }
    inputs
}

/// Wheel speeds in speed units (±20 = ±160 mm/s). Positive drives forward.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MotorCommand {
    pub left: f64,
    pub right: f64,
}

impl MotorCommand {
    /// Both wheels stopped.
    pub const STOP: MotorCommand = MotorCommand {
        left: 0.0,
        right: 0.0,
    };

    /// Builds a command, clamping each wheel to ±[`MAX_SPEED_UNITS`] (NaN becomes 0).
    pub fn clamped(left: f64, right: f64) -> MotorCommand {
        let clamp = |v: f64| {
            if v.is_nan() {
                0.0
            } else {
                v.clamp(-MAX_SPEED_UNITS, MAX_SPEED_UNITS)
            }
        };
        MotorCommand {
            left: clamp(left),
            right: clamp(right),
        }
    }
}

/// Where the gripper arm is commanded to be.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ArmPosition {
    #[default]
    Up,
    Down,
}

/// Where the gripper fingers are commanded to be.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum FingerPosition {
    #[default]
    Open,
    Closed,
}

/// A gripper command: the target arm and finger positions (the physics moves them over time).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct GripperCommand {
    pub arm: ArmPosition,
    pub fingers: FingerPosition,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binarisation_uses_a_strict_threshold_on_the_front_six_sensors() {
        let readings = [751, 750, 0, 1023, 749, 900, 1023, 1023];
        assert_eq!(binary_inputs(&readings), [1.0, 0.0, 0.0, 1.0, 0.0, 1.0]);
    }

    #[test]
    fn motor_commands_are_clamped_and_nan_stops() {
        let command = MotorCommand::clamped(35.0, f64::NAN);
        assert_eq!(
            command,
            MotorCommand {
                left: 20.0,
                right: 0.0
            }
        );
    }
}
