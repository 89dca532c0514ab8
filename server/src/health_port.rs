//! `grpc.health.v1` alone on a listener of its own (`--health-listen`): plaintext HTTP/2, no
//! token, no TLS, so an orchestrator's gRPC probe (Kubernetes' `grpc:` probe) can ask it while
//! the main port requires a token and TLS. It serves nothing else: any other call there is
//! UNIMPLEMENTED. The main port keeps its own health service; this is not it.
//!
//! It answers SERVING (for the server, `""`, and for each evolve service) from before the main
//! port serves until shutdown begins, then NOT_SERVING at once, while the main port drains; it
//! stops after the main port has (open Watch streams see NOT_SERVING, then end).

use std::time::Duration;

use proto::v1::{
    replay_service_server::ReplayServiceServer, user_service_server::UserServiceServer,
    worker_service_server::WorkerServiceServer,
};
use tokio::{
    net::TcpListener,
    sync::{oneshot, watch},
    task::JoinHandle,
};
use tonic::{server::NamedService, transport::Server};
use tonic_health::{ServingStatus, server::HealthReporter};

use crate::{
    ServerError,
    connections::{self, ConnectionLimits},
    dashboard::replays::ReplayApi,
    health_watches::BoundedWatches,
    service::{UserApi, WorkerApi},
};

/// How long the port may take to close its connections once the main port has stopped.
const CLOSE_TIMEOUT: Duration = Duration::from_secs(2);

/// The names whose status the port reports: the server as a whole and each evolve service.
const SERVICES: [&str; 4] = [
    "",
    <WorkerServiceServer<WorkerApi> as NamedService>::NAME,
    <UserServiceServer<UserApi> as NamedService>::NAME,
    <ReplayServiceServer<ReplayApi> as NamedService>::NAME,
];

/// The running health port.
#[derive(Debug)]
pub struct HealthPort {
    reporter: HealthReporter,
    stop: oneshot::Sender<()>,
    flip: JoinHandle<()>,
    serving: JoinHandle<Result<(), tonic::transport::Error>>,
}

impl HealthPort {
    /// Serves health on `listener` within `limits` (the connection cap, the idle timeout and
    /// the bound on Watch streams); every status turns NOT_SERVING when `stopping` turns true.
    pub async fn start(
        listener: TcpListener,
        limits: &ConnectionLimits,
        mut stopping: watch::Receiver<bool>,
    ) -> HealthPort {
        let (reporter, service) = tonic_health::server::health_reporter();
        for name in SERVICES {
            reporter
                .set_service_status(name, ServingStatus::Serving)
                .await;
        }
        let flip = {
            let reporter = reporter.clone();
            tokio::spawn(async move {
                // A dropped sender is a shutdown too.
                let _ = stopping.wait_for(|stop| *stop).await;
                for name in SERVICES {
                    reporter
                        .set_service_status(name, ServingStatus::NotServing)
                        .await;
                }
                tracing::info!("health port: NOT_SERVING (shutting down)");
            })
        };
        if let Ok(address) = listener.local_addr() {
            tracing::info!("health port on {address} (grpc.health.v1 only, plaintext)");
        }
        let (stop, stopped) = oneshot::channel::<()>();
        let service = BoundedWatches::new(service, limits.max_health_watches);
        let server = Server::builder()
            .http2_keepalive_interval(Some(limits.keepalive_interval))
            .http2_keepalive_timeout(Some(limits.keepalive_timeout))
            .max_concurrent_streams(limits.max_streams_per_connection)
            .add_service(service)
            .serve_with_incoming_shutdown(connections::incoming(listener, limits), async move {
                let _ = stopped.await;
            });
        HealthPort {
            reporter,
            stop,
            flip,
            serving: tokio::spawn(server),
        }
    }

    /// Stops the port (after the main port has): NOT_SERVING if not yet, open Watch streams
    /// ended, the listener closed.
    pub async fn stop(mut self) -> Result<(), ServerError> {
        for name in SERVICES {
            self.reporter
                .set_service_status(name, ServingStatus::NotServing)
                .await;
        }
        // The flip has begun or is about to (shutdown set `stopping`, or dropped its sender):
        // let it say so in the log rather than cut it short.
        if tokio::time::timeout(CLOSE_TIMEOUT, &mut self.flip)
            .await
            .is_err()
        {
            self.flip.abort();
        }
        // Dropping a status's sender ends the Watch streams that follow it.
        for name in SERVICES {
            self.reporter.clear_service_status(name).await;
        }
        let _ = self.stop.send(());
        match tokio::time::timeout(CLOSE_TIMEOUT, &mut self.serving).await {
            Ok(Ok(Ok(()))) => Ok(()),
            Ok(Ok(Err(error))) => Err(ServerError::HealthPort(error)),
            Ok(Err(_)) => Ok(()),
            Err(_) => {
                tracing::debug!("health port connections still open at shutdown");
                self.serving.abort();
                Ok(())
            }
        }
    }
}
