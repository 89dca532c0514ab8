//! Throughput benchmark (not a test): evaluations per second of wall-seek trials (a) through the
//! real server with two single-threaded worker processes, and (b) the very same trials (the
//! genomes and seeds the run evaluated, read back from its database) run in-process on two
//! threads, in interleaved passes; prints both rates, their ratio (overall and per pass) and the
//! time of one generation.
//!
//! ```text
//! cargo build --release -p evolve-server -p evolve-worker
//! cargo run --release -p evolve-tests --bin throughput -- [--passes 3] [--population 100] [--generations 5]
//!     [--trials 1] [--steps 3000] [--workers 2] [--batch N (jobs in hand per worker; default adaptive)]
//! ```

use std::{
    sync::{
        Arc,
        atomic::{AtomicUsize, Ordering},
    },
    time::{Duration, Instant},
};

use anyhow::{Context, Result, bail};
use brain::mlp::Mlp;
use evolve_tests::{
    ServerOptions, ServerProcess, Store, WorkerProcess, cpu_seconds, create_run, small_run,
};
use proto::v1::{Behaviour, GetStatusRequest, RunState, WatchProgressRequest};
use sim::{TrialBehaviour, TrialOptions};

struct Settings {
    /// Interleaved passes of each side.
    passes: u32,
    population: u32,
    generations: u32,
    trials: u32,
    steps: u32,
    workers: u32,
    /// Jobs each worker keeps in hand (`--batch`); 0: the worker's adaptive target.
    batch: u32,
}

fn parse_args() -> Result<Settings> {
    let mut settings = Settings {
        passes: 3,
        population: 100,
        generations: 5,
        trials: 1,
        steps: 3000,
        workers: 2,
        batch: 0,
    };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let value: u32 = args
            .next()
            .with_context(|| format!("{flag} needs a value"))?
            .parse()
            .with_context(|| format!("{flag} needs a whole number"))?;
        match flag.as_str() {
            "--passes" => settings.passes = value.max(1),
            "--population" => settings.population = value,
            "--generations" => settings.generations = value,
            "--trials" => settings.trials = value,
            "--steps" => settings.steps = value,
            "--workers" => settings.workers = value,
            "--batch" => settings.batch = value,
            other => bail!("unknown flag {other}"),
        }
    }
    Ok(settings)
}

/// One trial to run in-process: weights, seed, and the fitness the run stored for it.
struct Trial {
    weights: Vec<f64>,
    seed: u64,
    stored_fitness: f64,
}

/// Runs `trials` on `threads` threads; returns the elapsed time and whether every fitness matched
/// the stored one bit for bit.
fn in_process(trials: Arc<Vec<Trial>>, threads: usize, steps: u32) -> (Duration, bool) {
    let next = Arc::new(AtomicUsize::new(0));
    let start = Instant::now();
    let handles: Vec<_> = (0..threads)
        .map(|_| {
            let trials = Arc::clone(&trials);
            let next = Arc::clone(&next);
            std::thread::spawn(move || {
                let options = TrialOptions {
                    control_steps: steps,
                    ..TrialOptions::default()
                };
                let mut all_match = true;
                loop {
                    let index = next.fetch_add(1, Ordering::Relaxed);
                    let Some(trial) = trials.get(index) else {
                        break;
                    };
                    let controller = Mlp::from_weights(&trial.weights).expect("40 weights");
                    let report =
                        sim::run_trial(TrialBehaviour::WallSeek, &controller, trial.seed, &options)
                            .expect("trial runs");
                    all_match &= report.fitness.to_bits() == trial.stored_fitness.to_bits();
                }
                all_match
            })
        })
        .collect();
    let all_match = handles.into_iter().all(|h| h.join().expect("trial thread"));
    (start.elapsed(), all_match)
}

/// What one distributed run measured.
struct Distributed {
    elapsed: Duration,
    trials: Vec<Trial>,
    generation_times: String,
    server_cpu: f64,
    worker_cpu: Vec<f64>,
    round_trip: Duration,
}

/// Runs the benchmark's evolution through a fresh server and `settings.workers` worker processes.
async fn distributed(settings: &Settings) -> Result<Distributed> {
    let dir = tempfile::tempdir()?;
    let options = ServerOptions {
        lease_seconds: 30,
        ..ServerOptions::default()
    };
    let server = ServerProcess::start(dir.path(), options).await?;
    let mut client = server.user_client().await?;
    let mut workers = Vec::new();
    for i in 0..settings.workers {
        let batch = settings.batch.to_string();
        let extra: &[&str] = if settings.batch > 0 {
            &["--batch", &batch]
        } else {
            &[]
        };
        workers.push(WorkerProcess::start_with(
            &server,
            1,
            dir.path().join(format!("worker{i}.log")),
            extra,
        )?);
    }
    // Let the workers register before the clock starts; meanwhile time a small call.
    let probe = Instant::now();
    let calls = 20;
    for _ in 0..calls {
        client.get_status(GetStatusRequest {}).await?;
    }
    let round_trip = probe.elapsed() / calls;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let parameters = small_run(
        Behaviour::WallSeek,
        settings.population,
        settings.generations,
        settings.trials,
        settings.steps,
        2026,
    );
    // The end of the run is taken from the server's progress stream (no polling load).
    let mut progress = client
        .watch_progress(WatchProgressRequest {})
        .await?
        .into_inner();
    let server_cpu_at_start = server.pid().and_then(cpu_seconds).unwrap_or(f64::NAN);
    let start = Instant::now();
    let run = create_run(&mut client, "throughput", parameters).await?;
    loop {
        let event = tokio::time::timeout(Duration::from_secs(600), progress.message())
            .await
            .context("the run did not finish in 10 minutes")??
            .context("the progress stream ended")?;
        if event
            .run
            .is_some_and(|r| r.run_id == run.run_id && r.state == RunState::Finished as i32)
        {
            break;
        }
    }
    let elapsed = start.elapsed();
    let server_cpu = server.pid().and_then(cpu_seconds).unwrap_or(f64::NAN) - server_cpu_at_start;
    let worker_cpu = workers
        .iter()
        .map(|w| cpu_seconds(w.pid()).unwrap_or(f64::NAN))
        .collect();
    for worker in &mut workers {
        worker.terminate(Duration::from_secs(20)).await?;
    }
    let store = Store::open(&server.db_path).await?;
    let genomes = store.genomes(run.run_id).await?;
    let jobs = store.jobs(run.run_id).await?;
    let generation_times = sqlx_generation_times(&server).await?;
    store.close().await;
    let weights: std::collections::BTreeMap<i64, Vec<f64>> = genomes
        .into_iter()
        .map(|g| (g.genome_id, g.weights))
        .collect();
    let trials = jobs
        .iter()
        .map(|job| Trial {
            weights: weights[&job.genome_id].clone(),
            seed: job.seed,
            stored_fitness: job.fitness.unwrap_or(f64::NAN),
        })
        .collect();
    Ok(Distributed {
        elapsed,
        trials,
        generation_times,
        server_cpu,
        worker_cpu,
        round_trip,
    })
}

fn rate(count: usize, elapsed: Duration) -> f64 {
    count as f64 / elapsed.as_secs_f64()
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<()> {
    let settings = parse_args()?;
    // Interleaved passes (distributed, in-process, distributed, in-process, ...) so that a
    // change in the machine's other load affects both sides alike.
    let mut runs: Vec<Distributed> = Vec::new();
    let mut local: Vec<Duration> = Vec::new();
    let mut all_match = true;
    let mut same_history = true;
    let mut trials: Option<Arc<Vec<Trial>>> = None;
    let mut own_cpu_1 = f64::NAN;
    for pass in 0..settings.passes {
        let mut run = distributed(&settings).await?;
        let pass_trials = std::mem::take(&mut run.trials);
        let reference = match &trials {
            None => trials.insert(Arc::new(pass_trials)).clone(),
            Some(first) => {
                same_history &= pass_trials.len() == first.len()
                    && pass_trials.iter().zip(first.iter()).all(|(a, b)| {
                        a.seed == b.seed
                            && a.stored_fitness.to_bits() == b.stored_fitness.to_bits()
                            && a.weights
                                .iter()
                                .zip(&b.weights)
                                .all(|(x, y)| x.to_bits() == y.to_bits())
                    });
                first.clone()
            }
        };
        runs.push(run);
        let own_cpu_before = cpu_seconds(std::process::id()).unwrap_or(f64::NAN);
        let (elapsed, matched) = in_process(reference, 2, settings.steps);
        if pass == 0 {
            own_cpu_1 = cpu_seconds(std::process::id()).unwrap_or(f64::NAN) - own_cpu_before;
        }
        all_match &= matched;
        local.push(elapsed);
    }
    let count = trials.as_ref().map_or(0, |t| t.len());
    let passes = runs.len();
    let distributed_total: Duration = runs.iter().map(|r| r.elapsed).sum();
    let local_total: Duration = local.iter().sum();
    let distributed_rate = rate(passes * count, distributed_total);
    let local_rate = rate(passes * count, local_total);
    let seconds = |times: &mut dyn Iterator<Item = Duration>| {
        times
            .map(|t| format!("{:.2} s", t.as_secs_f64()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut pass_ratios: Vec<f64> = runs
        .iter()
        .zip(&local)
        .map(|(run, local)| local.as_secs_f64() / run.elapsed.as_secs_f64())
        .collect();
    println!(
        "{} wall-seek trials of {} steps ({} genomes x {} generations x {} trials), each side run {} times",
        count, settings.steps, settings.population, settings.generations, settings.trials, passes
    );
    println!(
        "server + {} worker processes: {:>8.1} evaluations/s ({})",
        settings.workers,
        distributed_rate,
        seconds(&mut runs.iter().map(|r| r.elapsed))
    );
    println!(
        "in-process, 2 threads:         {:>8.1} evaluations/s ({})",
        local_rate,
        seconds(&mut local.iter().copied())
    );
    println!(
        "ratio distributed / in-process: {:.3} (per pass: {})",
        distributed_rate / local_rate,
        pass_ratios
            .iter()
            .map(|r| format!("{r:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    pass_ratios.sort_by(f64::total_cmp);
    if let Some(median) = pass_ratios.get(pass_ratios.len() / 2) {
        println!("median pass ratio: {median:.3}");
    }
    println!(
        "one {}-genome generation through the server: {:.3} s (run time / generations); per generation from the store: {}",
        settings.population,
        distributed_total.as_secs_f64() / (passes as f64 * f64::from(settings.generations)),
        runs.iter()
            .map(|r| r.generation_times.clone())
            .collect::<Vec<_>>()
            .join(" | ")
    );
    for (pass, run) in runs.iter().enumerate() {
        println!(
            "pass {}: CPU seconds server {:.2}, workers {}; GetStatus round trip {:.2} ms",
            pass + 1,
            run.server_cpu,
            run.worker_cpu
                .iter()
                .map(|c| format!("{c:.2}"))
                .collect::<Vec<_>>()
                .join(", "),
            run.round_trip.as_secs_f64() * 1000.0
        );
    }
    println!("first in-process pass: CPU seconds {own_cpu_1:.2}");
    println!(
        "in-process fitness identical to the stored fitness: {all_match}; every run's history identical: {same_history}"
    );
    Ok(())
}

/// The generations' wall times from the store, "a s, b s, ...".
async fn sqlx_generation_times(server: &ServerProcess) -> Result<String> {
    use sqlx::Row;
    let options = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(&server.db_path)
        .read_only(true);
    let pool = sqlx::sqlite::SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await?;
    let rows = sqlx::query(
        "SELECT created_unix_ms, completed_unix_ms FROM generations ORDER BY run_id, generation",
    )
    .fetch_all(&pool)
    .await?;
    let leases: i64 = sqlx::query_scalar("SELECT COUNT(DISTINCT lease_token) FROM jobs")
        .fetch_one(&pool)
        .await?;
    pool.close().await;
    let times: String = rows
        .iter()
        .map(|row| {
            let created: i64 = row.get(0);
            let completed: Option<i64> = row.get(1);
            match completed {
                Some(done) => format!("{:.3} s", (done - created) as f64 / 1000.0),
                None => "unfinished".to_owned(),
            }
        })
        .collect::<Vec<_>>()
        .join(", ");
    Ok(format!("{leases} leases: {times}"))
}
