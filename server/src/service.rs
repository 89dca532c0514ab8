//! The gRPC services: `evolve.v1.WorkerService` and `evolve.v1.UserService`, which call the store
//! with what `crate::wire` makes of each request and answer with what it makes of the store's
//! records, plus the progress feed and the rate and activity meters they share. No evolution logic
//! and no message mapping lives here.

use std::{
    collections::{BTreeMap, VecDeque},
    sync::{Arc, Mutex},
    time::Duration,
};

use evo::{Behaviour, RunId};
use proto::v1 as pb;
use tokio::sync::{Notify, broadcast, mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::{
    activity::{ActivityMeter, Submission},
    clock::Clock,
    config::MAX_MESSAGE_BYTES,
    error::{Error, Result},
    experiment::{ExperimentConfig, train_cylinder_seek},
    monitoring,
    store::{Changes, GenomePage, Store, WorkerKey},
    wire,
};

/// The longest a `LeaseJobs` call is held open waiting for a job (its `wait_ms` is capped here).
pub const MAX_LEASE_WAIT_MS: u32 = 5000;

/// How often a held `LeaseJobs` call looks again even without a wake-up (a safety net: every
/// change that makes jobs pending also wakes the held calls).
const LEASE_WAIT_RECHECK: Duration = Duration::from_millis(250);

/// Accepted evaluations per whole second, for "evaluations per second over the last minute".
#[derive(Debug)]
#[doc(hidden)]
pub struct RateMeter {
    started_ms: i64,
    seconds: Mutex<VecDeque<(i64, u64)>>,
}

const RATE_WINDOW_SECONDS: i64 = 60;

impl RateMeter {
    pub fn new(now_ms: i64) -> RateMeter {
        RateMeter {
            started_ms: now_ms,
            seconds: Mutex::new(VecDeque::new()),
        }
    }

    pub fn record(&self, now_ms: i64, count: u64) {
        let second = now_ms.div_euclid(1000);
        let mut seconds = self.seconds.lock().unwrap_or_else(|e| e.into_inner());
        match seconds.back_mut() {
            Some((s, n)) if *s == second => *n += count,
            _ => seconds.push_back((second, count)),
        }
        while seconds
            .front()
            .is_some_and(|(s, _)| *s <= second - RATE_WINDOW_SECONDS)
        {
            seconds.pop_front();
        }
    }

    pub fn per_second(&self, now_ms: i64) -> f64 {
        let second = now_ms.div_euclid(1000);
        let seconds = self.seconds.lock().unwrap_or_else(|e| e.into_inner());
        let total: u64 = seconds
            .iter()
            .filter(|(s, _)| *s > second - RATE_WINDOW_SECONDS)
            .map(|(_, n)| n)
            .sum();
        let window_ms = (now_ms - self.started_ms).clamp(1000, RATE_WINDOW_SECONDS * 1000);
        total as f64 * 1000.0 / window_ms as f64
    }
}

/// What both services share.
#[derive(Debug)]
pub struct Shared {
    pub store: Store,
    pub clock: Arc<dyn Clock>,
    pub lease_seconds: u32,
    pub progress_interval: Duration,
    rate: RateMeter,
    /// Each run's evaluations per second and live workers (module [`crate::activity`]).
    activity: ActivityMeter,
    events: broadcast::Sender<pb::Run>,
    stopping: watch::Receiver<bool>,
    /// Woken whenever jobs may have become pending (held `LeaseJobs` calls wait on it).
    pub jobs_available: Notify,
}

impl Shared {
    /// State shared by the services; `stopping` turns true when the server shuts down (it ends the
    /// progress streams).
    pub fn new(
        store: Store,
        clock: Arc<dyn Clock>,
        lease_seconds: u32,
        progress_interval: Duration,
        stopping: watch::Receiver<bool>,
    ) -> Shared {
        let (events, _) = broadcast::channel(1024);
        Shared {
            rate: RateMeter::new(clock.now_ms()),
            activity: ActivityMeter::new(clock.now_ms()),
            store,
            clock,
            lease_seconds,
            progress_interval,
            events,
            stopping,
            jobs_available: Notify::new(),
        }
    }

    fn now(&self) -> i64 {
        self.clock.now_ms()
    }

    /// Each run's activity now: its accepted results over the window, and the workers holding
    /// its leases (module [`crate::activity`]).
    pub(crate) async fn run_activity(
        &self,
        now: i64,
    ) -> Result<std::collections::BTreeMap<RunId, crate::activity::RunActivity>> {
        let holders = self.store.lease_holders(now).await?;
        let lease_ms = i64::from(self.lease_seconds) * 1000;
        Ok(self.activity.report(now, lease_ms, &holders))
    }

    /// Accepted evaluations per second over the last minute, all runs.
    pub(crate) fn evaluations_per_second(&self, now_ms: i64) -> f64 {
        self.rate.per_second(now_ms)
    }

    /// Sends a progress event for every run a write changed.
    pub async fn publish(&self, changes: &Changes) {
        if !changes.runs.is_empty() {
            // A run that changed may have new jobs (a generation, a run started).
            self.jobs_available.notify_waiters();
        }
        for &run_id in &changes.runs {
            match self.store.run(run_id).await {
                Ok(run) => {
                    // No subscriber is not an error.
                    let _ = self.events.send(wire::run(&run));
                }
                Err(error) => {
                    tracing::warn!("cannot read run {run_id} for the progress feed: {error}")
                }
            }
        }
    }

    /// Creates the default experiment (module [`crate::experiment`]) in one transaction:
    /// cylinder-seek is trained first, so a crash at any moment leaves all of the experiment or
    /// none of it (and an empty database gets it again at the next start).
    pub async fn create_default_experiment(&self, experiment: &ExperimentConfig) -> Result<()> {
        let runs = experiment.runs();
        let trained = tokio::task::spawn_blocking(train_cylinder_seek)
            .await
            .map_err(|e| Error::Corrupt(format!("cylinder-seek training panicked: {e}")))?;
        if let Err(reason) = &trained {
            tracing::warn!(
                "no cylinder-seek or salience stage in the default experiment: {reason}"
            );
        }
        let (ids, changes) = self
            .store
            .create_experiment(&runs, trained.as_deref().ok(), self.now())
            .await?;
        self.publish(&changes).await;
        let ids: Vec<i64> = ids.iter().map(|id| id.0).collect();
        tracing::info!("created the default experiment: runs {ids:?}");
        Ok(())
    }
}

/// `evolve.v1.WorkerService`.
#[derive(Clone, Debug)]
pub struct WorkerApi(pub Arc<Shared>);

/// `evolve.v1.UserService`.
#[derive(Clone, Debug)]
pub struct UserApi(pub Arc<Shared>);

#[tonic::async_trait]
impl pb::worker_service_server::WorkerService for WorkerApi {
    async fn register(
        &self,
        request: Request<pb::RegisterRequest>,
    ) -> Result<Response<pb::RegisterResponse>, Status> {
        let request = request.into_inner();
        let worker = self
            .0
            .store
            .register_worker(
                &request.hostname,
                request.threads,
                &request.version,
                self.0.now(),
            )
            .await?;
        tracing::info!(
            "worker {} registered from {:?} with {} threads",
            worker.id,
            request.hostname,
            request.threads
        );
        Ok(Response::new(pb::RegisterResponse {
            worker_id: worker.id,
            lease_seconds: self.0.lease_seconds,
            heartbeat_interval_ms: (self.0.lease_seconds * 1000 / 3).max(100),
            worker_secret: worker.secret,
        }))
    }

    async fn lease_jobs(
        &self,
        request: Request<pb::LeaseJobsRequest>,
    ) -> Result<Response<pb::LeaseJobsResponse>, Status> {
        let request = request.into_inner();
        let worker = WorkerKey::new(request.worker_id, request.worker_secret);
        let shared = &self.0;
        let wait = Duration::from_millis(u64::from(request.wait_ms.min(MAX_LEASE_WAIT_MS)));
        let deadline = tokio::time::Instant::now() + wait;
        let mut stopping = shared.stopping.clone();
        loop {
            // Registered before the store is asked, so a commit in between is not missed.
            let notified = shared.jobs_available.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            let jobs = shared
                .store
                .lease_jobs(&worker, request.max_jobs, shared.now())
                .await?;
            let now = tokio::time::Instant::now();
            if !jobs.is_empty() || now >= deadline || *stopping.borrow() {
                let retry_after_ms = if jobs.is_empty() { 500 } else { 0 };
                // Said only of a server that is not stopping: a stopping one's runs go on later.
                let no_open_runs =
                    jobs.is_empty() && !*stopping.borrow() && !shared.store.has_open_runs().await?;
                return Ok(Response::new(pb::LeaseJobsResponse {
                    jobs: wire::jobs(jobs),
                    retry_after_ms,
                    no_open_runs,
                }));
            }
            tokio::select! {
                () = &mut notified => {}
                () = tokio::time::sleep_until(deadline.min(now + LEASE_WAIT_RECHECK)) => {}
                changed = stopping.changed() => {
                    if changed.is_err() {
                        // The server is going away: answer now.
                        return Ok(Response::new(pb::LeaseJobsResponse {
                            jobs: Vec::new(),
                            retry_after_ms: 500,
                            no_open_runs: false,
                        }));
                    }
                }
            }
        }
    }

    async fn heartbeat(
        &self,
        request: Request<pb::HeartbeatRequest>,
    ) -> Result<Response<pb::HeartbeatResponse>, Status> {
        let request = request.into_inner();
        let worker = WorkerKey::new(request.worker_id, request.worker_secret);
        let job_ids = wire::job_ids_from_wire(&request.job_ids);
        let held_job_ids = self
            .0
            .store
            .heartbeat(&worker, &job_ids, self.0.now())
            .await?;
        let held_job_ids = wire::job_ids(&held_job_ids);
        Ok(Response::new(pb::HeartbeatResponse { held_job_ids }))
    }

    async fn submit_results(
        &self,
        request: Request<pb::SubmitResultsRequest>,
    ) -> Result<Response<pb::SubmitResultsResponse>, Status> {
        let request = request.into_inner();
        let worker = WorkerKey::new(request.worker_id, request.worker_secret);
        let now = self.0.now();
        let results: Vec<_> = request
            .results
            .into_iter()
            .map(wire::result_from_wire)
            .collect();
        let submitted = results.len() as u64;
        let mut outcome = match self
            .0
            .store
            .submit_and_lease(&worker, &results, request.lease_max_jobs, now)
            .await
        {
            Ok(outcome) => outcome,
            Err(error) => {
                monitoring::count_results(0, submitted);
                return Err(error.into());
            }
        };
        let accepted = u64::from(outcome.accepted);
        monitoring::count_results(accepted, submitted.saturating_sub(accepted));
        self.0.rate.record(now, accepted);
        self.0.activity.record(Submission {
            at_ms: now,
            worker_id: worker.id.clone(),
            per_run: std::mem::take(&mut outcome.accepted_per_run),
        });
        self.0.publish(&outcome.changes).await;
        Ok(Response::new(pb::SubmitResultsResponse {
            accepted: outcome.accepted,
            jobs: wire::jobs(outcome.jobs),
        }))
    }

    async fn release_jobs(
        &self,
        request: Request<pb::ReleaseJobsRequest>,
    ) -> Result<Response<pb::ReleaseJobsResponse>, Status> {
        let request = request.into_inner();
        let leases = wire::leases_from_wire(&request.job_ids, request.lease_tokens)?;
        let worker = WorkerKey::new(request.worker_id, request.worker_secret);
        let released = self
            .0
            .store
            .release_jobs(&worker, &leases, self.0.now())
            .await?;
        if released > 0 {
            monitoring::count_requeued(monitoring::Requeue::Released, u64::from(released));
            self.0.jobs_available.notify_waiters();
        }
        Ok(Response::new(pb::ReleaseJobsResponse { released }))
    }
}

type ProgressStream = ReceiverStream<Result<pb::ProgressEvent, Status>>;
type ExportStream = ReceiverStream<Result<pb::ExportPage, Status>>;

#[tonic::async_trait]
impl pb::user_service_server::UserService for UserApi {
    async fn create_run(
        &self,
        request: Request<pb::CreateRunRequest>,
    ) -> Result<Response<pb::Run>, Status> {
        let request = request.into_inner();
        let parameters = request.parameters.unwrap_or_default();
        let params = wire::params_from_wire(&parameters)?;
        let name = if request.name.is_empty() {
            params.behaviour.name().to_owned()
        } else {
            request.name
        };
        if name.len() > 200 {
            return Err(Status::invalid_argument(
                "a run name is limited to 200 bytes",
            ));
        }
        let store = &self.0.store;
        let (run_id, changes) = match params.behaviour {
            Behaviour::CylinderSeek => {
                let weights = tokio::task::spawn_blocking(train_cylinder_seek)
                    .await
                    .map_err(|e| Status::internal(format!("cylinder-seek training panicked: {e}")))?
                    .map_err(Status::failed_precondition)?;
                store
                    .create_trained_run(&name, &params, &weights, self.0.now())
                    .await?
            }
            behaviour if behaviour == Behaviour::Salience || params.selection_in_foraging => {
                // A salience run, or a network run whose selection round forages, carries the
                // other behaviours' genomes: it depends on the newest run of each.
                let mut depends_on = Vec::new();
                for other in [
                    Behaviour::WallSeek,
                    Behaviour::CornerSeek,
                    Behaviour::CylinderSeek,
                ] {
                    if other == behaviour {
                        continue;
                    }
                    let run = store.newest_run_of(other).await?.ok_or_else(|| {
                        Status::failed_precondition(format!(
                            "a {behaviour} run {}needs a {other} run to take its genome from; \
                             there is none",
                            if params.selection_in_foraging {
                                "that selects in foraging trials "
                            } else {
                                ""
                            }
                        ))
                    })?;
                    depends_on.push(run);
                }
                store
                    .create_run(&name, &params, &depends_on, self.0.now())
                    .await?
            }
            _ => store.create_run(&name, &params, &[], self.0.now()).await?,
        };
        self.0.publish(&changes).await;
        tracing::info!("created run {run_id} ({name}, {})", params.behaviour);
        Ok(Response::new(wire::run(&store.run(run_id).await?)))
    }

    async fn list_runs(
        &self,
        _request: Request<pb::ListRunsRequest>,
    ) -> Result<Response<pb::ListRunsResponse>, Status> {
        Ok(Response::new(pb::ListRunsResponse {
            runs: self
                .0
                .store
                .list_runs()
                .await?
                .iter()
                .map(wire::run)
                .collect(),
        }))
    }

    async fn get_status(
        &self,
        _request: Request<pb::GetStatusRequest>,
    ) -> Result<Response<pb::GetStatusResponse>, Status> {
        let now = self.0.now();
        let since = now - i64::from(self.0.lease_seconds) * 1000;
        let runs = self.0.store.list_runs().await?;
        let workers = self.0.store.workers_seen_since(since, now).await?;
        let activity = self.0.run_activity(now).await?;
        Ok(Response::new(pb::GetStatusResponse {
            runs: runs.iter().map(wire::run).collect(),
            workers: workers.into_iter().map(wire::worker).collect(),
            evaluations_per_second: self.0.rate.per_second(now),
            run_activity: activity
                .iter()
                .map(|(&run_id, activity)| wire::run_activity(run_id, activity))
                .collect(),
        }))
    }

    type WatchProgressStream = ProgressStream;

    async fn watch_progress(
        &self,
        _request: Request<pb::WatchProgressRequest>,
    ) -> Result<Response<ProgressStream>, Status> {
        let shared = self.0.clone();
        let mut events = shared.events.subscribe();
        let snapshot = shared
            .store
            .list_runs()
            .await?
            .iter()
            .map(wire::run)
            .collect();
        let (sender, receiver) = mpsc::channel(256);
        tokio::spawn(async move {
            if let Err(error) = feed_progress(&shared, &mut events, snapshot, &sender).await {
                tracing::debug!("progress stream ended: {error}");
            }
        });
        Ok(Response::new(ReceiverStream::new(receiver)))
    }

    async fn get_best_genome(
        &self,
        request: Request<pb::GetBestGenomeRequest>,
    ) -> Result<Response<pb::Genome>, Status> {
        let request = request.into_inner();
        let behaviour = wire::behaviour_from_wire(request.behaviour)?;
        let run_id = wire::run_id_from_wire(request.run_id)?;
        if behaviour.is_none() && run_id.is_none() {
            return Err(Status::invalid_argument("give a behaviour or a run id"));
        }
        let genome = self.0.store.best_genome(behaviour, run_id).await?;
        Ok(Response::new(wire::genome(genome)))
    }

    async fn get_run_history(
        &self,
        request: Request<pb::GetRunHistoryRequest>,
    ) -> Result<Response<pb::RunHistory>, Status> {
        let request = request.into_inner();
        let run_id = wire::required_run_id(request.run_id)?;
        let page = if request.include_genomes {
            let run = self.0.store.run(run_id).await?;
            // The first page also carries a summary per generation.
            let generations = if request.genome_offset == 0 {
                u64::from(run.generation) + 1
            } else {
                0
            };
            let fit = genomes_per_message(run.params.behaviour.genome_length(), generations);
            let limit = match request.max_genomes {
                0 => fit,
                asked => u64::from(asked).min(fit),
            };
            Some(GenomePage {
                offset: request.genome_offset,
                limit,
            })
        } else {
            None
        };
        let history = self.0.store.history(run_id, page).await?;
        Ok(Response::new(wire::history(history)))
    }

    type ExportRunStream = ExportStream;

    async fn export_run(
        &self,
        request: Request<pb::ExportRunRequest>,
    ) -> Result<Response<ExportStream>, Status> {
        let request = request.into_inner();
        let run_id = wire::required_run_id(request.run_id)?;
        let run = self.0.store.run(run_id).await?;
        let limit = individuals_per_message(
            if request.include_weights {
                run.params.behaviour.genome_length()
            } else {
                0
            },
            run.params.trials_per_genome,
        );
        // Two pages in flight at most: the server holds a few pages, never the run.
        let (sender, receiver) = mpsc::channel(2);
        let shared = self.0.clone();
        tokio::spawn(async move {
            let first = pb::ExportPage {
                run: Some(wire::run(&run)),
                individuals: Vec::new(),
            };
            if sender.send(Ok(first)).await.is_err() {
                return;
            }
            if let Err(error) =
                feed_export(&shared, run_id, limit, request.include_weights, &sender).await
            {
                tracing::debug!("export of run {run_id} ended: {error}");
            }
        });
        Ok(Response::new(ReceiverStream::new(receiver)))
    }
}

/// Most exported individuals of `weights` weights and `trials` trials that fit one
/// `ExportPage`, with room to spare for the run itself (at least one).
fn individuals_per_message(weights: usize, trials: u32) -> u64 {
    // Upper bounds of the encoded sizes: an individual's fixed fields (generation, index, id,
    // fitness, tags and lengths), 8 bytes a weight, 8 + 5 bytes a trial (fitness and number).
    const INDIVIDUAL_FIXED_BYTES: u64 = 64;
    const RUN_BYTES: u64 = 64 * 1024;
    let room = (MAX_MESSAGE_BYTES as u64).saturating_sub(RUN_BYTES);
    (room / (INDIVIDUAL_FIXED_BYTES + 8 * weights as u64 + 13 * u64::from(trials))).max(1)
}

/// The individuals of run `run_id`, `limit` a page, each page read from the store once the
/// previous one is on its way (so the stream never holds the run), until the last page, the
/// client leaving or the server stopping.
async fn feed_export(
    shared: &Shared,
    run_id: RunId,
    limit: u64,
    include_weights: bool,
    sender: &mpsc::Sender<Result<pb::ExportPage, Status>>,
) -> std::result::Result<(), FeedEnd> {
    let stopping = shared.stopping.clone();
    let mut offset = 0;
    loop {
        if *stopping.borrow() {
            let _ = sender
                .send(Err(Status::unavailable(
                    "the server is stopping; export again once it is back",
                )))
                .await;
            return Err(FeedEnd::Stopping);
        }
        let read = async {
            let history = shared
                .store
                .history(run_id, Some(GenomePage { offset, limit }))
                .await?;
            let ids: Vec<_> = history.genomes.iter().map(|g| g.genome_id).collect();
            let trials = shared.store.trial_fitnesses(run_id, &ids).await?;
            Ok::<_, Error>((history, trials))
        };
        let (history, mut trials) = match read.await {
            Ok(read) => read,
            Err(error) => {
                tracing::warn!("export of run {run_id} failed: {error}");
                let _ = sender.send(Err(Status::from(error))).await;
                return Ok(());
            }
        };
        let individuals = history
            .genomes
            .into_iter()
            .map(|genome| {
                let done = trials.remove(&genome.genome_id).unwrap_or_default();
                wire::exported_individual(genome, done, include_weights)
            })
            .collect();
        let page = pb::ExportPage {
            run: None,
            individuals,
        };
        if sender.send(Ok(page)).await.is_err() {
            return Err(FeedEnd::ClientGone);
        }
        match history.next_genome_offset {
            Some(next) if next > offset => offset = next,
            _ => return Ok(()),
        }
    }
}

/// Most genomes of `genome_length` weights that fit one `RunHistory` beside `generations`
/// generation summaries, with room to spare for the run itself (at least one genome: a genome
/// alone is far below the limit).
fn genomes_per_message(genome_length: usize, generations: u64) -> u64 {
    // Upper bounds of the encoded sizes: a genome's fixed fields (ids, generation, index,
    // fitness, two parents, tags and lengths) and 8 bytes a weight; a summary's three doubles.
    const GENOME_FIXED_BYTES: u64 = 96;
    const SUMMARY_BYTES: u64 = 40;
    const RUN_BYTES: u64 = 64 * 1024;
    let room = (MAX_MESSAGE_BYTES as u64)
        .saturating_sub(RUN_BYTES)
        .saturating_sub(generations.saturating_mul(SUMMARY_BYTES));
    (room / (GENOME_FIXED_BYTES + 8 * genome_length as u64)).max(1)
}

/// Why a progress stream stopped.
#[derive(Debug)]
enum FeedEnd {
    ClientGone,
    Stopping,
    Store(Error),
}

impl std::fmt::Display for FeedEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FeedEnd::ClientGone => f.write_str("the client went away"),
            FeedEnd::Stopping => f.write_str("the server is stopping"),
            FeedEnd::Store(error) => write!(f, "{error}"),
        }
    }
}

/// The snapshot, then every run change from the writer, then each `progress_interval` the runs
/// whose job counts moved.
async fn feed_progress(
    shared: &Shared,
    events: &mut broadcast::Receiver<pb::Run>,
    snapshot: Vec<pb::Run>,
    sender: &mpsc::Sender<Result<pb::ProgressEvent, Status>>,
) -> std::result::Result<(), FeedEnd> {
    let mut stopping = shared.stopping.clone();
    let mut sent: BTreeMap<i64, pb::Run> = BTreeMap::new();
    let send = |run: pb::Run| {
        let event = pb::ProgressEvent {
            run: Some(run),
            evaluations_per_second: shared.rate.per_second(shared.now()),
        };
        async move {
            sender
                .send(Ok(event))
                .await
                .map_err(|_| FeedEnd::ClientGone)
        }
    };
    for run in snapshot {
        sent.insert(run.run_id, run.clone());
        send(run).await?;
    }
    let mut ticker = tokio::time::interval(shared.progress_interval);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        if *stopping.borrow() {
            return Err(FeedEnd::Stopping);
        }
        tokio::select! {
            event = events.recv() => match event {
                Ok(run) => {
                    sent.insert(run.run_id, run.clone());
                    send(run).await?;
                }
                Err(broadcast::error::RecvError::Lagged(_)) => {
                    // Too slow to follow: resend every run that differs.
                    for run in shared.store.list_runs().await.map_err(FeedEnd::Store)? {
                        let run = wire::run(&run);
                        if sent.get(&run.run_id) != Some(&run) {
                            sent.insert(run.run_id, run.clone());
                            send(run).await?;
                        }
                    }
                }
                Err(broadcast::error::RecvError::Closed) => return Ok(()),
            },
            _ = ticker.tick() => {
                for run in shared.store.list_runs().await.map_err(FeedEnd::Store)? {
                    let run = wire::run(&run);
                    let moved = sent.get(&run.run_id).is_none_or(|last| {
                        last.jobs_done != run.jobs_done || last.state != run.state
                            || last.generation != run.generation
                    });
                    if moved {
                        sent.insert(run.run_id, run.clone());
                        send(run).await?;
                    }
                }
            }
            _ = stopping.changed() => return Err(FeedEnd::Stopping),
            _ = sender.closed() => return Err(FeedEnd::ClientGone),
        }
    }
}
