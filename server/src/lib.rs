//! The evolve coordinator: the genetic algorithm's driver, the job queue with leases, the gRPC
//! services and the SQLite store. It never simulates anything: workers evaluate, the coordinator
//! breeds and stores.
//!
//! [`run`] serves `evolve.v1.WorkerService`, `evolve.v1.UserService`, `evolve.v1.ReplayService`,
//! `grpc.health.v1` and server reflection (v1 and v1alpha) on a listener until a shutdown future
//! resolves; [`run_with_dashboard`] also serves the web [`dashboard`] on a second one, and
//! [`run_with_listeners`] the Prometheus endpoint ([`monitoring`]) and the plaintext health port
//! ([`health_port`]) on their own. Module map:
//! [`store`] (SQLite, every state change, in the coordinator's own types), [`wire`] (those types
//! to and from the protocol's messages), [`service`] (the gRPC services), [`params`] (run
//! parameters and their defaults), [`experiment`] (the default experiment), [`auth`],
//! [`config`], [`clock`], [`connections`] (the accept loop and the connection limits),
//! [`health_watches`] (the bound on health Watch streams), [`monitoring`] (metrics),
//! [`health_port`] (health alone, for probes); [`certificates`] makes the TLS files `evolve-server tls init` writes.

pub mod activity;
pub mod auth;
pub mod certificates;
pub mod clock;
pub mod config;
pub mod connections;
pub mod dashboard;
pub mod error;
pub mod experiment;
pub mod health_port;
pub mod health_watches;
pub mod lock;
pub mod monitoring;
pub mod oversized;
pub mod params;
pub mod service;
pub mod store;
pub mod wire;

use std::{future::Future, pin::Pin, sync::Arc};

use proto::v1::{
    replay_service_server::ReplayServiceServer, user_service_server::UserServiceServer,
    worker_service_server::WorkerServiceServer,
};
use thiserror::Error;
use tokio::net::TcpListener;
use tonic::{
    service::interceptor::InterceptedService,
    transport::{Identity, Server, ServerTlsConfig},
};

pub use config::{ConfigError, FileConfig, ServerConfig};
pub use error::Error;
pub use store::Store;

use crate::{
    auth::TokenCheck,
    config::MAX_MESSAGE_BYTES,
    health_watches::BoundedWatches,
    monitoring::Timed,
    oversized::SizeLimitStatus,
    service::{Shared, UserApi, WorkerApi},
};

/// Why the coordinator stopped with an error.
#[derive(Debug, Error)]
pub enum ServerError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("database {path}: {source}")]
    Store { path: String, source: Error },
    #[error(transparent)]
    Lock(#[from] lock::LockError),
    #[error("cannot set up the default experiment: {0}")]
    Experiment(Error),
    #[error("TLS or transport error: {0}")]
    Transport(#[from] tonic::transport::Error),
    #[error("cannot build the reflection service: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    #[error("dashboard: {0}")]
    Dashboard(std::io::Error),
    #[error("metrics endpoint: {0}")]
    Metrics(std::io::Error),
    #[error("health port: {0}")]
    HealthPort(tonic::transport::Error),
}

/// The listeners a coordinator serves on: the gRPC services always, the others when given.
#[derive(Debug)]
pub struct Listeners {
    /// The worker, user and replay services, health and reflection (token and TLS apply).
    pub grpc: TcpListener,
    /// The web dashboard ([`dashboard::serve`]).
    pub dashboard: Option<TcpListener>,
    /// The Prometheus endpoint ([`monitoring::serve`]).
    pub metrics: Option<TcpListener>,
    /// `grpc.health.v1` alone, plaintext, no token ([`health_port::HealthPort`]).
    pub health: Option<TcpListener>,
}

/// The coordinator's future, boxed in this crate: its whole service stack (tonic, hyper, the
/// store's queries) is compiled once, here. An `async fn`'s body is compiled in the crate that
/// polls it, so an unboxed future would be compiled again in every crate that starts a
/// coordinator.
pub type Serving = Pin<Box<dyn Future<Output = Result<(), ServerError>> + Send>>;

/// Runs the coordinator on `listener` until `shutdown` resolves: opens (and migrates) the
/// database, re-queues the leases of a previous process, creates the default experiment on an
/// empty database, starts the reaper and serves. Nothing happens until the future is polled.
pub fn run(
    config: ServerConfig,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Serving {
    run_with_dashboard(config, listener, None, shutdown)
}

/// [`run`], and with `dashboard` a listener, the read-only web dashboard on it
/// ([`dashboard::serve`]) until the same shutdown.
pub fn run_with_dashboard(
    config: ServerConfig,
    listener: TcpListener,
    dashboard: Option<TcpListener>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Serving {
    let listeners = Listeners {
        grpc: listener,
        dashboard,
        metrics: None,
        health: None,
    };
    serving(config, listeners, Box::pin(shutdown))
}

/// [`run`] on every listener of `listeners`, until the same shutdown.
pub fn run_with_listeners(
    config: ServerConfig,
    listeners: Listeners,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Serving {
    serving(config, listeners, Box::pin(shutdown))
}

/// [`serve`] boxed: the one place its future is made, so the one crate it is compiled in.
#[inline(never)]
fn serving(
    config: ServerConfig,
    listeners: Listeners,
    shutdown: Pin<Box<dyn Future<Output = ()> + Send>>,
) -> Serving {
    Box::pin(serve(config, listeners, shutdown))
}

/// The coordinator until `shutdown` resolves (see [`run`]).
async fn serve(
    config: ServerConfig,
    listeners: Listeners,
    shutdown: Pin<Box<dyn Future<Output = ()> + Send>>,
) -> Result<(), ServerError> {
    let Listeners {
        grpc: listener,
        dashboard,
        metrics,
        health,
    } = listeners;
    config.validate()?;
    // Installed before the store opens, so the rows re-queued at start are counted.
    let exporter = metrics.as_ref().map(|_| monitoring::install());
    let db = config.db.to_string();
    let store_error = |source| ServerError::Store {
        path: db.clone(),
        source,
    };
    // Held until this function returns or its future is dropped: one coordinator per database
    // (a PostgreSQL store holds its own lock, on the database).
    let _lock = match config.db.sqlite_path() {
        Some(path) => Some(lock::DatabaseLock::acquire(path)?),
        None => None,
    };
    let store = Store::connect(&config.db, config.lease_seconds)
        .await
        .map_err(store_error)?;
    let requeued = store.requeue_all_leases().await.map_err(store_error)?;
    if requeued > 0 {
        monitoring::count_requeued(monitoring::Requeue::Restart, requeued);
        tracing::info!("re-queued {requeued} jobs an earlier version left leased in the database");
    }
    let (stop_sender, stopping) = tokio::sync::watch::channel(false);
    let stop_watch = stopping.clone();
    let shared = Arc::new(Shared::new(
        store.clone(),
        config.clock.clone(),
        config.lease_seconds,
        config.progress_interval,
        stopping,
    ));
    if config.create_default_experiment
        && !config.experiment.skip
        && store.is_empty().await.map_err(store_error)?
    {
        shared
            .create_default_experiment(&config.experiment)
            .await
            .map_err(ServerError::Experiment)?;
    }

    let replays = Arc::new(dashboard::replays::Replays::new(stop_watch.clone()));
    let dashboard = dashboard.map(|listener| {
        tokio::spawn(dashboard::serve(
            listener,
            shared.clone(),
            replays.clone(),
            config.admin_role_token().map(str::to_owned),
            stop_watch.clone(),
        ))
    });
    let metrics = match (metrics, exporter) {
        (Some(listener), Some(exporter)) => Some(tokio::spawn(monitoring::serve(
            listener,
            exporter,
            shared.clone(),
            stop_watch.clone(),
        ))),
        _ => None,
    };
    // Started before the main port serves, so a probe never sees it answer before health does.
    let health_port = match health {
        Some(listener) => Some(
            health_port::HealthPort::start(listener, &config.connections, stop_watch.clone()).await,
        ),
        None => None,
    };
    let reaper = tokio::spawn(reap(shared.clone(), config.reaper_interval));
    let checkpointer = tokio::spawn(checkpoint(store.clone()));

    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    let health_service = BoundedWatches::new(health_service, config.connections.max_health_watches);
    health_reporter
        .set_serving::<WorkerServiceServer<WorkerApi>>()
        .await;
    health_reporter
        .set_serving::<UserServiceServer<UserApi>>()
        .await;
    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()?;

    // Each service takes its role's token: a worker token cannot call the user service, nor an
    // admin token the worker service (one `token` serves both).
    // Timed only with the metrics endpoint on: otherwise no clock is read per call.
    let timed = metrics.is_some();
    let workers = Timed::new(
        SizeLimitStatus(InterceptedService::new(
            WorkerServiceServer::new(WorkerApi(shared.clone()))
                .max_decoding_message_size(MAX_MESSAGE_BYTES)
                .max_encoding_message_size(MAX_MESSAGE_BYTES),
            TokenCheck::new(config.worker_role_token().map(str::to_owned)),
        )),
        timed,
    );
    let users = Timed::new(
        SizeLimitStatus(InterceptedService::new(
            UserServiceServer::new(UserApi(shared.clone()))
                .max_decoding_message_size(MAX_MESSAGE_BYTES)
                .max_encoding_message_size(MAX_MESSAGE_BYTES),
            TokenCheck::new(config.admin_role_token().map(str::to_owned)),
        )),
        timed,
    );
    let replay_service = Timed::new(
        SizeLimitStatus(InterceptedService::new(
            ReplayServiceServer::new(dashboard::replays::ReplayApi(replays))
                .max_decoding_message_size(MAX_MESSAGE_BYTES)
                .max_encoding_message_size(MAX_MESSAGE_BYTES),
            TokenCheck::new(config.worker_role_token().map(str::to_owned)),
        )),
        timed,
    );

    let limits = &config.connections;
    // A live peer answers the pings, so it is never idle for long (connections.rs); one that
    // does not answer within the keepalive timeout is closed.
    let mut builder = Server::builder()
        .http2_keepalive_interval(Some(limits.keepalive_interval))
        .http2_keepalive_timeout(Some(limits.keepalive_timeout))
        .max_concurrent_streams(limits.max_streams_per_connection);
    if let Some(tls) = &config.tls {
        builder = builder.tls_config(
            ServerTlsConfig::new()
                .identity(Identity::from_pem(&tls.cert, &tls.key))
                .timeout(limits.idle_timeout),
        )?;
    }
    let address = listener.local_addr().ok();
    tracing::info!(
        "evolve-server listening on {} ({}, database {db})",
        address.map_or_else(|| "?".to_owned(), |a| a.to_string()),
        if config.tls.is_some() {
            "TLS"
        } else {
            "plaintext"
        }
    );
    let result = builder
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(workers)
        .add_service(users)
        .add_service(replay_service)
        .serve_with_incoming_shutdown(connections::incoming(listener, limits), async move {
            shutdown.await;
            let _ = stop_sender.send(true);
        })
        .await;
    reaper.abort();
    checkpointer.abort();
    if let Some(metrics) = metrics {
        match tokio::time::timeout(std::time::Duration::from_secs(2), metrics).await {
            Ok(Ok(Err(error))) => tracing::warn!("{}", ServerError::Metrics(error)),
            Ok(_) => {}
            Err(_) => tracing::debug!("metrics connections still open at shutdown"),
        }
    }
    if let Some(health_port) = health_port
        && let Err(error) = health_port.stop().await
    {
        tracing::warn!("{error}");
    }
    if let Some(dashboard) = dashboard {
        // Its open event streams end with the progress feed; give them a moment, then stop.
        match tokio::time::timeout(std::time::Duration::from_secs(2), dashboard).await {
            Ok(Ok(Err(error))) => tracing::warn!("{}", ServerError::Dashboard(error)),
            Ok(_) => {}
            Err(_) => tracing::debug!("dashboard connections still open at shutdown"),
        }
    }
    store.close().await;
    tracing::info!("evolve-server stopped");
    result.map_err(ServerError::from)
}

/// Copies the WAL back into the database file in the background (see [`Store::checkpoint`]).
async fn checkpoint(store: Store) {
    let mut ticker = tokio::time::interval(store::CHECKPOINT_INTERVAL);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        ticker.tick().await;
        if let Err(error) = store.checkpoint().await {
            tracing::warn!("WAL checkpoint: {error}");
        }
    }
}

/// Re-queues expired leases every `interval`, and retires idle registrations
/// ([`Store::retire_idle_workers`]) once a minute.
async fn reap(shared: Arc<Shared>, interval: std::time::Duration) {
    const RETIRE_INTERVAL: std::time::Duration = std::time::Duration::from_secs(60);
    let mut ticker = tokio::time::interval(interval);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut retired_at: Option<tokio::time::Instant> = None;
    loop {
        ticker.tick().await;
        if retired_at.is_none_or(|at| at.elapsed() >= RETIRE_INTERVAL) {
            retired_at = Some(tokio::time::Instant::now());
            match shared
                .store
                .retire_idle_workers(shared.clock.now_ms())
                .await
            {
                Ok(retired) if retired == store::RetiredWorkers::default() => {}
                Ok(retired) => tracing::info!(
                    "retired idle worker registrations: {} deleted, {} kept as provenance",
                    retired.deleted,
                    retired.revoked
                ),
                Err(error) => tracing::warn!("retiring idle workers: {error}"),
            }
        }
        match shared.store.requeue_expired(shared.clock.now_ms()).await {
            Ok(0) => {}
            Ok(n) => {
                monitoring::count_requeued(monitoring::Requeue::Expired, n);
                tracing::info!("re-queued {n} jobs whose lease expired");
                shared.jobs_available.notify_waiters();
            }
            Err(error) => tracing::warn!("reaper: {error}"),
        }
    }
}
