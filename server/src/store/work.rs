//! The job queue: workers and their registrations' secrets, leases (a random token and a deadline
//! per leased job, kept in the engine's [`LeaseBook`]), heartbeats that extend only the leases
//! they name, atomic result batches, hand-backs under their lease tokens and the reaper's
//! re-queueing of expired leases. Only results (and workers' rows) are written to the database:
//! a lease, a heartbeat's extension, a hand-back and a lease running out change the book alone.

use std::{
    collections::{BTreeMap, BTreeSet, HashMap},
    sync::{Arc, PoisonError, atomic::Ordering},
};

use evo::lease::LeaseDemand;
use evo::run::JobState;
use evo::{Behaviour, GenomeId, JobId, RunId};
use sqlx::Row;

use super::{
    Changes, Conn, DbRow, Engine, FitnessTask, ForagingTask, JobCounts, JobResult, LeasedJob,
    Statements, TaskSpec, WorkerSeen,
    book::{LeaseBook, NewJobs, OpenJob, Standing},
    in_json_ids,
    runs::{complete_generation, foraging_inputs_of, genome_weights, load_params},
    weights_from_blob,
};
use crate::error::{Error, Result};
use crate::experiment::hand_picked_salience;
use crate::monitoring::{WriterHeld, WriterOperation};

use crate::store::requests::*;

/// Every pending job, oldest first, with what a lease hands out: seed, run, genome and its
/// weights, and whether the job is its run's selection round's. A pending job's generation is
/// open (it completes with its last job), so the jobs are found through the open generations
/// (`generations_open`), the genomes of each and their jobs, each by index, never by a scan of
/// every job. `CROSS JOIN` holds SQLite to that order (its planner would otherwise scan the
/// jobs in id order to save the sort); PostgreSQL plans the same joins from its statistics.
pub const PENDING_JOBS: &str = "SELECT j.job_id, j.run_id, j.seed, j.genome_id, g.weights, \
    n.kind, j.generation FROM generations n CROSS JOIN genomes g CROSS JOIN jobs j \
    WHERE n.completed_unix_ms IS NULL AND g.run_id = n.run_id AND g.generation = n.generation \
    AND j.genome_id = g.genome_id AND j.state = 'pending' ORDER BY j.job_id";

impl Engine {
    /// Fills the lease book as a process's start finds the database: jobs a previous version of
    /// the coordinator left leased in their rows are pending again (their leases are void), then
    /// every pending job is read in. Returns how many rows were re-queued.
    pub(super) async fn open_book(&self) -> Result<u64> {
        let mut conn = self.writer.acquire().await?;
        let requeued = sqlx::query(
            "UPDATE jobs SET state = 'pending', lease_token = NULL, worker_id = NULL, \
             deadline_unix_ms = NULL WHERE state = 'leased'",
        )
        .execute(&mut *conn)
        .await?
        .rows_affected();
        let fresh = Self::pending_jobs(&mut conn).await?;
        self.add_to_book(fresh);
        Ok(requeued)
    }

    /// Every pending job, on `conn` (the writer, as the store opens).
    async fn pending_jobs(conn: &mut Conn) -> Result<NewJobs> {
        let rows = sqlx::query(PENDING_JOBS).fetch_all(&mut *conn).await?;
        let mut genes: HashMap<i64, Arc<Vec<f64>>> = HashMap::new();
        let mut fresh = NewJobs::default();
        for row in &rows {
            let genome_id: i64 = row.try_get(3)?;
            let weights = match genes.get(&genome_id) {
                Some(weights) => weights.clone(),
                None => {
                    let blob: Vec<u8> = row.try_get(4)?;
                    let weights = Arc::new(weights_from_blob(&blob)?);
                    genes.insert(genome_id, weights.clone());
                    weights
                }
            };
            fresh.push(
                row.try_get(0)?,
                OpenJob {
                    run_id: RunId(row.try_get(1)?),
                    generation: row.try_get::<i64, _>(6)? as u32,
                    seed: row.try_get::<i64, _>(2)? as u64,
                    selection_round: row.try_get::<String, _>(5)? == "selection",
                    genes: weights,
                },
            );
        }
        Ok(fresh)
    }

    /// Adds the jobs a transaction wrote to the book, once it has committed.
    pub(super) fn add_to_book(&self, fresh: NewJobs) {
        self.book.lock().add_pending(fresh);
    }

    /// Records a new worker and returns its id with the registration's secret (of which only
    /// the hash is stored).
    pub async fn register_worker(
        &self,
        hostname: &str,
        threads: u32,
        version: &str,
        now: i64,
    ) -> Result<WorkerKey> {
        if hostname.len() > 255 || version.len() > 255 {
            return Err(Error::InvalidArgument(
                "hostname and version are limited to 255 bytes".into(),
            ));
        }
        if threads == 0 || threads > MAX_WORKER_THREADS {
            return Err(Error::InvalidArgument(format!(
                "threads must be in 1..={MAX_WORKER_THREADS}, got {threads}"
            )));
        }
        let worker = WorkerKey::new(
            format!("w-{:016x}", rand::random::<u64>()),
            format!(
                "{:032x}{:032x}",
                rand::random::<u128>(),
                rand::random::<u128>()
            ),
        );
        sqlx::query(
            "INSERT INTO workers (worker_id, hostname, threads, version, registered_unix_ms, \
             last_seen_unix_ms, secret_sha256) VALUES ($1, $2, $3, $4, $5, $6, $7)",
        )
        .bind(&worker.id)
        .bind(hostname)
        .bind(i64::from(threads))
        .bind(version)
        .bind(now)
        .bind(now)
        .bind(worker.secret_hash())
        .execute(&self.writer)
        .await?;
        Ok(worker)
    }

    /// Marks a worker as seen; NOT_FOUND for an unknown one or a wrong secret.
    async fn touch_worker(conn: &mut Conn, worker: &WorkerKey, now: i64) -> Result<()> {
        check_worker_id(worker)?;
        let updated = sqlx::query(
            "UPDATE workers SET last_seen_unix_ms = $1 WHERE worker_id = $2 AND secret_sha256 = $3",
        )
        .bind(now)
        .bind(&worker.id)
        .bind(worker.secret_hash())
        .execute(&mut *conn)
        .await?
        .rows_affected();
        if updated == 0 {
            return Err(unknown_worker(worker));
        }
        Ok(())
    }

    /// Leases up to `max_jobs` pending jobs, oldest first, to a worker (within its share, see
    /// [`evo::lease`]). The jobs of one lease share its random token; a result is accepted only
    /// with the token and worker of the job's current lease. The worker's registration and the
    /// live workers' threads are read on a reader connection and the jobs come from the lease
    /// book: a lease writes nothing and never waits for the writer. (A worker is seen when it
    /// registers, heartbeats, submits or hands back: one holding jobs heartbeats well within a
    /// lease time, so it stays live.)
    pub async fn lease_jobs(
        &self,
        worker: &WorkerKey,
        max_jobs: u32,
        now: i64,
    ) -> Result<Vec<LeasedJob>> {
        if max_jobs == 0 {
            return Err(Error::InvalidArgument("max_jobs must be at least 1".into()));
        }
        check_worker_id(worker)?;
        let mut reader = self.reader.acquire().await?;
        let mut query = Statements::new("");
        push_worker_counts(&mut query, worker, now, self.lease_ms);
        // Every row read to the end, so that SQLite resets the statement at once and the
        // reader does not keep its snapshot for the next caller.
        let rows = query.fetch_all(&mut reader).await?;
        let row = rows
            .first()
            .ok_or_else(|| Error::Corrupt("the worker counts read no row".into()))?;
        let counts = WorkerCounts::from_row(row, 1)?;
        if counts.threads.is_none() {
            return Err(unknown_worker(worker));
        }
        let token = random_token();
        let leased = self.lease_share(worker, counts, max_jobs, &token, now)?;
        if leased.is_empty() {
            return Ok(Vec::new());
        }
        let handed_out = self.jobs_of_lease(Some(&mut reader), &leased, &token).await;
        if handed_out.is_err() {
            self.hand_back_unsent(worker, &leased, &token);
        }
        handed_out
    }

    /// Leases the worker's share of the pending jobs (see [`evo::lease`]) from the book, from
    /// `counts` read from its registration and the book's own counts; `max_jobs` is capped at
    /// [`MAX_JOBS_PER_LEASE`].
    fn lease_share(
        &self,
        worker: &WorkerKey,
        counts: WorkerCounts,
        max_jobs: u32,
        token: &str,
        now: i64,
    ) -> Result<Vec<(JobId, OpenJob)>> {
        let mut book = self.book.lock();
        let Some(demand) = counts.demand(&book, &worker.id, max_jobs)? else {
            return Ok(Vec::new());
        };
        let share = evo::lease::lease_share(&demand);
        if share == 0 {
            return Ok(Vec::new());
        }
        Ok(book.lease(&worker.id, share, token, now + self.lease_ms))
    }

    /// Puts back the jobs of a lease whose reply is not sent (an error came after the book
    /// leased them).
    fn hand_back_unsent(&self, worker: &WorkerKey, leased: &[(JobId, OpenJob)], token: &str) {
        let leases: Vec<(JobId, String)> = leased
            .iter()
            .map(|(job_id, _)| (*job_id, token.to_owned()))
            .collect();
        self.book.lock().release(&worker.id, &leases);
    }

    /// The jobs of a lease: each run's cached task with the job's seed and genome. A task not
    /// cached yet is read on `reader` (or a reader connection of its own when `None`).
    async fn jobs_of_lease(
        &self,
        reader: Option<&mut Conn>,
        leased: &[(JobId, OpenJob)],
        token: &str,
    ) -> Result<Vec<LeasedJob>> {
        let keys: BTreeSet<(RunId, bool)> = leased
            .iter()
            .map(|(_, job)| (job.run_id, job.selection_round))
            .collect();
        let mut templates: BTreeMap<(RunId, bool), TaskTemplate> = BTreeMap::new();
        let missing: Vec<(RunId, bool)> = keys
            .into_iter()
            .filter(|key| match self.cached_template(*key) {
                Some(template) => {
                    templates.insert(*key, template);
                    false
                }
                None => true,
            })
            .collect();
        if !missing.is_empty() {
            let mut own = None;
            let conn: &mut Conn = match reader {
                Some(conn) => conn,
                None => &mut *own.insert(self.reader.acquire().await?),
            };
            for (run_id, selection_round) in missing {
                let template = self.task_template(conn, run_id, selection_round).await?;
                templates.insert((run_id, selection_round), template);
            }
        }
        leased
            .iter()
            .map(|(job_id, job)| {
                let template = templates[&(job.run_id, job.selection_round)].clone();
                Ok(LeasedJob {
                    job_id: *job_id,
                    lease_token: token.to_owned(),
                    seed: job.seed,
                    task: template.with_genome(job.genes.as_ref().clone()),
                })
            })
            .collect()
    }

    /// The task of a run's jobs (of its evolved generations, or of its selection round) with
    /// everything but the job's own genome filled in, cached: it never changes once the run has
    /// such jobs (the behaviour genomes a foraging job carries are fixed when the run starts,
    /// before its first job exists).
    pub(super) async fn task_template(
        &self,
        conn: &mut Conn,
        run_id: RunId,
        selection_round: bool,
    ) -> Result<TaskTemplate> {
        let key = (run_id, selection_round);
        if let Some(template) = self.cached_template(key) {
            return Ok(template);
        }
        let template = task_template(conn, run_id, selection_round).await?;
        self.templates
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .insert(key, template.clone());
        Ok(template)
    }

    fn cached_template(&self, key: (RunId, bool)) -> Option<TaskTemplate> {
        self.templates
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(&key)
            .cloned()
    }

    /// Extends the worker's valid leases of the jobs it names (those it holds); returns the ids of
    /// those it still holds. A lease it does not name is left to expire at its deadline: its job
    /// may be one whose lease reply never reached the worker.
    pub async fn heartbeat(
        &self,
        worker: &WorkerKey,
        job_ids: &[JobId],
        now: i64,
    ) -> Result<Vec<JobId>> {
        check_job_count("a heartbeat", job_ids.len())?;
        let mut conn = self.writer.acquire().await?;
        Self::touch_worker(&mut conn, worker, now).await?;
        Ok(self
            .book
            .lock()
            .extend(&worker.id, job_ids, now, now + self.lease_ms))
    }

    /// Hands jobs back to the queue, each under the token of its current lease (`leases`: job
    /// and token); returns how many this worker held under those tokens.
    pub async fn release_jobs(
        &self,
        worker: &WorkerKey,
        leases: &[(JobId, String)],
        now: i64,
    ) -> Result<u32> {
        check_job_count("a hand-back", leases.len())?;
        for (job_id, token) in leases {
            if let Some(problem) = check_lease_token(*job_id, token) {
                return Err(Error::InvalidArgument(problem));
            }
        }
        let mut conn = self.writer.acquire().await?;
        Self::touch_worker(&mut conn, worker, now).await?;
        Ok(self.book.lock().release(&worker.id, leases))
    }

    /// Re-queues every lease whose deadline has passed; returns how many.
    pub async fn requeue_expired(&self, now: i64) -> Result<u64> {
        Ok(self.book.lock().requeue_expired(now))
    }

    /// Re-queues every lease (at start: the previous server's leases are void), with the jobs a
    /// previous version left leased in their rows when the store was opened.
    pub async fn requeue_all_leases(&self) -> Result<u64> {
        let in_rows = self.requeued_at_open.swap(0, Ordering::Relaxed);
        Ok(in_rows + self.requeue_expired(i64::MAX).await?)
    }

    /// Stores a batch of results atomically (see [`crate::Store::submit_and_lease`]) without leasing.
    pub async fn submit_results(
        &self,
        worker: &WorkerKey,
        results: &[JobResult],
        now: i64,
    ) -> Result<SubmitOutcome> {
        self.submit_and_lease(worker, results, 0, now).await
    }

    /// Stores a batch of results atomically: nothing is stored when any result is at fault, and
    /// the error names every fault. Completes the generations whose last job this was, and then
    /// leases up to `lease_max_jobs` pending jobs to the worker (the jobs of a generation the
    /// batch completed among them).
    ///
    /// The results are checked against the lease book first (each under this worker's current
    /// lease with its token, not expired) and set aside there while they are stored; a foraging
    /// trial's result must carry its summary (checked against the run's cached task). The
    /// common case is then one call to SQLite's thread for the results and one for the commit:
    /// one UPDATE per chunk of results stores exactly the results whose jobs are pending. When
    /// anything is amiss, the transaction is rolled back, the leases are put back as they were,
    /// nothing is leased and the batch is checked result by result to say what is wrong.
    pub async fn submit_and_lease(
        &self,
        worker: &WorkerKey,
        results: &[JobResult],
        lease_max_jobs: u32,
        now: i64,
    ) -> Result<SubmitOutcome> {
        if results.len() > MAX_RESULTS_PER_SUBMISSION {
            return Err(Error::InvalidArgument(format!(
                "a submission carries at most {MAX_RESULTS_PER_SUBMISSION} results, got {}",
                results.len()
            )));
        }
        check_worker_id(worker)?;
        let mut problems = Vec::new();
        let mut seen = BTreeSet::new();
        for result in results {
            if let Some(text) = check_result_fields(result) {
                problems.push(Problem::Invalid(text));
            }
            if !seen.insert(result.job_id) {
                problems.push(Problem::Duplicate(format!(
                    "job {}: duplicate submission (twice in this batch)",
                    result.job_id
                )));
            }
        }
        if !problems.is_empty() {
            // An unknown worker is the first thing to say, before the results' own faults.
            let mut conn = self.writer.acquire().await?;
            Self::check_worker_known(&mut conn, worker).await?;
            return Err(batch_error(problems));
        }
        let (changes, counts, accepted_per_run) = to_the_end(self.clone().store_batch(
            worker.clone(),
            results.to_vec(),
            now,
        ))
        .await?;
        let jobs = if lease_max_jobs == 0 {
            Vec::new()
        } else {
            self.lease_after_submission(worker, counts, lease_max_jobs, now)
                .await
        };
        Ok(SubmitOutcome {
            accepted: results.len() as u32,
            accepted_per_run,
            changes,
            jobs,
        })
    }

    /// The part of a submission that writes (see [`Engine::submit_and_lease`]), on a task of its
    /// own ([`to_the_end`]): the results checked against the book and set aside there, stored,
    /// the generations they completed written, and the book told the outcome. Returns the runs
    /// changed, the counts of the worker's share of the lease that follows, and the results
    /// stored per run.
    async fn store_batch(
        self,
        worker: WorkerKey,
        results: Vec<JobResult>,
        now: i64,
    ) -> Result<(Changes, WorkerCounts, Vec<(RunId, u64)>)> {
        let job_ids: Vec<JobId> = results.iter().map(|result| result.job_id).collect();
        // The book's steps for the batch are taken while the writer is held, so they follow
        // the database's commits in order.
        let mut writer = self.writer.acquire().await?;
        let mut tx = sqlx::Connection::begin(&mut *writer).await?;
        let mut held = WriterHeld::start(WriterOperation::Submit);
        let held_jobs = {
            let mut book = self.book.lock();
            let current = results.iter().all(|result| {
                book.standing(result.job_id, &worker.id, &result.lease_token, now)
                    == Standing::Current
            });
            current.then(|| book.hold_for_storing(&job_ids))
        };
        let Some(held_jobs) = held_jobs else {
            Self::check_worker_known(&mut tx, &worker).await?;
            let problems = diagnose_batch(&mut tx, &self.book, &worker.id, &results, now).await?;
            tx.rollback().await?;
            return Err(batch_error_or_changed(problems));
        };
        let mut accepted_per_run: BTreeMap<RunId, u64> = BTreeMap::new();
        for job in &held_jobs {
            *accepted_per_run.entry(job.run_id).or_default() += 1;
        }
        let stored = async {
            if !self
                .summaries_where_needed(&mut tx, &results, &held_jobs)
                .await?
            {
                return Ok(Err(()));
            }
            let mut per_generation: BTreeMap<(RunId, u32), i64> = BTreeMap::new();
            for job in &held_jobs {
                *per_generation
                    .entry((job.run_id, job.generation))
                    .or_default() += 1;
            }
            let batch = super::store_results(
                &mut tx,
                &worker,
                &results,
                &per_generation,
                now,
                self.lease_ms,
            )
            .await?;
            if !batch.worker_known {
                return Err(unknown_worker(&worker));
            }
            if batch.stored != results.len() {
                return Ok(Err(()));
            }
            let mut completed = batch.completed;
            completed.sort_unstable();
            let mut changes = Changes::default();
            let mut fresh = NewJobs::default();
            for &(run_id, generation) in &completed {
                changes.runs.extend(
                    complete_generation(&mut tx, run_id, generation, now, &mut fresh).await?,
                );
            }
            if !completed.is_empty() {
                held.became(WriterOperation::Generation);
            }
            Ok(Ok((changes, batch.counts, fresh)))
        }
        .await;
        let (mut changes, counts, fresh) = match stored {
            Ok(Ok(stored)) => stored,
            Ok(Err(())) => {
                let rolled_back = tx.rollback().await;
                self.book.lock().not_stored(&job_ids);
                rolled_back?;
                let problems =
                    diagnose_batch(&mut writer, &self.book, &worker.id, &results, now).await?;
                return Err(batch_error_or_changed(problems));
            }
            Err(error) => {
                self.book.lock().not_stored(&job_ids);
                return Err(error);
            }
        };
        if let Err(error) = tx.commit().await {
            self.book.lock().not_stored(&job_ids);
            return Err(error.into());
        }
        {
            let mut book = self.book.lock();
            book.stored(&job_ids);
            book.add_pending(fresh);
        }
        drop(writer);
        drop(held);
        changes.runs.sort_unstable();
        changes.runs.dedup();
        Ok((changes, counts, accepted_per_run.into_iter().collect()))
    }

    /// Whether every result of a foraging trial among `results` carries its foraging summary
    /// (`jobs`: the results' jobs, in order), from the jobs' tasks.
    async fn summaries_where_needed(
        &self,
        conn: &mut Conn,
        results: &[JobResult],
        jobs: &[OpenJob],
    ) -> Result<bool> {
        for (result, job) in results.iter().zip(jobs) {
            if result.foraging.is_none()
                && self
                    .task_template(conn, job.run_id, job.selection_round)
                    .await?
                    .is_foraging()
            {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// The lease that follows an accepted submission: the worker's share from the book. The
    /// results are stored whatever happens here; a failure is logged and nothing is leased.
    async fn lease_after_submission(
        &self,
        worker: &WorkerKey,
        counts: WorkerCounts,
        lease_max_jobs: u32,
        now: i64,
    ) -> Vec<LeasedJob> {
        let token = random_token();
        let leased = match self.lease_share(worker, counts, lease_max_jobs, &token, now) {
            Ok(leased) => leased,
            Err(error) => {
                tracing::warn!("no lease with the submission of {}: {error}", worker.id);
                return Vec::new();
            }
        };
        if leased.is_empty() {
            return Vec::new();
        }
        match self.jobs_of_lease(None, &leased, &token).await {
            Ok(jobs) => jobs,
            Err(error) => {
                tracing::warn!("no lease with the submission of {}: {error}", worker.id);
                self.hand_back_unsent(worker, &leased, &token);
                Vec::new()
            }
        }
    }

    /// NOT_FOUND unless the worker is registered with this secret.
    async fn check_worker_known(conn: &mut Conn, worker: &WorkerKey) -> Result<()> {
        let known: Option<i64> = sqlx::query_scalar(
            "SELECT CAST(1 AS BIGINT) FROM workers WHERE worker_id = $1 AND secret_sha256 = $2",
        )
        .bind(&worker.id)
        .bind(worker.secret_hash())
        .fetch_optional(&mut *conn)
        .await?;
        match known {
            Some(_) => Ok(()),
            None => Err(unknown_worker(worker)),
        }
    }

    /// Workers seen since `since` (Unix ms), with the jobs they hold now.
    pub async fn workers_seen_since(&self, since: i64, now: i64) -> Result<Vec<WorkerSeen>> {
        let rows = sqlx::query(
            "SELECT worker_id, hostname, threads, last_seen_unix_ms, jobs_done \
             FROM workers WHERE last_seen_unix_ms >= $1 ORDER BY worker_id",
        )
        .bind(since)
        .fetch_all(&self.reader)
        .await?;
        let book = self.book.lock();
        let held = book.held_unexpired_by_worker(now);
        rows.iter()
            .map(|row| {
                let worker_id: String = row.try_get("worker_id")?;
                Ok(WorkerSeen {
                    jobs_held: held.get(worker_id.as_str()).copied().unwrap_or(0) as u32,
                    worker_id,
                    hostname: row.try_get("hostname")?,
                    threads: row.try_get::<i64, _>("threads")? as u32,
                    last_seen_unix_ms: row.try_get("last_seen_unix_ms")?,
                    jobs_done: row.try_get::<i64, _>("jobs_done")? as u64,
                })
            })
            .collect()
    }

    /// Counts of jobs by state: the open ones from the book, the done ones from the database.
    /// Not one snapshot: a submission that completes a generation commits its results (done
    /// here at once) a moment before it hands the next generation's jobs to the book.
    pub async fn job_counts(&self) -> Result<JobCounts> {
        let done: Vec<i64> = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE state = 'done'")
            .fetch_all(&self.reader)
            .await?;
        let done = done.first().copied().unwrap_or(0);
        let (pending, leased) = self.book.lock().counts();
        Ok(JobCounts {
            pending,
            leased,
            done: done as u64,
        })
    }

    /// The workers holding an unexpired lease (deadline at or after `now`) on a job of each run,
    /// from the lease book (for the per-run activity of the status).
    pub async fn lease_holders(&self, now: i64) -> Result<Vec<(RunId, String)>> {
        Ok(self.book.lock().lease_holders(now))
    }

    /// Every worker holding a lease (expired or not), as a JSON array of strings.
    pub(super) fn holders_json(&self) -> String {
        let holders = self.book.lock().holders();
        let quoted: Vec<&str> = holders.iter().map(String::as_str).collect();
        json_of_tokens(&quoted)
    }
}

/// Runs a write that the lease book follows (jobs set aside while results are stored, or new jobs
/// to add once they are committed) on a task of its own, so that it runs to its end even when
/// the caller's future is dropped halfway (a client gone mid-call): cut short, it could leave
/// jobs set aside for good, or a committed generation's jobs out of the book. A panic in it is
/// the caller's panic.
pub(super) async fn to_the_end<T: Send + 'static>(
    write: impl Future<Output = Result<T>> + Send + 'static,
) -> Result<T> {
    match tokio::spawn(write).await {
        Ok(outcome) => outcome,
        Err(error) if error.is_panic() => std::panic::resume_unwind(error.into_panic()),
        Err(_) => Err(Error::FailedPrecondition(
            "the coordinator is shutting down".into(),
        )),
    }
}

/// The error for a batch checked result by result: its faults, or, when none is found, that its
/// jobs' leases changed while it was being stored.
fn batch_error_or_changed(problems: Vec<Problem>) -> Error {
    if problems.is_empty() {
        return Error::FailedPrecondition(
            "batch rejected, nothing stored: its jobs' leases changed while it was being stored"
                .into(),
        );
    }
    batch_error(problems)
}

/// What an engine's `store_results` found.
#[derive(Default)]
pub(super) struct StoredBatch {
    /// The worker is registered with the secret it presented.
    pub(super) worker_known: bool,
    /// Results stored.
    pub(super) stored: usize,
    /// (run, generation) whose last job the batch was.
    pub(super) completed: Vec<(RunId, u32)>,
    /// The worker's own threads and the live workers' (see [`push_worker_counts`]).
    pub(super) counts: WorkerCounts,
}

/// What a worker's share of a lease is computed from in the database ([`push_worker_counts`]);
/// the open jobs and the jobs it holds are the book's.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct WorkerCounts {
    /// The worker's threads; `None` for an unknown worker.
    pub(super) threads: Option<i64>,
    /// Threads of the live workers and the worker's own.
    pub(super) live_threads: i64,
}

impl WorkerCounts {
    /// The two counts in columns `first` and `first + 1` of `row`.
    pub(super) fn from_row(row: &DbRow, first: usize) -> Result<WorkerCounts> {
        Ok(WorkerCounts {
            threads: row.try_get(first)?,
            live_threads: row.try_get(first + 1)?,
        })
    }

    /// The demand of a lease of up to `max_jobs` (capped at [`MAX_JOBS_PER_LEASE`]) by `worker`,
    /// with the open jobs and the worker's leases as `book` has them; `None` for an unknown
    /// worker.
    fn demand(&self, book: &LeaseBook, worker: &str, max_jobs: u32) -> Result<Option<LeaseDemand>> {
        let Some(threads) = self.threads else {
            return Ok(None);
        };
        let live_threads = u64::try_from(self.live_threads).map_err(|_| {
            Error::Corrupt(format!("a negative thread count {}", self.live_threads))
        })?;
        Ok(Some(LeaseDemand {
            asked: u64::from(max_jobs.min(MAX_JOBS_PER_LEASE)),
            threads: u64::try_from(threads)
                .map_err(|_| Error::Corrupt(format!("a worker with {threads} threads")))?,
            live_threads,
            open_jobs: book.open_jobs(),
            held: book.held(worker),
        }))
    }
}

/// Which part of a job's task its genome fills.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum GenomeSlot {
    /// The network of a fitness trial.
    Fitness,
    /// A foraging trial's wall-seek network.
    WallSeek,
    /// A foraging trial's corner-seek network.
    CornerSeek,
    /// A foraging trial's salience weights.
    Salience,
}

/// A run's task with everything but the job's genome, and where that genome goes.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct TaskTemplate {
    task: TaskSpec,
    slot: GenomeSlot,
}

impl TaskTemplate {
    /// The task is a foraging trial (whose result carries a foraging summary).
    fn is_foraging(&self) -> bool {
        matches!(self.task, TaskSpec::Foraging(_))
    }

    /// The task with a job's genome in its slot.
    pub(super) fn with_genome(self, genes: Vec<f64>) -> TaskSpec {
        let mut task = self.task;
        match (&mut task, self.slot) {
            (TaskSpec::Fitness(trial), _) => trial.weights = genes,
            (TaskSpec::Foraging(trial), GenomeSlot::WallSeek) => trial.wall_seek_weights = genes,
            (TaskSpec::Foraging(trial), GenomeSlot::CornerSeek) => {
                trial.corner_seek_weights = genes
            }
            (TaskSpec::Foraging(trial), GenomeSlot::Salience | GenomeSlot::Fitness) => {
                trial.salience_weights = genes
            }
        }
        task
    }
}

/// A stored job state; a text that names none is a corrupt store.
fn parse_job_state(text: &str) -> Result<JobState> {
    JobState::parse(text).map_err(|e| Error::Corrupt(e.to_string()))
}

/// NOT_FOUND for a worker id unknown or named with the wrong secret (one answer for both, so
/// that it says nothing of which ids exist).
fn unknown_worker(worker: &WorkerKey) -> Error {
    Error::NotFound(format!(
        "no worker {:?} registered with this secret; register first",
        worker.id
    ))
}

/// Refuses a heartbeat or hand-back naming more than [`MAX_JOBS_PER_CALL`] jobs.
fn check_job_count(what: &str, count: usize) -> Result<()> {
    if count > MAX_JOBS_PER_CALL {
        return Err(Error::InvalidArgument(format!(
            "{what} names at most {MAX_JOBS_PER_CALL} jobs, got {count}"
        )));
    }
    Ok(())
}

/// Lease tokens as a JSON array of strings (for `json_each`), escaped as JSON wants.
fn json_of_tokens(tokens: &[&str]) -> String {
    let mut json = String::from("[");
    for (index, token) in tokens.iter().enumerate() {
        if index > 0 {
            json.push(',');
        }
        json.push('"');
        for c in token.chars() {
            match c {
                '"' => json.push_str("\\\""),
                '\\' => json.push_str("\\\\"),
                c if (c as u32) < 0x20 => json.push_str(&format!("\\u{:04x}", c as u32)),
                c => json.push(c),
            }
        }
        json.push('"');
    }
    json.push(']');
    json
}

/// Appends the statement that reads, tagged `'share'`, the counts a worker's share of a lease
/// is computed from in the database ([`WorkerCounts`]): its threads (NULL for an unknown worker)
/// and the threads of the live workers (seen within `lease_ms` of `now`) and its own.
pub(super) fn push_worker_counts(
    query: &mut Statements,
    worker: &WorkerKey,
    now: i64,
    lease_ms: i64,
) {
    let worker_id = worker.id.as_str();
    query.push("SELECT 'share', (SELECT threads FROM workers WHERE worker_id = ");
    query.push_bind(worker_id.to_owned());
    query.push(" AND secret_sha256 = ");
    query.push_bind(worker.secret_hash());
    query.push("), coalesce((SELECT CAST(sum(threads) AS BIGINT) FROM workers WHERE worker_id = ");
    query.push_bind(worker_id.to_owned());
    query.push(" OR last_seen_unix_ms >= ");
    query.push_bind(now - lease_ms);
    query.push("), 0)");
    query.end_statement();
}

/// Why a batch that was not stored in full is at fault: each result checked against its job
/// and the lease book (no such job, not this worker's current lease or expired, already stored,
/// a foraging trial without a summary).
async fn diagnose_batch(
    conn: &mut Conn,
    book: &super::book::SharedBook,
    worker_id: &str,
    results: &[JobResult],
    now: i64,
) -> Result<Vec<Problem>> {
    let mut problems = Vec::new();
    let ids = format!(
        "[{}]",
        results
            .iter()
            .map(|r| r.job_id.to_string())
            .collect::<Vec<_>>()
            .join(",")
    );
    let mut found: BTreeMap<JobId, DbRow> = BTreeMap::new();
    for row in sqlx::query(sqlx::AssertSqlSafe(format!(
        "SELECT j.job_id, j.state, j.lease_token, j.worker_id, \
         (r.behaviour = 'salience' OR (r.selection_in_foraging = 1 AND n.kind = 'selection')) \
         AS foraging FROM jobs j JOIN runs r ON r.run_id = j.run_id \
         JOIN generations n ON n.run_id = j.run_id AND n.generation = j.generation \
         WHERE j.job_id {}",
        in_json_ids("$1")
    )))
    .bind(ids)
    .fetch_all(&mut *conn)
    .await?
    {
        found.insert(JobId(row.try_get("job_id")?), row);
    }
    for result in results {
        let Some(row) = found.get(&result.job_id) else {
            problems.push(Problem::NotFound(format!(
                "job {}: no such job",
                result.job_id
            )));
            continue;
        };
        let state: String = row.try_get("state")?;
        let token: Option<String> = row.try_get("lease_token")?;
        let holder: Option<String> = row.try_get("worker_id")?;
        let foraging: bool = row.try_get("foraging")?;
        let id = result.job_id;
        let current = || {
            book.lock()
                .standing(id, worker_id, &result.lease_token, now)
                == Standing::Current
        };
        match parse_job_state(&state)? {
            // A done job keeps the token and worker of the lease its result came under.
            JobState::Done
                if token.as_deref() == Some(result.lease_token.as_str())
                    && holder.as_deref() == Some(worker_id) =>
            {
                problems.push(Problem::Duplicate(format!(
                    "job {id}: duplicate submission"
                )));
                continue;
            }
            JobState::Pending if current() => {}
            _ => {
                problems.push(Problem::Expired(format!(
                    "job {id}: lease expired (the job was re-queued or handed to another worker)"
                )));
                continue;
            }
        }
        if foraging && result.foraging.is_none() {
            problems.push(Problem::Invalid(format!(
                "job {id}: a foraging trial's result needs a foraging summary"
            )));
        }
    }
    Ok(problems)
}

/// The task of a run's jobs (or of its selection round's) with everything but the job's own
/// genome filled in, and the slot that genome fills.
async fn task_template(
    conn: &mut Conn,
    run_id: RunId,
    selection_round: bool,
) -> Result<TaskTemplate> {
    let params = load_params(conn, run_id).await?;
    let foraging = params.behaviour == Behaviour::Salience
        || (selection_round && params.selection_in_foraging);
    if !foraging {
        return Ok(TaskTemplate {
            task: TaskSpec::Fitness(FitnessTask {
                behaviour: params.behaviour,
                weights: Vec::new(),
                control_steps: params.control_steps,
            }),
            slot: GenomeSlot::Fitness,
        });
    }
    let inputs = foraging_inputs_of(conn, run_id).await?;
    let weights = async |conn: &mut Conn, id: Option<GenomeId>, what: &str| match id {
        Some(id) => genome_weights(conn, id).await,
        None => Err(Error::Corrupt(format!("run {run_id} has no {what} genome"))),
    };
    let (slot, wall_seek_weights, corner_seek_weights, salience_weights) = match params.behaviour {
        Behaviour::WallSeek => (
            GenomeSlot::WallSeek,
            Vec::new(),
            weights(conn, inputs.corner_seek, "corner-seek").await?,
            hand_picked_salience().to_vec(),
        ),
        Behaviour::CornerSeek => (
            GenomeSlot::CornerSeek,
            weights(conn, inputs.wall_seek, "wall-seek").await?,
            Vec::new(),
            hand_picked_salience().to_vec(),
        ),
        _ => (
            GenomeSlot::Salience,
            weights(conn, inputs.wall_seek, "wall-seek").await?,
            weights(conn, inputs.corner_seek, "corner-seek").await?,
            Vec::new(),
        ),
    };
    Ok(TaskTemplate {
        task: TaskSpec::Foraging(ForagingTask {
            wall_seek_weights,
            corner_seek_weights,
            cylinder_seek_weights: weights(conn, inputs.cylinder_seek, "cylinder-seek").await?,
            salience_weights,
            duration_seconds: params.foraging_duration_seconds,
        }),
        slot,
    })
}
