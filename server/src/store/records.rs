//! What the store reads and writes, as the coordinator's own types: runs with their progress,
//! generations' statistics, genomes, workers, leased jobs with their tasks, and submitted
//! results. No protobuf type appears here; `crate::wire` translates these to and from the wire.

use evo::run::RunState;
use evo::{Behaviour, GenomeId, JobId, RunId};

use crate::params::RunParams;

/// A run with its progress, as listed.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    pub run_id: RunId,
    pub name: String,
    pub params: RunParams,
    pub state: RunState,
    /// The generation being evaluated (or the last one).
    pub generation: u32,
    /// The best and mean fitness of the last completed evolved generation.
    pub best_fitness: Option<f64>,
    pub mean_fitness: Option<f64>,
    pub jobs_done: u64,
    pub jobs_total: u64,
    /// The jobs of the current generation (0 when it has none).
    pub generation_jobs_done: u64,
    pub generation_jobs_total: u64,
    /// The current generation is the run's selection round or its final.
    pub selection_round: bool,
    /// The genome the selection round (or its final) chose.
    pub output_genome_id: Option<GenomeId>,
    /// Generations evolved so far (the selection round and its final not counted).
    pub evolved_generations: u32,
}

/// A completed evolved generation's statistics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GenerationRecord {
    pub generation: u32,
    pub best_fitness: f64,
    pub mean_fitness: f64,
    pub worst_fitness: f64,
}

/// A stored genome.
#[derive(Clone, Debug, PartialEq)]
pub struct GenomeRecord {
    pub genome_id: GenomeId,
    pub run_id: RunId,
    pub generation: u32,
    /// Its place in its generation.
    pub index: u32,
    pub behaviour: Behaviour,
    pub weights: Vec<f64>,
    pub fitness: Option<f64>,
    /// An elite's or a selection candidate's one parent, a child's two.
    pub parents: Vec<GenomeId>,
}

/// A run's statistics per completed evolved generation and, on request, its evolved genomes.
#[derive(Clone, Debug, PartialEq)]
pub struct RunHistory {
    pub run: RunSummary,
    pub generations: Vec<GenerationRecord>,
    pub genomes: Vec<GenomeRecord>,
    /// Where the next page of genomes starts, when genomes are left after this page.
    pub next_genome_offset: Option<u64>,
}

/// A worker seen recently, with the jobs it holds now.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WorkerSeen {
    pub worker_id: String,
    pub hostname: String,
    pub threads: u32,
    pub last_seen_unix_ms: i64,
    pub jobs_held: u32,
    pub jobs_done: u64,
}

/// Counts of jobs by state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct JobCounts {
    pub pending: u64,
    pub leased: u64,
    pub done: u64,
}

/// A job a lease handed out: its id, the lease's token, its seed and everything its trial needs.
#[derive(Clone, Debug, PartialEq)]
pub struct LeasedJob {
    pub job_id: JobId,
    pub lease_token: String,
    pub seed: u64,
    pub task: TaskSpec,
}

/// What a job evaluates.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskSpec {
    /// A wall-seek or corner-seek fitness trial of one network.
    Fitness(FitnessTask),
    /// A foraging trial of a whole controller.
    Foraging(ForagingTask),
}

/// A fitness trial: the behaviour, the network's weights and the trial's length.
#[derive(Clone, Debug, PartialEq)]
pub struct FitnessTask {
    pub behaviour: Behaviour,
    pub weights: Vec<f64>,
    pub control_steps: u32,
}

/// A foraging trial: the four behaviours' networks and weights, and its duration.
#[derive(Clone, Debug, PartialEq)]
pub struct ForagingTask {
    pub wall_seek_weights: Vec<f64>,
    pub corner_seek_weights: Vec<f64>,
    pub cylinder_seek_weights: Vec<f64>,
    pub salience_weights: Vec<f64>,
    pub duration_seconds: f64,
}

/// One job's result as a worker submitted it.
#[derive(Clone, Debug, PartialEq)]
pub struct JobResult {
    pub job_id: JobId,
    pub lease_token: String,
    pub fitness: f64,
    pub steps: u32,
    pub termination: String,
    /// A foraging trial's summary (required for foraging trials).
    pub foraging: Option<ForagingSummary>,
}

/// What a foraging trial reports besides its fitness.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForagingSummary {
    pub cylinders_deposited: u32,
    pub last_deposit_seconds: f64,
    pub behaviour_switches: u32,
    pub none_fraction: f64,
}

/// Which of a run's genomes a history carries: `limit` of them (at least one), after skipping
/// `offset`, in generation then index order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GenomePage {
    pub offset: u64,
    pub limit: u64,
}

/// How long a registration may go unseen before it is retired: an hour, far past any lease.
pub const WORKER_RETENTION_MS: i64 = 60 * 60 * 1000;

/// What one clean-up did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RetiredWorkers {
    /// Registrations deleted (no job names them).
    pub deleted: u64,
    /// Registrations kept as provenance of the jobs they evaluated, their secrets dropped.
    pub revoked: u64,
}
