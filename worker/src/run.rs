//! The worker's loop: register, lease jobs in batches, run them on a pool of plain threads,
//! heartbeat, submit the results, and hand back what is left at shutdown. This module moves jobs
//! and results between the coordinator and the threads; it computes nothing itself (that is
//! [`crate::execute`]).
//!
//! # Design
//! - One async task talks to the server, strictly one call at a time, so a heartbeat's answer and
//!   a lease never race. Every call has a deadline ([`RPC_TIMEOUT`]).
//! - `threads` std threads take jobs from a shared queue (a mutex and a condition variable, held
//!   only while pushing or popping, never across an `.await`) and leave their results in it. A
//!   thread wakes the network task (a signal on a tokio channel) only when the jobs left fall
//!   to the submission threshold the task set (so the last job always wakes it); otherwise the
//!   task collects the results every [`COLLECT_INTERVAL`] while it has jobs out, and holds them
//!   from the moment the first finished. A batch of results costs the task a wake-up or two
//!   instead of one each (each is a context switch on the cores the trials need).
//! - Jobs in hand (queued + running + results not yet submitted) are kept near a target: the
//!   worker leases again as soon as they fall to half of it, and right after each submission
//!   (which may have completed a generation), so the threads always have the next job queued
//!   while the network is in flight. The target is `--batch` when given; otherwise it adapts
//!   [choice] to the measured lease round trip and trial time (see `target_in_hand`): enough for
//!   the round trip plus [`BATCH_WORK`] of trials per thread, from `2 × threads` (long trials)
//!   to `32 × threads` (trials of a few milliseconds, where each call would otherwise cost the
//!   coordinator a noticeable share of the cores). Large batches do not lengthen a generation's
//!   tail: towards its end the server deals jobs in shrinking guided shares.
//! - A lease that brings fewer jobs than asked means the server has none to spare (the rest of
//!   the generation is in the workers' hands): the worker is *drained* and asks for no more
//!   until it submits, which it then does once nothing is left queued (its threads run the last
//!   jobs meanwhile), instead of one call per finished job.
//! - A worker that holds no job asks with a long poll ([`LONG_POLL`]): the server holds the call
//!   until a job is pending (typically the next generation, the moment the other workers finish
//!   the last trials of this one) or the wait is over, and the worker asks again at once. Against
//!   a server that answers at once, the worker asks again every 10 ms for 20 empty answers, then
//!   after 20, 40, ... ms, never longer than the server's `retry_after_ms` nor 1 s [choice].
//! - Results are submitted once the jobs running or queued are down to half the target in hand
//!   (drained: down to what the threads are running), with a lease for the jobs that top it up
//!   in the same call (the server stores the results and leases in one transaction), or at most
//!   [`MAX_RESULT_HOLD`] after they finish; see `should_submit`. One call per half-target of
//!   jobs instead of two per job.
//!   If the server rejects a batch because one of its jobs is no longer ours (lease expired,
//!   already done, unknown), the others are resubmitted one by one and the stale ones dropped.
//! - When the server is away (unavailable, timeouts) every call backs off exponentially (100 ms
//!   doubling to 10 s, with ±25 % jitter from an OS-seeded RNG; this is not model code) and the
//!   threads keep working through the queue. If the server no longer knows the worker
//!   (`NOT_FOUND` on a heartbeat or lease, e.g. after a restart on a new database) the worker
//!   registers again.
//! - Shutdown: jobs not started are released at once; the running ones finish (bounded by
//!   [`WorkerConfig::drain_timeout`]) and are submitted; then [`run`] returns.

use std::{
    collections::{BTreeSet, VecDeque},
    future::Future,
    sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError},
    time::Duration,
};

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

use crate::{
    connect::{ClientConfig, ConnectError, WorkerClient},
    execute::{ExecuteError, execute},
};

/// Deadline of every call to the server.
pub const RPC_TIMEOUT: Duration = Duration::from_secs(10);
/// First wait after a failed call.
pub const BACKOFF_MIN: Duration = Duration::from_millis(100);
/// Longest wait between attempts.
pub const BACKOFF_MAX: Duration = Duration::from_secs(10);
/// Longest wait for new jobs when the server has none, whatever it asks for.
pub const MAX_IDLE_POLL: Duration = Duration::from_secs(1);
/// Wait after an empty lease; after [`IDLE_POLLS_BEFORE_BACKOFF`] empty answers in a row it
/// doubles with each further one, up to the server's `retry_after_ms` (and [`MAX_IDLE_POLL`]).
pub const FIRST_IDLE_POLL: Duration = Duration::from_millis(10);
/// Empty lease answers at [`FIRST_IDLE_POLL`] before the wait starts doubling.
pub const IDLE_POLLS_BEFORE_BACKOFF: u32 = 20;
/// How long a lease asked for while holding no job lets the server hold the call open until a
/// job is pending (a long poll: the next generation reaches the worker the moment it exists).
pub const LONG_POLL: Duration = Duration::from_secs(1);
/// The trial time a batch of jobs in hand covers per thread beyond a lease's round trip
/// [choice]: with trials of a few milliseconds a call every ~50 ms per thread, so the
/// coordinator's share of the cores stays small (measured with two workers on two cores: its
/// CPU per 500 wall-seek trials 0.09 s at 50 ms, 0.07 s at 100 ms; see `Worker::target_in_hand`).
pub const BATCH_WORK: Duration = Duration::from_millis(100);
/// The longest a finished result waits to be submitted with others (up to a
/// [`COLLECT_INTERVAL`] more before the network task sees it).
pub const MAX_RESULT_HOLD: Duration = Duration::from_millis(500);
/// How often the network task collects the results the trial threads left, while it has jobs
/// out and no thread has woken it [choice]: a tenth of [`MAX_RESULT_HOLD`].
pub const COLLECT_INTERVAL: Duration = Duration::from_millis(50);

/// How a worker runs.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    pub client: ClientConfig,
    /// Trial threads (at least 1).
    pub threads: usize,
    /// Jobs to keep in hand; `None`: adapted (see `Worker::target_in_hand`).
    pub batch: Option<usize>,
    /// Give up at start if the server has not answered within this time (`None`: keep trying).
    pub connect_timeout: Option<Duration>,
    /// How long shutdown waits for the trials in progress.
    pub drain_timeout: Duration,
    /// The name the worker registers under.
    pub hostname: String,
}

impl WorkerConfig {
    /// A configuration for `client` with one thread per available core.
    pub fn new(client: ClientConfig) -> WorkerConfig {
        WorkerConfig {
            client,
            threads: default_threads(),
            batch: None,
            connect_timeout: None,
            drain_timeout: Duration::from_secs(60),
            hostname: local_hostname(),
        }
    }

    /// The smallest adaptive target of jobs in hand.
    fn min_in_hand(&self) -> usize {
        2 * self.threads
    }

    /// The largest adaptive target of jobs in hand.
    fn max_in_hand(&self) -> usize {
        32 * self.threads
    }
}

/// An exponentially weighted moving average of durations, in seconds.
#[derive(Clone, Copy, Debug, Default)]
struct Average {
    seconds: Option<f64>,
}

impl Average {
    fn add(&mut self, sample: Duration) {
        let sample = sample.as_secs_f64();
        self.seconds = Some(match self.seconds {
            None => sample,
            Some(mean) => 0.8 * mean + 0.2 * sample,
        });
    }
}

/// The number of cores available to this process (1 if unknown).
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// This machine's host name, for the server's worker list.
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
    /// Results dropped because the job was no longer ours.
    pub dropped: u64,
    /// Jobs handed back (at shutdown or because they could not be run).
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

/// A function that runs one job (the real one is [`execute`]; tests may inject another).
pub type Executor = Arc<dyn Fn(&Job) -> Result<JobResult, ExecuteError> + Send + Sync>;

/// Runs a worker until `shutdown` completes, executing jobs with [`execute`].
pub async fn run(
    config: WorkerConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<WorkerSummary, WorkerError> {
    run_with(config, Arc::new(execute), shutdown).await
}

/// Runs a worker until `shutdown` completes, executing jobs with `executor`.
pub async fn run_with(
    config: WorkerConfig,
    executor: Executor,
    shutdown: impl Future<Output = ()>,
) -> Result<WorkerSummary, WorkerError> {
    if config.threads == 0 {
        return Err(WorkerError::NoThreads);
    }
    let channel = config.client.lazy_channel()?;
    let client = config.client.worker_client_on(channel)?;
    let (wake_tx, wake_rx) = mpsc::unbounded_channel();
    let pool = Pool::start(config.threads, executor, wake_tx)?;
    let mut worker = Worker {
        client,
        config,
        pool,
        wake_rx,
        session: None,
        unsubmitted: Vec::new(),
        running: BTreeSet::new(),
        stale: BTreeSet::new(),
        to_release: Vec::new(),
        backoff: Backoff::default(),
        idle_polls: 0,
        drained: false,
        unsubmitted_since: None,
        lease_time: Average::default(),
        trial_time: Average::default(),
        summary: WorkerSummary::default(),
    };
    let outcome = worker.main_loop(shutdown).await;
    worker.pool.close();
    outcome.map(|()| worker.summary)
}

/// A registration with the server.
#[derive(Clone, Debug)]
struct Session {
    worker_id: String,
    heartbeat_interval: Duration,
}

/// A finished job on its way back from a thread.
struct Done {
    job: Job,
    outcome: Result<JobResult, ExecuteError>,
    /// How long the trial took.
    elapsed: Duration,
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

/// Exponential backoff with jitter.
#[derive(Debug, Default)]
struct Backoff {
    failures: u32,
}

impl Backoff {
    fn next_delay(&mut self) -> Duration {
        let doubling = BACKOFF_MIN.saturating_mul(1 << self.failures.min(16));
        self.failures = self.failures.saturating_add(1);
        let base = doubling.min(BACKOFF_MAX);
        base.mul_f64(rand::rng().random_range(0.75..1.25))
    }

    fn reset(&mut self) {
        self.failures = 0;
    }
}

struct Worker {
    client: WorkerClient,
    config: WorkerConfig,
    pool: Pool,
    /// A trial thread has left results for the task to collect (see [`Pool::take_finished`]).
    wake_rx: mpsc::UnboundedReceiver<()>,
    session: Option<Session>,
    /// Finished results not yet accepted by the server.
    unsubmitted: Vec<JobResult>,
    /// When the oldest of `unsubmitted` finished.
    unsubmitted_since: Option<Instant>,
    /// Jobs a thread has taken (or queued) and not finished: every job in hand but unsubmitted.
    running: BTreeSet<i64>,
    /// Jobs the server no longer gives us: their results are dropped when they come.
    stale: BTreeSet<i64>,
    /// Jobs to hand back (they could not be run).
    to_release: Vec<i64>,
    backoff: Backoff,
    /// Empty lease answers in a row.
    idle_polls: u32,
    /// How long a lease call takes, and a trial.
    /// The last lease brought fewer jobs than asked: the server has none to spare until one of
    /// its generations ends, so the worker does not ask again before it submits.
    drained: bool,
    lease_time: Average,
    trial_time: Average,
    summary: WorkerSummary,
}

impl Worker {
    fn in_hand(&self) -> usize {
        self.running.len() + self.unsubmitted.len()
    }

    /// Results are submitted [choice] once the jobs still running or queued are down to half the
    /// target in hand (the same moment the worker leases again, so one call does both), or, when
    /// drained, to what the threads are running; or when the oldest has waited
    /// [`MAX_RESULT_HOLD`]. Holding them meanwhile delays no generation: the worker still has
    /// jobs of its own to finish first.
    fn should_submit(&self) -> bool {
        let ready = self.running.len() <= self.submit_threshold();
        !self.unsubmitted.is_empty()
            && (ready || self.hold_deadline().is_some_and(|at| at <= Instant::now()))
    }

    /// The jobs still running or queued at or below which the results are submitted: half the
    /// target in hand, or, drained, what the threads are running (nothing queued any more: the
    /// server has none to spare, so nothing is gained by holding the results, and the call asks
    /// again while the last trials run).
    fn submit_threshold(&self) -> usize {
        if self.drained {
            self.config.threads
        } else {
            self.target_in_hand() / 2
        }
    }

    /// Takes the results the threads have left in the queue; they count as held since the first
    /// of them finished.
    fn collect(&mut self) {
        let (finished, first_at) = self.pool.take_finished();
        for done in finished {
            self.finished(done);
        }
        if let (Some(first_at), Some(since)) = (first_at, self.unsubmitted_since.as_mut()) {
            *since = (*since).min(Instant::from_std(first_at));
        }
    }

    /// When the oldest unsubmitted result must be submitted.
    fn hold_deadline(&self) -> Option<Instant> {
        if self.unsubmitted.is_empty() {
            return None;
        }
        self.unsubmitted_since.map(|since| since + MAX_RESULT_HOLD)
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

    /// How many jobs to keep in hand: `--batch` when given; otherwise twice what keeps every
    /// thread busy for a lease call's round trip plus [`BATCH_WORK`] (the worker submits and
    /// leases again at half of it): `threads × 2 × ⌈(lease time + BATCH_WORK) / trial time⌉`,
    /// between `2 × threads` and `32 × threads`. Short trials go in large batches (few calls per
    /// trial; the server's guided shares keep a generation's tail short), long ones two at a time.
    fn target_in_hand(&self) -> usize {
        if let Some(batch) = self.config.batch {
            return batch.max(1);
        }
        let threads = self.config.threads;
        let per_thread = match (self.lease_time.seconds, self.trial_time.seconds) {
            (Some(lease), Some(trial)) if trial > 0.0 => {
                2 * ((lease + BATCH_WORK.as_secs_f64()) / trial)
                    .ceil()
                    .min(64.0) as usize
            }
            _ => 2,
        };
        (threads * per_thread).clamp(self.config.min_in_hand(), self.config.max_in_hand())
    }

    async fn main_loop(&mut self, shutdown: impl Future<Output = ()>) -> Result<(), WorkerError> {
        tokio::pin!(shutdown);
        let started = Instant::now();
        let mut last_error = String::new();
        // Register first, patiently.
        loop {
            match self.register().await {
                Ok(()) => break,
                Err(Failure::Fatal(error)) => return Err(error),
                Err(
                    Failure::Retry(status) | Failure::Unknown(status) | Failure::Rejected(status),
                ) => {
                    last_error = status.message().to_owned();
                    let delay = self.backoff.next_delay();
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
        let _ = last_error;
        let mut heartbeat = self.heartbeat_timer();
        let mut next_lease = Instant::now();
        let mut retry_at: Option<Instant> = None;
        loop {
            let hold_deadline = self.hold_deadline();
            // With results to submit, the submission leases (one call instead of two).
            let want_lease = self.unsubmitted.is_empty()
                && self.in_hand() <= self.target_in_hand() / 2
                && !(self.drained && self.in_hand() > 0);
            self.pool.wake_at(self.submit_threshold());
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
            if retry_at.is_none() && self.should_submit() {
                match self.submit(true).await {
                    Ok(()) => next_lease = Instant::now(),
                    Err(failure) => retry_at = self.failed(failure, &mut heartbeat).await?,
                }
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
                let delay = self.backoff.next_delay();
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
                    Err(_) => Ok(Some(Instant::now() + self.backoff.next_delay())),
                }
            }
            Failure::Rejected(status) => {
                error!(code = ?status.code(), error = status.message(), "the server refused a request");
                Ok(Some(Instant::now() + self.backoff.next_delay()))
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
            "registered with {}",
            self.config.client.server
        );
        self.session = Some(Session {
            worker_id: response.worker_id,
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

    /// Leases jobs up to the target in hand; returns how long to wait when the server had none.
    async fn lease(&mut self) -> Result<Option<Duration>, Failure> {
        let wanted = self.target_in_hand().saturating_sub(self.in_hand());
        if wanted == 0 {
            return Ok(None);
        }
        // Holding nothing, the worker cannot need to submit or heartbeat meanwhile: let the
        // server hold the call until a job is pending.
        let wait = if self.in_hand() == 0 {
            LONG_POLL
        } else {
            Duration::ZERO
        };
        let request = LeaseJobsRequest {
            worker_id: self.worker_id(),
            max_jobs: u32::try_from(wanted).unwrap_or(u32::MAX),
            wait_ms: wait.as_millis() as u32,
        };
        let sent = Instant::now();
        let response = call(self.client.lease_jobs(request))
            .await
            .map_err(|status| classify(status, true))?;
        self.backoff.reset();
        self.drained = response.jobs.len() < wanted;
        if response.jobs.is_empty() && !wait.is_zero() && sent.elapsed() >= wait / 2 {
            // The server held the call: ask again at once (it holds the next one too).
            self.idle_polls = 0;
            return Ok(None);
        }
        if response.jobs.is_empty() {
            let asked = Duration::from_millis(u64::from(response.retry_after_ms));
            // Steady short polls first (a generation boundary lasts tens of milliseconds), then
            // doubling.
            let doublings = self
                .idle_polls
                .saturating_sub(IDLE_POLLS_BEFORE_BACKOFF)
                .min(10);
            let doubling = FIRST_IDLE_POLL.saturating_mul(1 << doublings);
            self.idle_polls = self.idle_polls.saturating_add(1);
            return Ok(Some(
                doubling
                    .min(asked)
                    .min(MAX_IDLE_POLL)
                    .max(Duration::from_millis(1)),
            ));
        }
        self.idle_polls = 0;
        self.lease_time.add(sent.elapsed());
        debug!(
            count = response.jobs.len(),
            ms = sent.elapsed().as_secs_f64() * 1000.0,
            target = self.target_in_hand(),
            "leased jobs"
        );
        self.take_jobs(response.jobs);
        Ok(None)
    }

    async fn heartbeat(&mut self) -> Result<(), Failure> {
        let request = HeartbeatRequest {
            worker_id: self.worker_id(),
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

    fn finished(&mut self, done: Done) {
        let job_id = done.job.job_id;
        self.trial_time.add(done.elapsed);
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
                self.to_release.push(job_id);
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
        let target = self.target_in_hand();
        let lease_max_jobs = if lease && self.running.len() <= target / 2 {
            target.saturating_sub(self.running.len())
        } else {
            0
        };
        let request = SubmitResultsRequest {
            worker_id: self.worker_id(),
            results: results.clone(),
            lease_max_jobs: u32::try_from(lease_max_jobs).unwrap_or(u32::MAX),
        };
        let sent = Instant::now();
        match call(self.client.submit_results(request)).await {
            Ok(response) => {
                debug!(
                    count = results.len(),
                    leased = response.jobs.len(),
                    ms = sent.elapsed().as_secs_f64() * 1000.0,
                    "submitted results"
                );
                self.summary.submitted += u64::from(response.accepted);
                self.clear_unsubmitted();
                self.backoff.reset();
                if lease_max_jobs > 0 {
                    self.drained = response.jobs.len() < lease_max_jobs;
                }
                if !response.jobs.is_empty() {
                    self.idle_polls = 0;
                    self.lease_time.add(sent.elapsed());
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

    async fn release(&mut self, job_ids: Vec<i64>) -> Result<(), Failure> {
        let count = job_ids.len();
        let request = ReleaseJobsRequest {
            worker_id: self.worker_id(),
            job_ids,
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
        let queued: Vec<i64> = self
            .pool
            .drain()
            .into_iter()
            .map(|job| job.job_id)
            .collect();
        for id in &queued {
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
                    tokio::time::sleep(self.backoff.next_delay()).await;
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

/// The trial threads and their queue.
struct Pool {
    queue: Arc<Queue>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

#[derive(Default)]
struct Queue {
    state: Mutex<QueueState>,
    ready: Condvar,
}

#[derive(Default)]
struct QueueState {
    jobs: VecDeque<Job>,
    closed: bool,
    /// Results the network task has not collected yet.
    finished: Vec<Done>,
    /// When the first of `finished` was left.
    first_finished_at: Option<std::time::Instant>,
    /// Jobs pushed and neither finished nor taken back (queued or running).
    unfinished: usize,
    /// A thread wakes the network task when `unfinished` falls to this or below.
    wake_at: usize,
}

impl Queue {
    fn lock(&self) -> MutexGuard<'_, QueueState> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl Pool {
    fn start(
        threads: usize,
        executor: Executor,
        wake: mpsc::UnboundedSender<()>,
    ) -> Result<Pool, WorkerError> {
        let queue = Arc::new(Queue::default());
        let mut handles = Vec::with_capacity(threads);
        for index in 0..threads {
            let queue = Arc::clone(&queue);
            let executor = Arc::clone(&executor);
            let wake = wake.clone();
            let handle = std::thread::Builder::new()
                .name(format!("trial-{index}"))
                .spawn(move || trial_thread(&queue, &*executor, &wake))
                .map_err(WorkerError::Spawn)?;
            handles.push(handle);
        }
        Ok(Pool {
            queue,
            threads: handles,
        })
    }

    fn push(&self, jobs: Vec<Job>) {
        let mut state = self.queue.lock();
        state.unfinished += jobs.len();
        state.jobs.extend(jobs);
        drop(state);
        self.queue.ready.notify_all();
    }

    /// Keeps the queued jobs for which `keep` holds; returns the others.
    fn retain(&self, keep: impl Fn(&Job) -> bool) -> Vec<Job> {
        let mut state = self.queue.lock();
        let (kept, dropped): (VecDeque<Job>, VecDeque<Job>) = std::mem::take(&mut state.jobs)
            .into_iter()
            .partition(|job| keep(job));
        state.jobs = kept;
        state.unfinished -= dropped.len();
        dropped.into()
    }

    /// Takes every queued job out.
    fn drain(&self) -> Vec<Job> {
        let mut state = self.queue.lock();
        let jobs: Vec<Job> = state.jobs.drain(..).collect();
        state.unfinished -= jobs.len();
        jobs
    }

    /// Takes the results the threads have left since the last call, and when the first of
    /// them was left.
    fn take_finished(&self) -> (Vec<Done>, Option<std::time::Instant>) {
        let mut state = self.queue.lock();
        (
            std::mem::take(&mut state.finished),
            state.first_finished_at.take(),
        )
    }

    /// Sets how few unfinished jobs (queued or running) make a thread wake the network task.
    fn wake_at(&self, unfinished: usize) {
        self.queue.lock().wake_at = unfinished;
    }

    /// Lets the threads finish the queue and exit (the process does not wait for them).
    fn close(&mut self) {
        self.queue.lock().closed = true;
        self.queue.ready.notify_all();
        for handle in self.threads.drain(..) {
            if handle.is_finished() {
                let _ = handle.join();
            }
        }
    }
}

fn trial_thread(
    queue: &Queue,
    executor: &(dyn Fn(&Job) -> Result<JobResult, ExecuteError> + Send + Sync),
    wake: &mpsc::UnboundedSender<()>,
) {
    loop {
        let mut waited_since = None;
        let job = {
            let mut state = queue.lock();
            loop {
                if let Some(job) = state.jobs.pop_front() {
                    break job;
                }
                if state.closed {
                    return;
                }
                waited_since.get_or_insert_with(std::time::Instant::now);
                state = queue
                    .ready
                    .wait(state)
                    .unwrap_or_else(PoisonError::into_inner);
            }
        };
        if let Some(since) = waited_since {
            tracing::debug!(
                ms = since.elapsed().as_secs_f64() * 1000.0,
                "trial thread waited for a job"
            );
        }
        let started = std::time::Instant::now();
        let outcome = executor(&job);
        tracing::trace!(
            job_id = job.job_id,
            ms = started.elapsed().as_secs_f64() * 1000.0,
            "ran job"
        );
        let elapsed = started.elapsed();
        let wake_task = {
            let mut state = queue.lock();
            state.finished.push(Done {
                job,
                outcome,
                elapsed,
            });
            state
                .first_finished_at
                .get_or_insert_with(std::time::Instant::now);
            state.unfinished = state.unfinished.saturating_sub(1);
            state.unfinished <= state.wake_at
        };
        if wake_task && wake.send(()).is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jobs(count: i64) -> Vec<Job> {
        (1..=count)
            .map(|job_id| Job {
                job_id,
                ..Job::default()
            })
            .collect()
    }

    /// Runs `count` instant jobs on one thread with the wake threshold at `wake_at`; returns
    /// the wake-ups and the results left in the queue.
    async fn wakes_for(count: i64, wake_at: usize) -> (usize, Vec<Done>, bool) {
        let executor: Executor = Arc::new(|job: &Job| {
            Ok(JobResult {
                job_id: job.job_id,
                ..JobResult::default()
            })
        });
        let (wake_tx, mut wake_rx) = mpsc::unbounded_channel();
        let mut pool = Pool::start(1, executor, wake_tx).expect("a thread");
        pool.wake_at(wake_at);
        pool.push(jobs(count));
        // Closed: the thread runs the queue out, then exits and drops its end of the channel.
        pool.close();
        let mut wakes = 0;
        while tokio::time::timeout(Duration::from_secs(10), wake_rx.recv())
            .await
            .expect("the thread runs the queue out")
            .is_some()
        {
            wakes += 1;
        }
        let (finished, first_at) = pool.take_finished();
        (wakes, finished, first_at.is_some())
    }

    #[tokio::test]
    async fn trial_threads_wake_the_network_task_only_at_the_threshold() {
        // Ten results, threshold 3: the jobs left after each are 9, 8, ..., 0, so exactly the
        // last four wake the task (one wake-up per result would be ten).
        let (wakes, finished, stamped) = wakes_for(10, 3).await;
        assert_eq!(wakes, 4);
        let ids: Vec<i64> = finished.iter().map(|done| done.job.job_id).collect();
        assert_eq!(ids, (1..=10).collect::<Vec<_>>());
        assert!(stamped, "the queue records when the first result was left");
        // Threshold 0: only the last job wakes it, and every result is still collected.
        let (wakes, finished, _) = wakes_for(25, 0).await;
        assert_eq!(wakes, 1);
        assert_eq!(finished.len(), 25);
    }

    #[test]
    fn jobs_taken_back_no_longer_count_as_unfinished() {
        // A pool without threads: nothing runs, so only pushes and take-backs count.
        let pool = Pool {
            queue: Arc::new(Queue::default()),
            threads: Vec::new(),
        };
        pool.push(jobs(6));
        assert_eq!(pool.retain(|job| job.job_id % 2 == 0).len(), 3);
        assert_eq!(pool.queue.lock().unfinished, 3);
        assert_eq!(pool.drain().len(), 3);
        assert_eq!(pool.queue.lock().unfinished, 0);
    }
}
