//! Throughput benchmark (not a test): evaluations per second of trials (a) through the real
//! server with two single-threaded worker processes, and the very same trials (the genomes and
//! seeds the runs evaluated, read back from the database) run in-process on two threads, (b) all
//! at once (no generation boundary: the strictest baseline) and (c) generation by generation
//! (what an in-process GA does: each generation's trials, then the next), in interleaved passes;
//! prints the rates, the ratios (overall, median and per pass), the time of one generation and
//! where the CPU went.
//!
//! By default one wall-seek run is evolved, so every generation boundary is a barrier for both
//! workers (the hardest case). `--runs 2` evolves a wall-seek and a corner-seek run at the same
//! time, as the default experiment does; the in-process GA then breeds both runs' generation g
//! before either's g + 1.
//!
//! ```text
//! cargo build --release -p evolve-server -p evolve-worker
//! cargo run --release -p evolve-bench --bin throughput -- [--passes 3] [--population 100] [--generations 5]
//!     [--trials 1] [--steps 3000] [--workers 2] [--runs 1|2] [--batch N (jobs in hand per worker; default adaptive)]
//! ```

use std::{
    sync::Arc,
    time::{Duration, Instant},
};

use anyhow::{Context, Result, bail};
use brain::mlp::Mlp;
use evolve_tests::{
    ServerOptions, ServerProcess, Store, WorkerProcess, cpu_seconds, create_run, small_run,
    thread_cpu_seconds,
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
    /// Runs evolved at the same time: wall-seek, then corner-seek.
    runs: u32,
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
        runs: 1,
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
            "--runs" if (1..=2).contains(&value) => settings.runs = value,
            "--runs" => bail!("--runs is 1 (wall-seek) or 2 (wall-seek and corner-seek)"),
            other => bail!("unknown flag {other}"),
        }
    }
    Ok(settings)
}

/// One trial to run in-process: weights, seed, and the fitness the run stored for it.
struct Trial {
    behaviour: TrialBehaviour,
    generation: i64,
    weights: Vec<f64>,
    seed: u64,
    stored_fitness: f64,
}

/// Runs `trials` on `threads` threads, one group after the other (each group's trials shared
/// out as the threads free up, in batches as a worker takes them; the next group started when
/// the last trial of this one ends);
/// returns the elapsed time and whether every fitness matched the stored one bit for bit.
fn in_process(
    trials: &Arc<Vec<Trial>>,
    groups: &[std::ops::Range<usize>],
    threads: usize,
    steps: u32,
) -> (Duration, bool) {
    let options = TrialOptions {
        control_steps: steps,
        ..TrialOptions::default()
    };
    let start = Instant::now();
    let mut all_match = true;
    for group in groups {
        let next = std::sync::Mutex::new(group.start);
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|_| {
                    scope.spawn(|| {
                        let mut all_match = true;
                        loop {
                            // As a worker's trial thread takes them: the next trial with those
                            // of its behaviour right behind it, up to an even share and
                            // `sim::trial::TRIALS_PER_BATCH`, stepped side by side.
                            let taken = {
                                let mut next = next.lock().expect("no thread panicked");
                                let start = *next;
                                let share = (group.end - start)
                                    .div_ceil(threads)
                                    .clamp(1, sim::trial::TRIALS_PER_BATCH);
                                let mut end = start;
                                while end < group.end
                                    && end - start < share
                                    && trials[end].behaviour == trials[start].behaviour
                                {
                                    end += 1;
                                }
                                *next = end;
                                start..end
                            };
                            if taken.is_empty() {
                                break;
                            }
                            let controllers: Vec<Mlp> = trials[taken.clone()]
                                .iter()
                                .map(|trial| Mlp::from_weights(&trial.weights).expect("40 weights"))
                                .collect();
                            let batch: Vec<(&Mlp, u64)> = controllers
                                .iter()
                                .zip(&trials[taken.clone()])
                                .map(|(controller, trial)| (controller, trial.seed))
                                .collect();
                            let reports = sim::run_trials_batched(
                                trials[taken.start].behaviour,
                                &batch,
                                &options,
                            )
                            .expect("trials run");
                            for (report, trial) in reports.iter().zip(&trials[taken]) {
                                all_match &=
                                    report.fitness.to_bits() == trial.stored_fitness.to_bits();
                            }
                        }
                        all_match
                    })
                })
                .collect();
            for handle in handles {
                all_match &= handle.join().expect("trial thread");
            }
        });
    }
    (start.elapsed(), all_match)
}

/// The trials' index ranges, one per generation (the trials are ordered by generation).
fn generation_groups(trials: &[Trial]) -> Vec<std::ops::Range<usize>> {
    let mut groups: Vec<std::ops::Range<usize>> = Vec::new();
    for (index, trial) in trials.iter().enumerate() {
        match groups.last_mut() {
            Some(group) if trials[group.start].generation == trial.generation => {
                group.end = index + 1
            }
            _ => groups.push(index..index + 1),
        }
    }
    groups
}

/// What one distributed run measured.
struct Distributed {
    elapsed: Duration,
    trials: Vec<Trial>,
    generation_times: String,
    server_cpu: f64,
    worker_cpu: Vec<f64>,
    /// The workers' CPU seconds outside their trial threads (network, bookkeeping).
    worker_overhead_cpu: f64,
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
    let behaviours = [Behaviour::WallSeek, Behaviour::CornerSeek];
    let behaviours = &behaviours[..settings.runs as usize];
    // The end of the runs is taken from the server's progress stream (no polling load).
    let mut progress = client
        .watch_progress(WatchProgressRequest {})
        .await?
        .into_inner();
    let server_cpu_at_start = server.pid().and_then(cpu_seconds).unwrap_or(f64::NAN);
    let start = Instant::now();
    let mut unfinished = std::collections::BTreeSet::new();
    for (index, &behaviour) in behaviours.iter().enumerate() {
        let parameters = small_run(
            behaviour,
            settings.population,
            settings.generations,
            settings.trials,
            settings.steps,
            2026 + index as u64,
        );
        let run = create_run(&mut client, behaviour.as_str_name(), parameters).await?;
        unfinished.insert(run.run_id);
    }
    let run_ids: Vec<i64> = unfinished.iter().copied().collect();
    while !unfinished.is_empty() {
        let event = tokio::time::timeout(Duration::from_secs(600), progress.message())
            .await
            .context("the runs did not finish in 10 minutes")??
            .context("the progress stream ended")?;
        if let Some(run) = event.run
            && run.state == RunState::Finished as i32
        {
            unfinished.remove(&run.run_id);
        }
    }
    let elapsed = start.elapsed();
    let server_cpu = server.pid().and_then(cpu_seconds).unwrap_or(f64::NAN) - server_cpu_at_start;
    let worker_cpu = workers
        .iter()
        .map(|w| cpu_seconds(w.pid()).unwrap_or(f64::NAN))
        .collect();
    let worker_overhead_cpu = workers
        .iter()
        .flat_map(|w| thread_cpu_seconds(w.pid()))
        .filter(|(name, _)| !name.starts_with("trial-"))
        .map(|(_, seconds)| seconds)
        .sum();
    for worker in &mut workers {
        worker.terminate(Duration::from_secs(20)).await?;
    }
    let store = Store::open(&server.db_path).await?;
    let mut trials = Vec::new();
    for (&run_id, &behaviour) in run_ids.iter().zip(behaviours) {
        let weights: std::collections::BTreeMap<i64, Vec<f64>> = store
            .genomes(run_id)
            .await?
            .into_iter()
            .map(|g| (g.genome_id, g.weights))
            .collect();
        let behaviour = match behaviour {
            Behaviour::CornerSeek => TrialBehaviour::CornerSeek,
            _ => TrialBehaviour::WallSeek,
        };
        for job in store.jobs(run_id).await? {
            trials.push(Trial {
                behaviour,
                generation: job.generation,
                weights: weights[&job.genome_id].clone(),
                seed: job.seed,
                stored_fitness: job.fitness.unwrap_or(f64::NAN),
            });
        }
    }
    // By generation (stable: each run's trials stay in job order), so that the in-process GA
    // breeds every run's generation g before any run's g + 1.
    trials.sort_by_key(|trial| trial.generation);
    let generation_times = sqlx_generation_times(&server).await?;
    store.close().await;
    Ok(Distributed {
        elapsed,
        trials,
        generation_times,
        server_cpu,
        worker_cpu,
        worker_overhead_cpu,
        round_trip,
    })
}

fn rate(count: usize, elapsed: Duration) -> f64 {
    count as f64 / elapsed.as_secs_f64()
}

/// Each in-process baseline's times, one per pass.
struct Baseline {
    name: &'static str,
    times: Vec<Duration>,
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<()> {
    let settings = parse_args()?;
    // Interleaved passes (distributed, in-process flat, in-process by generation, distributed,
    // ...) so that a change in the machine's other load affects every side alike.
    let mut runs: Vec<Distributed> = Vec::new();
    let mut baselines = [
        Baseline {
            name: "in-process, 2 threads, all trials at once:     ",
            times: Vec::new(),
        },
        Baseline {
            name: "in-process, 2 threads, generation by generation:",
            times: Vec::new(),
        },
    ];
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
        let all_at_once = std::iter::once(0..reference.len()).collect::<Vec<_>>();
        let groups = [all_at_once, generation_groups(&reference)];
        for (baseline, groups) in baselines.iter_mut().zip(&groups) {
            let own_cpu_before = cpu_seconds(std::process::id()).unwrap_or(f64::NAN);
            let (elapsed, matched) = in_process(&reference, groups, 2, settings.steps);
            if pass == 0 && own_cpu_1.is_nan() {
                own_cpu_1 = cpu_seconds(std::process::id()).unwrap_or(f64::NAN) - own_cpu_before;
            }
            all_match &= matched;
            baseline.times.push(elapsed);
        }
    }
    let count = trials.as_ref().map_or(0, |t| t.len());
    let passes = runs.len();
    let distributed_total: Duration = runs.iter().map(|r| r.elapsed).sum();
    let distributed_rate = rate(passes * count, distributed_total);
    let seconds = |times: &mut dyn Iterator<Item = Duration>| {
        times
            .map(|t| format!("{:.2} s", t.as_secs_f64()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "{} trials of {} steps ({} run(s): wall-seek{}; {} genomes x {} generations x {} trials each), each side run {} times",
        count,
        settings.steps,
        settings.runs,
        if settings.runs > 1 {
            ", corner-seek at the same time"
        } else {
            ""
        },
        settings.population,
        settings.generations,
        settings.trials,
        passes
    );
    println!(
        "server + {} worker processes:                    {:>8.1} evaluations/s ({})",
        settings.workers,
        distributed_rate,
        seconds(&mut runs.iter().map(|r| r.elapsed))
    );
    for baseline in &baselines {
        let total: Duration = baseline.times.iter().sum();
        println!(
            "{} {:>8.1} evaluations/s ({})",
            baseline.name,
            rate(passes * count, total),
            seconds(&mut baseline.times.iter().copied())
        );
    }
    for baseline in &baselines {
        let total: Duration = baseline.times.iter().sum();
        let mut pass_ratios: Vec<f64> = runs
            .iter()
            .zip(&baseline.times)
            .map(|(run, local)| local.as_secs_f64() / run.elapsed.as_secs_f64())
            .collect();
        let listed = pass_ratios
            .iter()
            .map(|r| format!("{r:.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        let (low, high) = mean_interval(&pass_ratios);
        pass_ratios.sort_by(f64::total_cmp);
        // The machine's other load only ever adds time: the fastest pass of each side is the
        // least disturbed one.
        let fastest = |times: &mut dyn Iterator<Item = Duration>| {
            times.min().unwrap_or_default().as_secs_f64()
        };
        let best_of_best = fastest(&mut baseline.times.iter().copied())
            / fastest(&mut runs.iter().map(|r| r.elapsed));
        println!(
            "ratio distributed / {}: {:.3}, median pass {:.3}, mean pass {:.3} (95 % interval {low:.3}–{high:.3}), fastest pass against fastest pass {best_of_best:.3} (per pass: {listed})",
            baseline.name.trim_end().trim_end_matches(':'),
            distributed_rate / rate(passes * count, total),
            pass_ratios[pass_ratios.len() / 2],
            pass_ratios.iter().sum::<f64>() / pass_ratios.len() as f64,
        );
    }
    println!(
        "one {}-genome generation through the server: {:.3} s (run time / generations / runs); per generation from the store: {}",
        settings.population,
        distributed_total.as_secs_f64()
            / (passes as f64 * f64::from(settings.generations) * f64::from(settings.runs)),
        runs.iter()
            .map(|r| r.generation_times.clone())
            .collect::<Vec<_>>()
            .join(" | ")
    );
    for (pass, run) in runs.iter().enumerate() {
        println!(
            "pass {}: CPU seconds server {:.2}, workers {} (outside trial threads {:.2}); GetStatus round trip {:.2} ms",
            pass + 1,
            run.server_cpu,
            run.worker_cpu
                .iter()
                .map(|c| format!("{c:.2}"))
                .collect::<Vec<_>>()
                .join(", "),
            run.worker_overhead_cpu,
            run.round_trip.as_secs_f64() * 1000.0
        );
    }
    println!("first in-process pass (all trials at once): CPU seconds {own_cpu_1:.2}");
    println!(
        "in-process fitness identical to the stored fitness: {all_match}; every run's history identical: {same_history}"
    );
    Ok(())
}

/// An approximate 95 % interval for the mean of `values` (mean ± 2 standard errors; NaN for
/// fewer than two values): how far the machine's noise leaves the mean pass ratio uncertain.
fn mean_interval(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    if values.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n;
    let variance = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let half = 2.0 * (variance / n).sqrt();
    (mean - half, mean + half)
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
    let span: Option<i64> =
        sqlx::query_scalar("SELECT MAX(completed_unix_ms) - MIN(created_unix_ms) FROM generations")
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
    Ok(format!(
        "{leases} leases, first generation created to last completed {:.3} s: {times}",
        span.unwrap_or(0) as f64 / 1000.0
    ))
}
