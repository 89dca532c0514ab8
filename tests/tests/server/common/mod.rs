//! Starts the real coordinator (`evolve_server::run`) on `127.0.0.1:0` with a database in a
//! temporary folder, and connects real tonic clients to it.
#![allow(dead_code)]

use std::{net::SocketAddr, path::PathBuf, sync::Arc, time::Duration};

use evolve_server::{ServerConfig, ServerError, clock::ManualClock};
use proto::v1::{
    self as pb, user_service_client::UserServiceClient, worker_service_client::WorkerServiceClient,
};
use tokio::{sync::oneshot, task::JoinHandle};
use tonic::transport::Channel;

pub struct TestServer {
    pub addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    handle: Option<JoinHandle<Result<(), ServerError>>>,
}

/// A configuration for tests: no default experiment, a fast reaper and progress feed.
pub fn test_config(db: PathBuf) -> ServerConfig {
    let mut config = ServerConfig::new(db);
    config.create_default_experiment = false;
    config.reaper_interval = Duration::from_millis(20);
    config.progress_interval = Duration::from_millis(50);
    config
}

/// A manual clock at a fixed, plausible instant, and the config using it.
pub fn manual_clock(config: &mut ServerConfig) -> Arc<ManualClock> {
    let clock = Arc::new(ManualClock::new(1_800_000_000_000));
    config.clock = clock.clone();
    clock
}

impl TestServer {
    pub async fn start(config: ServerConfig) -> TestServer {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (stop, stopped) = oneshot::channel::<()>();
        let handle = tokio::spawn(evolve_server::run(config, listener, async move {
            let _ = stopped.await;
        }));
        TestServer {
            addr,
            stop: Some(stop),
            handle: Some(handle),
        }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    pub async fn channel(&self) -> Channel {
        for _ in 0..200 {
            if let Ok(channel) = Channel::from_shared(self.url()).unwrap().connect().await {
                return channel;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        panic!("the server at {} never answered", self.addr);
    }

    pub async fn workers(&self) -> WorkerServiceClient<Channel> {
        WorkerServiceClient::new(self.channel().await)
    }

    pub async fn users(&self) -> UserServiceClient<Channel> {
        UserServiceClient::new(self.channel().await)
    }

    /// Graceful shutdown; returns the server's result.
    pub async fn stop(mut self) -> Result<(), ServerError> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        self.handle.take().unwrap().await.unwrap()
    }

    /// Kills the server task abruptly (as close to `kill -9` as one process allows: no graceful
    /// shutdown, in-flight work dropped).
    pub async fn kill(mut self) {
        let handle = self.handle.take().unwrap();
        handle.abort();
        let _ = handle.await;
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        if let Some(handle) = self.handle.take() {
            handle.abort();
        }
    }
}

/// Run parameters for a tiny fitness run.
pub fn tiny_run(population: u32, generations: u32, trials: u32, seed: u64) -> pb::CreateRunRequest {
    pb::CreateRunRequest {
        name: "tiny".into(),
        parameters: Some(pb::RunParameters {
            behaviour: pb::Behaviour::WallSeek as i32,
            population,
            generations,
            trials_per_genome: trials,
            seed,
            target_fitness: Some(1e12),
            ..Default::default()
        }),
    }
}

/// The trivial evaluation of these tests: the sum of the weights, plus a little of the seed so
/// trials differ.
pub fn trivial_fitness(job: &pb::Job) -> f64 {
    // A foraging job's own genome is its salience weights, or the network a selection round in
    // foraging trials varies; the others are the same for every job of the round.
    let sum = match job.task.as_ref().unwrap() {
        pb::job::Task::FitnessTrial(trial) => trial.weights.iter().sum::<f64>(),
        pb::job::Task::ForagingTrial(trial) => [
            &trial.salience_weights,
            &trial.wall_seek_weights,
            &trial.corner_seek_weights,
        ]
        .iter()
        .flat_map(|w| w.iter())
        .sum::<f64>(),
    };
    sum + (job.seed % 1000) as f64 * 1e-6
}

pub fn result_for(job: &pb::Job) -> pb::JobResult {
    let foraging =
        matches!(job.task, Some(pb::job::Task::ForagingTrial(_))).then_some(pb::ForagingSummary {
            cylinders_deposited: 1,
            last_deposit_seconds: 10.0,
            behaviour_switches: 3,
            none_fraction: 0.1,
        });
    pb::JobResult {
        job_id: job.job_id,
        lease_token: job.lease_token.clone(),
        fitness: trivial_fitness(job),
        steps: 3000,
        termination: "completed".into(),
        foraging,
    }
}

/// A registered worker: its id and its registration's secret.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TestWorker {
    pub id: String,
    pub secret: String,
}

impl TestWorker {
    /// A heartbeat naming `job_ids` as the jobs this worker holds.
    pub fn heartbeat(&self, job_ids: &[i64]) -> pb::HeartbeatRequest {
        pb::HeartbeatRequest {
            worker_id: self.id.clone(),
            job_ids: job_ids.to_vec(),
            worker_secret: self.secret.clone(),
        }
    }

    /// A submission of `results` without a lease.
    pub fn submit(&self, results: Vec<pb::JobResult>) -> pb::SubmitResultsRequest {
        pb::SubmitResultsRequest {
            worker_id: self.id.clone(),
            results,
            lease_max_jobs: 0,
            worker_secret: self.secret.clone(),
        }
    }
}

/// Leases up to `max_jobs` jobs for `worker` without waiting.
pub async fn lease(
    workers: &mut WorkerServiceClient<Channel>,
    worker: &TestWorker,
    max_jobs: u32,
) -> Vec<pb::Job> {
    workers
        .lease_jobs(pb::LeaseJobsRequest {
            worker_id: worker.id.clone(),
            worker_secret: worker.secret.clone(),
            max_jobs,
            wait_ms: 0,
        })
        .await
        .unwrap()
        .into_inner()
        .jobs
}

pub async fn register(workers: &mut WorkerServiceClient<Channel>) -> TestWorker {
    let registered = workers
        .register(pb::RegisterRequest {
            hostname: "test".into(),
            threads: 1,
            version: "test".into(),
        })
        .await
        .unwrap()
        .into_inner();
    TestWorker {
        id: registered.worker_id,
        secret: registered.worker_secret,
    }
}

/// Every run, as `ListRuns` gives them.
pub async fn all_runs(users: &mut UserServiceClient<Channel>) -> Vec<pb::Run> {
    users
        .list_runs(pb::ListRunsRequest {})
        .await
        .unwrap()
        .into_inner()
        .runs
}

/// A run's history with its genomes.
pub async fn history_with_genomes(
    users: &mut UserServiceClient<Channel>,
    run_id: i64,
) -> pb::RunHistory {
    let history = users
        .get_run_history(pb::GetRunHistoryRequest {
            run_id,
            include_genomes: true,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        history.next_genome_offset, None,
        "the test's runs fit one page"
    );
    history
}

/// Leases and submits until no job is left; returns how many were evaluated.
pub async fn work_until_idle(
    workers: &mut WorkerServiceClient<Channel>,
    worker: &TestWorker,
    batch: u32,
) -> usize {
    let mut evaluated = 0;
    loop {
        let jobs = workers
            .lease_jobs(pb::LeaseJobsRequest {
                worker_id: worker.id.clone(),
                worker_secret: worker.secret.clone(),
                max_jobs: batch,
                wait_ms: 0,
            })
            .await
            .unwrap()
            .into_inner()
            .jobs;
        if jobs.is_empty() {
            return evaluated;
        }
        evaluated += jobs.len();
        workers
            .submit_results(pb::SubmitResultsRequest {
                worker_id: worker.id.clone(),
                worker_secret: worker.secret.clone(),
                results: jobs.iter().map(result_for).collect(),
                lease_max_jobs: 0,
            })
            .await
            .unwrap();
    }
}
