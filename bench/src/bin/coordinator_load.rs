//! `coordinator_load`: a benchmark of the coordinator alone (not a test). It starts the real
//! `evolve-server` of its own build profile on a temporary database, creates one wall-seek run
//! big enough never to run dry, and drives it with many lightweight simulated workers (tokio
//! tasks, each with its own gRPC connection) that register, lease jobs in batches, "evaluate"
//! them trivially (the fitness is the sum of the genome's weights) and submit the results, with
//! a heartbeat now and then. It prints the sustained accepted evaluations per second, the
//! p50/p99 latency of `LeaseJobs` and `SubmitResults`, the RPC errors seen and the server's
//! peak resident memory. Nothing is simulated, so the figure is the cost of gRPC and the store per
//! evaluation, the ceiling the coordinator puts on a fleet of real workers.
//!
//! `--engines sqlite,postgres` measures the coordinator on each store in turn, in the same run:
//! a SQLite file in a temporary folder, and a database on a throwaway PostgreSQL cluster on
//! loopback with PostgreSQL's default settings (`testpg`, which needs PostgreSQL's server
//! binaries installed), and prints the figures side by side.
//!
//! ```text
//! cargo build --release -p evolve-server
//! cargo run --release -p evolve-bench --bin coordinator_load -- [--workers 200] [--seconds 20] \
//!     [--batch 64] [--population 20000] [--engines sqlite,postgres]
//! ```
//!
//! The simulated workers live in this file as plain functions ([`run_load`],
//! [`simulated_worker`]) so that the load test (`tests/tests/load.rs`) drives the server with the
//! very same code; there they are checked for correctness, here they are only timed.

use std::{
    collections::BTreeMap,
    path::Path,
    sync::{
        Arc,
        atomic::{AtomicBool, Ordering},
    },
    time::{Duration, Instant},
};

use anyhow::{Context, Result, bail};
use evolve_worker::ClientConfig;
use proto::v1::{
    GetStatusRequest, HeartbeatRequest, Job, JobResult, LeaseJobsRequest, RegisterRequest,
    RunState, SubmitResultsRequest, job::Task,
};
use tokio::sync::Barrier;
use tonic::Code;

/// How long a simulated worker holding no job lets the server hold its lease call.
pub const LONG_POLL_MS: u32 = 1000;

/// How a load is shaped.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Simulated workers, each with its own connection.
    pub workers: usize,
    /// Jobs asked for per `LeaseJobs` call.
    pub batch: u32,
    /// How long the workers run (they also stop when the run finishes).
    pub duration: Duration,
    /// The longest a worker waits after an empty lease (the server's `retry_after_ms` is
    /// honoured up to this, so the coordinator, not the polling, is what is measured).
    pub max_retry_wait: Duration,
}

/// An RPC that failed.
#[derive(Clone, Debug)]
pub struct RpcError {
    pub rpc: &'static str,
    pub code: Code,
    pub message: String,
}

/// What one simulated worker did.
#[derive(Clone, Debug, Default)]
pub struct WorkerTally {
    /// Ids of the jobs whose results the server accepted.
    pub accepted: Vec<i64>,
    /// Every failed RPC.
    pub errors: Vec<RpcError>,
    /// Latency of each `LeaseJobs` call, microseconds.
    pub lease_us: Vec<u64>,
    /// Latency of each `SubmitResults` call, microseconds.
    pub submit_us: Vec<u64>,
    /// `LeaseJobs` calls that returned no job.
    pub empty_leases: u64,
    pub heartbeats: u64,
}

impl WorkerTally {
    fn absorb(&mut self, other: WorkerTally) {
        self.accepted.extend(other.accepted);
        self.errors.extend(other.errors);
        self.lease_us.extend(other.lease_us);
        self.submit_us.extend(other.submit_us);
        self.empty_leases += other.empty_leases;
        self.heartbeats += other.heartbeats;
    }
}

/// The outcome of a load.
#[derive(Clone, Debug)]
pub struct LoadReport {
    /// Every worker's tally, merged.
    pub tally: WorkerTally,
    /// From the moment every worker was connected and registered to the moment all stopped.
    pub elapsed: Duration,
    /// Workers that could not connect or register (their errors are in the tally).
    pub failed_to_start: usize,
    /// The server's resident memory before the load, at the end, and its peak (kB).
    pub rss_start_kb: u64,
    pub rss_end_kb: u64,
    pub rss_peak_kb: u64,
    /// Whether the run finished during the load.
    pub run_finished: bool,
}

impl LoadReport {
    /// Accepted evaluations per second over the whole load.
    pub fn evaluations_per_second(&self) -> f64 {
        self.tally.accepted.len() as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }

    /// Failed RPCs by (rpc, code).
    pub fn error_counts(&self) -> BTreeMap<(&'static str, String), usize> {
        let mut counts = BTreeMap::new();
        for error in &self.tally.errors {
            *counts
                .entry((error.rpc, format!("{:?}", error.code)))
                .or_default() += 1;
        }
        counts
    }
}

/// The trivial evaluation: the sum of the weights (deterministic, free).
pub fn trivial_fitness(weights: &[f64]) -> f64 {
    weights.iter().sum()
}

/// The `p`-quantile (0..=1) of `values`, sorting them; 0 when empty.
pub fn quantile(values: &mut [u64], p: f64) -> u64 {
    if values.is_empty() {
        return 0;
    }
    values.sort_unstable();
    let index = ((values.len() - 1) as f64 * p).round() as usize;
    values[index.min(values.len() - 1)]
}

/// A value of `/proc/<pid>/status` in kB (`field` such as `VmRSS` or `VmHWM`).
pub fn proc_status_kb(pid: u32, field: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    text.lines().find_map(|line| {
        let rest = line.strip_prefix(field)?.strip_prefix(':')?;
        rest.split_whitespace().next()?.parse().ok()
    })
}

/// The pid of the process whose command line has the argument `needle` (e.g. a server's unique
/// database path).
pub fn pid_with_argument(needle: &Path) -> Option<u32> {
    let needle = needle.display().to_string();
    for entry in std::fs::read_dir("/proc").ok()? {
        let Ok(entry) = entry else { continue };
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|name| name.parse::<u32>().ok())
        else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        if cmdline
            .split(|&byte| byte == 0)
            .any(|arg| arg == needle.as_bytes())
        {
            return Some(pid);
        }
    }
    None
}

fn elapsed_us(start: Instant) -> u64 {
    u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX)
}

/// One simulated worker: connects (its own channel), registers, waits at `barrier` for the
/// others, then leases, evaluates trivially and submits until `stop` is set or `deadline`
/// passes. Returns its tally; `Err` only when it could not connect or register (with the tally
/// holding the error).
pub async fn simulated_worker(
    config: ClientConfig,
    batch: u32,
    max_retry_wait: Duration,
    barrier: Arc<Barrier>,
    stop: Arc<AtomicBool>,
    duration: Duration,
) -> std::result::Result<WorkerTally, WorkerTally> {
    let mut tally = WorkerTally::default();
    let registered = async {
        let channel = config.channel().await.map_err(|e| RpcError {
            rpc: "connect",
            code: Code::Unavailable,
            message: e.to_string(),
        })?;
        let mut client = config.worker_client_on(channel).map_err(|e| RpcError {
            rpc: "connect",
            code: Code::InvalidArgument,
            message: e.to_string(),
        })?;
        let response = client
            .register(RegisterRequest {
                hostname: "load-test".to_owned(),
                threads: 1,
                version: "load".to_owned(),
            })
            .await
            .map_err(|status| RpcError {
                rpc: "Register",
                code: status.code(),
                message: status.message().to_owned(),
            })?
            .into_inner();
        Ok::<_, RpcError>((client, response))
    }
    .await;
    // Everyone meets at the barrier, connected or not, so the clock starts together.
    barrier.wait().await;
    let (mut client, registration) = match registered {
        Ok(ok) => ok,
        Err(error) => {
            tally.errors.push(error);
            return Err(tally);
        }
    };
    let worker_id = registration.worker_id;
    let worker_secret = registration.worker_secret;
    let heartbeat_every = Duration::from_millis(u64::from(registration.heartbeat_interval_ms));
    let deadline = Instant::now() + duration;
    let mut last_heartbeat = Instant::now();
    // Jobs leased and not yet evaluated.
    let mut in_hand: Vec<Job> = Vec::new();
    while !stop.load(Ordering::Relaxed) && Instant::now() < deadline {
        if last_heartbeat.elapsed() >= heartbeat_every {
            last_heartbeat = Instant::now();
            match client
                .heartbeat(HeartbeatRequest {
                    worker_id: worker_id.clone(),
                    job_ids: in_hand.iter().map(|job| job.job_id).collect(),
                    worker_secret: worker_secret.clone(),
                })
                .await
            {
                Ok(_) => tally.heartbeats += 1,
                Err(status) => tally.errors.push(RpcError {
                    rpc: "Heartbeat",
                    code: status.code(),
                    message: status.message().to_owned(),
                }),
            }
        }
        if in_hand.is_empty() {
            // Holding nothing: a long poll, as the real worker does.
            let started = Instant::now();
            let leased = client
                .lease_jobs(LeaseJobsRequest {
                    worker_id: worker_id.clone(),
                    max_jobs: batch,
                    wait_ms: LONG_POLL_MS,
                    worker_secret: worker_secret.clone(),
                })
                .await;
            tally.lease_us.push(elapsed_us(started));
            let leased = match leased {
                Ok(response) => response.into_inner(),
                Err(status) => {
                    tally.errors.push(RpcError {
                        rpc: "LeaseJobs",
                        code: status.code(),
                        message: status.message().to_owned(),
                    });
                    tokio::time::sleep(max_retry_wait).await;
                    continue;
                }
            };
            if leased.jobs.is_empty() {
                tally.empty_leases += 1;
                if started.elapsed() < Duration::from_millis(u64::from(LONG_POLL_MS / 2)) {
                    // A server that answered at once: wait as it asks.
                    let wait =
                        Duration::from_millis(u64::from(leased.retry_after_ms)).min(max_retry_wait);
                    tokio::time::sleep(wait).await;
                }
                continue;
            }
            in_hand = leased.jobs;
        }
        let results: Vec<JobResult> = in_hand
            .iter()
            .map(|job| {
                let (fitness, steps) = match &job.task {
                    Some(Task::FitnessTrial(trial)) => {
                        (trivial_fitness(&trial.weights), trial.control_steps)
                    }
                    Some(Task::ForagingTrial(trial)) => {
                        (trivial_fitness(&trial.salience_weights), 1)
                    }
                    None => (0.0, 0),
                };
                JobResult {
                    job_id: job.job_id,
                    lease_token: job.lease_token.clone(),
                    fitness,
                    steps,
                    termination: "completed".to_owned(),
                    foraging: None,
                }
            })
            .collect();
        in_hand.clear();
        let ids: Vec<i64> = results.iter().map(|result| result.job_id).collect();
        // The results and the next batch in one call, as the real worker does.
        let started = Instant::now();
        let submitted = client
            .submit_results(SubmitResultsRequest {
                worker_id: worker_id.clone(),
                results,
                lease_max_jobs: batch,
                worker_secret: worker_secret.clone(),
            })
            .await;
        tally.submit_us.push(elapsed_us(started));
        match submitted {
            Ok(response) => {
                let response = response.into_inner();
                let accepted = response.accepted as usize;
                if accepted == ids.len() {
                    tally.accepted.extend(ids);
                } else {
                    tally.errors.push(RpcError {
                        rpc: "SubmitResults",
                        code: Code::Internal,
                        message: format!("{accepted} of {} results accepted", ids.len()),
                    });
                }
                in_hand = response.jobs;
            }
            Err(status) => tally.errors.push(RpcError {
                rpc: "SubmitResults",
                code: status.code(),
                message: status.message().to_owned(),
            }),
        }
    }
    Ok(tally)
}

/// Drives run `run_id` on the server at `config` (process `server_pid`) with `options.workers`
/// simulated workers; stops them when the run finishes or the time is up.
pub async fn run_load(
    config: &ClientConfig,
    options: &LoadOptions,
    server_pid: u32,
    run_id: i64,
) -> Result<LoadReport> {
    let rss = |field| proc_status_kb(server_pid, field).unwrap_or(0);
    let rss_start_kb = rss("VmRSS");
    let barrier = Arc::new(Barrier::new(options.workers + 1));
    let stop = Arc::new(AtomicBool::new(false));
    let mut handles = Vec::with_capacity(options.workers);
    for _ in 0..options.workers {
        handles.push(tokio::spawn(simulated_worker(
            config.clone(),
            options.batch,
            options.max_retry_wait,
            barrier.clone(),
            stop.clone(),
            options.duration,
        )));
    }
    barrier.wait().await;
    let started = Instant::now();
    // The monitor: stops the workers when the run finishes.
    let monitor =
        {
            let config = config.clone();
            let stop = stop.clone();
            let deadline = started + options.duration;
            tokio::spawn(async move {
                let mut client = config.user_client().await.ok();
                while Instant::now() < deadline && !stop.load(Ordering::Relaxed) {
                    tokio::time::sleep(Duration::from_millis(200)).await;
                    let Some(c) = client.as_mut() else { continue };
                    if let Ok(status) = c.get_status(GetStatusRequest {}).await
                        && status.into_inner().runs.iter().any(|run| {
                            run.run_id == run_id && run.state == RunState::Finished as i32
                        })
                    {
                        stop.store(true, Ordering::Relaxed);
                        return true;
                    }
                }
                false
            })
        };
    let mut tally = WorkerTally::default();
    let mut failed_to_start = 0;
    for handle in handles {
        match handle.await.context("a simulated worker panicked")? {
            Ok(worker) => tally.absorb(worker),
            Err(worker) => {
                failed_to_start += 1;
                tally.absorb(worker);
            }
        }
    }
    let elapsed = started.elapsed();
    stop.store(true, Ordering::Relaxed);
    let run_finished = monitor.await.unwrap_or(false);
    Ok(LoadReport {
        tally,
        elapsed,
        failed_to_start,
        rss_start_kb,
        rss_end_kb: rss("VmRSS"),
        rss_peak_kb: rss("VmHWM"),
        run_finished,
    })
}

const USAGE: &str = "\
coordinator_load: accepted evaluations per second of the evolve coordinator alone (gRPC and
SQLite, trivial evaluation), with many simulated workers on one machine.

Build the server first, in the same profile:
    cargo build --release -p evolve-server
    cargo run --release -p evolve-bench --bin coordinator_load -- [OPTIONS]

Options:
    --workers N      simulated workers, one connection each   [default: 200]
    --seconds S      how long to drive the server              [default: 20]
    --batch B        jobs per LeaseJobs call                   [default: 64]
    --population P   genomes per generation of the run         [default: 20000]
    --engines LIST   stores to measure in turn: sqlite, postgres [default: sqlite]
    --metrics-listen ADDR  start the server with --metrics-listen ADDR (every RPC timed);
                     the endpoint is scraped once at the end  [default: off]
    --help           this text";

struct Args {
    workers: usize,
    seconds: u64,
    batch: u32,
    population: u32,
    engines: Vec<Engine>,
    metrics_listen: Option<std::net::SocketAddr>,
}

/// A store the coordinator runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    Sqlite,
    Postgres,
}

impl Engine {
    fn name(self) -> &'static str {
        match self {
            Engine::Sqlite => "sqlite",
            Engine::Postgres => "postgres",
        }
    }
}

fn parse_args() -> Result<Args> {
    let mut args = Args {
        workers: 200,
        seconds: 20,
        batch: 64,
        population: 20000,
        engines: vec![Engine::Sqlite],
        metrics_listen: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        if flag == "--help" || flag == "-h" {
            println!("{USAGE}");
            std::process::exit(0);
        }
        let value = it
            .next()
            .with_context(|| format!("{flag} needs a value\n\n{USAGE}"))?;
        let bad = || format!("invalid value {value:?} for {flag}");
        match flag.as_str() {
            "--workers" => args.workers = value.parse().with_context(bad)?,
            "--seconds" => args.seconds = value.parse().with_context(bad)?,
            "--batch" => args.batch = value.parse().with_context(bad)?,
            "--population" => args.population = value.parse().with_context(bad)?,
            "--engines" => {
                args.engines = value
                    .split(',')
                    .map(|name| match name.trim() {
                        "sqlite" => Ok(Engine::Sqlite),
                        "postgres" => Ok(Engine::Postgres),
                        other => bail!("unknown engine {other:?}: sqlite or postgres"),
                    })
                    .collect::<Result<_>>()?
            }
            "--metrics-listen" => args.metrics_listen = Some(value.parse().with_context(bad)?),
            _ => bail!("unknown flag {flag}\n\n{USAGE}"),
        }
    }
    if args.workers == 0 || args.batch == 0 || args.seconds == 0 || args.population == 0 {
        bail!("--workers, --seconds, --batch and --population must be at least 1");
    }
    Ok(args)
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let mut figures = Vec::new();
        for &engine in &args.engines {
            println!("== {}", engine.name());
            figures.push((engine, benchmark(&args, engine).await?));
        }
        if figures.len() > 1 {
            println!(
                "accepted evaluations per second, same run: {}",
                figures
                    .iter()
                    .map(|(engine, rate)| format!("{} {rate:.0}", engine.name()))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        Ok(())
    })
}

/// One measurement on `engine`; returns the accepted evaluations per second.
async fn benchmark(args: &Args, engine: Engine) -> Result<f64> {
    use evolve_tests::{ServerOptions, ServerProcess, create_run, small_run, thread_cpu_seconds};
    use proto::v1::Behaviour;

    let dir = tempfile::tempdir()?;
    let server = ServerProcess::start(
        dir.path(),
        ServerOptions {
            lease_seconds: 60,
            postgres: (engine == Engine::Postgres)
                .then(|| testpg::cluster(testpg::Durability::Defaults).fresh_database()),
            extra_args: match args.metrics_listen {
                Some(address) => vec!["--metrics-listen".to_owned(), address.to_string()],
                None => Vec::new(),
            },
            ..ServerOptions::default()
        },
    )
    .await?;
    let pid = pid_with_argument(Path::new(&server.db_url())).context("find the server's pid")?;
    let mut client = server.user_client().await?;
    // Enough generations that the run outlasts the load; one trial per genome.
    let parameters = small_run(Behaviour::WallSeek, args.population, 10_000, 1, 3000, 7);
    let run = create_run(&mut client, "coordinator load", parameters).await?;
    let options = LoadOptions {
        workers: args.workers,
        batch: args.batch,
        duration: Duration::from_secs(args.seconds),
        max_retry_wait: Duration::from_millis(50),
    };
    println!(
        "server {} (pid {pid}), {} workers, batch {}, population {}, {} s, metrics {}",
        evolve_tests::binary("evolve-server").display(),
        args.workers,
        args.batch,
        args.population,
        args.seconds,
        args.metrics_listen
            .map_or_else(|| "off".to_owned(), |address| format!("on {address}"))
    );
    let cpu_before = thread_cpu_seconds(pid);
    let own_before = thread_cpu_seconds(std::process::id());
    let mut report = run_load(&server.client_config(), &options, pid, run.run_id).await?;
    let cpu_after = thread_cpu_seconds(pid);
    let own_after = thread_cpu_seconds(std::process::id());
    let status = evolve_tests::run_status(&server.client_config(), run.run_id).await?;
    let tally = &mut report.tally;
    let lease_calls = tally.lease_us.len();
    let submit_calls = tally.submit_us.len();
    let lease = (
        quantile(&mut tally.lease_us, 0.5),
        quantile(&mut tally.lease_us, 0.99),
    );
    let submit = (
        quantile(&mut tally.submit_us, 0.5),
        quantile(&mut tally.submit_us, 0.99),
    );
    println!(
        "accepted evaluations: {} in {:.2} s = {:.0} per second",
        report.tally.accepted.len(),
        report.elapsed.as_secs_f64(),
        report.evaluations_per_second()
    );
    println!(
        "run at generation {} with {} jobs done",
        status.generation, status.jobs_done
    );
    println!(
        "LeaseJobs:     {lease_calls} calls ({} empty), p50 {:.2} ms, p99 {:.2} ms",
        report.tally.empty_leases,
        lease.0 as f64 / 1000.0,
        lease.1 as f64 / 1000.0
    );
    println!(
        "SubmitResults: {submit_calls} calls, p50 {:.2} ms, p99 {:.2} ms",
        submit.0 as f64 / 1000.0,
        submit.1 as f64 / 1000.0
    );
    println!("heartbeats: {}", report.tally.heartbeats);
    println!(
        "server RSS: {:.1} MB at the start, {:.1} MB at the end, peak {:.1} MB",
        report.rss_start_kb as f64 / 1024.0,
        report.rss_end_kb as f64 / 1024.0,
        report.rss_peak_kb as f64 / 1024.0
    );
    println!(
        "workers that failed to start: {}; RPC errors: {:?}",
        report.failed_to_start,
        report.error_counts()
    );
    let spent = |after: &BTreeMap<String, f64>, before: &BTreeMap<String, f64>| {
        after
            .iter()
            .map(|(name, seconds)| {
                let used = seconds - before.get(name).copied().unwrap_or(0.0);
                format!("{name} {used:.1} s")
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "server CPU by thread during the load: {}",
        spent(&cpu_after, &cpu_before)
    );
    println!(
        "simulated workers' CPU (this process): {}",
        spent(&own_after, &own_before)
    );
    if let Some(error) = report.tally.errors.first() {
        println!(
            "first error: {} {:?}: {}",
            error.rpc, error.code, error.message
        );
    }
    if let Some(address) = args.metrics_listen {
        let exposition = scrape_metrics(address)?;
        let timed: Vec<&str> = exposition
            .lines()
            .filter(|line| line.starts_with("evolve_rpc_duration_seconds_count"))
            .collect();
        println!("metrics: RPC calls timed: {}", timed.join("; "));
        println!(
            "metrics: the store's writer held, of the load's {:.2} s: {}",
            report.elapsed.as_secs_f64(),
            writer_held(&exposition)
        );
    }
    Ok(report.evaluations_per_second())
}

/// Each operation's count, mean and total of `evolve_store_writer_seconds` in an exposition, in
/// a line (`lease 1792 x 0.91 ms = 1.63 s; ...`).
fn writer_held(exposition: &str) -> String {
    use evolve_server::monitoring::{STORE_WRITER_SECONDS, WriterOperation};
    let series = |suffix: &str, operation: &str| {
        let prefix = format!("{STORE_WRITER_SECONDS}_{suffix}{{operation=\"{operation}\"}} ");
        exposition
            .lines()
            .find_map(|line| line.strip_prefix(prefix.as_str()))
            .and_then(|value| value.trim().parse::<f64>().ok())
    };
    WriterOperation::ALL
        .into_iter()
        .map(WriterOperation::label)
        .filter_map(|operation| {
            let count = series("count", operation)?;
            let sum = series("sum", operation)?;
            Some(format!(
                "{operation} {count} x {:.2} ms = {sum:.2} s",
                1000.0 * sum / count.max(1.0)
            ))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The body of `GET /metrics` at `address`.
fn scrape_metrics(address: std::net::SocketAddr) -> Result<String> {
    use std::io::{Read, Write};
    let mut stream = std::net::TcpStream::connect(address)?;
    stream.set_read_timeout(Some(Duration::from_secs(10)))?;
    stream.write_all(b"GET /metrics HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")?;
    let mut response = String::new();
    stream.read_to_string(&mut response)?;
    let (_, body) = response
        .split_once("\r\n\r\n")
        .context("not an HTTP response")?;
    Ok(body.to_owned())
}
