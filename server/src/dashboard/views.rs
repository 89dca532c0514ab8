//! The dashboard's JSON: the protocol's messages (what the user service answers) as the shapes
//! the page reads. A translation only, like `crate::wire`, one direction, no store access.

use proto::v1 as pb;
use serde::Serialize;

use crate::wire;

/// A run's row in the runs table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunView {
    pub run_id: i64,
    pub name: String,
    pub behaviour: String,
    pub state: &'static str,
    pub generation: u32,
    /// The run's budget of evolved generations.
    pub generations: u32,
    pub evolved_generations: u32,
    pub population: u32,
    pub trials_per_genome: u32,
    pub best_fitness: Option<f64>,
    pub mean_fitness: Option<f64>,
    pub jobs_done: u64,
    pub jobs_total: u64,
    pub generation_jobs_done: u64,
    pub generation_jobs_total: u64,
    pub selection_round: bool,
    pub output_genome_id: Option<i64>,
}

fn behaviour_name(value: i32) -> String {
    match wire::behaviour_from_wire(value) {
        Ok(Some(behaviour)) => behaviour.to_string(),
        _ => "unknown".to_owned(),
    }
}

fn state_name(value: i32) -> &'static str {
    match pb::RunState::try_from(value) {
        Ok(pb::RunState::Waiting) => "waiting",
        Ok(pb::RunState::Running) => "running",
        Ok(pb::RunState::Finished) => "finished",
        _ => "unknown",
    }
}

/// The row of `run`.
pub fn run(run: &pb::Run) -> RunView {
    let params = run.parameters.unwrap_or_default();
    RunView {
        run_id: run.run_id,
        name: run.name.clone(),
        behaviour: behaviour_name(params.behaviour),
        state: state_name(run.state),
        generation: run.generation,
        generations: params.generations,
        evolved_generations: run.evolved_generations,
        population: params.population,
        trials_per_genome: params.trials_per_genome,
        best_fitness: run.best_fitness,
        mean_fitness: run.mean_fitness,
        jobs_done: run.jobs_done,
        jobs_total: run.jobs_total,
        generation_jobs_done: run.generation_jobs_done,
        generation_jobs_total: run.generation_jobs_total,
        selection_round: run.selection_round,
        output_genome_id: run.output_genome_id,
    }
}

/// A worker seen within the last lease period.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WorkerView {
    pub worker_id: String,
    pub hostname: String,
    pub threads: u32,
    pub jobs_held: u32,
    pub jobs_done: u64,
}

/// A run's activity now: its evaluations per second and live workers (`crate::activity`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunActivityView {
    pub run_id: i64,
    pub evaluations_per_second: f64,
    pub live_workers: u32,
}

/// The live part of the status: workers, the evaluation rate, and each active run's share.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RatesView {
    pub workers: Vec<WorkerView>,
    pub evaluations_per_second: f64,
    /// The runs with any activity now (a run not listed has none).
    pub activity: Vec<RunActivityView>,
}

/// The whole status: every run, the workers, the rate, the runs' activity.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StatusView {
    pub runs: Vec<RunView>,
    #[serde(flatten)]
    pub rates: RatesView,
}

/// The status from `GetStatus`.
pub fn status(status: &pb::GetStatusResponse) -> StatusView {
    StatusView {
        runs: status.runs.iter().map(run).collect(),
        rates: rates(status),
    }
}

/// The workers, rate and runs' activity from `GetStatus`.
pub fn rates(status: &pb::GetStatusResponse) -> RatesView {
    RatesView {
        workers: status
            .workers
            .iter()
            .map(|w| WorkerView {
                worker_id: w.worker_id.clone(),
                hostname: w.hostname.clone(),
                threads: w.threads,
                jobs_held: w.jobs_held,
                jobs_done: w.jobs_done,
            })
            .collect(),
        evaluations_per_second: status.evaluations_per_second,
        activity: status
            .run_activity
            .iter()
            .map(|a| RunActivityView {
                run_id: a.run_id,
                evaluations_per_second: a.evaluations_per_second,
                live_workers: a.live_workers,
            })
            .collect(),
    }
}

/// One completed generation's statistics: a point of the fitness curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GenerationView {
    pub generation: u32,
    pub best_fitness: f64,
    pub mean_fitness: f64,
    pub worst_fitness: f64,
}

/// A run with its fitness curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HistoryView {
    pub run: RunView,
    pub generations: Vec<GenerationView>,
}

/// A genome: where it sits, its fitness, parents and (on its own page) its weights.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GenomeView {
    pub genome_id: i64,
    pub run_id: i64,
    pub generation: u32,
    pub index: u32,
    pub behaviour: String,
    pub fitness: Option<f64>,
    pub parent_ids: Vec<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<f64>>,
}

/// `genome`, with its weights when `weights`.
pub fn genome(genome: &pb::Genome, weights: bool) -> GenomeView {
    GenomeView {
        genome_id: genome.genome_id,
        run_id: genome.run_id,
        generation: genome.generation,
        index: genome.index,
        behaviour: behaviour_name(genome.behaviour),
        fitness: genome.fitness,
        parent_ids: genome.parent_ids.clone(),
        weights: weights.then(|| genome.weights.clone()),
    }
}

/// The history's run and curve.
pub fn history(history: &pb::RunHistory) -> HistoryView {
    HistoryView {
        run: history
            .run
            .as_ref()
            .map(run)
            .unwrap_or_else(|| run(&pb::Run::default())),
        generations: history
            .generations
            .iter()
            .map(|g| GenerationView {
                generation: g.generation,
                best_fitness: g.best_fitness,
                mean_fitness: g.mean_fitness,
                worst_fitness: g.worst_fitness,
            })
            .collect(),
    }
}

/// A generation's individuals, best first.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GenerationGenomesView {
    pub run: RunView,
    pub generation: u32,
    pub genomes: Vec<GenomeView>,
}

/// One genome's page: the genome with its weights and its run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GenomePageView {
    pub run: RunView,
    pub genome: GenomeView,
}
