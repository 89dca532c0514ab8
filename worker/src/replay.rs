//! The dashboard's replays, on the worker's side: a replay is one trial of a stored genome run
//! again with its per-step trace recorded ([`trace_document`], pure: the same replay gives the
//! same document on any worker of the same build), and [`serve_replays`] leases them from the
//! coordinator's `ReplayService`, runs each on a blocking thread beside the trial pool and sends
//! the document back.
//!
//! Not the place for job results: a replay changes nothing the coordinator stores about its run.
//! The document's format (`evolve-replay/1`) is what the dashboard's page draws; the coordinator
//! checks its envelope and relays it unchanged.

use std::time::Duration;

use brain::SalienceWeights;
use evo::behaviour::SALIENCE_GENOME_LENGTH;
use forage::{ForagingConfig, ForagingTermination};
use proto::v1::{
    FitnessTrial, ForagingTrial, Job, LeaseReplayRequest, ReplayJob, SubmitReplayRequest,
    job::Task, replay_service_client::ReplayServiceClient,
};
use serde::Serialize;
use sim::{Scenario, TrialOptions, robot::SENSOR_MOUNTS};
use tonic::{service::interceptor::InterceptedService, transport::Channel};

use crate::{
    connect::{AuthInterceptor, ClientConfig},
    execute::{ExecuteError, checked, fitness_trial, mlp, termination_text},
    wire::behaviour_from_proto,
};

/// The format name the document carries.
pub const REPLAY_FORMAT: &str = "evolve-replay/1";

/// How long a `LeaseReplay` call is held open by the coordinator.
const LEASE_WAIT_MS: u32 = 5000;
/// How long to wait before asking again after a failed call.
const RETRY_DELAY: Duration = Duration::from_secs(2);
/// Deadline of one call (the long poll plus margin).
const CALL_TIMEOUT: Duration = Duration::from_secs(15);

/// The behaviour channels of a foraging trial, in the basal ganglia's order (the ethogram's
/// rows 1–5).
const CHANNELS: [&str; 5] = [
    "cylinder-seek",
    "cylinder-pickup",
    "wall-seek",
    "corner-seek",
    "cylinder-deposit",
];

/// A replay's trace as the dashboard draws it.
#[derive(Debug, Serialize)]
pub struct ReplayDocument {
    pub format: &'static str,
    /// `fitness` (a wall-seek or corner-seek trial) or `foraging`.
    pub kind: &'static str,
    pub behaviour: String,
    /// The trial's seed, in decimal (a u64 does not fit a JavaScript number).
    pub seed: String,
    pub fitness: f64,
    pub termination: String,
    /// Control steps the trial ran.
    pub steps: u64,
    pub arena: Arena,
    pub robot_radius: f64,
    /// Each IR sensor's direction from the robot's heading, radians (index order).
    pub sensor_angles: Vec<f64>,
    /// The behaviour channels' names (foraging trials; empty otherwise).
    pub channels: Vec<&'static str>,
    /// Evenly spaced steps of the trial, the first and the last always among them.
    pub frames: Vec<Frame>,
}

/// The arena: its inner size, its walls as rotated rectangles and its cylinders where they start.
#[derive(Debug, Serialize)]
pub struct Arena {
    pub width: f64,
    pub height: f64,
    /// `[centre x, centre y, half width, half height, angle]`, metres and radians.
    pub walls: Vec<[f64; 5]>,
    /// `[x, y, radius]`, metres.
    pub cylinders: Vec<[f64; 3]>,
}

/// One step: the robot's pose at its start and what the controller saw and did.
#[derive(Debug, Serialize)]
pub struct Frame {
    /// Seconds from the start.
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    /// The 8 IR readings (0–1023; empty in a foraging trial, whose trace keeps the percepts).
    pub ir: Vec<u16>,
    pub left: f64,
    pub right: f64,
    /// Fitness trials: touching a wall or cylinder.
    pub collision: bool,
    /// Foraging trials: the selected channel (index into `channels`), none when nothing is.
    pub selected: Option<usize>,
    /// Foraging trials: each channel's salience.
    pub saliences: Vec<f64>,
}

fn arena(scenario: &Scenario) -> Arena {
    Arena {
        width: scenario.width,
        height: scenario.height,
        walls: scenario
            .walls
            .iter()
            .map(|w| {
                [
                    w.centre[0],
                    w.centre[1],
                    w.half_extents[0],
                    w.half_extents[1],
                    w.angle,
                ]
            })
            .collect(),
        cylinders: scenario
            .cylinders
            .iter()
            .map(|c| [c.x, c.y, c.radius])
            .collect(),
    }
}

/// The indices of at most `max_frames` evenly spaced steps of `steps`, first and last included.
fn kept_steps(steps: usize, max_frames: u32) -> Vec<usize> {
    let max = (max_frames as usize).max(2);
    if steps <= max {
        return (0..steps).collect();
    }
    (0..max).map(|k| k * (steps - 1) / (max - 1)).collect()
}

/// Runs `job`'s trial with its trace recorded and returns the document of at most `max_frames`
/// steps.
pub fn trace_document(job: &Job, max_frames: u32) -> Result<ReplayDocument, ExecuteError> {
    match &job.task {
        None => Err(ExecuteError::NoTask { job_id: job.job_id }),
        Some(Task::FitnessTrial(trial)) => {
            fitness_document(job.job_id, job.seed, trial, max_frames)
        }
        Some(Task::ForagingTrial(trial)) => {
            foraging_document(job.job_id, job.seed, trial, max_frames)
        }
    }
}

fn fitness_document(
    job_id: i64,
    seed: u64,
    trial: &FitnessTrial,
    max_frames: u32,
) -> Result<ReplayDocument, ExecuteError> {
    let wire_behaviour = behaviour_from_proto(trial.behaviour);
    let behaviour =
        wire_behaviour
            .and_then(fitness_trial)
            .ok_or_else(|| ExecuteError::NoFitnessTrial {
                job_id,
                behaviour: format!("#{}", trial.behaviour),
            })?;
    let controller = mlp(job_id, "the genome", &trial.weights)?;
    let options = TrialOptions {
        control_steps: if trial.control_steps == 0 {
            sim::trial::DEFAULT_CONTROL_STEPS
        } else {
            trial.control_steps
        },
        record_trace: true,
        // The job's own stepping, so the replay's fitness is the stored one, bit for bit.
        ..TrialOptions::default()
    };
    let report = sim::run_trial(behaviour, &controller, seed, &options).map_err(|error| {
        ExecuteError::InvalidTrial {
            job_id,
            reason: error.to_string(),
        }
    })?;
    let trace = report.trace.clone().unwrap_or_default();
    let frames = kept_steps(trace.len(), max_frames)
        .into_iter()
        .map(|k| {
            let step = &trace[k];
            Frame {
                t: step.time,
                x: step.pose.x,
                y: step.pose.y,
                heading: step.pose.heading,
                ir: step.ir.to_vec(),
                left: step.motors.left,
                right: step.motors.right,
                collision: step.in_collision,
                selected: None,
                saliences: Vec::new(),
            }
        })
        .collect();
    Ok(ReplayDocument {
        format: REPLAY_FORMAT,
        kind: "fitness",
        behaviour: wire_behaviour.map_or_else(String::new, |b| b.to_string()),
        seed: seed.to_string(),
        fitness: report.fitness,
        termination: termination_text(report.termination),
        steps: u64::from(report.steps),
        arena: arena(&sim::trial::scenario_for(behaviour)),
        robot_radius: sim::robot::ROBOT_RADIUS,
        sensor_angles: SENSOR_MOUNTS.iter().map(|m| m.heading).collect(),
        channels: Vec::new(),
        frames,
    })
}

fn foraging_document(
    job_id: i64,
    seed: u64,
    trial: &ForagingTrial,
    max_frames: u32,
) -> Result<ReplayDocument, ExecuteError> {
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
    let duration = if trial.duration_seconds != 0.0 {
        trial.duration_seconds
    } else {
        forage::DEFAULT_DURATION_SECONDS
    };
    let mut config = ForagingConfig::salience_trial(
        [&wall_seek, &corner_seek, &cylinder_seek],
        salience,
        seed,
        duration,
    );
    config.record_trace = true;
    let report = forage::try_run_foraging(&config).map_err(|error| ExecuteError::InvalidTrial {
        job_id,
        reason: error.to_string(),
    })?;
    let termination = match report.termination {
        ForagingTermination::Completed => "completed".to_owned(),
        ForagingTermination::Diverged => format!("diverged at step {}", report.steps),
    };
    let trace = report.trace.clone().unwrap_or_default();
    let frames = kept_steps(trace.len(), max_frames)
        .into_iter()
        .map(|k| {
            let step = &trace[k];
            Frame {
                t: step.time,
                x: step.x,
                y: step.y,
                heading: step.heading,
                ir: Vec::new(),
                left: step.left,
                right: step.right,
                collision: false,
                selected: step.selected,
                saliences: step.saliences.to_vec(),
            }
        })
        .collect();
    Ok(ReplayDocument {
        format: REPLAY_FORMAT,
        kind: "foraging",
        behaviour: evo::Behaviour::Salience.to_string(),
        seed: seed.to_string(),
        fitness: report.fitness,
        termination,
        steps: report.steps as u64,
        arena: arena(&config.scenario),
        robot_radius: sim::robot::ROBOT_RADIUS,
        sensor_angles: SENSOR_MOUNTS.iter().map(|m| m.heading).collect(),
        channels: CHANNELS.to_vec(),
        frames,
    })
}

/// What a replay gives back: the document as JSON, or why it could not be run.
fn run_replay(replay: &ReplayJob) -> SubmitReplayRequest {
    let outcome = match &replay.job {
        None => Err("the replay carries no job".to_owned()),
        Some(job) => trace_document(job, replay.max_frames)
            .map_err(|error| error.to_string())
            .and_then(|document| {
                serde_json::to_string(&document).map_err(|error| error.to_string())
            }),
    };
    match outcome {
        Ok(trace_json) => SubmitReplayRequest {
            replay_id: replay.replay_id,
            trace_json,
            error: String::new(),
        },
        Err(error) => SubmitReplayRequest {
            replay_id: replay.replay_id,
            trace_json: String::new(),
            error,
        },
    }
}

/// Leases replays from the coordinator on `channel` and runs them, one at a time, until the
/// future is dropped. Failed calls are retried after [`RETRY_DELAY`]; a server without the
/// replay service (UNIMPLEMENTED) ends the loop.
pub async fn serve_replays(config: ClientConfig, channel: Channel) {
    let interceptor = match config.interceptor() {
        Ok(interceptor) => interceptor,
        Err(error) => {
            tracing::warn!("no replays: {error}");
            return;
        }
    };
    let mut client: ReplayServiceClient<InterceptedService<Channel, AuthInterceptor>> =
        ReplayServiceClient::with_interceptor(channel, interceptor);
    loop {
        let mut request = tonic::Request::new(LeaseReplayRequest {
            wait_ms: LEASE_WAIT_MS,
        });
        request.set_timeout(CALL_TIMEOUT);
        let replay = match client.lease_replay(request).await {
            Ok(response) => response.into_inner().replay,
            Err(status) if status.code() == tonic::Code::Unimplemented => {
                tracing::info!("the coordinator runs no replays");
                return;
            }
            Err(status) => {
                tracing::debug!("lease replay: {status}");
                tokio::time::sleep(RETRY_DELAY).await;
                continue;
            }
        };
        let Some(replay) = replay else { continue };
        let replay_id = replay.replay_id;
        let submission = match tokio::task::spawn_blocking(move || run_replay(&replay)).await {
            Ok(submission) => submission,
            Err(error) => SubmitReplayRequest {
                replay_id,
                trace_json: String::new(),
                error: format!("the replay panicked: {error}"),
            },
        };
        let mut request = tonic::Request::new(submission);
        request.set_timeout(CALL_TIMEOUT);
        if let Err(status) = client.submit_replay(request).await {
            tracing::warn!("submit replay {replay_id}: {status}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall_seek_job(seed: u64) -> Job {
        Job {
            job_id: 3,
            lease_token: String::new(),
            seed,
            task: Some(Task::FitnessTrial(FitnessTrial {
                behaviour: proto::v1::Behaviour::WallSeek as i32,
                weights: (0..40)
                    .map(|i| ((i * 37 % 17) as f64 - 8.0) / 8.0)
                    .collect(),
                control_steps: 300,
            })),
        }
    }

    #[test]
    fn kept_steps_are_evenly_spaced_with_both_ends() {
        assert_eq!(kept_steps(5, 10), vec![0, 1, 2, 3, 4]);
        assert_eq!(kept_steps(11, 3), vec![0, 5, 10]);
        assert_eq!(kept_steps(0, 10), Vec::<usize>::new());
    }

    #[test]
    fn a_replay_has_the_fitness_of_its_job_and_a_moving_robot() {
        let job = wall_seek_job(11);
        let document = trace_document(&job, 100).expect("replays");
        let result = crate::execute::execute(&job).expect("runs");
        assert_eq!(document.fitness.to_bits(), result.fitness.to_bits());
        assert_eq!(document.frames.len(), 100);
        assert_eq!(document.frames[0].ir.len(), 8);
        let first = &document.frames[0];
        let last = document.frames.last().expect("frames");
        assert!((first.x - last.x).abs() + (first.y - last.y).abs() > 0.0);
        assert_eq!(document.sensor_angles.len(), 8);
        assert!(!document.arena.walls.is_empty());
    }

    #[test]
    fn a_foraging_replay_has_its_selections_and_its_jobs_fitness() {
        let network = || -> Vec<f64> {
            (0..40)
                .map(|i| ((i * 37 % 17) as f64 - 8.0) / 8.0)
                .collect()
        };
        let job = Job {
            job_id: 4,
            lease_token: String::new(),
            seed: 5,
            task: Some(Task::ForagingTrial(ForagingTrial {
                wall_seek_weights: network(),
                corner_seek_weights: network(),
                cylinder_seek_weights: network(),
                salience_weights: SalienceWeights::hand_picked().to_genome().to_vec(),
                duration_seconds: 4.0,
            })),
        };
        let document = trace_document(&job, 50).expect("replays");
        let result = crate::execute::execute(&job).expect("runs");
        assert_eq!(document.kind, "foraging");
        assert_eq!(document.fitness.to_bits(), result.fitness.to_bits());
        assert_eq!(document.channels.len(), 5);
        assert_eq!(document.frames.len(), 50);
        assert!(document.frames.iter().all(|f| f.saliences.len() == 5));
        assert!(
            document
                .frames
                .iter()
                .any(|f| f.selected.is_some_and(|k| k < 5)),
            "no behaviour was ever selected"
        );
        let last = document.frames.last().map_or(0.0, |f| f.t);
        assert!(
            last > 3.9 && last < 4.0,
            "the last frame is at {last} s of 4"
        );
        assert!(!document.arena.cylinders.is_empty());
    }

    #[test]
    fn a_job_without_a_task_is_an_error() {
        let replay = ReplayJob {
            replay_id: 9,
            job: Some(Job::default()),
            max_frames: 10,
        };
        let submission = run_replay(&replay);
        assert!(submission.trace_json.is_empty());
        assert!(submission.error.contains("no task"), "{}", submission.error);
    }
}
