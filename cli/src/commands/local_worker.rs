//! `evolve-cli local-worker` (hidden): a worker process of the pipeline, started by `pipeline`
//! with the embedded coordinator's address and token. It runs `evolve_worker::run` on
//! `--threads` trial threads (the pipeline asks for one) until its standard input closes (the
//! pipeline stopped or died).

use std::io::Read;

use anyhow::Context;
use clap::Args;
use evolve_worker::{ClientConfig, WorkerConfig};

/// A worker process of the pipeline (started by the pipeline itself, not by people).
#[derive(Debug, Args)]
pub struct LocalWorkerArgs {
    #[arg(long)]
    pub server: String,
    #[arg(long, env = "EVOLVE_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    #[arg(long, default_value_t = 1)]
    pub threads: u32,
    /// As `evolve-worker --trials-together` (the pipeline's workers inherit the variable).
    #[arg(
        long,
        env = "EVOLVE_TRIALS_TOGETHER",
        default_value_t = evolve_worker::pool::MAX_JOBS_PER_TAKE as u32,
        value_parser = clap::value_parser!(u32).range(1..=256)
    )]
    pub trials_together: u32,
}

/// Runs a local worker until its standard input closes (the pipeline stopped or died).
pub fn run(args: LocalWorkerArgs) -> anyhow::Result<()> {
    let mut client = ClientConfig::new(args.server);
    if let Some(token) = args.token {
        client = client.with_token(token);
    }
    let mut config = WorkerConfig::new(client);
    config.threads = args.threads as usize;
    config.trials_together = args.trials_together as usize;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let stdin_closed = async {
        // A blocking read of stdin returns when the parent closes the pipe or dies.
        let _ = tokio::task::spawn_blocking(|| {
            let mut sink = [0u8; 64];
            let mut stdin = std::io::stdin();
            while matches!(stdin.read(&mut sink), Ok(n) if n > 0) {}
        })
        .await;
    };
    runtime.block_on(evolve_worker::run(config, stdin_closed))?;
    Ok(())
}
