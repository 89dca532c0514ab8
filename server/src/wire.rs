//! The one translation between the wire (`proto::v1`) and the coordinator's types: behaviours
//! and run states, run parameters (a request's unset fields take the defaults), runs and their
//! histories and activity, genomes, workers, leased jobs and submitted results. Validation of what a request
//! means (a run's parameters, a batch of results) is the store's and `params`'s; here only the
//! shapes change.

use evo::run::RunState;
use evo::{Behaviour, JobId, RunId};
use proto::v1 as pb;

use crate::{
    activity::RunActivity,
    error::{Error, Result},
    params::{RunOverrides, RunParams},
    store::{
        ForagingSummary, GenerationRecord, GenomeRecord, JobResult, LeasedJob, RunHistory,
        RunSummary, TaskSpec, WorkerSeen,
    },
};

/// The wire enum of a behaviour.
pub fn behaviour(behaviour: Behaviour) -> pb::Behaviour {
    match behaviour {
        Behaviour::WallSeek => pb::Behaviour::WallSeek,
        Behaviour::CornerSeek => pb::Behaviour::CornerSeek,
        Behaviour::CylinderSeek => pb::Behaviour::CylinderSeek,
        Behaviour::Salience => pb::Behaviour::Salience,
    }
}

/// A behaviour from its wire value; `None` for UNSPECIFIED, an error for an unknown value.
pub fn behaviour_from_wire(value: i32) -> Result<Option<Behaviour>> {
    match pb::Behaviour::try_from(value) {
        Ok(pb::Behaviour::Unspecified) => Ok(None),
        Ok(pb::Behaviour::WallSeek) => Ok(Some(Behaviour::WallSeek)),
        Ok(pb::Behaviour::CornerSeek) => Ok(Some(Behaviour::CornerSeek)),
        Ok(pb::Behaviour::CylinderSeek) => Ok(Some(Behaviour::CylinderSeek)),
        Ok(pb::Behaviour::Salience) => Ok(Some(Behaviour::Salience)),
        Err(_) => Err(Error::InvalidArgument(format!("unknown behaviour {value}"))),
    }
}

/// The wire form of a run's state.
pub fn run_state(state: RunState) -> pb::RunState {
    match state {
        RunState::Waiting => pb::RunState::Waiting,
        RunState::Running => pb::RunState::Running,
        RunState::Finished => pb::RunState::Finished,
    }
}

/// The wire form of run parameters.
pub fn params(params: &RunParams) -> pb::RunParameters {
    pb::RunParameters {
        behaviour: behaviour(params.behaviour) as i32,
        population: params.population,
        generations: params.generations,
        trials_per_genome: params.trials_per_genome,
        seed: params.seed,
        mutation_probability: params.mutation_probability,
        per_gene_mutation_rate: params.per_gene_mutation_rate,
        crossover_probability: params.crossover_probability,
        elites: params.elites,
        tournament_size: params.tournament_size,
        target_fitness: params.target_fitness,
        control_steps: params.control_steps,
        foraging_duration_seconds: params.foraging_duration_seconds,
        initial_range: params.initial_range,
        selection_candidates: params.selection_candidates,
        selection_trials: params.selection_trials,
        selection_in_foraging: params.selection_in_foraging,
        islands: params.islands,
        selection_finalists: params.selection_finalists,
        selection_final_trials: params.selection_final_trials,
    }
}

/// A request's parameters: zero fields take the behaviour's defaults; negative or NaN rates are
/// errors.
pub fn params_from_wire(wire: &pb::RunParameters) -> Result<RunParams> {
    let behaviour = behaviour_from_wire(wire.behaviour)?
        .ok_or_else(|| Error::InvalidArgument("parameters.behaviour is unspecified".into()))?;
    for (name, value) in [
        ("mutation_probability", wire.mutation_probability),
        ("per_gene_mutation_rate", wire.per_gene_mutation_rate),
        ("crossover_probability", wire.crossover_probability),
        ("foraging_duration_seconds", wire.foraging_duration_seconds),
        ("initial_range", wire.initial_range),
    ] {
        // Stored even when the run does not use it (foraging_duration_seconds of a fitness
        // run), so finite in every case.
        if !value.is_finite() || value < 0.0 {
            return Err(Error::InvalidArgument(format!(
                "invalid run parameters: {name} must be a finite non-negative number, got {value}"
            )));
        }
    }
    let nonzero_u32 = |v: u32| (v != 0).then_some(v);
    let nonzero_f64 = |v: f64| (v != 0.0).then_some(v);
    let overrides = RunOverrides {
        population: nonzero_u32(wire.population),
        generations: nonzero_u32(wire.generations),
        trials_per_genome: nonzero_u32(wire.trials_per_genome),
        seed: (wire.seed != 0).then_some(wire.seed),
        mutation_probability: nonzero_f64(wire.mutation_probability),
        per_gene_mutation_rate: nonzero_f64(wire.per_gene_mutation_rate),
        crossover_probability: nonzero_f64(wire.crossover_probability),
        elites: nonzero_u32(wire.elites),
        tournament_size: nonzero_u32(wire.tournament_size),
        target_fitness: wire.target_fitness,
        no_target: false,
        control_steps: nonzero_u32(wire.control_steps),
        foraging_duration_seconds: nonzero_f64(wire.foraging_duration_seconds),
        initial_range: nonzero_f64(wire.initial_range),
        selection_candidates: nonzero_u32(wire.selection_candidates),
        selection_trials: nonzero_u32(wire.selection_trials),
        selection_finalists: nonzero_u32(wire.selection_finalists),
        selection_final_trials: nonzero_u32(wire.selection_final_trials),
        selection_in_foraging: wire.selection_in_foraging.then_some(true),
        islands: nonzero_u32(wire.islands),
    };
    let params = overrides.apply(behaviour);
    params.validate()?;
    Ok(params)
}

/// A run id from the wire; 0 (unset) is none, a negative one an error (it would otherwise be
/// taken for "none" and answer for the newest run instead).
pub fn run_id_from_wire(value: i64) -> Result<Option<RunId>> {
    if value < 0 {
        return Err(Error::InvalidArgument(format!(
            "run_id {value} is negative; run ids are positive (0: the newest run of the behaviour)"
        )));
    }
    Ok((value > 0).then_some(RunId(value)))
}

/// A run id from the wire where one run must be named: 0 (unset) and negative ids are errors.
pub fn required_run_id(value: i64) -> Result<RunId> {
    if value <= 0 {
        return Err(Error::InvalidArgument(format!(
            "run_id {value} is not a run id; run ids are positive"
        )));
    }
    Ok(RunId(value))
}

/// The wire form of a run.
pub fn run(run: &RunSummary) -> pb::Run {
    pb::Run {
        run_id: run.run_id.0,
        name: run.name.clone(),
        parameters: Some(params(&run.params)),
        state: run_state(run.state) as i32,
        generation: run.generation,
        best_fitness: run.best_fitness,
        mean_fitness: run.mean_fitness,
        jobs_done: run.jobs_done,
        jobs_total: run.jobs_total,
        generation_jobs_done: run.generation_jobs_done,
        generation_jobs_total: run.generation_jobs_total,
        selection_round: run.selection_round,
        output_genome_id: run.output_genome_id.map(|id| id.0),
        evolved_generations: run.evolved_generations,
    }
}

/// The wire form of a generation's statistics.
pub fn generation(generation: &GenerationRecord) -> pb::GenerationSummary {
    pb::GenerationSummary {
        generation: generation.generation,
        best_fitness: generation.best_fitness,
        mean_fitness: generation.mean_fitness,
        worst_fitness: generation.worst_fitness,
    }
}

/// The wire form of a genome.
pub fn genome(genome: GenomeRecord) -> pb::Genome {
    pb::Genome {
        genome_id: genome.genome_id.0,
        run_id: genome.run_id.0,
        generation: genome.generation,
        behaviour: behaviour(genome.behaviour) as i32,
        weights: genome.weights,
        fitness: genome.fitness,
        index: genome.index,
        parent_ids: genome.parents.into_iter().map(|id| id.0).collect(),
    }
}

/// The wire form of a run's history.
pub fn history(history: RunHistory) -> pb::RunHistory {
    pb::RunHistory {
        run: Some(run(&history.run)),
        generations: history.generations.iter().map(generation).collect(),
        genomes: history.genomes.into_iter().map(genome).collect(),
        next_genome_offset: history.next_genome_offset,
    }
}

/// The wire form of one individual of an export: `genome` with its done trials, its weights
/// only when `include_weights`.
pub fn exported_individual(
    genome: GenomeRecord,
    trials: Vec<(u32, f64)>,
    include_weights: bool,
) -> pb::ExportedIndividual {
    let (trials_done, trial_fitnesses) = trials.into_iter().unzip();
    pb::ExportedIndividual {
        generation: genome.generation,
        index: genome.index,
        genome_id: genome.genome_id.0,
        fitness: genome.fitness,
        trial_fitnesses,
        trials_done,
        weights: if include_weights {
            genome.weights
        } else {
            Vec::new()
        },
    }
}

/// The wire form of a worker seen recently.
pub fn worker(worker: WorkerSeen) -> pb::WorkerInfo {
    pb::WorkerInfo {
        worker_id: worker.worker_id,
        hostname: worker.hostname,
        threads: worker.threads,
        last_seen_unix_ms: worker.last_seen_unix_ms,
        jobs_held: worker.jobs_held,
        jobs_done: worker.jobs_done,
    }
}

/// The wire form of a run's activity now.
pub fn run_activity(run_id: RunId, activity: &RunActivity) -> pb::RunActivity {
    pb::RunActivity {
        run_id: run_id.0,
        evaluations_per_second: activity.evaluations_per_second,
        live_workers: activity.live_workers,
    }
}

/// The wire form of a leased job.
pub fn job(job: LeasedJob) -> pb::Job {
    let task = match job.task {
        TaskSpec::Fitness(trial) => pb::job::Task::FitnessTrial(pb::FitnessTrial {
            behaviour: behaviour(trial.behaviour) as i32,
            weights: trial.weights,
            control_steps: trial.control_steps,
        }),
        TaskSpec::Foraging(trial) => pb::job::Task::ForagingTrial(pb::ForagingTrial {
            wall_seek_weights: trial.wall_seek_weights,
            corner_seek_weights: trial.corner_seek_weights,
            cylinder_seek_weights: trial.cylinder_seek_weights,
            salience_weights: trial.salience_weights,
            duration_seconds: trial.duration_seconds,
        }),
    };
    pb::Job {
        job_id: job.job_id.0,
        lease_token: job.lease_token,
        seed: job.seed,
        task: Some(task),
    }
}

/// The wire form of leased jobs.
pub fn jobs(jobs: Vec<LeasedJob>) -> Vec<pb::Job> {
    jobs.into_iter().map(job).collect()
}

/// A submitted result from the wire.
pub fn result_from_wire(result: pb::JobResult) -> JobResult {
    JobResult {
        job_id: JobId(result.job_id),
        lease_token: result.lease_token,
        fitness: result.fitness,
        steps: result.steps,
        termination: result.termination,
        foraging: result.foraging.map(|summary| ForagingSummary {
            cylinders_deposited: summary.cylinders_deposited,
            last_deposit_seconds: summary.last_deposit_seconds,
            behaviour_switches: summary.behaviour_switches,
            none_fraction: summary.none_fraction,
        }),
    }
}

/// Job ids from the wire.
pub fn job_ids_from_wire(ids: &[i64]) -> Vec<JobId> {
    ids.iter().copied().map(JobId).collect()
}

/// A hand-back's jobs with their lease tokens (`job_ids[i]` under `lease_tokens[i]`).
pub fn leases_from_wire(
    job_ids: &[i64],
    lease_tokens: Vec<String>,
) -> Result<Vec<(JobId, String)>> {
    if job_ids.len() != lease_tokens.len() {
        return Err(Error::InvalidArgument(format!(
            "{} job ids and {} lease tokens: each job is handed back under its lease token",
            job_ids.len(),
            lease_tokens.len()
        )));
    }
    Ok(job_ids
        .iter()
        .copied()
        .map(JobId)
        .zip(lease_tokens)
        .collect())
}

/// Job ids for the wire.
pub fn job_ids(ids: &[JobId]) -> Vec<i64> {
    ids.iter().map(|id| id.0).collect()
}
