//! `evolve-server`: parses flags, sets up tracing and runs the coordinator, or makes its TLS
//! files (`tls init`).

use std::{net::SocketAddr, path::PathBuf, time::SystemTime};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use evolve_server::{
    FileConfig, Listeners, ServerConfig,
    certificates::{self, TlsInit},
    config::{self, DEFAULT_DB, DEFAULT_LEASE_SECONDS, DEFAULT_LISTEN, TlsPem},
    connections::{self, ConnectionLimits},
};
use terminal::{colour_logs, log_levels, parse_command_line};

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
    Start(Box<StartArgs>),
    /// TLS files for the server.
    #[command(subcommand)]
    Tls(TlsCommand),
}

#[derive(Subcommand)]
enum TlsCommand {
    /// Make a CA certificate (ca.pem, for the clients' --tls-ca) and a server certificate signed
    /// by it with its key (server.pem, server.key, for --tls-cert and --tls-key). The
    /// certificate is for the names given and localhost, 127.0.0.1 and ::1; the CA's key is not
    /// kept.
    Init(TlsInitArgs),
}

#[derive(clap::Args)]
struct TlsInitArgs {
    /// Host names and IP addresses clients will connect to, comma-separated (e.g.
    /// coordinator.example,10.0.0.5).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    names: Vec<String>,
    /// The folder to write ca.pem, server.pem and server.key into (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Days the certificates are valid.
    #[arg(long, default_value_t = certificates::DEFAULT_DAYS)]
    days: u32,
    /// Replace the files if they exist.
    #[arg(long)]
    force: bool,
}

#[derive(clap::Args)]
struct StartArgs {
    /// Address to listen on [default: 127.0.0.1:50051].
    #[arg(long, env = "EVOLVE_LISTEN")]
    listen: Option<SocketAddr>,
    /// The database: a SQLite file (created if missing; a path or sqlite://PATH) or a
    /// PostgreSQL database (postgres://USER[:PASSWORD]@HOST[:PORT]/NAME) [default: ./evolve.db].
    #[arg(long, env = "EVOLVE_DB", value_name = "PATH|URL")]
    db: Option<config::Database>,
    /// TOML config file (same settings, plus the default experiment's parameters).
    #[arg(long, env = "EVOLVE_CONFIG")]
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
    #[arg(long, env = "EVOLVE_TOKEN_FILE")]
    token_file: Option<PathBuf>,
    /// Token for the worker service only, in place of --token there: it can make worker calls
    /// and nothing else. Goes with --admin-token (or --token).
    #[arg(
        long,
        env = "EVOLVE_WORKER_TOKEN",
        hide_env_values = true,
        conflicts_with = "worker_token_file"
    )]
    worker_token: Option<String>,
    /// File holding the worker token.
    #[arg(long, env = "EVOLVE_WORKER_TOKEN_FILE")]
    worker_token_file: Option<PathBuf>,
    /// Token for the user service only (runs, status, history), in place of --token there: it
    /// cannot make worker calls. Goes with --worker-token (or --token).
    #[arg(
        long,
        env = "EVOLVE_ADMIN_TOKEN",
        hide_env_values = true,
        conflicts_with = "admin_token_file"
    )]
    admin_token: Option<String>,
    /// File holding the admin token.
    #[arg(long, env = "EVOLVE_ADMIN_TOKEN_FILE")]
    admin_token_file: Option<PathBuf>,
    /// PEM certificate chain for TLS.
    #[arg(long, env = "EVOLVE_TLS_CERT", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// PEM private key for TLS.
    #[arg(long, env = "EVOLVE_TLS_KEY", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Allow a non-loopback address without a token.
    #[arg(long, env = "EVOLVE_INSECURE")]
    insecure: bool,
    /// Seconds a leased job stays with a worker without a heartbeat [default: 30].
    #[arg(long, env = "EVOLVE_LEASE_SECONDS")]
    lease_seconds: Option<u32>,
    /// Serve the read-only web dashboard on this address (e.g. 127.0.0.1:8080; plain HTTP). A
    /// non-loopback address needs a token or --insecure, as --listen does [default: off].
    #[arg(long, env = "EVOLVE_HTTP_LISTEN", value_name = "ADDR")]
    http_listen: Option<SocketAddr>,
    /// Connections open at once; past it, new ones wait until one closes [default: 1024].
    #[arg(long, env = "EVOLVE_MAX_CONNECTIONS", value_name = "N")]
    max_connections: Option<usize>,
    /// Seconds after which a connection that sent nothing is closed; live clients answer the
    /// keepalive pings, so only silent or dead ones are [default: 60].
    #[arg(long, env = "EVOLVE_IDLE_TIMEOUT_SECONDS", value_name = "SECONDS")]
    idle_timeout_seconds: Option<f64>,
    /// Seconds of silence after which the server pings a connection (HTTP/2 PING); less than
    /// the idle timeout [default: 20].
    #[arg(
        long,
        env = "EVOLVE_KEEPALIVE_INTERVAL_SECONDS",
        value_name = "SECONDS"
    )]
    keepalive_interval_seconds: Option<f64>,
    /// Seconds a ping may go unanswered before the connection is closed [default: 20].
    #[arg(long, env = "EVOLVE_KEEPALIVE_TIMEOUT_SECONDS", value_name = "SECONDS")]
    keepalive_timeout_seconds: Option<f64>,
    /// Concurrent calls (HTTP/2 streams) one connection may have open [default: 100].
    #[arg(long, env = "EVOLVE_MAX_STREAMS_PER_CONNECTION", value_name = "N")]
    max_streams_per_connection: Option<u32>,
    /// grpc.health.v1 Watch streams open at once over all connections [default: 64].
    #[arg(long, env = "EVOLVE_MAX_HEALTH_WATCHES", value_name = "N")]
    max_health_watches: Option<usize>,
    /// Serve Prometheus metrics at http://ADDR/metrics (plain HTTP, no token: a loopback or
    /// cluster-internal address, e.g. 127.0.0.1:9090) [default: off].
    #[arg(long, env = "EVOLVE_METRICS_LISTEN", value_name = "ADDR")]
    metrics_listen: Option<SocketAddr>,
    /// Serve grpc.health.v1 alone on this address, plaintext HTTP/2 with no token and no TLS,
    /// for Kubernetes gRPC probes (e.g. 0.0.0.0:50052); it answers NOT_SERVING from the moment
    /// shutdown begins [default: off].
    #[arg(long, env = "EVOLVE_HEALTH_LISTEN", value_name = "ADDR")]
    health_listen: Option<SocketAddr>,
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

fn main() -> std::process::ExitCode {
    // Every flag that takes a value takes a negative number too (`--lease-seconds -1` is an
    // invalid value, not an unknown flag).
    let cli: Cli = parse_command_line();
    let outcome = match cli.command {
        Command::Start(args) => match tokio::runtime::Runtime::new() {
            Ok(runtime) => runtime.block_on(start(*args)),
            Err(error) => Err(anyhow::Error::new(error).context("cannot start the async runtime")),
        },
        Command::Tls(TlsCommand::Init(args)) => tls_init(args),
    };
    match outcome {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {}", one_line(&error));
            std::process::ExitCode::FAILURE
        }
    }
}

/// `tls init`: writes the three files and says what to do with them.
fn tls_init(args: TlsInitArgs) -> anyhow::Result<()> {
    let request = TlsInit {
        names: args.names,
        out: args.out,
        days: args.days,
        force: args.force,
    };
    let written = certificates::init(&request, SystemTime::now())?;
    println!(
        "wrote {} (the CA: give it to every worker and client, --tls-ca)",
        written.ca.display()
    );
    println!(
        "wrote {} and {} (the server's certificate and its key, readable by you only)",
        written.cert.display(),
        written.key.display()
    );
    println!(
        "the certificate is for {}; it expires on {} (UTC)",
        written.names.join(", "),
        written.valid_until
    );
    println!(
        "serve with: evolve-server start --tls-cert {} --tls-key {} ...",
        written.cert.display(),
        written.key.display()
    );
    Ok(())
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

/// Logs to standard error at `RUST_LOG`'s levels (default info), as text or JSON lines.
fn init_logging(format: LogFormat) {
    use tracing_subscriber::{layer::SubscriberExt as _, util::SubscriberInitExt as _};
    let logs = tracing_subscriber::registry().with(log_levels(tracing::Level::INFO));
    let layer = tracing_subscriber::fmt::layer().with_writer(std::io::stderr);
    match format {
        LogFormat::Text => logs.with(layer.with_ansi(colour_logs())).init(),
        LogFormat::Json => logs.with(layer.json().with_ansi(false)).init(),
    }
}

async fn start(args: StartArgs) -> anyhow::Result<()> {
    init_logging(args.log_format);
    let file = match &args.config {
        Some(path) => FileConfig::load(path)?,
        None => FileConfig::default(),
    };
    let listen = match args.listen.or(file.listen) {
        Some(addr) => addr,
        None => DEFAULT_LISTEN.parse().context("default listen address")?,
    };
    let connections = connection_limits(&args, &file)?;
    let token = resolve_token(&args.token, &args.token_file, &file.token, &file.token_file)?;
    let worker_token = resolve_token(
        &args.worker_token,
        &args.worker_token_file,
        &file.worker_token,
        &file.worker_token_file,
    )?;
    let admin_token = resolve_token(
        &args.admin_token,
        &args.admin_token_file,
        &file.admin_token,
        &file.admin_token_file,
    )?;
    let insecure = args.insecure || file.insecure.unwrap_or(false);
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
            .unwrap_or_else(|| config::Database::Sqlite(PathBuf::from(DEFAULT_DB))),
    );
    config.token = token;
    config.worker_token = worker_token;
    config.admin_token = admin_token;
    config.tls = tls;
    config.lease_seconds = args
        .lease_seconds
        .or(file.lease_seconds)
        .unwrap_or(DEFAULT_LEASE_SECONDS);
    config.connections = connections;
    config.experiment = file.experiment;
    config.validate()?;
    config::check_exposure(listen, config.worker_role_token(), insecure)?;
    if let Some(http_listen) = args.http_listen {
        // The dashboard shows what the user service shows: it needs the admin role's token.
        config::check_exposure(http_listen, config.admin_role_token(), insecure)?;
    }
    let bind = |address: Option<SocketAddr>, flag: &'static str| async move {
        match address {
            Some(address) => tokio::net::TcpListener::bind(address)
                .await
                .map(Some)
                .with_context(|| format!("cannot listen on {address} ({flag})")),
            None => Ok(None),
        }
    };

    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .with_context(|| format!("cannot listen on {listen}"))?;
    let listeners = Listeners {
        grpc: listener,
        dashboard: bind(args.http_listen, "--http-listen").await?,
        metrics: bind(args.metrics_listen, "--metrics-listen").await?,
        health: bind(args.health_listen, "--health-listen").await?,
    };
    evolve_server::run_with_listeners(config, listeners, shutdown_signal()).await?;
    Ok(())
}

/// The connection limits from the flags, the config file, or their defaults, in that order.
fn connection_limits(args: &StartArgs, file: &FileConfig) -> anyhow::Result<ConnectionLimits> {
    let defaults = ConnectionLimits::default();
    let duration = |what, flag: Option<f64>, value: Option<f64>, default| match flag.or(value) {
        Some(seconds) => connections::seconds(what, seconds),
        None => Ok(default),
    };
    Ok(ConnectionLimits {
        max_connections: args
            .max_connections
            .or(file.max_connections)
            .unwrap_or(defaults.max_connections),
        idle_timeout: duration(
            "idle_timeout_seconds",
            args.idle_timeout_seconds,
            file.idle_timeout_seconds,
            defaults.idle_timeout,
        )?,
        keepalive_interval: duration(
            "keepalive_interval_seconds",
            args.keepalive_interval_seconds,
            file.keepalive_interval_seconds,
            defaults.keepalive_interval,
        )?,
        keepalive_timeout: duration(
            "keepalive_timeout_seconds",
            args.keepalive_timeout_seconds,
            file.keepalive_timeout_seconds,
            defaults.keepalive_timeout,
        )?,
        max_streams_per_connection: args
            .max_streams_per_connection
            .or(file.max_streams_per_connection)
            .unwrap_or(defaults.max_streams_per_connection),
        max_health_watches: args
            .max_health_watches
            .or(file.max_health_watches)
            .unwrap_or(defaults.max_health_watches),
    })
}

/// A token from its flag, its flag's file, the config file's value or its file, in that order.
fn resolve_token(
    flag: &Option<String>,
    flag_file: &Option<PathBuf>,
    value: &Option<String>,
    value_file: &Option<PathBuf>,
) -> anyhow::Result<Option<String>> {
    Ok(match (flag, flag_file, value, value_file) {
        (Some(token), _, _, _) => Some(token.clone()),
        (None, Some(path), _, _) => Some(config::read_token_file(path)?),
        (None, None, Some(token), _) => Some(token.clone()),
        (None, None, None, Some(path)) => Some(config::read_token_file(path)?),
        _ => None,
    })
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
