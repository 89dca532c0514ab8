//! What a genome encodes, and how long it is.

use std::{fmt, str::FromStr};

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Number of weights of an MLP genome (6-5-2, no biases).
pub const MLP_GENOME_LENGTH: usize = 40;
/// Number of salience weights: 5 channels × 5 inputs.
pub const SALIENCE_GENOME_LENGTH: usize = 25;

/// The evolved or trained parts of the controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Behaviour {
    WallSeek,
    CornerSeek,
    CylinderSeek,
    Salience,
}

impl Behaviour {
    pub const ALL: [Behaviour; 4] = [
        Behaviour::WallSeek,
        Behaviour::CornerSeek,
        Behaviour::CylinderSeek,
        Behaviour::Salience,
    ];

    /// The kebab-case name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Behaviour::WallSeek => "wall-seek",
            Behaviour::CornerSeek => "corner-seek",
            Behaviour::CylinderSeek => "cylinder-seek",
            Behaviour::Salience => "salience",
        }
    }

    /// How many genes a genome of this behaviour has.
    pub fn genome_length(self) -> usize {
        match self {
            Behaviour::Salience => SALIENCE_GENOME_LENGTH,
            _ => MLP_GENOME_LENGTH,
        }
    }
}

impl fmt::Display for Behaviour {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Error, PartialEq, Eq)]
#[error("unknown behaviour {0:?}; expected one of wall-seek, corner-seek, cylinder-seek, salience")]
pub struct UnknownBehaviour(pub String);

impl FromStr for Behaviour {
    type Err = UnknownBehaviour;

    fn from_str(text: &str) -> Result<Behaviour, UnknownBehaviour> {
        Behaviour::ALL
            .into_iter()
            .find(|b| b.name() == text)
            .ok_or_else(|| UnknownBehaviour(text.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_rejected() {
        for behaviour in Behaviour::ALL {
            assert_eq!(behaviour.name().parse::<Behaviour>(), Ok(behaviour));
        }
        assert!("wallseek".parse::<Behaviour>().is_err());
        assert_eq!(Behaviour::Salience.genome_length(), 25);
        assert_eq!(Behaviour::CornerSeek.genome_length(), 40);
    }
}
