//! Translation between the protocol's messages and what the commands use: a behaviour to and
//! from its wire value (the worker crate's mapping, re-exported), a server's genome as a genome
//! file or a re-evaluation candidate, a generation's statistics as a fitness point, and the
//! names printed for wire values. The only place in this crate that maps a protocol message to
//! its own types or back.

use evo::{Behaviour, GenomeFile, GenomeId, RunId};
use proto::v1 as pb;

pub use evolve_worker::wire::{behaviour_from_proto, behaviour_to_proto};

use crate::{plot::GenerationPoint, robust::Candidate};

/// The name printed for a wire behaviour ("unspecified" for unspecified or unknown values).
pub fn behaviour_name(value: i32) -> &'static str {
    behaviour_from_proto(value).map_or("unspecified", Behaviour::name)
}

/// The name printed for a wire run state ("unknown" for unspecified or unknown values).
pub fn run_state_name(value: i32) -> &'static str {
    match pb::RunState::try_from(value) {
        Ok(pb::RunState::Waiting) => "waiting",
        Ok(pb::RunState::Running) => "running",
        Ok(pb::RunState::Finished) => "finished",
        _ => "unknown",
    }
}

/// A run's id as the wire gives it.
pub fn run_id(run: &pb::Run) -> RunId {
    RunId(run.run_id)
}

/// A run id for a request (0, unset, for none).
pub fn run_id_to_proto(run: Option<RunId>) -> i64 {
    run.map_or(0, |id| id.0)
}

/// A genome from the server as a genome file of `behaviour`, with a note of where it came from.
pub fn genome_file(genome: pb::Genome, behaviour: Behaviour, note: String) -> GenomeFile {
    GenomeFile {
        fitness: genome.fitness,
        run_id: Some(genome.run_id),
        generation: Some(genome.generation),
        genome_id: Some(genome.genome_id),
        note: Some(note),
        ..GenomeFile::new(behaviour, genome.weights)
    }
}

/// A genome of a run's history as a candidate for re-evaluation.
pub fn candidate(genome: pb::Genome) -> Candidate {
    Candidate {
        genome_id: GenomeId(genome.genome_id),
        generation: genome.generation,
        weights: genome.weights,
        stored_fitness: genome.fitness.unwrap_or(f64::NAN),
    }
}

/// A generation's best and mean fitness as a point of the fitness curve.
pub fn generation_point(generation: &pb::GenerationSummary) -> GenerationPoint {
    GenerationPoint {
        generation: generation.generation,
        best: generation.best_fitness,
        mean: generation.mean_fitness,
    }
}
