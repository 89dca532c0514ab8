//! Controllers of the simulated Khepera: the 6-5-2 networks (forward pass and backpropagation),
//! the basal ganglia selection model, salience, motivation, perception and the fixed action
//! patterns. Pure and synchronous: no I/O, no clock, no physics types.

pub mod body;
pub mod mlp;

pub use body::{ArmPosition, FingerPosition, GripperCommand, IrReadings, MotorCommand};
pub use mlp::{Mlp, MlpError};
