//! The genome file: one JSON document per genome, written by `evolve-cli fetch-best` and read by
//! `replay`, `forage` and the pipeline.
//!
//! ```json
//! { "format": "evolve-genome/1", "behaviour": "corner-seek", "weights": [ ... 40 numbers ... ],
//!   "fitness": 1234.5, "run_id": 2, "generation": 8, "genome_id": 812, "note": "..." }
//! ```
//! Only `behaviour` and `weights` are required; the rest says where the genome came from.

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::behaviour::Behaviour;

/// The `format` tag of version 1 of the file.
pub const GENOME_FILE_FORMAT: &str = "evolve-genome/1";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenomeFile {
    #[serde(default = "default_format")]
    pub format: String,
    pub behaviour: Behaviour,
    pub weights: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fitness: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_id: Option<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generation: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub genome_id: Option<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

fn default_format() -> String {
    GENOME_FILE_FORMAT.to_owned()
}

#[derive(Debug, Error)]
pub enum GenomeFileError {
    #[error("cannot read genome file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot write genome file {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("genome file {path} is not valid JSON of format {GENOME_FILE_FORMAT}: {source}")]
    Parse {
        path: String,
        source: serde_json::Error,
    },
    #[error("genome file {path} has format {found:?}; this build reads {GENOME_FILE_FORMAT:?}")]
    Format { path: String, found: String },
    #[error("genome file {path}: a {behaviour} genome has {expected} weights, found {found}")]
    Length {
        path: String,
        behaviour: Behaviour,
        expected: usize,
        found: usize,
    },
    #[error("genome file {path}: weight {index} is not a finite number")]
    NotFinite { path: String, index: usize },
    #[error("genome file {path} holds a {found} genome, expected {expected}")]
    WrongBehaviour {
        path: String,
        expected: Behaviour,
        found: Behaviour,
    },
}

impl GenomeFile {
    /// A file for the given weights, with no provenance.
    pub fn new(behaviour: Behaviour, weights: Vec<f64>) -> GenomeFile {
        GenomeFile {
            format: default_format(),
            behaviour,
            weights,
            fitness: None,
            run_id: None,
            generation: None,
            genome_id: None,
            note: None,
        }
    }

    /// Parses and validates (format, length, finiteness) a genome from JSON text; `origin` names
    /// the source in error messages.
    pub fn from_json(text: &str, origin: &str) -> Result<GenomeFile, GenomeFileError> {
        let file: GenomeFile =
            serde_json::from_str(text).map_err(|source| GenomeFileError::Parse {
                path: origin.to_owned(),
                source,
            })?;
        file.validate(origin)?;
        Ok(file)
    }

    /// Checks the format tag, the length for the behaviour and that every weight is finite.
    pub fn validate(&self, origin: &str) -> Result<(), GenomeFileError> {
        if self.format != GENOME_FILE_FORMAT {
            return Err(GenomeFileError::Format {
                path: origin.to_owned(),
                found: self.format.clone(),
            });
        }
        let expected = self.behaviour.genome_length();
        if self.weights.len() != expected {
            return Err(GenomeFileError::Length {
                path: origin.to_owned(),
                behaviour: self.behaviour,
                expected,
                found: self.weights.len(),
            });
        }
        if let Some(index) = self.weights.iter().position(|w| !w.is_finite()) {
            return Err(GenomeFileError::NotFinite {
                path: origin.to_owned(),
                index,
            });
        }
        Ok(())
    }

    /// Reads and validates a genome file.
    pub fn read(path: &Path) -> Result<GenomeFile, GenomeFileError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| GenomeFileError::Read {
            path: origin.clone(),
            source,
        })?;
        GenomeFile::from_json(&text, &origin)
    }

    /// Reads a genome file and checks that it holds the expected behaviour.
    pub fn read_expecting(path: &Path, expected: Behaviour) -> Result<GenomeFile, GenomeFileError> {
        let file = GenomeFile::read(path)?;
        if file.behaviour != expected {
            return Err(GenomeFileError::WrongBehaviour {
                path: path.display().to_string(),
                expected,
                found: file.behaviour,
            });
        }
        Ok(file)
    }

    /// Pretty JSON text of the file.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a genome file always serialises")
    }

    /// Writes the file (pretty JSON, trailing newline).
    pub fn write(&self, path: &Path) -> Result<(), GenomeFileError> {
        std::fs::write(path, self.to_json() + "\n").map_err(|source| GenomeFileError::Write {
            path: path.display().to_string(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_genome_round_trips_through_json() {
        let mut file = GenomeFile::new(
            Behaviour::WallSeek,
            (0..40).map(|i| i as f64 / 7.0).collect(),
        );
        file.fitness = Some(1234.5);
        let parsed = GenomeFile::from_json(&file.to_json(), "test").unwrap();
        assert_eq!(parsed, file);
    }

    #[test]
    fn bad_files_get_precise_errors() {
        let short = r#"{"behaviour":"salience","weights":[1.0,2.0]}"#;
        assert!(matches!(
            GenomeFile::from_json(short, "x"),
            Err(GenomeFileError::Length {
                expected: 25,
                found: 2,
                ..
            })
        ));
        let unknown = r#"{"behaviour":"dance","weights":[]}"#;
        assert!(matches!(
            GenomeFile::from_json(unknown, "x"),
            Err(GenomeFileError::Parse { .. })
        ));
        let format = r#"{"format":"other/9","behaviour":"salience","weights":[]}"#;
        assert!(matches!(
            GenomeFile::from_json(format, "x"),
            Err(GenomeFileError::Format { .. })
        ));
    }
}
