//! Coordinator throughput: many lightweight simulated workers in this process lease and submit
//! trivially evaluated jobs against one real server (gRPC over loopback, SQLite on disk) for a
//! bounded time. Reports accepted evaluations per second, checks that no job was lost or counted
//! twice, and prints the process's peak resident memory.
//!
//! `cargo run --release -p evolve-server --example coordinator_load -- [WORKERS] [SECONDS] [BATCH]
//! [RUNS] [POPULATION]` (defaults: 200 workers, 20 s, batches of 50, 4 concurrent runs of 20000
//! genomes each, so that generation boundaries never leave the workers idle).

use std::{
    sync::{
        Arc,
        atomic::{AtomicBool, AtomicU64, Ordering},
    },
    time::{Duration, Instant},
};

use evolve_server::ServerConfig;
use proto::v1::{
    self as pb, user_service_client::UserServiceClient, worker_service_client::WorkerServiceClient,
};
use tonic::transport::Channel;

fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// CPU seconds (user + system) this process has used.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which is in parentheses): utime is the 14th, stime the 15th.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

async fn connect(url: &str) -> Channel {
    loop {
        if let Ok(channel) = Channel::from_shared(url.to_owned())
            .unwrap()
            .connect()
            .await
        {
            return channel;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn worker(
    url: String,
    batch: u32,
    stop: Arc<AtomicBool>,
    accepted: Arc<AtomicU64>,
    errors: Arc<AtomicU64>,
) {
    let mut client = WorkerServiceClient::new(connect(&url).await);
    let worker_id = client
        .register(pb::RegisterRequest {
            hostname: "load".into(),
            threads: 1,
            version: "load".into(),
        })
        .await
        .expect("register")
        .into_inner()
        .worker_id;
    while !stop.load(Ordering::Relaxed) {
        let jobs = match client
            .lease_jobs(pb::LeaseJobsRequest {
                worker_id: worker_id.clone(),
                max_jobs: batch,
                wait_ms: 0,
            })
            .await
        {
            Ok(answer) => answer.into_inner().jobs,
            Err(status) => {
                eprintln!("lease: {status}");
                errors.fetch_add(1, Ordering::Relaxed);
                continue;
            }
        };
        if jobs.is_empty() {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        }
        let results = jobs
            .iter()
            .map(|job| {
                let weights = match &job.task {
                    Some(pb::job::Task::FitnessTrial(trial)) => trial.weights.as_slice(),
                    _ => &[],
                };
                pb::JobResult {
                    job_id: job.job_id,
                    lease_token: job.lease_token.clone(),
                    fitness: weights.iter().sum(),
                    steps: 3000,
                    termination: "completed".into(),
                    foraging: None,
                }
            })
            .collect();
        match client
            .submit_results(pb::SubmitResultsRequest {
                worker_id: worker_id.clone(),
                results,
                lease_max_jobs: 0,
            })
            .await
        {
            Ok(answer) => {
                accepted.fetch_add(u64::from(answer.into_inner().accepted), Ordering::Relaxed);
            }
            Err(status) => {
                eprintln!("submit: {status}");
                errors.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let workers: usize = args.next().map_or(Ok(200), |a| a.parse())?;
    let seconds: u64 = args.next().map_or(Ok(20), |a| a.parse())?;
    let batch: u32 = args.next().map_or(Ok(50), |a| a.parse())?;
    let runs: usize = args.next().map_or(Ok(4), |a| a.parse())?;
    let population: u32 = args.next().map_or(Ok(20_000), |a| a.parse())?;

    let dir = tempfile::tempdir()?;
    let mut config = ServerConfig::new(dir.path().join("load.db"));
    config.create_default_experiment = false;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let url = format!("http://{}", listener.local_addr()?);
    let (stop_server, server_stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(evolve_server::run(config, listener, async move {
        let _ = server_stopped.await;
    }));

    let mut users = UserServiceClient::new(connect(&url).await);
    for run in 0..runs {
        users
            .create_run(pb::CreateRunRequest {
                name: format!("load-{run}"),
                parameters: Some(pb::RunParameters {
                    behaviour: pb::Behaviour::WallSeek as i32,
                    population,
                    generations: 1000,
                    trials_per_genome: 1,
                    seed: run as u64 + 1,
                    target_fitness: Some(1e300),
                    ..Default::default()
                }),
            })
            .await?;
    }

    let stop = Arc::new(AtomicBool::new(false));
    let accepted = Arc::new(AtomicU64::new(0));
    let errors = Arc::new(AtomicU64::new(0));
    let tasks: Vec<_> = (0..workers)
        .map(|_| {
            tokio::spawn(worker(
                url.clone(),
                batch,
                stop.clone(),
                accepted.clone(),
                errors.clone(),
            ))
        })
        .collect();
    // Let every worker connect and register before measuring.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let start_count = accepted.load(Ordering::Relaxed);
    let started = Instant::now();
    let cpu_start = cpu_seconds();
    tokio::time::sleep(Duration::from_secs(seconds)).await;
    let measured = accepted.load(Ordering::Relaxed) - start_count;
    let elapsed = started.elapsed().as_secs_f64();
    let cpu_used = cpu_start.zip(cpu_seconds()).map(|(a, b)| b - a);
    stop.store(true, Ordering::Relaxed);
    for task in tasks {
        task.await?;
    }

    let status = users
        .get_status(pb::GetStatusRequest {})
        .await?
        .into_inner();
    let stored: u64 = status.runs.iter().map(|r| r.jobs_done).sum();
    let total = accepted.load(Ordering::Relaxed);
    println!("workers: {workers}, batch: {batch}, measured over {elapsed:.1} s");
    println!(
        "accepted evaluations per second: {:.0}",
        measured as f64 / elapsed
    );
    if let Some(cpu) = cpu_used {
        println!(
            "CPU used by the process (server and workers): {cpu:.1} s, {:.2} cores on average; \
             {:.0} evaluations per CPU-second",
            cpu / elapsed,
            measured as f64 / cpu
        );
    }
    println!(
        "server's own figure (last minute): {:.0}/s",
        status.evaluations_per_second
    );
    println!(
        "accepted in all: {total}, stored as done: {stored}, errors: {}",
        errors.load(Ordering::Relaxed)
    );
    let generations: u32 = status.runs.iter().map(|r| r.generation).sum();
    println!("runs: {runs} of {population} genomes; generations completed: {generations}");
    if let Some(kib) = peak_rss_kib() {
        println!(
            "peak resident memory of the process (server and workers): {} MiB",
            kib / 1024
        );
    }
    let _ = stop_server.send(());
    server.await??;
    if stored != total {
        return Err(format!("{total} accepted but {stored} stored").into());
    }
    Ok(())
}
