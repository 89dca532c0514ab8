//! The Prometheus endpoint (`--metrics-listen`): the metric names, the recorder behind the
//! `metrics` facade, the per-RPC latency wrapper around the gRPC services, and the HTTP route
//! that renders the text exposition format. Not the health port (`health_port.rs`) nor the
//! dashboard.
//!
//! **What is counted where** [choice]: counters are counted where the event happens (results
//! accepted and refused in `service.rs`, leases re-queued by the reaper, at a restart or by a
//! hand-back), RPC latencies by [`Timed`] around each service; the gauges that describe the
//! store (jobs by state, generations, fitness, workers) are read from it **on scrape**, once
//! per request to `/metrics`, so an idle coordinator nobody scrapes reads nothing and a scrape
//! always sees the store as it is. Without `--metrics-listen` no recorder is installed, the
//! counters are the facade's no-ops and [`Timed`] reads no clock.
//!
//! One recorder serves the whole process (the facade's recorder is global): a second
//! coordinator in the same process shares it.

use std::{
    collections::BTreeMap,
    future::Future,
    pin::Pin,
    sync::{Arc, OnceLock},
    task::{Context, Poll},
    time::{Duration, Instant},
};

use axum::{extract::State, http::StatusCode, response::IntoResponse, routing::get};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};
use prost::Message;
use tokio::{net::TcpListener, sync::watch};
use tonic::{
    codegen::{Service, http},
    server::NamedService,
};

use crate::service::Shared;

/// Histogram: seconds from a gRPC request's arrival to its response headers, by `service` and
/// `method` (a long-polled `LeaseJobs` includes its wait).
pub const RPC_DURATION_SECONDS: &str = "evolve_rpc_duration_seconds";
/// Histogram: seconds a state change of the workers' holds the store's one writer, by
/// `operation` ([`WriterOperation`]): the coordinator's rate is bounded by their sum.
pub const STORE_WRITER_SECONDS: &str = "evolve_store_writer_seconds";
/// Counter: results the coordinator stored.
pub const RESULTS_ACCEPTED: &str = "evolve_results_accepted_total";
/// Counter: submitted results not stored (a lease that expired or was never this worker's, a
/// job already done, a batch refused whole).
pub const RESULTS_REFUSED: &str = "evolve_results_refused_total";
/// Counter: leased jobs put back to pending, by `reason` (`expired`, `released`, `restart`: rows
/// an earlier version of the server left leased in the database).
pub const LEASES_REQUEUED: &str = "evolve_leases_requeued_total";
/// Gauge: a run's jobs by `state` (`pending`, `leased`, `done`), label `run_id`.
pub const RUN_JOBS: &str = "evolve_run_jobs";
/// Gauge: the generation a run is evaluating (or its last).
pub const RUN_GENERATION: &str = "evolve_run_generation";
/// Gauge: the best fitness of a run's latest completed evolved generation.
pub const RUN_BEST_FITNESS: &str = "evolve_run_best_fitness";
/// Gauge: the mean fitness of a run's latest completed evolved generation.
pub const RUN_MEAN_FITNESS: &str = "evolve_run_mean_fitness";
/// Gauge: a run's accepted evaluations per second over the last minute.
pub const RUN_EVALUATIONS_PER_SECOND: &str = "evolve_run_evaluations_per_second";
/// Gauge: the workers holding or lately submitting a run's jobs.
pub const RUN_LIVE_WORKERS: &str = "evolve_run_live_workers";
/// Gauge: accepted evaluations per second over the last minute, all runs.
pub const EVALUATIONS_PER_SECOND: &str = "evolve_evaluations_per_second";
/// Gauge: workers seen within the last lease period.
pub const LIVE_WORKERS: &str = "evolve_live_workers";
/// Gauge: the trial threads of those workers.
pub const LIVE_WORKER_THREADS: &str = "evolve_live_worker_threads";

/// The histograms' bucket bounds, seconds: a tenth of a millisecond (a lease from an open
/// generation) to ten seconds (past the longest long poll, 5 s, and a boundary of the largest
/// generation).
const RPC_BUCKETS: &[f64] = &[
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5,
    5.0, 10.0,
];

/// How often the recorder folds recorded samples into its histograms between scrapes, so they
/// do not pile up unscraped.
const UPKEEP_INTERVAL: Duration = Duration::from_secs(5);

/// Why leased jobs went back to pending.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Requeue {
    /// The lease ran out without a heartbeat (the reaper).
    Expired,
    /// The worker handed the jobs back (`ReleaseJobs`).
    Released,
    /// An earlier version of the server left them leased in the database's rows.
    Restart,
}

impl Requeue {
    fn label(self) -> &'static str {
        match self {
            Requeue::Expired => "expired",
            Requeue::Released => "released",
            Requeue::Restart => "restart",
        }
    }
}

/// Counts `jobs` leased jobs re-queued for `reason`.
pub fn count_requeued(reason: Requeue, jobs: u64) {
    metrics::counter!(LEASES_REQUEUED, "reason" => reason.label()).increment(jobs);
}

/// Counts a submission's results: `accepted` stored, `refused` not.
pub fn count_results(accepted: u64, refused: u64) {
    metrics::counter!(RESULTS_ACCEPTED).increment(accepted);
    metrics::counter!(RESULTS_REFUSED).increment(refused);
}

/// What holds the store's writer, as [`STORE_WRITER_SECONDS`] labels it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WriterOperation {
    /// A submission (the lease that follows it takes the lease book alone).
    Submit,
    /// A submission that completed a generation: also its statistics and the next generation's
    /// genomes and jobs.
    Generation,
}

impl WriterOperation {
    /// Every operation, in the order a report lists them.
    pub const ALL: [WriterOperation; 2] = [WriterOperation::Submit, WriterOperation::Generation];

    /// The value of the `operation` label.
    pub fn label(self) -> &'static str {
        match self {
            WriterOperation::Submit => "submit",
            WriterOperation::Generation => "generation",
        }
    }
}

/// The store's writer held since this was made: recorded in [`STORE_WRITER_SECONDS`] when it is
/// dropped (a no-op without `--metrics-listen`, but for the clock's two reads).
pub struct WriterHeld {
    operation: WriterOperation,
    since: Instant,
}

impl WriterHeld {
    /// The writer held from now on, for `operation`.
    pub fn start(operation: WriterOperation) -> WriterHeld {
        WriterHeld {
            operation,
            since: Instant::now(),
        }
    }

    /// The operation turned out to be `operation` (a submission that completed a generation).
    pub fn became(&mut self, operation: WriterOperation) {
        self.operation = operation;
    }
}

impl Drop for WriterHeld {
    fn drop(&mut self) {
        metrics::histogram!(STORE_WRITER_SECONDS, "operation" => self.operation.label())
            .record(self.since.elapsed().as_secs_f64());
    }
}

/// The process's recorder, installed as the facade's global recorder on the first call.
pub fn install() -> PrometheusHandle {
    static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();
    HANDLE
        .get_or_init(|| {
            let builder = PrometheusBuilder::new()
                .set_buckets_for_metric(Matcher::Full(RPC_DURATION_SECONDS.to_owned()), RPC_BUCKETS)
                .and_then(|builder| {
                    builder.set_buckets_for_metric(
                        Matcher::Full(STORE_WRITER_SECONDS.to_owned()),
                        RPC_BUCKETS,
                    )
                })
                .unwrap_or_else(|_| PrometheusBuilder::new());
            let recorder = builder.build_recorder();
            let handle = recorder.handle();
            if let Err(error) = metrics::set_global_recorder(recorder) {
                tracing::warn!(
                    "metrics: another recorder is installed, /metrics stays empty: {error}"
                );
            }
            describe();
            handle
        })
        .clone()
}

/// The help lines of the exposition.
fn describe() {
    use metrics::{describe_counter, describe_gauge, describe_histogram};
    describe_histogram!(
        RPC_DURATION_SECONDS,
        metrics::Unit::Seconds,
        "Seconds from a gRPC request to its response headers, by service and method"
    );
    describe_histogram!(
        STORE_WRITER_SECONDS,
        metrics::Unit::Seconds,
        "Seconds a lease or a submission holds the store's one writer, by operation \
         (lease, submit, generation)"
    );
    describe_counter!(RESULTS_ACCEPTED, "Results stored");
    describe_counter!(RESULTS_REFUSED, "Submitted results not stored");
    describe_counter!(
        LEASES_REQUEUED,
        "Leased jobs put back to pending, by reason (expired, released, restart)"
    );
    describe_gauge!(RUN_JOBS, "A run's jobs by state (pending, leased, done)");
    describe_gauge!(RUN_GENERATION, "The generation a run is evaluating");
    describe_gauge!(
        RUN_BEST_FITNESS,
        "Best fitness of a run's latest completed evolved generation"
    );
    describe_gauge!(
        RUN_MEAN_FITNESS,
        "Mean fitness of a run's latest completed evolved generation"
    );
    describe_gauge!(
        RUN_EVALUATIONS_PER_SECOND,
        "A run's accepted evaluations per second over the last minute"
    );
    describe_gauge!(
        RUN_LIVE_WORKERS,
        "Workers holding a lease of a run or lately submitting its results"
    );
    describe_gauge!(
        EVALUATIONS_PER_SECOND,
        "Accepted evaluations per second over the last minute"
    );
    describe_gauge!(LIVE_WORKERS, "Workers seen within the last lease period");
    describe_gauge!(LIVE_WORKER_THREADS, "Trial threads of the live workers");
}

/// Serves `GET /metrics` on `listener` until `stopping` turns true, and keeps the recorder's
/// upkeep going meanwhile.
pub async fn serve(
    listener: TcpListener,
    handle: PrometheusHandle,
    shared: Arc<Shared>,
    mut stopping: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let upkeep = {
        let handle = handle.clone();
        tokio::spawn(async move {
            let mut ticker = tokio::time::interval(UPKEEP_INTERVAL);
            ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                ticker.tick().await;
                handle.run_upkeep();
            }
        })
    };
    if let Ok(address) = listener.local_addr() {
        tracing::info!("metrics on http://{address}/metrics");
    }
    let router = axum::Router::new()
        .route("/metrics", get(scrape))
        .with_state(Arc::new(Scrape { handle, shared }));
    let served = axum::serve(listener, router)
        .with_graceful_shutdown(async move {
            let _ = stopping.wait_for(|stop| *stop).await;
        })
        .await;
    upkeep.abort();
    served
}

/// What a scrape reads.
struct Scrape {
    handle: PrometheusHandle,
    shared: Arc<Shared>,
}

/// `GET /metrics`: the gauges read from the store, then every metric in the text format.
async fn scrape(State(scrape): State<Arc<Scrape>>) -> axum::response::Response {
    if let Err(error) = record_gauges(&scrape.shared).await {
        tracing::warn!("metrics: cannot read the store: {error}");
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("cannot read the store: {error}\n"),
        )
            .into_response();
    }
    (
        [(
            axum::http::header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        scrape.handle.render(),
    )
        .into_response()
}

/// Sets the gauges from the store and the activity meters.
async fn record_gauges(shared: &Shared) -> crate::error::Result<()> {
    use metrics::gauge;
    let now = shared.clock.now_ms();
    let runs = shared.store.list_runs().await?;
    let open = shared.store.open_job_counts_by_run().await?;
    let activity = shared.run_activity(now).await?;
    let since = now - i64::from(shared.lease_seconds) * 1000;
    let workers = shared.store.workers_seen_since(since, now).await?;
    for run in &runs {
        let run_id = run.run_id.0.to_string();
        let counts = open.get(&run.run_id).copied().unwrap_or_default();
        for (state, jobs) in [
            ("pending", counts.pending),
            ("leased", counts.leased),
            ("done", run.jobs_done),
        ] {
            gauge!(RUN_JOBS, "run_id" => run_id.clone(), "state" => state).set(jobs as f64);
        }
        gauge!(RUN_GENERATION, "run_id" => run_id.clone()).set(f64::from(run.generation));
        if let Some(best) = run.best_fitness {
            gauge!(RUN_BEST_FITNESS, "run_id" => run_id.clone()).set(best);
        }
        if let Some(mean) = run.mean_fitness {
            gauge!(RUN_MEAN_FITNESS, "run_id" => run_id.clone()).set(mean);
        }
        let activity = activity.get(&run.run_id).cloned().unwrap_or_default();
        gauge!(RUN_EVALUATIONS_PER_SECOND, "run_id" => run_id.clone())
            .set(activity.evaluations_per_second);
        gauge!(RUN_LIVE_WORKERS, "run_id" => run_id).set(f64::from(activity.live_workers));
    }
    gauge!(EVALUATIONS_PER_SECOND).set(shared.evaluations_per_second(now));
    gauge!(LIVE_WORKERS).set(workers.len() as f64);
    let threads: u64 = workers.iter().map(|worker| u64::from(worker.threads)).sum();
    gauge!(LIVE_WORKER_THREADS).set(threads as f64);
    Ok(())
}

/// The service and method of every RPC the protocol defines, by request path
/// (`/evolve.v1.WorkerService/LeaseJobs`): the only label values the latency histogram takes,
/// so a client cannot grow the exposition by calling made-up paths.
#[doc(hidden)]
pub fn known_methods() -> &'static BTreeMap<String, (String, String)> {
    static METHODS: OnceLock<BTreeMap<String, (String, String)>> = OnceLock::new();
    METHODS.get_or_init(|| {
        let mut methods = BTreeMap::new();
        let Ok(files) = prost_types::FileDescriptorSet::decode(proto::FILE_DESCRIPTOR_SET) else {
            return methods;
        };
        for file in &files.file {
            for service in &file.service {
                let service_name = format!("{}.{}", file.package(), service.name());
                for method in &service.method {
                    methods.insert(
                        format!("/{service_name}/{}", method.name()),
                        (service_name.clone(), method.name().to_owned()),
                    );
                }
            }
        }
        methods
    })
}

/// A gRPC service whose calls are timed into [`RPC_DURATION_SECONDS`] (when `enabled`).
#[derive(Clone, Debug)]
pub struct Timed<S> {
    inner: S,
    enabled: bool,
}

impl<S> Timed<S> {
    /// Wraps `inner`; with `enabled` false calls go straight through.
    pub fn new(inner: S, enabled: bool) -> Timed<S> {
        Timed { inner, enabled }
    }
}

impl<S: NamedService> NamedService for Timed<S> {
    const NAME: &'static str = S::NAME;
}

impl<S, RequestBody, ResponseBody> Service<http::Request<RequestBody>> for Timed<S>
where
    S: Service<http::Request<RequestBody>, Response = http::Response<ResponseBody>>,
    S::Future: Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<RequestBody>) -> Self::Future {
        let labels = if self.enabled {
            known_methods().get(request.uri().path())
        } else {
            None
        };
        let answer = self.inner.call(request);
        let Some((service, method)) = labels else {
            return Box::pin(answer);
        };
        let started = Instant::now();
        Box::pin(async move {
            let response = answer.await;
            metrics::histogram!(
                RPC_DURATION_SECONDS,
                "service" => service.as_str(),
                "method" => method.as_str()
            )
            .record(started.elapsed().as_secs_f64());
            response
        })
    }
}
