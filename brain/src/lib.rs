//! Controllers of the simulated Khepera: the 6-5-2 networks (forward pass and backpropagation),
//! the basal ganglia selection model, salience and the selection rule. Pure and synchronous: no
//! I/O, no clock, no physics types.
//!
//! Where this crate chose a value the paper leaves open, the module docs say what and why:
//! - [`salience`]: raw saliences are scaled by 0.4 before the basal ganglia
//!   ([`salience::SalienceInput::DEFAULT`]), so the hand-picked sums stay in the model's range;
//! - [`selection`]: taken up below y_GPi 0.025, kept until 0.1 (the authors' Simulink values);
//! - [`backprop`]: batch gradient descent on `Σ (t − y)²`, seeded initial weights;
//! - [`cylinder_seek`]: the 15 training patterns and the default run (997 iterations).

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
