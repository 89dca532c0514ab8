//! `evolve-worker`: parses flags, sets up tracing (to stderr) and runs the worker until SIGINT or
//! SIGTERM (with `--exit-when-done`, also until the server has no open run). Exit code 0 after a clean shutdown, 1 on an error (bad token, server unreachable
//! within `--connect-timeout`), 2 on a bad flag.

use std::{process::ExitCode, time::Duration};

use anyhow::Context;
use clap::Parser;
use evolve_worker::{ClientArgs, WorkerConfig};
use terminal::{colour_logs, log_levels, parse_command_line};
use tracing_subscriber::layer::SubscriberExt as _;
use tracing_subscriber::util::SubscriberInitExt as _;

/// Leases trials from an evolve server and runs them on this machine's cores.
#[derive(Debug, Parser)]
#[command(name = "evolve-worker", version, about)]
struct Cli {
    #[command(flatten)]
    client: ClientArgs,
    /// Trial threads (default: the number of cores).
    #[arg(long, env = "EVOLVE_THREADS", value_parser = clap::value_parser!(u32).range(1..=1024))]
    threads: Option<u32>,
    /// Jobs to keep in hand (default: adapted to the trial and network times, 2 to 32 per thread).
    #[arg(long, env = "EVOLVE_BATCH", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    batch: Option<u32>,
    /// The most fitness trials a thread steps side by side in one world (1: one at a time); the
    /// results are the same bits whatever it is.
    #[arg(
        long,
        env = "EVOLVE_TRIALS_TOGETHER",
        default_value_t = evolve_worker::pool::MAX_JOBS_PER_TAKE as u32,
        value_parser = clap::value_parser!(u32).range(1..=256)
    )]
    trials_together: u32,
    /// Give up if the server has not answered within this many seconds at start (default:
    /// keep trying).
    #[arg(long, env = "EVOLVE_CONNECT_TIMEOUT", value_name = "SECONDS")]
    connect_timeout: Option<u64>,
    /// How long a shutdown waits for the trials in progress, seconds.
    #[arg(
        long,
        env = "EVOLVE_DRAIN_TIMEOUT",
        value_name = "SECONDS",
        default_value_t = 60
    )]
    drain_timeout: u64,
    /// Stop once the server says no run is running or waiting and nothing is in hand (exit code
    /// 0): for a bounded experiment, such as a Kubernetes Job or a Slurm job array. Create the
    /// runs before starting such workers.
    #[arg(long, env = "EVOLVE_EXIT_WHEN_DONE")]
    exit_when_done: bool,
    /// Log lines as text, or as one JSON object a line for log collectors.
    #[arg(long, env = "EVOLVE_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
}

/// How log lines are written to standard error.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object a line: timestamp, level, target, fields (message and the others).
    Json,
}

async fn shutdown_signal() {
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(error) => {
                tracing::warn!(%error, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        () = terminate => {}
    }
    tracing::info!("shutdown requested");
}

fn main() -> ExitCode {
    let cli: Cli = parse_command_line();
    let logs = tracing_subscriber::registry().with(log_levels(tracing::Level::INFO));
    let layer = tracing_subscriber::fmt::layer().with_writer(std::io::stderr);
    match cli.log_format {
        LogFormat::Text => logs.with(layer.with_ansi(colour_logs())).init(),
        LogFormat::Json => logs.with(layer.json().with_ansi(false)).init(),
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let client = cli.client.to_config().context("bad client settings")?;
    let mut config = WorkerConfig::new(client);
    if let Some(threads) = cli.threads {
        config.threads = threads as usize;
    }
    config.batch = cli.batch.map(|batch| batch as usize);
    config.trials_together = cli.trials_together as usize;
    config.connect_timeout = cli.connect_timeout.map(Duration::from_secs);
    config.drain_timeout = Duration::from_secs(cli.drain_timeout);
    config.exit_when_done = cli.exit_when_done;
    // The runtime only moves messages; the trials run on the worker's own threads.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let summary = runtime.block_on(evolve_worker::run(config, shutdown_signal()))?;
    tracing::info!(?summary, "done");
    Ok(())
}
