//! Running one job: a pure translation from the wire's [`Job`] to the model crates' trial
//! functions (`sim::run_trial` for wall-seek and corner-seek fitness trials,
//! `forage::try_run_foraging` for salience foraging trials) and back to a [`JobResult`].
//! Stateless (everything comes from the job), no I/O, no clock: the same job gives the same bits
//! on any worker of the same build. Also which fitness trial scores a behaviour
//! ([`fitness_trial`]), the one such mapping of the workspace.
//!
//! Not the place for scheduling or networking ([`mod@crate::run`] does that). A job that cannot be
//! run (wrong genome length, a behaviour that has no fitness trial) is an [`ExecuteError`], never
//! a panic. A trial whose physics diverged is a result like any other: the fitness `sim` reports
//! and the termination `"diverged at step N"`.

use brain::SalienceWeights;
use brain::mlp::Mlp;
use evo::Behaviour;
use evo::behaviour::{MLP_GENOME_LENGTH, SALIENCE_GENOME_LENGTH};
use forage::{ForagingConfig, ForagingTermination};
use proto::v1::{FitnessTrial, ForagingSummary, ForagingTrial, Job, JobResult, job::Task};
use sim::{Termination, TrialBehaviour, TrialOptions};
use thiserror::Error;

use crate::wire::behaviour_from_proto;

/// Why a job cannot be run.
#[derive(Debug, Error, PartialEq)]
pub enum ExecuteError {
    #[error("job {job_id} has no task")]
    NoTask { job_id: i64 },
    #[error(
        "job {job_id}: behaviour {behaviour} has no fitness trial (only wall-seek and corner-seek)"
    )]
    NoFitnessTrial { job_id: i64, behaviour: String },
    #[error("job {job_id}: {what} has {actual} weights, expected {expected}")]
    WrongLength {
        job_id: i64,
        what: &'static str,
        expected: usize,
        actual: usize,
    },
    #[error("job {job_id}: {what} contains a non-finite weight")]
    NonFinite { job_id: i64, what: &'static str },
    #[error("job {job_id}: invalid trial: {reason}")]
    InvalidTrial { job_id: i64, reason: String },
    #[error("job {job_id}: the trial gave a non-finite fitness ({fitness})")]
    NonFiniteFitness { job_id: i64, fitness: f64 },
}

/// Runs `job` and returns its result (with the job's id and lease token).
pub fn execute(job: &Job) -> Result<JobResult, ExecuteError> {
    let job_id = job.job_id;
    let result = match &job.task {
        None => return Err(ExecuteError::NoTask { job_id }),
        Some(Task::FitnessTrial(trial)) => run_fitness_trial(job_id, job.seed, trial)?,
        Some(Task::ForagingTrial(trial)) => foraging_trial(job_id, job.seed, trial)?,
    };
    finished(job, result)
}

/// Runs `jobs` and returns their results in the same order, each what [`execute`] gives for it,
/// bit for bit: the fitness trials of one behaviour and length run side by side in one world
/// (`sim::run_trials_batched`, whose reports are the lone trials'), every other job alone.
pub fn execute_all(jobs: &[Job]) -> Vec<Result<JobResult, ExecuteError>> {
    let mut results: Vec<Option<Result<JobResult, ExecuteError>>> =
        jobs.iter().map(|_| None).collect();
    // Fitness trials ready to run, grouped by behaviour and length in the order they come: each
    // group's jobs by index in `jobs`, with their networks.
    type Group = (TrialBehaviour, TrialOptions, Vec<(usize, Mlp)>);
    let mut groups: Vec<Group> = Vec::new();
    for (index, job) in jobs.iter().enumerate() {
        let Some(Task::FitnessTrial(trial)) = &job.task else {
            results[index] = Some(execute(job));
            continue;
        };
        match fitness_trial_setup(job.job_id, trial) {
            Err(error) => results[index] = Some(Err(error)),
            Ok((behaviour, controller, options)) => {
                match groups
                    .iter_mut()
                    .find(|(b, o, _)| *b == behaviour && o.control_steps == options.control_steps)
                {
                    Some((_, _, members)) => members.push((index, controller)),
                    None => groups.push((behaviour, options, vec![(index, controller)])),
                }
            }
        }
    }
    for (behaviour, options, members) in groups {
        let trials: Vec<(&Mlp, u64)> = members
            .iter()
            .map(|(index, controller)| (controller, jobs[*index].seed))
            .collect();
        match sim::run_trials_batched(behaviour, &trials, &options) {
            Ok(reports) => {
                for ((index, _), report) in members.iter().zip(reports) {
                    results[*index] = Some(finished(&jobs[*index], fitness_result(&report)));
                }
            }
            Err(error) => {
                for (index, _) in &members {
                    results[*index] = Some(Err(ExecuteError::InvalidTrial {
                        job_id: jobs[*index].job_id,
                        reason: error.to_string(),
                    }));
                }
            }
        }
    }
    results
        .into_iter()
        .map(|result| result.expect("every job has a result"))
        .collect()
}

/// True when `next` runs in one world with `first` ([`execute_all`] steps them side by side):
/// both are fitness trials of the same behaviour and length.
pub fn run_together(first: &Job, next: &Job) -> bool {
    match (&first.task, &next.task) {
        (Some(Task::FitnessTrial(a)), Some(Task::FitnessTrial(b))) => {
            a.behaviour == b.behaviour && a.control_steps == b.control_steps
        }
        _ => false,
    }
}

/// A trial's result as the server takes it: refused if its fitness is not finite, otherwise
/// with the job's id and lease token.
fn finished(job: &Job, mut result: JobResult) -> Result<JobResult, ExecuteError> {
    if !result.fitness.is_finite() {
        return Err(ExecuteError::NonFiniteFitness {
            job_id: job.job_id,
            fitness: result.fitness,
        });
    }
    result.job_id = job.job_id;
    result.lease_token = job.lease_token.clone();
    Ok(result)
}

pub(crate) fn checked<'a>(
    job_id: i64,
    what: &'static str,
    weights: &'a [f64],
    expected: usize,
) -> Result<&'a [f64], ExecuteError> {
    if weights.len() != expected {
        return Err(ExecuteError::WrongLength {
            job_id,
            what,
            expected,
            actual: weights.len(),
        });
    }
    if weights.iter().any(|w| !w.is_finite()) {
        return Err(ExecuteError::NonFinite { job_id, what });
    }
    Ok(weights)
}

pub(crate) fn mlp(job_id: i64, what: &'static str, weights: &[f64]) -> Result<Mlp, ExecuteError> {
    let weights = checked(job_id, what, weights, MLP_GENOME_LENGTH)?;
    Mlp::from_weights(weights).map_err(|error| ExecuteError::InvalidTrial {
        job_id,
        reason: error.to_string(),
    })
}

pub(crate) fn termination_text(termination: Termination) -> String {
    match termination {
        Termination::Completed => "completed".to_owned(),
        Termination::Diverged { step } => format!("diverged at step {step}"),
    }
}

/// The fitness trial that scores genomes of `behaviour`: wall-seek and corner-seek have one;
/// cylinder-seek is trained by backpropagation and salience weights are scored by foraging
/// trials, so they have none. The one mapping from `evo::Behaviour` to `sim::TrialBehaviour`.
pub fn fitness_trial(behaviour: Behaviour) -> Option<TrialBehaviour> {
    match behaviour {
        Behaviour::WallSeek => Some(TrialBehaviour::WallSeek),
        Behaviour::CornerSeek => Some(TrialBehaviour::CornerSeek),
        Behaviour::CylinderSeek | Behaviour::Salience => None,
    }
}

fn run_fitness_trial(
    job_id: i64,
    seed: u64,
    trial: &FitnessTrial,
) -> Result<JobResult, ExecuteError> {
    let (behaviour, controller, options) = fitness_trial_setup(job_id, trial)?;
    let report = sim::run_trial(behaviour, &controller, seed, &options).map_err(|error| {
        ExecuteError::InvalidTrial {
            job_id,
            reason: error.to_string(),
        }
    })?;
    Ok(fitness_result(&report))
}

/// What a fitness trial job asks for: its behaviour, network and options, checked.
fn fitness_trial_setup(
    job_id: i64,
    trial: &FitnessTrial,
) -> Result<(TrialBehaviour, Mlp, TrialOptions), ExecuteError> {
    let behaviour = behaviour_from_proto(trial.behaviour)
        .and_then(fitness_trial)
        .ok_or_else(|| ExecuteError::NoFitnessTrial {
            job_id,
            behaviour: match proto::v1::Behaviour::try_from(trial.behaviour) {
                Ok(wire) => wire.as_str_name().to_owned(),
                Err(_) => format!("#{}", trial.behaviour),
            },
        })?;
    let controller = mlp(job_id, "the genome", &trial.weights)?;
    let options = TrialOptions {
        control_steps: if trial.control_steps == 0 {
            sim::trial::DEFAULT_CONTROL_STEPS
        } else {
            trial.control_steps
        },
        ..TrialOptions::default()
    };
    Ok((behaviour, controller, options))
}

fn fitness_result(report: &sim::TrialReport) -> JobResult {
    JobResult {
        fitness: report.fitness,
        steps: report.steps,
        termination: termination_text(report.termination),
        ..JobResult::default()
    }
}

fn foraging_trial(
    job_id: i64,
    seed: u64,
    trial: &ForagingTrial,
) -> Result<JobResult, ExecuteError> {
    let wall_seek = mlp(job_id, "the wall-seek genome", &trial.wall_seek_weights)?;
    let corner_seek = mlp(job_id, "the corner-seek genome", &trial.corner_seek_weights)?;
    let cylinder_seek = mlp(
        job_id,
        "the cylinder-seek network",
        &trial.cylinder_seek_weights,
    )?;
    let genome = checked(
        job_id,
        "the salience genome",
        &trial.salience_weights,
        SALIENCE_GENOME_LENGTH,
    )?;
    let salience =
        SalienceWeights::from_genome(genome).map_err(|error| ExecuteError::InvalidTrial {
            job_id,
            reason: error.to_string(),
        })?;
    // Unset (0) takes the foraging trial's default duration, as control_steps 0 does for
    // fitness trials.
    let duration = if trial.duration_seconds != 0.0 {
        trial.duration_seconds
    } else {
        forage::DEFAULT_DURATION_SECONDS
    };
    let config = ForagingConfig::salience_trial(
        [&wall_seek, &corner_seek, &cylinder_seek],
        salience,
        seed,
        duration,
    );
    let report = forage::try_run_foraging(&config).map_err(|error| ExecuteError::InvalidTrial {
        job_id,
        reason: error.to_string(),
    })?;
    let termination = match report.termination {
        ForagingTermination::Completed => "completed".to_owned(),
        ForagingTermination::Diverged => format!("diverged at step {}", report.steps),
    };
    Ok(JobResult {
        fitness: report.fitness,
        steps: u32::try_from(report.steps).unwrap_or(u32::MAX),
        termination,
        foraging: Some(ForagingSummary {
            cylinders_deposited: report.cylinders_deposited,
            last_deposit_seconds: report.last_deposit_seconds,
            behaviour_switches: report.behaviour_switches,
            none_fraction: report.none_fraction,
        }),
        ..JobResult::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall_seek_job(weights: Vec<f64>, seed: u64) -> Job {
        Job {
            job_id: 7,
            lease_token: "lease".to_owned(),
            seed,
            task: Some(Task::FitnessTrial(FitnessTrial {
                behaviour: proto::v1::Behaviour::WallSeek as i32,
                weights,
                control_steps: 300,
            })),
        }
    }

    fn genome() -> Vec<f64> {
        (0..40)
            .map(|i| ((i * 37 % 17) as f64 - 8.0) / 8.0)
            .collect()
    }

    #[test]
    fn only_wall_seek_and_corner_seek_have_a_fitness_trial() {
        assert_eq!(
            fitness_trial(Behaviour::WallSeek),
            Some(TrialBehaviour::WallSeek)
        );
        assert_eq!(
            fitness_trial(Behaviour::CornerSeek),
            Some(TrialBehaviour::CornerSeek)
        );
        assert_eq!(fitness_trial(Behaviour::CylinderSeek), None);
        assert_eq!(fitness_trial(Behaviour::Salience), None);
    }

    #[test]
    fn the_same_job_gives_the_same_bits() {
        let job = wall_seek_job(genome(), 42);
        let first = execute(&job).expect("runs");
        let second = execute(&job).expect("runs");
        assert_eq!(first.fitness.to_bits(), second.fitness.to_bits());
        assert_eq!(first, second);
        assert_eq!(first.job_id, 7);
        assert_eq!(first.lease_token, "lease");
        assert_eq!(first.steps, 300);
        assert!(first.foraging.is_none());
    }

    #[test]
    fn the_result_is_the_sim_trial() {
        let job = wall_seek_job(genome(), 9);
        let controller = Mlp::from_weights(&genome()).expect("40 weights");
        let options = TrialOptions {
            control_steps: 300,
            ..TrialOptions::default()
        };
        let report =
            sim::run_trial(TrialBehaviour::WallSeek, &controller, 9, &options).expect("trial");
        let result = execute(&job).expect("runs");
        assert_eq!(result.fitness.to_bits(), report.fitness.to_bits());
        assert_eq!(result.termination, termination_text(report.termination));
    }

    #[test]
    fn jobs_run_together_give_each_the_bits_it_gives_alone() {
        let job = |job_id: i64, behaviour: proto::v1::Behaviour, control_steps, scale: f64| Job {
            job_id,
            lease_token: format!("lease-{job_id}"),
            seed: 1000 + job_id as u64,
            task: Some(Task::FitnessTrial(FitnessTrial {
                behaviour: behaviour as i32,
                weights: genome()
                    .iter()
                    .enumerate()
                    .map(|(i, w)| w * scale + 0.01 * (i as f64) * (job_id as f64).sin())
                    .collect(),
                control_steps,
            })),
        };
        use proto::v1::Behaviour::{CornerSeek, Salience, WallSeek};
        let mut jobs: Vec<Job> = (1..=12)
            .map(|id| {
                let behaviour = if id % 3 == 0 { CornerSeek } else { WallSeek };
                // Two lengths of wall-seek trial, so groups split by length too.
                let steps = if id % 4 == 1 { 200 } else { 450 };
                job(id, behaviour, steps, 1.0 + id as f64 / 4.0)
            })
            .collect();
        // Jobs that fail, between the others: a short genome, a behaviour with no fitness
        // trial, an overlong trial, a job without a task.
        jobs.insert(3, wall_seek_job(vec![0.5; 39], 1));
        jobs.insert(6, job(40, Salience, 300, 1.0));
        jobs.insert(
            8,
            job(41, CornerSeek, sim::trial::MAX_CONTROL_STEPS + 1, 1.0),
        );
        jobs.push(Job {
            job_id: 42,
            ..Job::default()
        });
        let together = execute_all(&jobs);
        assert_eq!(together.len(), jobs.len());
        let mut ran = 0;
        for (job, result) in jobs.iter().zip(&together) {
            let alone = execute(job);
            assert_eq!(result, &alone, "job {}", job.job_id);
            if let (Ok(together), Ok(alone)) = (result, &alone) {
                assert_eq!(together.fitness.to_bits(), alone.fitness.to_bits());
                ran += 1;
            }
        }
        assert_eq!(ran, 12, "every good job ran");
        assert!(execute_all(&[]).is_empty());
    }

    #[test]
    fn a_diverged_trial_is_reported_not_an_error() {
        assert_eq!(termination_text(Termination::Completed), "completed");
        assert_eq!(
            termination_text(Termination::Diverged { step: 17 }),
            "diverged at step 17"
        );
    }

    #[test]
    fn bad_jobs_are_errors_not_panics() {
        let short = wall_seek_job(vec![0.5; 39], 1);
        assert!(matches!(
            execute(&short),
            Err(ExecuteError::WrongLength {
                expected: 40,
                actual: 39,
                ..
            })
        ));
        let mut nan = genome();
        nan[3] = f64::NAN;
        assert!(matches!(
            execute(&wall_seek_job(nan, 1)),
            Err(ExecuteError::NonFinite { .. })
        ));
        let mut salience = wall_seek_job(genome(), 1);
        if let Some(Task::FitnessTrial(trial)) = &mut salience.task {
            trial.behaviour = proto::v1::Behaviour::Salience as i32;
        }
        assert!(matches!(
            execute(&salience),
            Err(ExecuteError::NoFitnessTrial { .. })
        ));
        let mut unknown = wall_seek_job(genome(), 1);
        if let Some(Task::FitnessTrial(trial)) = &mut unknown.task {
            trial.behaviour = 99;
        }
        assert!(matches!(
            execute(&unknown),
            Err(ExecuteError::NoFitnessTrial { .. })
        ));
        let empty = Job {
            job_id: 3,
            ..Job::default()
        };
        assert_eq!(execute(&empty), Err(ExecuteError::NoTask { job_id: 3 }));
        let foraging = Job {
            job_id: 4,
            task: Some(Task::ForagingTrial(ForagingTrial {
                wall_seek_weights: genome(),
                corner_seek_weights: genome(),
                cylinder_seek_weights: genome(),
                salience_weights: vec![0.0; 24],
                duration_seconds: 10.0,
            })),
            ..Job::default()
        };
        assert!(matches!(
            execute(&foraging),
            Err(ExecuteError::WrongLength { expected: 25, .. })
        ));
    }

    #[test]
    fn a_foraging_job_is_the_forage_trial_and_repeats_bit_for_bit() {
        let salience = SalienceWeights::hand_picked().to_genome().to_vec();
        let job = Job {
            job_id: 11,
            lease_token: "f".to_owned(),
            seed: 5,
            task: Some(Task::ForagingTrial(ForagingTrial {
                wall_seek_weights: genome(),
                corner_seek_weights: genome(),
                cylinder_seek_weights: genome(),
                salience_weights: salience,
                duration_seconds: 4.0,
            })),
        };
        let first = execute(&job).expect("runs");
        let second = execute(&job).expect("runs");
        assert_eq!(first, second);
        assert_eq!(first.fitness.to_bits(), second.fitness.to_bits());
        let network = || Mlp::from_weights(&genome()).expect("mlp");
        let mut config = ForagingConfig::new(network(), network(), network());
        config.seed = 5;
        config.duration_seconds = 4.0;
        let report = forage::try_run_foraging(&config).expect("runs");
        assert_eq!(first.fitness.to_bits(), report.fitness.to_bits());
        assert_eq!(first.steps as usize, report.steps);
        let summary = first.foraging.expect("a foraging summary");
        assert_eq!(summary.behaviour_switches, report.behaviour_switches);
        assert_eq!(
            summary.none_fraction.to_bits(),
            report.none_fraction.to_bits()
        );
        assert_eq!(summary.cylinders_deposited, report.cylinders_deposited);
    }
}
