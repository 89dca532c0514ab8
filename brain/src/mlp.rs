//! The paper's 6-5-2 feed-forward network: sigmoid hidden and output units, no biases, 40 weights.
//!
//! Weight index order (the genome layout every part of evolve uses):
//! - `w[h * 6 + i]` for input `i` (0..6) → hidden unit `h` (0..5): indices 0..30;
//! - `w[30 + o * 5 + h]` for hidden unit `h` → output `o` (0 = left motor, 1 = right motor):
//!   indices 30..40.

use thiserror::Error;

use crate::body::{MAX_SPEED_UNITS, MotorCommand};

pub const INPUTS: usize = 6;
pub const HIDDEN: usize = 5;
pub const OUTPUTS: usize = 2;
/// Length of an MLP genome.
pub const WEIGHT_COUNT: usize = INPUTS * HIDDEN + HIDDEN * OUTPUTS;
/// Index of the first hidden → output weight.
pub const OUTPUT_WEIGHTS_START: usize = INPUTS * HIDDEN;

#[derive(Debug, Error, PartialEq)]
pub enum MlpError {
    #[error("an MLP genome has {WEIGHT_COUNT} weights, got {0}")]
    WrongLength(usize),
    #[error("weight {index} is not finite ({value})")]
    NotFinite { index: usize, value: f64 },
}

/// The logistic function.
pub fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// A 6-5-2 network with its 40 weights in the documented order.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    weights: [f64; WEIGHT_COUNT],
}

/// The activations of one forward pass (kept for backpropagation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Activations {
    pub hidden: [f64; HIDDEN],
    pub outputs: [f64; OUTPUTS],
}

impl Mlp {
    /// Builds a network from 40 finite weights.
    pub fn from_weights(weights: &[f64]) -> Result<Mlp, MlpError> {
        let weights: [f64; WEIGHT_COUNT] = weights
            .try_into()
            .map_err(|_| MlpError::WrongLength(weights.len()))?;
        if let Some((index, &value)) = weights.iter().enumerate().find(|(_, w)| !w.is_finite()) {
            return Err(MlpError::NotFinite { index, value });
        }
        Ok(Mlp { weights })
    }

    pub fn weights(&self) -> &[f64; WEIGHT_COUNT] {
        &self.weights
    }

    pub fn weights_mut(&mut self) -> &mut [f64; WEIGHT_COUNT] {
        &mut self.weights
    }

    /// The forward pass with every activation.
    pub fn activations(&self, inputs: &[f64; INPUTS]) -> Activations {
        let mut hidden = [0.0; HIDDEN];
        for (h, unit) in hidden.iter_mut().enumerate() {
            let row = &self.weights[h * INPUTS..(h + 1) * INPUTS];
            let sum: f64 = row.iter().zip(inputs).map(|(w, x)| w * x).sum();
            *unit = sigmoid(sum);
        }
        let mut outputs = [0.0; OUTPUTS];
        for (o, unit) in outputs.iter_mut().enumerate() {
            let start = OUTPUT_WEIGHTS_START + o * HIDDEN;
            let row = &self.weights[start..start + HIDDEN];
            let sum: f64 = row.iter().zip(&hidden).map(|(w, x)| w * x).sum();
            *unit = sigmoid(sum);
        }
        Activations { hidden, outputs }
    }

    /// The two outputs, each in (0, 1).
    pub fn forward(&self, inputs: &[f64; INPUTS]) -> [f64; OUTPUTS] {
        self.activations(inputs).outputs
    }

    /// Motor speeds for the given inputs: speed = (2·o − 1)·20 for the left and right output.
    pub fn motor_command(&self, inputs: &[f64; INPUTS]) -> MotorCommand {
        let [left, right] = self.forward(inputs);
        MotorCommand {
            left: (2.0 * left - 1.0) * MAX_SPEED_UNITS,
            right: (2.0 * right - 1.0) * MAX_SPEED_UNITS,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_weights_give_half_outputs_and_standstill() {
        let mlp = Mlp::from_weights(&[0.0; WEIGHT_COUNT]).unwrap();
        assert_eq!(mlp.forward(&[1.0; INPUTS]), [0.5, 0.5]);
        assert_eq!(mlp.motor_command(&[0.0; INPUTS]), MotorCommand::STOP);
    }

    #[test]
    fn index_order_is_hidden_major_then_output_major() {
        // Only input 2 → hidden 3 and hidden 3 → right output are non-zero.
        let mut weights = [0.0; WEIGHT_COUNT];
        weights[3 * INPUTS + 2] = 10.0;
        weights[OUTPUT_WEIGHTS_START + HIDDEN + 3] = 10.0;
        let mlp = Mlp::from_weights(&weights).unwrap();
        let mut inputs = [0.0; INPUTS];
        inputs[2] = 1.0;
        let activations = mlp.activations(&inputs);
        assert!(activations.hidden[3] > 0.99);
        assert_eq!(activations.outputs[0], 0.5);
        assert!(activations.outputs[1] > 0.99);
    }

    #[test]
    fn wrong_length_and_non_finite_genomes_are_rejected() {
        assert_eq!(
            Mlp::from_weights(&[0.0; 39]),
            Err(MlpError::WrongLength(39))
        );
        let mut weights = [0.0; WEIGHT_COUNT];
        weights[7] = f64::NAN;
        assert!(matches!(
            Mlp::from_weights(&weights),
            Err(MlpError::NotFinite { index: 7, .. })
        ));
    }
}
