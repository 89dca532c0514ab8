//! Times a generation boundary (not a test): the one `SubmitResults` that completes a generation
//! and so, in its transaction, averages every job's fitness, breeds the next generation and
//! writes its genomes and jobs, holding the store's only writer all the while. The coordinator
//! bounds a generation's jobs (`evolve_server::params::MAX_JOBS_PER_GENERATION`) so that this stays
//! a small fraction of a lease; this prints the figure for generations of given sizes.
//!
//! ```text
//! cargo run --release -p evolve-bench --bin generation_boundary -- [JOBS ...]
//! ```
//!
//! Each size is a fresh coordinator (in this process, on a temporary database) with a wall-seek
//! run of that many jobs (genomes of one trial, or 100 000 genomes of several trials past that).
//! Every job but one is leased and submitted first;
//! then the last is submitted alone and timed, with `CreateRun` (the first generation's write)
//! beside it.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use proto::v1::{
    self as pb, user_service_client::UserServiceClient, worker_service_client::WorkerServiceClient,
};
use tonic::transport::Channel;

/// The largest batch a submission may carry.
const BATCH: usize = 1000;
/// The largest population a run may have.
const MAX_POPULATION: u32 = 100_000;

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<()> {
    let mut sizes = Vec::new();
    for arg in std::env::args().skip(1) {
        match arg.parse::<u32>() {
            Ok(jobs) if jobs >= 2 => sizes.push(jobs),
            _ => bail!("usage: generation_boundary [JOBS ...] (each at least 2), got {arg:?}"),
        }
    }
    if sizes.is_empty() {
        sizes = vec![
            10_000,
            evolve_server::params::MAX_JOBS_PER_GENERATION as u32,
        ];
    }
    let lease = Duration::from_secs(u64::from(evolve_server::config::DEFAULT_LEASE_SECONDS));
    println!(
        "{:>10}  {:>12}  {:>12}  {:>16}",
        "jobs", "CreateRun", "boundary", "of a lease"
    );
    for jobs in sizes {
        let (create, boundary) = measure(jobs).await?;
        println!(
            "{jobs:>10}  {:>10.0}ms  {:>10.0}ms  {:>15.1}%",
            create.as_secs_f64() * 1e3,
            boundary.as_secs_f64() * 1e3,
            100.0 * boundary.as_secs_f64() / lease.as_secs_f64()
        );
    }
    Ok(())
}

/// `CreateRun`'s time and the boundary's, for a generation of `jobs` genomes of one trial.
async fn measure(jobs: u32) -> Result<(Duration, Duration)> {
    let dir = tempfile::tempdir()?;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let url = format!("http://{}", listener.local_addr()?);
    let mut config = evolve_server::ServerConfig::new(dir.path().join("evolve.db"));
    config.create_default_experiment = false;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(evolve_server::run(config, listener, async move {
        let _ = stopped.await;
    }));
    let channel = connect(&url).await?;
    let mut users = UserServiceClient::new(channel.clone());
    let mut workers = WorkerServiceClient::new(channel);

    // Past the largest population, several trials a genome.
    let population = jobs.min(MAX_POPULATION);
    if !jobs.is_multiple_of(population) {
        bail!("{jobs} jobs is not a whole number of trials of {population} genomes");
    }
    let started = Instant::now();
    let run = users
        .create_run(pb::CreateRunRequest {
            name: "boundary".into(),
            parameters: Some(pb::RunParameters {
                behaviour: pb::Behaviour::WallSeek as i32,
                population,
                generations: 2,
                trials_per_genome: jobs / population,
                seed: 1,
                ..Default::default()
            }),
        })
        .await
        .context("CreateRun")?
        .into_inner();
    let create = started.elapsed();

    let worker = workers
        .register(pb::RegisterRequest {
            hostname: "bench".into(),
            threads: 1,
            version: "bench".into(),
        })
        .await?
        .into_inner();
    let submit = |results: Vec<pb::JobResult>| pb::SubmitResultsRequest {
        worker_id: worker.worker_id.clone(),
        worker_secret: worker.worker_secret.clone(),
        results,
        lease_max_jobs: 0,
    };
    // Leased and submitted a batch at a time (well inside a lease), all but the very last job.
    let mut remaining = jobs as usize;
    let mut last = None;
    while remaining > 0 {
        let batch = workers
            .lease_jobs(pb::LeaseJobsRequest {
                worker_id: worker.worker_id.clone(),
                worker_secret: worker.worker_secret.clone(),
                max_jobs: BATCH as u32,
                wait_ms: 0,
            })
            .await?
            .into_inner()
            .jobs;
        if batch.is_empty() {
            bail!(
                "run {} leased only {} of {jobs} jobs",
                run.run_id,
                jobs as usize - remaining
            );
        }
        remaining -= batch.len();
        let mut results: Vec<pb::JobResult> = batch.iter().map(result_for).collect();
        if remaining == 0 {
            last = results.pop();
        }
        if !results.is_empty() {
            workers.submit_results(submit(results)).await?;
        }
    }
    let last = last.context("a job")?;
    let started = Instant::now();
    workers.submit_results(submit(vec![last])).await?;
    let boundary = started.elapsed();

    let _ = stop.send(());
    server.await??;
    Ok((create, boundary))
}

/// A result whose fitness is the sum of the genome's weights.
fn result_for(job: &pb::Job) -> pb::JobResult {
    let fitness = match &job.task {
        Some(pb::job::Task::FitnessTrial(trial)) => trial.weights.iter().sum(),
        _ => 0.0,
    };
    pb::JobResult {
        job_id: job.job_id,
        lease_token: job.lease_token.clone(),
        fitness,
        steps: 1,
        termination: "completed".into(),
        foraging: None,
    }
}

async fn connect(url: &str) -> Result<Channel> {
    let endpoint = Channel::from_shared(url.to_owned())?;
    for _ in 0..50 {
        if let Ok(channel) = endpoint.connect().await {
            return Ok(channel);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    bail!("no coordinator at {url}")
}
