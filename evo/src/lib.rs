//! Genomes and how they are evolved: the behaviour kinds and their genome lengths, the genome
//! file format shared by every tool, seed derivation, the genetic algorithm's operators, and a
//! run's life cycle ([`run`]: generations, jobs, statistics, the stop rule, the selection round),
//! the ids of runs, genomes and jobs ([`ids`]) and a lease's share of the pending jobs
//! ([`lease`]).
//! Pure and seeded: no I/O beyond (de)serialising a genome file's text.

pub mod behaviour;
pub mod ga;
pub mod genome_file;
pub mod ids;
pub mod lease;
pub mod run;
pub mod seed;

pub use behaviour::{Behaviour, UnknownBehaviour};
pub use ga::{GaError, GaParameters, Offspring, Parentage, initial_population, next_generation};
pub use genome_file::{GenomeFile, GenomeFileError};
pub use ids::{GenomeId, JobId, RunId};
pub use seed::derive_seed;
