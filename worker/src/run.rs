//! The worker's loop: register, lease jobs in batches, hand them to the trial pool, heartbeat,
//! submit the results, and hand back what is left at shutdown. This module moves jobs and
//! results between the coordinator and the threads and makes the calls; it computes nothing
//! (that is [`mod@crate::execute`]), runs no trial (that is the trial pool, `crate::pool`) and
//! decides neither how many jobs to hold nor when to lease, submit or retry (that is the pure
//! policy, `crate::policy`, which it asks with the counts it holds and the time it reads).
//!
//! # Design
//! - One async task talks to the server, strictly one call at a time, so a heartbeat's answer and
//!   a lease never race. Every call has a deadline ([`RPC_TIMEOUT`]).
//! - The trial threads wake the task only when the jobs left unfinished fall to the policy's
//!   submission threshold; otherwise the task collects their results every
//!   [`COLLECT_INTERVAL`] while it has jobs out, and holds them from the moment the first
//!   finished.
//! - The task leases when the policy wants it (jobs in hand down to half the target, not
//!   drained), and right after each submission (which may have completed a generation), so the
//!   threads always have the next job queued while the network is in flight. Holding no job it
//!   asks with a long poll ([`LONG_POLL`]): the server holds the call until a job is pending
//!   (typically the next generation, the moment the other workers finish the last trials of this
//!   one) or the wait is over, and the worker asks again at once. Against a server that answers
//!   at once, it waits as the policy says ([`FIRST_IDLE_POLL`], then doubling).
//! - It submits when the policy says (jobs queued or running down to the threshold, or the
//!   oldest result held [`MAX_RESULT_HOLD`]), with a lease for the jobs that top the target up
//!   in the same call (the server stores the results and leases in one transaction). One call
//!   per half-target of jobs instead of two per job. If the server rejects a batch because one
//!   of its jobs is no longer ours (lease expired, already done, unknown), the others are
//!   resubmitted one by one and the stale ones dropped.
//! - When the server is away (unavailable, timeouts) every call backs off exponentially
//!   ([`BACKOFF_MIN`] doubling to [`BACKOFF_MAX`], with ±25 % jitter from an OS-seeded RNG; this
//!   is not model code) and the threads keep working through the queue. If the server no longer
//!   knows the worker (`NOT_FOUND` on a heartbeat or lease, e.g. after a restart on a new
//!   database) the worker registers again.
//! - A first registration that fails because the URL's scheme is not what the server speaks, or
//!   because the server's certificate cannot be trusted, stops the worker with that reason in
//!   words (`crate::diagnose`): waiting would not mend it.
//! - Shutdown: jobs not started are released at once; the running ones finish (bounded by
//!   [`WorkerConfig::drain_timeout`]) and are submitted; then [`run`] returns.

use std::{collections::BTreeSet, future::Future, pin::Pin, sync::Arc, time::Duration};

use proto::v1::{
    HeartbeatRequest, Job, JobResult, LeaseJobsRequest, RegisterRequest, ReleaseJobsRequest,
    SubmitResultsRequest,
};
use rand::Rng;
use thiserror::Error;
use tokio::{
    sync::mpsc,
    time::{Instant, MissedTickBehavior},
};
use tonic::{Code, Status};
use tracing::{debug, error, info, warn};

pub use crate::policy::{
    BACKOFF_MAX, BACKOFF_MIN, BATCH_WORK, FIRST_IDLE_POLL, IDLE_POLLS_BEFORE_BACKOFF, LONG_POLL,
    MAX_IDLE_POLL, MAX_RESULT_HOLD,
};
pub use crate::pool::Executor;
use crate::{
    connect::{ClientConfig, ConnectError, WorkerClient},
    execute::execute_all,
    policy::{BACKOFF_JITTER, Backoff, Held, LeaseAnswer, Policy},
    pool::{Done, Pool},
};

/// Deadline of every call to the server.
pub const RPC_TIMEOUT: Duration = Duration::from_secs(10);
/// How often the network task collects the results the trial threads left, while it has jobs
/// out and no thread has woken it [choice]: a tenth of [`MAX_RESULT_HOLD`].
pub const COLLECT_INTERVAL: Duration = Duration::from_millis(50);

/// How a worker runs.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    pub client: ClientConfig,
    /// Trial threads (at least 1).
    pub threads: usize,
    /// Jobs to keep in hand (0 counts as 1); `None`: adapted to the measured lease and trial
    /// times, from 2 to 32 per thread (see `Policy::target_in_hand`).
    pub batch: Option<usize>,
    /// Give up at start if the server has not answered within this time (`None`: keep trying).
    pub connect_timeout: Option<Duration>,
    /// How long shutdown waits for the trials in progress.
    pub drain_timeout: Duration,
    /// The name the worker registers under.
    pub hostname: String,
    /// Stop, as after a shutdown signal, once the server says no run is open (none running or
    /// waiting) and nothing is in hand: for a bounded experiment (a Kubernetes Job, a Slurm array).
    pub exit_when_done: bool,
    /// The most fitness trials a thread steps side by side in one world (0 counts as 1; 1: one
    /// at a time). The results are the same bits whatever it is; see
    /// [`crate::pool::MAX_JOBS_PER_TAKE`], the default.
    pub trials_together: usize,
}

impl WorkerConfig {
    /// A configuration for `client` with one thread per available core ([`crate::cores`]),
    /// an adapted batch, no connect timeout, a 60 s drain timeout, this machine's host name, no
    /// stop when the runs are done, and up to [`crate::pool::MAX_JOBS_PER_TAKE`] fitness trials
    /// stepped together.
    pub fn new(client: ClientConfig) -> WorkerConfig {
        WorkerConfig {
            client,
            threads: crate::cores(),
            batch: None,
            connect_timeout: None,
            drain_timeout: Duration::from_secs(60),
            hostname: local_hostname(),
            exit_when_done: false,
            trials_together: crate::pool::MAX_JOBS_PER_TAKE,
        }
    }
}

/// This machine's host name, for the server's worker list: `/proc/sys/kernel/hostname`, else
/// `$HOSTNAME`, else `"unknown"`.
pub fn local_hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|name| name.trim().to_owned())
        .filter(|name| !name.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".to_owned())
}

/// What a worker did before it stopped.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WorkerSummary {
    /// Results the server accepted.
    pub submitted: u64,
    /// Jobs given up without a result accepted: no longer ours (the server re-queued the lease,
    /// or refused the result as stale) or their results refused as invalid.
    pub dropped: u64,
    /// Jobs the server took back when the worker released them (at shutdown or because they
    /// could not be run).
    pub released: u64,
    /// Jobs that could not be run (bad job contents).
    pub failed: u64,
}

/// Why a worker stopped with an error.
#[derive(Debug, Error)]
pub enum WorkerError {
    #[error(transparent)]
    Config(#[from] ConnectError),
    #[error("--threads must be at least 1")]
    NoThreads,
    #[error("the server refused the worker's credentials: {0}")]
    Unauthenticated(String),
    #[error("the server at {url} did not answer within {seconds} s (last error: {last})")]
    ConnectTimeout {
        url: String,
        seconds: u64,
        last: String,
    },
    #[error("cannot start a trial thread: {0}")]
    Spawn(#[source] std::io::Error),
}

/// The worker's future, boxed in this crate: its loop (the gRPC client, the pool) is compiled
/// once, here. An `async fn`'s body is compiled in the crate that polls it, so an unboxed future
/// would be compiled again in every crate that starts a worker.
pub type Working<'a> =
    Pin<Box<dyn Future<Output = Result<WorkerSummary, WorkerError>> + Send + 'a>>;

/// Runs a worker until `shutdown` completes, executing jobs with [`execute_all`]. Nothing
/// happens until the future is polled.
pub fn run<'a>(
    config: WorkerConfig,
    shutdown: impl Future<Output = ()> + Send + 'a,
) -> Working<'a> {
    run_with(config, Arc::new(execute_all), shutdown)
}

/// Runs a worker until `shutdown` completes, executing jobs with `executor`.
pub fn run_with<'a>(
    config: WorkerConfig,
    executor: Executor,
    shutdown: impl Future<Output = ()> + Send + 'a,
) -> Working<'a> {
    working(config, executor, Box::pin(shutdown))
}

/// [`work`] boxed: the one place its future is made, so the one crate it is compiled in.
#[inline(never)]
fn working<'a>(
    config: WorkerConfig,
    executor: Executor,
    shutdown: Pin<Box<dyn Future<Output = ()> + Send + 'a>>,
) -> Working<'a> {
    Box::pin(work(config, executor, shutdown))
}

/// The worker until `shutdown` completes (see [`run_with`]).
async fn work(
    config: WorkerConfig,
    executor: Executor,
    shutdown: Pin<Box<dyn Future<Output = ()> + Send + '_>>,
) -> Result<WorkerSummary, WorkerError> {
    if config.threads == 0 {
        return Err(WorkerError::NoThreads);
    }
    let channel = config.client.lazy_channel()?;
    let client = config.client.worker_client_on(channel.clone())?;
    let (wake_tx, wake_rx) = mpsc::unbounded_channel();
    let pool = Pool::start(config.threads, config.trials_together, executor, wake_tx)
        .map_err(WorkerError::Spawn)?;
    let mut worker = Worker {
        client,
        policy: Policy::new(config.threads, config.batch),
        config,
        pool,
        wake_rx,
        session: None,
        unsubmitted: Vec::new(),
        running: BTreeSet::new(),
        stale: BTreeSet::new(),
        to_release: Vec::new(),
        backoff: Backoff::default(),
        unsubmitted_since: None,
        summary: WorkerSummary::default(),
        no_open_runs: false,
    };
    // The dashboard's replays run beside the jobs, on the same connection (crate::replay).
    let replays = tokio::spawn(crate::replay::serve_replays(
        worker.config.client.clone(),
        channel,
    ));
    let outcome = worker.main_loop(shutdown).await;
    replays.abort();
    worker.pool.close();
    outcome.map(|()| worker.summary)
}

/// A registration with the server.
#[derive(Clone)]
struct Session {
    worker_id: String,
    /// The registration's secret, which every call after Register carries.
    worker_secret: String,
    heartbeat_interval: Duration,
}

/// How a failed call should be handled.
enum Failure {
    /// The server is away or overloaded: wait and try again.
    Retry(Status),
    /// The server forgot this worker: register again.
    Unknown(Status),
    /// The credentials are wrong: stop.
    Fatal(WorkerError),
    /// The request itself was refused (e.g. a stale job in a batch).
    Rejected(Status),
}

/// Sorts a failed call's status; `unknown_means_reregister`: a `NOT_FOUND` means the server
/// forgot this worker (on calls that name only the worker, not a job).
fn classify(status: Status, unknown_means_reregister: bool) -> Failure {
    match status.code() {
        Code::Unauthenticated | Code::PermissionDenied => {
            Failure::Fatal(WorkerError::Unauthenticated(status.message().to_owned()))
        }
        Code::NotFound if unknown_means_reregister => Failure::Unknown(status),
        Code::Unavailable
        | Code::DeadlineExceeded
        | Code::Unknown
        | Code::Cancelled
        | Code::ResourceExhausted
        | Code::Aborted
        | Code::Internal => Failure::Retry(status),
        _ => Failure::Rejected(status),
    }
}

/// Awaits a call for at most [`RPC_TIMEOUT`].
async fn call<T>(
    future: impl Future<Output = Result<tonic::Response<T>, Status>>,
) -> Result<T, Status> {
    match tokio::time::timeout(RPC_TIMEOUT, future).await {
        Ok(result) => result.map(tonic::Response::into_inner),
        Err(_) => Err(Status::deadline_exceeded(
            "the server did not answer in time",
        )),
    }
}

/// The network task's state: the session, the jobs and results in hand, and the policy.
struct Worker {
    client: WorkerClient,
    config: WorkerConfig,
    /// How many jobs to hold, when to lease and submit.
    policy: Policy,
    pool: Pool,
    /// A trial thread has left results for the task to collect (see [`Pool::take_finished`]).
    wake_rx: mpsc::UnboundedReceiver<()>,
    session: Option<Session>,
    /// Finished results not yet accepted by the server.
    unsubmitted: Vec<JobResult>,
    /// When the oldest of `unsubmitted` finished.
    unsubmitted_since: Option<Instant>,
    /// Jobs queued or running on a thread: every job in hand but the unsubmitted results.
    running: BTreeSet<i64>,
    /// Jobs the server no longer gives us: their results are dropped when they come.
    stale: BTreeSet<i64>,
    /// Jobs to hand back (they could not be run), with their lease tokens.
    to_release: Vec<(i64, String)>,
    /// The wait before retrying a failed call.
    backoff: Backoff,
    summary: WorkerSummary,
    /// The last lease found no job and the server said no run is open.
    no_open_runs: bool,
}

impl Worker {
    /// The counts the policy decides on.
    fn held(&self) -> Held {
        Held {
            running: self.running.len(),
            unsubmitted: self.unsubmitted.len(),
            unsubmitted_since: self.unsubmitted_since,
        }
    }

    /// The wait after a failed call: the backoff's next step, with its jitter drawn from an
    /// OS-seeded RNG (not model code: nothing a run stores depends on it).
    fn retry_delay(&mut self) -> Duration {
        self.backoff
            .next_delay(rand::rng().random_range(BACKOFF_JITTER))
    }

    /// Takes the results the threads have left in the queue; they count as held since the first
    /// of them finished.
    fn collect(&mut self) {
        let finished = self.pool.take_finished();
        for done in finished.done {
            self.finished(done);
        }
        if let (Some(first_at), Some(since)) = (finished.first_at, self.unsubmitted_since.as_mut())
        {
            *since = (*since).min(Instant::from_std(first_at));
        }
    }

    /// Jobs leased (by a lease or with a submission) go to the threads.
    fn take_jobs(&mut self, jobs: Vec<Job>) {
        for job in &jobs {
            self.running.insert(job.job_id);
            self.stale.remove(&job.job_id);
        }
        self.pool.push(jobs);
    }

    /// Forgets the unsubmitted results (accepted or dropped).
    fn clear_unsubmitted(&mut self) {
        self.unsubmitted.clear();
        self.unsubmitted_since = None;
    }

    /// Registers (patiently, within `connect_timeout`), then leases, heartbeats and submits
    /// until `shutdown` completes, then shuts down.
    async fn main_loop(&mut self, shutdown: impl Future<Output = ()>) -> Result<(), WorkerError> {
        tokio::pin!(shutdown);
        let started = Instant::now();
        // Register first, patiently.
        loop {
            match self.register().await {
                Ok(()) => break,
                Err(Failure::Fatal(error)) => return Err(error),
                Err(
                    Failure::Retry(status) | Failure::Unknown(status) | Failure::Rejected(status),
                ) => {
                    // A scheme the server does not speak or a certificate this worker cannot
                    // trust will not mend by waiting: say so and stop.
                    if let Some(problem) = self.config.client.diagnose_call(&status).await {
                        return Err(WorkerError::Config(ConnectError::Refused {
                            url: self.config.client.server.clone(),
                            problem,
                        }));
                    }
                    let last_error = status.message().to_owned();
                    let delay = self.retry_delay();
                    warn!(
                        server = %self.config.client.server,
                        error = %last_error,
                        "waiting for the server; retrying in {:.1} s",
                        delay.as_secs_f64()
                    );
                    if let Some(limit) = self.config.connect_timeout
                        && started.elapsed() + delay > limit
                    {
                        return Err(WorkerError::ConnectTimeout {
                            url: self.config.client.server.clone(),
                            seconds: limit.as_secs(),
                            last: last_error,
                        });
                    }
                    tokio::select! {
                        () = &mut shutdown => return Ok(()),
                        () = tokio::time::sleep(delay) => {}
                    }
                }
            }
        }
        let mut heartbeat = self.heartbeat_timer();
        let mut next_lease = Instant::now();
        let mut retry_at: Option<Instant> = None;
        loop {
            let held = self.held();
            let hold_deadline = held.hold_deadline();
            let want_lease = self.policy.wants_lease(held);
            self.pool.wake_at(self.policy.submit_threshold());
            let collect_at = (!self.running.is_empty()).then(|| Instant::now() + COLLECT_INTERVAL);
            tokio::select! {
                () = &mut shutdown => break,
                _ = self.wake_rx.recv() => {
                    while self.wake_rx.try_recv().is_ok() {}
                }
                () = sleep_until_option(collect_at) => {}
                _ = heartbeat.tick(), if retry_at.is_none() => {
                    match self.heartbeat().await {
                        Ok(()) => self.backoff.reset(),
                        Err(failure) => retry_at = self.failed(failure, &mut heartbeat).await?,
                    }
                }
                () = tokio::time::sleep_until(next_lease), if want_lease && retry_at.is_none() => {
                    match self.lease().await {
                        Ok(Some(wait)) => next_lease = Instant::now() + wait,
                        Ok(None) => next_lease = Instant::now(),
                        Err(failure) => retry_at = self.failed(failure, &mut heartbeat).await?,
                    }
                }
                () = sleep_until_option(retry_at) => {
                    retry_at = None;
                    next_lease = Instant::now();
                }
                () = sleep_until_option(hold_deadline), if retry_at.is_none() => {}
            }
            self.collect();
            if retry_at.is_none() && self.policy.should_submit(self.held(), Instant::now()) {
                match self.submit(true).await {
                    Ok(()) => next_lease = Instant::now(),
                    Err(failure) => retry_at = self.failed(failure, &mut heartbeat).await?,
                }
            }
            if self.config.exit_when_done
                && self.no_open_runs
                && self.held().in_hand() == 0
                && self.to_release.is_empty()
            {
                info!(
                    submitted = self.summary.submitted,
                    "no run is open on the server: stopping (--exit-when-done)"
                );
                break;
            }
        }
        self.shut_down().await;
        Ok(())
    }

    fn heartbeat_timer(&self) -> tokio::time::Interval {
        let period = self
            .session
            .as_ref()
            .map_or(Duration::from_secs(5), |session| session.heartbeat_interval);
        let mut timer = tokio::time::interval_at(Instant::now() + period, period);
        timer.set_missed_tick_behavior(MissedTickBehavior::Delay);
        timer
    }

    /// Handles a failed call; returns when to try again (`None`: at once).
    async fn failed(
        &mut self,
        failure: Failure,
        heartbeat: &mut tokio::time::Interval,
    ) -> Result<Option<Instant>, WorkerError> {
        match failure {
            Failure::Fatal(error) => Err(error),
            Failure::Retry(status) => {
                let delay = self.retry_delay();
                warn!(
                    code = ?status.code(),
                    error = status.message(),
                    "server unavailable; retrying in {:.1} s",
                    delay.as_secs_f64()
                );
                Ok(Some(Instant::now() + delay))
            }
            Failure::Unknown(status) => {
                info!(
                    error = status.message(),
                    "the server does not know this worker; registering again"
                );
                match self.register().await {
                    Ok(()) => {
                        *heartbeat = self.heartbeat_timer();
                        Ok(None)
                    }
                    Err(Failure::Fatal(error)) => Err(error),
                    Err(_) => Ok(Some(Instant::now() + self.retry_delay())),
                }
            }
            Failure::Rejected(status) => {
                error!(code = ?status.code(), error = status.message(), "the server refused a request");
                Ok(Some(Instant::now() + self.retry_delay()))
            }
        }
    }

    async fn register(&mut self) -> Result<(), Failure> {
        let request = RegisterRequest {
            hostname: self.config.hostname.clone(),
            threads: u32::try_from(self.config.threads).unwrap_or(u32::MAX),
            version: env!("CARGO_PKG_VERSION").to_owned(),
        };
        let response = call(self.client.register(request))
            .await
            .map_err(|status| classify(status, false))?;
        let heartbeat_ms = if response.heartbeat_interval_ms > 0 {
            u64::from(response.heartbeat_interval_ms)
        } else {
            // No interval given: a third of the lease, or 5 s.
            (u64::from(response.lease_seconds) * 1000 / 3).clamp(100, 5000)
        };
        info!(
            worker_id = %response.worker_id,
            lease_seconds = response.lease_seconds,
            heartbeat_ms,
            threads = self.config.threads,
            trials_together = self.config.trials_together,
            "registered with {}",
            self.config.client.server
        );
        self.session = Some(Session {
            worker_id: response.worker_id,
            worker_secret: response.worker_secret,
            heartbeat_interval: Duration::from_millis(heartbeat_ms),
        });
        self.backoff.reset();
        Ok(())
    }

    fn worker_id(&self) -> String {
        self.session
            .as_ref()
            .map(|s| s.worker_id.clone())
            .unwrap_or_default()
    }

    fn worker_secret(&self) -> String {
        self.session
            .as_ref()
            .map(|s| s.worker_secret.clone())
            .unwrap_or_default()
    }

    /// Leases jobs up to the target in hand; returns how long to wait before the next lease
    /// (`None`: at once).
    async fn lease(&mut self) -> Result<Option<Duration>, Failure> {
        let held = self.held();
        let wanted = self.policy.lease_size(held);
        if wanted == 0 {
            return Ok(None);
        }
        let wait = self.policy.lease_wait(held);
        let request = LeaseJobsRequest {
            worker_id: self.worker_id(),
            max_jobs: u32::try_from(wanted).unwrap_or(u32::MAX),
            wait_ms: wait.as_millis() as u32,
            worker_secret: self.worker_secret(),
        };
        let sent = Instant::now();
        let response = call(self.client.lease_jobs(request))
            .await
            .map_err(|status| classify(status, true))?;
        let round_trip = sent.elapsed();
        self.backoff.reset();
        self.no_open_runs = response.jobs.is_empty() && response.no_open_runs;
        let next = self.policy.lease_answered(LeaseAnswer {
            asked: wanted,
            received: response.jobs.len(),
            round_trip,
            long_poll: wait,
            retry_after: Duration::from_millis(u64::from(response.retry_after_ms)),
        });
        if !response.jobs.is_empty() {
            debug!(
                count = response.jobs.len(),
                ms = round_trip.as_secs_f64() * 1000.0,
                target = self.policy.target_in_hand(),
                "leased jobs"
            );
            self.take_jobs(response.jobs);
        }
        Ok(next)
    }

    /// Tells the server the worker is alive and which jobs it holds (queued, running, finished
    /// and unsubmitted: only their leases are extended), and drops the jobs whose lease it
    /// re-queued: queued ones at once, finished ones unsubmitted, running ones when they finish.
    async fn heartbeat(&mut self) -> Result<(), Failure> {
        self.collect();
        let job_ids: Vec<i64> = self
            .running
            .iter()
            .copied()
            .filter(|id| !self.stale.contains(id))
            .chain(self.unsubmitted.iter().map(|result| result.job_id))
            .collect();
        let request = HeartbeatRequest {
            worker_id: self.worker_id(),
            job_ids,
            worker_secret: self.worker_secret(),
        };
        let response = call(self.client.heartbeat(request))
            .await
            .map_err(|status| classify(status, true))?;
        let held: BTreeSet<i64> = response.held_job_ids.into_iter().collect();
        self.collect();
        let dropped_queued = self.pool.retain(|job| held.contains(&job.job_id));
        for job in &dropped_queued {
            self.running.remove(&job.job_id);
        }
        let lost: Vec<i64> = self
            .running
            .iter()
            .copied()
            .filter(|id| !held.contains(id))
            .collect();
        self.stale.extend(lost.iter().copied());
        let before = self.unsubmitted.len();
        self.unsubmitted
            .retain(|result| held.contains(&result.job_id));
        let dropped = dropped_queued.len() + lost.len() + (before - self.unsubmitted.len());
        if dropped > 0 {
            info!(
                queued = dropped_queued.len(),
                running = lost.len(),
                finished = before - self.unsubmitted.len(),
                "dropping jobs whose lease the server re-queued"
            );
            self.summary.dropped += (dropped_queued.len() + before - self.unsubmitted.len()) as u64;
        }
        Ok(())
    }

    /// Takes one result from a thread: held for submission, dropped if the job is stale, or
    /// the job queued for release if it could not be run.
    fn finished(&mut self, done: Done) {
        let job_id = done.job.job_id;
        self.policy.trial_finished(done.elapsed);
        self.running.remove(&job_id);
        if self.stale.remove(&job_id) {
            self.summary.dropped += 1;
            debug!(job_id, "dropping the result of a job no longer held");
            return;
        }
        match done.outcome {
            Ok(result) => {
                self.unsubmitted.push(result);
                self.unsubmitted_since.get_or_insert_with(Instant::now);
            }
            Err(error) => {
                error!(job_id, %error, "cannot run job; handing it back");
                self.summary.failed += 1;
                self.to_release.push((job_id, done.job.lease_token.clone()));
            }
        }
    }

    /// Submits the finished results; with `lease`, asks for jobs up to the target in hand in
    /// the same call when the jobs left are down to half of it.
    async fn submit(&mut self, lease: bool) -> Result<(), Failure> {
        self.release_failed().await?;
        if self.unsubmitted.is_empty() {
            return Ok(());
        }
        let results = self.unsubmitted.clone();
        let lease_max_jobs = if lease {
            self.policy.submission_lease_size(self.running.len())
        } else {
            0
        };
        let request = SubmitResultsRequest {
            worker_id: self.worker_id(),
            results: results.clone(),
            lease_max_jobs: u32::try_from(lease_max_jobs).unwrap_or(u32::MAX),
            worker_secret: self.worker_secret(),
        };
        let sent = Instant::now();
        match call(self.client.submit_results(request)).await {
            Ok(response) => {
                let round_trip = sent.elapsed();
                debug!(
                    count = results.len(),
                    leased = response.jobs.len(),
                    ms = round_trip.as_secs_f64() * 1000.0,
                    "submitted results"
                );
                self.summary.submitted += u64::from(response.accepted);
                self.clear_unsubmitted();
                self.backoff.reset();
                self.policy
                    .submission_answered(lease_max_jobs, response.jobs.len(), round_trip);
                if !response.jobs.is_empty() {
                    self.take_jobs(response.jobs);
                }
                Ok(())
            }
            Err(status) if is_stale(&status) && results.len() > 1 => {
                debug!(
                    error = status.message(),
                    "batch refused; submitting one by one"
                );
                self.submit_singly().await
            }
            Err(status) if is_stale(&status) => {
                info!(
                    job_id = results[0].job_id,
                    error = status.message(),
                    "dropping a stale result"
                );
                self.summary.dropped += 1;
                self.clear_unsubmitted();
                Ok(())
            }
            Err(status) => match classify(status, false) {
                Failure::Rejected(status) => {
                    // Invalid content (e.g. a non-finite fitness): resubmitting cannot help.
                    error!(code = ?status.code(), error = status.message(), "results refused; dropping them");
                    self.summary.dropped += results.len() as u64;
                    self.clear_unsubmitted();
                    Ok(())
                }
                other => Err(other),
            },
        }
    }

    async fn submit_singly(&mut self) -> Result<(), Failure> {
        while let Some(result) = self.unsubmitted.last().cloned() {
            let request = SubmitResultsRequest {
                worker_id: self.worker_id(),
                results: vec![result.clone()],
                lease_max_jobs: 0,
                worker_secret: self.worker_secret(),
            };
            match call(self.client.submit_results(request)).await {
                Ok(response) => self.summary.submitted += u64::from(response.accepted),
                Err(status) => match classify(status, false) {
                    Failure::Rejected(status) => {
                        info!(
                            job_id = result.job_id,
                            error = status.message(),
                            "dropping a refused result"
                        );
                        self.summary.dropped += 1;
                    }
                    other => return Err(other),
                },
            }
            self.unsubmitted.pop();
        }
        self.clear_unsubmitted();
        Ok(())
    }

    /// Hands back jobs that could not be run.
    async fn release_failed(&mut self) -> Result<(), Failure> {
        if self.to_release.is_empty() {
            return Ok(());
        }
        let ids = self.to_release.clone();
        self.release(ids).await?;
        self.to_release.clear();
        Ok(())
    }

    /// Hands jobs back, each under its lease token.
    async fn release(&mut self, leases: Vec<(i64, String)>) -> Result<(), Failure> {
        let count = leases.len();
        let (job_ids, lease_tokens) = leases.into_iter().unzip();
        let request = ReleaseJobsRequest {
            worker_id: self.worker_id(),
            job_ids,
            worker_secret: self.worker_secret(),
            lease_tokens,
        };
        match call(self.client.release_jobs(request)).await {
            Ok(response) => {
                self.summary.released += u64::from(response.released);
                debug!(count, released = response.released, "released jobs");
                Ok(())
            }
            Err(status) => match classify(status, false) {
                Failure::Rejected(status) => {
                    warn!(
                        error = status.message(),
                        "release refused; the leases will expire"
                    );
                    Ok(())
                }
                other => Err(other),
            },
        }
    }

    /// Releases the jobs not started, lets the running ones finish (bounded) and submits them.
    async fn shut_down(&mut self) {
        let queued: Vec<(i64, String)> = self
            .pool
            .drain()
            .into_iter()
            .map(|job| (job.job_id, job.lease_token))
            .collect();
        for (id, _) in &queued {
            self.running.remove(id);
        }
        info!(
            released = queued.len(),
            running = self.running.len(),
            "shutting down: handing back the jobs not started, finishing the running ones"
        );
        let mut to_release = queued;
        to_release.append(&mut self.to_release);
        if !to_release.is_empty()
            && let Err(failure) = self.release(to_release).await
        {
            warn!(error = %failure_message(&failure), "could not release jobs; their leases will expire");
        }
        let deadline = Instant::now() + self.config.drain_timeout;
        // Every result wakes the task now.
        self.pool.wake_at(usize::MAX);
        loop {
            self.collect();
            if self.running.is_empty() {
                break;
            }
            match tokio::time::timeout_at(deadline, self.wake_rx.recv()).await {
                Ok(Some(())) => {}
                Ok(None) => break,
                Err(_) => {
                    warn!(
                        running = self.running.len(),
                        "trials still running at the drain deadline"
                    );
                    break;
                }
            }
        }
        // A few attempts to submit what finished; the leases expire if the server is away.
        for _ in 0..3 {
            if self.unsubmitted.is_empty() && self.to_release.is_empty() {
                break;
            }
            match self.submit(false).await {
                Ok(()) => {}
                Err(failure) => {
                    warn!(error = %failure_message(&failure), "could not submit at shutdown");
                    let delay = self.retry_delay();
                    tokio::time::sleep(delay).await;
                }
            }
        }
        info!(
            submitted = self.summary.submitted,
            dropped = self.summary.dropped,
            released = self.summary.released,
            "worker stopped"
        );
    }
}

fn failure_message(failure: &Failure) -> String {
    match failure {
        Failure::Fatal(error) => error.to_string(),
        Failure::Retry(status) | Failure::Unknown(status) | Failure::Rejected(status) => {
            status.message().to_owned()
        }
    }
}

/// A result the server refuses because the job is no longer this worker's to submit.
fn is_stale(status: &Status) -> bool {
    matches!(
        status.code(),
        Code::FailedPrecondition | Code::AlreadyExists | Code::NotFound
    )
}

async fn sleep_until_option(deadline: Option<Instant>) {
    match deadline {
        Some(deadline) => tokio::time::sleep_until(deadline).await,
        None => std::future::pending().await,
    }
}
