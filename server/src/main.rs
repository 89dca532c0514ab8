//! `evolve-server`: parses flags, sets up tracing and runs the coordinator.

use std::{net::SocketAddr, path::PathBuf};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use evolve_server::{
    FileConfig, ServerConfig,
    config::{self, DEFAULT_DB, DEFAULT_LEASE_SECONDS, DEFAULT_LISTEN, TlsPem},
};

#[derive(Parser)]
#[command(
    name = "evolve-server",
    version,
    about = "The evolve coordinator: GA, job queue, SQLite store"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve until SIGINT or SIGTERM.
    Start(StartArgs),
}

#[derive(clap::Args)]
struct StartArgs {
    /// Address to listen on [default: 127.0.0.1:50051].
    #[arg(long)]
    listen: Option<SocketAddr>,
    /// SQLite database file (created if missing) [default: ./evolve.db].
    #[arg(long)]
    db: Option<PathBuf>,
    /// TOML config file (same settings, plus the default experiment's parameters).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Bearer token every client must present.
    #[arg(
        long,
        env = "EVOLVE_TOKEN",
        hide_env_values = true,
        conflicts_with = "token_file"
    )]
    token: Option<String>,
    /// File holding the token.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// PEM certificate chain for TLS.
    #[arg(long, requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// PEM private key for TLS.
    #[arg(long, requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Allow a non-loopback address without a token.
    #[arg(long)]
    insecure: bool,
    /// Seconds a leased job stays with a worker without a heartbeat [default: 30].
    #[arg(long)]
    lease_seconds: Option<u32>,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(runtime) => runtime,
        Err(error) => {
            eprintln!("error: cannot start the async runtime: {error}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match runtime.block_on(start(cli)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {}", one_line(&error));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line, leaving out a cause its parent's message already says.
fn one_line(error: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if !line.contains(&text) {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
        }
    }
    line
}

async fn start(cli: Cli) -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let Command::Start(args) = cli.command;
    let file = match &args.config {
        Some(path) => FileConfig::load(path)?,
        None => FileConfig::default(),
    };
    let listen = match args.listen.or(file.listen) {
        Some(addr) => addr,
        None => DEFAULT_LISTEN.parse().context("default listen address")?,
    };
    let token = match (&args.token, &args.token_file, &file.token, &file.token_file) {
        (Some(token), _, _, _) => Some(token.clone()),
        (None, Some(path), _, _) => Some(config::read_token_file(path)?),
        (None, None, Some(token), _) => Some(token.clone()),
        (None, None, None, Some(path)) => Some(config::read_token_file(path)?),
        _ => None,
    };
    let insecure = args.insecure || file.insecure.unwrap_or(false);
    config::check_exposure(listen, token.as_deref(), insecure)?;
    let tls = match (
        args.tls_cert.or(file.tls_cert),
        args.tls_key.or(file.tls_key),
    ) {
        (Some(cert), Some(key)) => Some(TlsPem::read(&cert, &key)?),
        (None, None) => None,
        _ => bail!(config::ConfigError::TlsHalf),
    };
    let mut config = ServerConfig::new(
        args.db
            .or(file.db)
            .unwrap_or_else(|| PathBuf::from(DEFAULT_DB)),
    );
    config.token = token;
    config.tls = tls;
    config.lease_seconds = args
        .lease_seconds
        .or(file.lease_seconds)
        .unwrap_or(DEFAULT_LEASE_SECONDS);
    config.experiment = file.experiment;
    config.validate()?;

    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .with_context(|| format!("cannot listen on {listen}"))?;
    evolve_server::run(config, listener, shutdown_signal()).await?;
    Ok(())
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown_signal() {
    let interrupt = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut terminate) => {
                tokio::select! {
                    _ = interrupt => {}
                    _ = terminate.recv() => {}
                }
            }
            Err(_) => {
                let _ = interrupt.await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = interrupt.await;
    }
}
