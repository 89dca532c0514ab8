//! Controllers of the simulated Khepera: the 6-5-2 networks (forward pass and backpropagation),
//! the basal ganglia selection model, salience and the selection rule. Pure and synchronous: no
//! I/O, no clock, no physics types.

pub mod backprop;
pub mod basal_ganglia;
pub mod body;
pub mod cylinder_seek;
pub mod mlp;
pub mod salience;
pub mod selection;

pub use backprop::{Pattern, TrainingOptions, TrainingReport};
pub use basal_ganglia::{BasalGanglia, GprParameters, LoopVariant, NucleusOutputs, resting_gpi};
pub use body::{ArmPosition, FingerPosition, GripperCommand, IrReadings, MotorCommand};
pub use mlp::{Mlp, MlpError};
pub use salience::{Channel, ChannelInputs, SalienceInput, SalienceWeights};
pub use selection::{ActionSelector, SelectionThresholds};
