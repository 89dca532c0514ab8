//! The simulated Khepera I with its gripper turret, in numbers: body, wheels, IR sensor layout and
//! response curve, gripper rates and geometry, and the robot's pose and gripper state types.
//!
//! This module is pure geometry and arithmetic; it names no physics-engine type (see `world`).
//!
//! Choices (SPEC §1 \[choice\]):
//! - **Sensors 2 and 3 point ±10°** off the forward axis, as KiKS does (Webots and Enki point them
//!   straight ahead): the two front sensors then see a centred cylinder symmetrically.
//! - **A sensor is a cone of [`RAYS_PER_SENSOR`] rays** spread evenly over ±[`SENSOR_HALF_ANGLE`]
//!   (−15°, 0°, +15°) from the sensor's heading; the sensor reads the nearest hit.
//! - **Response curve**: linear, 1023 at 0 mm from the sensor to 0 at [`IR_RANGE`] (50 mm), as
//!   Webots' Khepera model: `reading = 1023 · (1 − d / 0.05)`. A sensor whose rays hit nothing within
//!   range reads exactly 0.
//! - **Noise**: Gaussian, standard deviation [`IR_NOISE_FRACTION`] (1 %) of 1023, added to a sensor
//!   that sees something; the sum is rounded to the nearest integer and clamped to 0..=1023.
//!   A sensor that sees nothing is not noised, so an open arena reads all zeros.

use std::f64::consts::PI;

use brain::body::{
    ArmPosition, FingerPosition, IR_MAX, IR_SENSOR_COUNT, METRES_PER_SECOND_PER_UNIT, MotorCommand,
};
use serde::{Deserialize, Serialize};

/// Radius of the robot's body (55 mm diameter disc).
pub const ROBOT_RADIUS: f64 = 0.0275;
/// Mass of the robot with its gripper turret, in kg.
pub const ROBOT_MASS: f64 = 0.08;
/// Distance between the two wheels.
pub const WHEEL_SEPARATION: f64 = 0.053;

/// Range of an IR sensor: beyond this distance it reads 0.
pub const IR_RANGE: f64 = 0.05;
/// Rays per sensor cone.
pub const RAYS_PER_SENSOR: usize = 3;
/// Half the opening angle of a sensor's cone (15°).
pub const SENSOR_HALF_ANGLE: f64 = 15.0 * PI / 180.0;
/// Standard deviation of the reading noise as a fraction of [`IR_MAX`].
pub const IR_NOISE_FRACTION: f64 = 0.01;

/// One IR sensor's mounting in the robot frame (x forward, y left).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorMount {
    /// Position in metres.
    pub x: f64,
    /// Position in metres.
    pub y: f64,
    /// Heading in radians, counter-clockwise from forward.
    pub heading: f64,
}

const fn mount(x_mm: f64, y_mm: f64, heading_degrees: f64) -> SensorMount {
    SensorMount {
        x: x_mm / 1000.0,
        y: y_mm / 1000.0,
        heading: heading_degrees * PI / 180.0,
    }
}

/// The 8 sensors in index order (SPEC §1 table; sensors 2 and 3 at ±10° as KiKS).
pub const SENSOR_MOUNTS: [SensorMount; IR_SENSOR_COUNT] = [
    mount(10.0, 24.0, 90.0),
    mount(19.0, 17.0, 45.0),
    mount(25.0, 6.0, 10.0),
    mount(25.0, -6.0, -10.0),
    mount(19.0, -17.0, -45.0),
    mount(10.0, -24.0, -90.0),
    mount(-24.0, -10.0, 180.0),
    mount(-24.0, 10.0, 180.0),
];

/// The ray directions of a sensor relative to its heading, in radians.
pub fn ray_offsets() -> [f64; RAYS_PER_SENSOR] {
    let mut offsets = [0.0; RAYS_PER_SENSOR];
    for (k, offset) in offsets.iter_mut().enumerate() {
        let t = k as f64 / (RAYS_PER_SENSOR - 1) as f64;
        *offset = -SENSOR_HALF_ANGLE + 2.0 * SENSOR_HALF_ANGLE * t;
    }
    offsets
}

/// The noiseless response curve: 1023 at 0 m, falling linearly to 0 at [`IR_RANGE`] and beyond.
pub fn ideal_reading(distance: f64) -> f64 {
    if !distance.is_finite() || distance >= IR_RANGE {
        0.0
    } else {
        f64::from(IR_MAX) * (1.0 - distance.max(0.0) / IR_RANGE)
    }
}

/// A reading from the nearest hit distance (None = nothing in range) and a standard normal draw.
pub fn noisy_reading(distance: Option<f64>, standard_normal: f64) -> u16 {
    match distance {
        None => 0,
        Some(d) if d >= IR_RANGE => 0,
        Some(d) => {
            let noisy = ideal_reading(d) + standard_normal * IR_NOISE_FRACTION * f64::from(IR_MAX);
            noisy.round().clamp(0.0, f64::from(IR_MAX)) as u16
        }
    }
}

/// Forward speed (m/s) and turn rate (rad/s, counter-clockwise) of a differential drive.
pub fn body_velocity(motors: MotorCommand) -> (f64, f64) {
    let motors = MotorCommand::clamped(motors.left, motors.right);
    let left = motors.left * METRES_PER_SECOND_PER_UNIT;
    let right = motors.right * METRES_PER_SECOND_PER_UNIT;
    ((left + right) / 2.0, (right - left) / WHEEL_SEPARATION)
}

/// Where the robot is: metres and radians (heading counter-clockwise from +x).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Radians, counter-clockwise from +x.
    pub heading: f64,
}

impl Pose {
    /// A pose from its parts.
    pub fn new(x: f64, y: f64, heading: f64) -> Pose {
        Pose { x, y, heading }
    }

    /// A point given in the robot frame (x forward, y left), in world coordinates.
    pub fn to_world(&self, local_x: f64, local_y: f64) -> [f64; 2] {
        let (sin, cos) = self.heading.sin_cos();
        [
            self.x + cos * local_x - sin * local_y,
            self.y + sin * local_x + cos * local_y,
        ]
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.heading.is_finite()
    }
}

/// Arm travel per second (0 = up, 1 = down): a full stroke takes 1 s.
pub const ARM_RATE: f64 = 1.0;
/// Finger travel per second (0 = open, 1 = closed): a full stroke takes 0.5 s.
pub const FINGER_RATE: f64 = 2.0;
/// The arm counts as down (its fingers at floor level) from this position.
pub const ARM_DOWN_THRESHOLD: f64 = 0.95;
/// Closing fingers grip a cylinder in reach when they pass this position; opening fingers let a
/// held cylinder go when they fall below it.
pub const FINGER_GRIP_THRESHOLD: f64 = 0.8;
/// The gripper point (the centre between the fingers) lies this far ahead of the robot's centre.
pub const GRIPPER_REACH: f64 = 0.042;
/// A cylinder is "in reach" (between the fingers) when its centre lies within this distance of the
/// gripper point.
pub const GRIPPER_TOLERANCE: f64 = 0.012;

/// The gripper's actuators and sensor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GripperState {
    /// 0 = up .. 1 = down; moves at [`ARM_RATE`] toward the commanded position.
    pub arm: f64,
    /// 0 = open .. 1 = closed; moves at [`FINGER_RATE`] toward the commanded position.
    pub fingers: f64,
    /// The object-present sensor: true while a cylinder is held, or while the arm is down
    /// (≥ [`ARM_DOWN_THRESHOLD`]) and a free cylinder is between the fingers.
    pub object_present: bool,
    /// Index (in the scenario's cylinder list) of the held cylinder.
    pub held: Option<usize>,
}

impl GripperState {
    /// Moves arm and fingers toward their commanded positions over `dt` seconds.
    pub fn actuate(&mut self, arm: ArmPosition, fingers: FingerPosition, dt: f64) {
        let arm_target = match arm {
            ArmPosition::Up => 0.0,
            ArmPosition::Down => 1.0,
        };
        let finger_target = match fingers {
            FingerPosition::Open => 0.0,
            FingerPosition::Closed => 1.0,
        };
        self.arm = approach(self.arm, arm_target, ARM_RATE * dt);
        self.fingers = approach(self.fingers, finger_target, FINGER_RATE * dt);
    }

    /// True when the arm is at floor level.
    pub fn arm_down(&self) -> bool {
        self.arm >= ARM_DOWN_THRESHOLD
    }
}

fn approach(value: f64, target: f64, max_step: f64) -> f64 {
    if (target - value).abs() <= max_step {
        target
    } else if target > value {
        value + max_step
    } else {
        value - max_step
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn response_curve_is_linear_from_1023_to_zero_at_50_mm() {
        assert_eq!(ideal_reading(0.0), 1023.0);
        assert!((ideal_reading(0.025) - 511.5).abs() < 1e-9);
        assert_eq!(ideal_reading(0.05), 0.0);
        assert_eq!(ideal_reading(0.2), 0.0);
        assert_eq!(noisy_reading(None, 3.0), 0);
        assert_eq!(noisy_reading(Some(0.0), 5.0), 1023);
        assert_eq!(noisy_reading(Some(0.025), 0.0), 512);
        // One standard deviation of noise is 10.23 units.
        assert_eq!(noisy_reading(Some(0.025), 1.0), 522);
    }

    #[test]
    fn sensor_layout_matches_spec_with_kiks_front_angles() {
        assert_eq!(SENSOR_MOUNTS[0].heading, PI / 2.0);
        assert!((SENSOR_MOUNTS[2].heading - 10f64.to_radians()).abs() < 1e-12);
        assert!((SENSOR_MOUNTS[3].heading + 10f64.to_radians()).abs() < 1e-12);
        assert_eq!(SENSOR_MOUNTS[6].x, -0.024);
        // Every sensor sits on or inside the body.
        for mount in SENSOR_MOUNTS {
            assert!(mount.x.hypot(mount.y) <= ROBOT_RADIUS);
        }
        let offsets = ray_offsets();
        assert!((offsets[0] + SENSOR_HALF_ANGLE).abs() < 1e-12);
        assert_eq!(offsets[1], 0.0);
    }

    #[test]
    fn differential_drive_kinematics() {
        let (v, w) = body_velocity(MotorCommand {
            left: 20.0,
            right: 20.0,
        });
        assert!((v - 0.16).abs() < 1e-12 && w == 0.0);
        let (v, w) = body_velocity(MotorCommand {
            left: -10.0,
            right: 10.0,
        });
        assert_eq!(v, 0.0);
        assert!((w - 0.16 / 0.053).abs() < 1e-12);
        // Out-of-range commands are clamped.
        assert_eq!(
            body_velocity(MotorCommand {
                left: 99.0,
                right: 99.0
            })
            .0,
            0.16
        );
    }

    #[test]
    fn gripper_moves_at_its_rates() {
        let mut gripper = GripperState::default();
        gripper.actuate(ArmPosition::Down, FingerPosition::Closed, 0.25);
        assert!((gripper.arm - 0.25).abs() < 1e-12);
        assert!((gripper.fingers - 0.5).abs() < 1e-12);
        gripper.actuate(ArmPosition::Down, FingerPosition::Closed, 1.0);
        assert_eq!((gripper.arm, gripper.fingers), (1.0, 1.0));
        assert!(gripper.arm_down());
        gripper.actuate(ArmPosition::Up, FingerPosition::Open, 0.1);
        assert!((gripper.arm - 0.9).abs() < 1e-12);
        assert!(!gripper.arm_down());
    }
}
