//! The job queue: workers and their registrations' secrets, leases (a random token and a deadline
//! per leased job), heartbeats that extend only the leases they name, atomic result batches,
//! hand-backs under their lease tokens and the reaper's re-queueing of expired leases.

use std::{
    collections::{BTreeMap, BTreeSet},
    sync::{PoisonError, atomic::Ordering},
};

use evo::lease::LeaseDemand;
use evo::run::JobState;
use evo::{Behaviour, GenomeId, JobId, RunId};
use sqlx::Row;

use super::{
    Changes, Conn, DbRow, Engine, FitnessTask, ForagingTask, JobCounts, JobResult, LeasedJob,
    Statements, TaskSpec, WorkerSeen, in_json_ids, json_id_token_pairs,
    runs::{complete_generation, foraging_inputs_of, genome_weights, load_params},
    weights_from_blob,
};
use crate::error::{Error, Result};
use crate::experiment::hand_picked_salience;
use crate::monitoring::{WriterHeld, WriterOperation};

use crate::store::requests::*;

/// The least time between two looks below the pending floor (see
/// [`Engine::may_look_below_floor`]).
const LOOK_BELOW_FLOOR_EVERY_MS: i64 = 1000;

impl Engine {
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
    /// with the token and worker of the job's current lease. Two calls to SQLite's thread on the
    /// one writer connection, held throughout so that no other write comes between them (a long
    /// poll makes them once per wake-up): the counts the share is computed from (which also say
    /// whether the worker is known), then, only if the share is not zero, the lease and the
    /// worker's last-seen time, refreshed only if it got jobs (so an empty lease writes nothing).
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
        let worker_id = worker.id.as_str();
        let mut conn = self.writer.acquire().await?;
        let _held = WriterHeld::start(WriterOperation::Lease);
        let share = self
            .read_share(&mut conn, worker, max_jobs, now)
            .await?
            .ok_or_else(|| unknown_worker(worker))?;
        if share == 0 {
            return Ok(Vec::new());
        }
        let token = random_token();
        let floor = self.pending_floor.load(Ordering::Relaxed);
        let mut query = Statements::new("");
        push_lease(
            &mut query,
            worker_id,
            share,
            &token,
            now,
            self.lease_ms,
            floor,
        );
        query.push("UPDATE workers SET last_seen_unix_ms = ");
        query.push_bind(now);
        query.push(" WHERE worker_id = ");
        query.push_bind(worker_id.to_owned());
        query.push(
            " AND EXISTS (SELECT 1 FROM jobs WHERE state = 'leased' AND worker_id = \
             workers.worker_id AND lease_token = ",
        );
        query.push_bind(token.clone());
        query.push(")");
        query.end_statement();
        let rows = query.fetch_all(&mut conn).await?;
        let mut leased = rows.iter().map(leased_row).collect::<Result<Vec<_>>>()?;
        let found_above = !leased.is_empty();
        let found_below = self
            .top_up_lease(&mut conn, &mut leased, share, floor, worker_id, &token, now)
            .await?;
        if found_below && !found_above {
            sqlx::query("UPDATE workers SET last_seen_unix_ms = $1 WHERE worker_id = $2")
                .bind(now)
                .bind(worker_id)
                .execute(&mut *conn)
                .await?;
        }
        self.jobs_of_lease(&mut conn, leased, &token).await
    }

    /// After a lease's scan from `floor` found `leased`: raises the pending floor past them and,
    /// when they are fewer than `share` and it may look (see [`Engine::may_look_below_floor`]),
    /// adds the pending jobs found below the floor. Returns whether it added any.
    #[allow(clippy::too_many_arguments)] // the lease's own arguments, passed on
    async fn top_up_lease(
        &self,
        conn: &mut Conn,
        leased: &mut Vec<LeasedRow>,
        share: u64,
        floor: i64,
        worker_id: &str,
        token: &str,
        now: i64,
    ) -> Result<bool> {
        self.raise_pending_floor(leased);
        if (leased.len() as u64) >= share || !self.may_look_below_floor(floor, now) {
            return Ok(false);
        }
        let more = share - leased.len() as u64;
        let below = self
            .lease_from(conn, worker_id, more, token, now, 0)
            .await?;
        let found = !below.is_empty();
        leased.extend(below);
        Ok(found)
    }

    /// Raises the pending floor past a lease's jobs found at or above it: every pending job
    /// between the floor and the highest of them was leased (a lease takes the lowest ids).
    fn raise_pending_floor(&self, leased: &[LeasedRow]) {
        if let Some(highest) = leased.iter().map(|job| job.job_id.0).max() {
            self.pending_floor
                .fetch_max(highest.saturating_add(1), Ordering::Relaxed);
        }
    }

    /// Whether a lease that found too few jobs at or above `floor` looks below it now: at most
    /// once a second, so the leases at a generation's end, which find nothing anywhere, do not
    /// each scan the pending jobs from the start. The floor is exact unless a job was made
    /// pending behind the store's back (a hand edit, or an id SQLite handed out again after rows
    /// were deleted), and such a job waits at most that second once the jobs above it are gone.
    fn may_look_below_floor(&self, floor: i64, now: i64) -> bool {
        if floor <= 0 {
            return false;
        }
        let last = self.looked_below_floor_ms.load(Ordering::Relaxed);
        if now.saturating_sub(last) < LOOK_BELOW_FLOOR_EVERY_MS {
            return false;
        }
        self.looked_below_floor_ms.store(now, Ordering::Relaxed);
        true
    }

    /// Lowers the pending floor to the lowest of jobs made pending again.
    fn lower_pending_floor(&self, requeued: impl IntoIterator<Item = i64>) {
        if let Some(lowest) = requeued.into_iter().min() {
            self.pending_floor.fetch_min(lowest, Ordering::Relaxed);
        }
    }

    /// Leases up to `share` pending jobs from id `floor` up (see [`push_lease`]): below the
    /// pending floor when `floor` is 0 (see [`Engine::may_look_below_floor`]).
    async fn lease_from(
        &self,
        conn: &mut Conn,
        worker_id: &str,
        share: u64,
        token: &str,
        now: i64,
        floor: i64,
    ) -> Result<Vec<LeasedRow>> {
        let mut query = Statements::new("");
        push_lease(
            &mut query,
            worker_id,
            share,
            token,
            now,
            self.lease_ms,
            floor,
        );
        let rows = query.fetch_all(&mut *conn).await?;
        rows.iter().map(leased_row).collect()
    }

    /// A worker's share of the pending jobs for a lease of up to `max_jobs` (see
    /// [`evo::lease`]), from the counts as they are now on `conn`; `None` for an unknown worker.
    async fn read_share(
        &self,
        conn: &mut Conn,
        worker: &WorkerKey,
        max_jobs: u32,
        now: i64,
    ) -> Result<Option<u64>> {
        let mut query = Statements::new("");
        push_share_counts(&mut query, worker, now, self.lease_ms);
        let row = query.fetch_one(&mut *conn).await?;
        Ok(ShareCounts::from_row(&row, 1)?
            .demand(max_jobs)?
            .map(|demand| evo::lease::lease_share(&demand)))
    }

    /// Leases up to `max_jobs` pending jobs inside a transaction (the caller has checked the
    /// worker): the share's counts, then one UPDATE that marks the jobs and returns them with
    /// their genomes' weights; the rest of each job comes from its run's cached task template.
    async fn lease_in(
        &self,
        conn: &mut Conn,
        worker: &WorkerKey,
        max_jobs: u32,
        now: i64,
    ) -> Result<Vec<LeasedJob>> {
        let share = self
            .read_share(conn, worker, max_jobs, now)
            .await?
            .unwrap_or(0);
        let token = random_token();
        let leased = self
            .lease_rows(conn, &worker.id, share, &token, now)
            .await?;
        self.jobs_of_lease(conn, leased, &token).await
    }

    /// Marks `share` pending jobs, oldest first (fewer if fewer are pending), as leased to a
    /// worker under `token`; returns their rows.
    async fn lease_rows(
        &self,
        conn: &mut Conn,
        worker_id: &str,
        share: u64,
        token: &str,
        now: i64,
    ) -> Result<Vec<LeasedRow>> {
        if share == 0 {
            return Ok(Vec::new());
        }
        let floor = self.pending_floor.load(Ordering::Relaxed);
        let mut leased = self
            .lease_from(conn, worker_id, share, token, now, floor)
            .await?;
        self.top_up_lease(conn, &mut leased, share, floor, worker_id, token, now)
            .await?;
        Ok(leased)
    }

    /// The jobs of a lease from its rows: each run's cached task with the job's genome.
    async fn jobs_of_lease(
        &self,
        conn: &mut Conn,
        mut leased: Vec<LeasedRow>,
        token: &str,
    ) -> Result<Vec<LeasedJob>> {
        leased.sort_unstable_by_key(|l| l.job_id);
        let mut jobs = Vec::with_capacity(leased.len());
        for job in leased {
            let template = self
                .task_template(conn, job.run_id, job.selection_round)
                .await?;
            jobs.push(LeasedJob {
                job_id: job.job_id,
                lease_token: token.to_owned(),
                seed: job.seed,
                task: template.with_genome(job.genes),
            });
        }
        Ok(jobs)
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
        let mut tx = self.writer.begin().await?;
        Self::touch_worker(&mut tx, worker, now).await?;
        let mut held: Vec<i64> = if job_ids.is_empty() {
            Vec::new()
        } else {
            sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
                "UPDATE jobs SET deadline_unix_ms = $1 WHERE job_id {} AND worker_id = $3 \
                 AND state = 'leased' AND deadline_unix_ms >= $4 RETURNING job_id",
                in_json_ids("$2")
            )))
            .bind(now + self.lease_ms)
            .bind(json_of_ids(job_ids))
            .bind(&worker.id)
            .bind(now)
            .fetch_all(&mut *tx)
            .await?
        };
        tx.commit().await?;
        held.sort_unstable();
        Ok(held.into_iter().map(JobId).collect())
    }

    /// Hands jobs back to the queue, each under the token of its current lease (`leases`: job
    /// and token); returns how many this worker held under those tokens. One UPDATE for the
    /// whole batch.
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
        let mut tx = self.writer.begin().await?;
        Self::touch_worker(&mut tx, worker, now).await?;
        let released = if leases.is_empty() {
            Vec::new()
        } else {
            let ids: Vec<JobId> = leases.iter().map(|(id, _)| *id).collect();
            let tokens: Vec<&str> = leases.iter().map(|(_, token)| token.as_str()).collect();
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "UPDATE jobs SET state = 'pending', lease_token = NULL, worker_id = NULL, \
                 deadline_unix_ms = NULL FROM {} AS handed \
                 WHERE jobs.job_id = handed.job_id AND jobs.lease_token = handed.token \
                 AND jobs.worker_id = $3 AND jobs.state = 'leased' RETURNING jobs.job_id",
                json_id_token_pairs("$1", "$2")
            )))
            .bind(json_of_ids(&ids))
            .bind(json_of_tokens(&tokens))
            .bind(&worker.id)
            .fetch_all(&mut *tx)
            .await?
            .iter()
            .map(|row| row.try_get::<i64, _>(0))
            .collect::<std::result::Result<Vec<_>, _>>()?
        };
        tx.commit().await?;
        self.lower_pending_floor(released.iter().copied());
        Ok(released.len() as u32)
    }

    /// Re-queues every lease whose deadline has passed; returns how many.
    pub async fn requeue_expired(&self, now: i64) -> Result<u64> {
        let requeued: Vec<i64> = sqlx::query_scalar(
            "UPDATE jobs SET state = 'pending', lease_token = NULL, worker_id = NULL, \
             deadline_unix_ms = NULL WHERE state = 'leased' AND deadline_unix_ms < $1 \
             RETURNING job_id",
        )
        .bind(now)
        .fetch_all(&self.writer)
        .await?;
        self.lower_pending_floor(requeued.iter().copied());
        Ok(requeued.len() as u64)
    }

    /// Re-queues every lease (at start: the previous server's leases are void).
    pub async fn requeue_all_leases(&self) -> Result<u64> {
        self.requeue_expired(i64::MAX).await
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
    /// leases up to `lease_max_jobs` pending jobs to the worker, all in one transaction (so the
    /// jobs of a generation the batch completed are already offered).
    ///
    /// The common case costs one call to SQLite's thread for the results and one for the lease:
    /// one UPDATE per chunk of results stores exactly the results that are valid (current lease
    /// of this worker, not expired, a foraging summary for a foraging trial). When it stores
    /// fewer than the batch, the transaction is rolled back, nothing is leased and the batch is
    /// checked result by result to say what is wrong.
    pub async fn submit_and_lease(
        &self,
        worker: &WorkerKey,
        results: &[JobResult],
        lease_max_jobs: u32,
        now: i64,
    ) -> Result<SubmitOutcome> {
        let worker_id = worker.id.as_str();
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
        let mut tx = self.writer.begin().await?;
        let mut held = WriterHeld::start(WriterOperation::Submit);
        let token = random_token();
        let round_trip = self
            .submission_round_trip(&mut tx, worker, results, lease_max_jobs, now)
            .await?;
        if !round_trip.worker_known {
            return Err(unknown_worker(worker));
        }
        if round_trip.stored != results.len() {
            tx.rollback().await?;
            let mut conn = self.writer.acquire().await?;
            let problems = diagnose_batch(&mut conn, worker_id, results, now).await?;
            if problems.is_empty() {
                return Err(Error::FailedPrecondition(
                    "batch rejected, nothing stored: its jobs' leases changed while it was being \
                     stored"
                        .into(),
                ));
            }
            return Err(batch_error(problems));
        }
        if !round_trip.completed.is_empty() {
            held.became(WriterOperation::Generation);
        }
        // A lease rolled back leaves its jobs pending below the floor it raised: put it back.
        let floor = self.pending_floor.load(Ordering::Relaxed);
        let outcome = self
            .lease_and_commit(tx, worker, &round_trip, lease_max_jobs, &token, now)
            .await;
        if outcome.is_err() {
            self.pending_floor.fetch_min(floor, Ordering::Relaxed);
        }
        let (changes, jobs) = outcome?;
        Ok(SubmitOutcome {
            accepted: results.len() as u32,
            changes,
            jobs,
        })
    }

    /// The rest of a submission whose results are stored in `tx`: leases the worker's share,
    /// writes the successors of the generations the batch completed (leasing their jobs too
    /// when the share came up short) and commits.
    async fn lease_and_commit(
        &self,
        mut tx: sqlx::Transaction<'static, super::Db>,
        worker: &WorkerKey,
        round_trip: &RoundTrip,
        lease_max_jobs: u32,
        token: &str,
        now: i64,
    ) -> Result<(Changes, Vec<LeasedJob>)> {
        let leased = self
            .lease_rows(&mut tx, &worker.id, round_trip.share, token, now)
            .await?;
        let mut changes = Changes::default();
        for &(run_id, generation) in &round_trip.completed {
            changes
                .runs
                .extend(complete_generation(&mut tx, run_id, generation, now).await?);
        }
        let mut jobs = self.jobs_of_lease(&mut tx, leased, token).await?;
        let wanted = lease_max_jobs.min(MAX_JOBS_PER_LEASE) as usize;
        if !round_trip.completed.is_empty() && jobs.len() < wanted {
            // The generations this batch completed have new jobs now.
            let more = (wanted - jobs.len()) as u32;
            jobs.extend(self.lease_in(&mut tx, worker, more, now).await?);
        }
        tx.commit().await?;
        changes.runs.sort_unstable();
        changes.runs.dedup();
        Ok((changes, jobs))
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

    /// The whole common case of a submission but its lease, in one round trip where the engine
    /// allows (see the engines' `store_results`): the worker's counters, the results, the
    /// counters of their generations and runs, and, when `lease_max_jobs` is not zero, the
    /// worker's share of a lease once the results are stored. The caller rolls it all back
    /// unless every result was stored, and otherwise leases the share.
    async fn submission_round_trip(
        &self,
        conn: &mut Conn,
        worker: &WorkerKey,
        results: &[JobResult],
        lease_max_jobs: u32,
        now: i64,
    ) -> Result<RoundTrip> {
        let share_lease_ms = (lease_max_jobs > 0).then_some(self.lease_ms);
        let batch = super::store_results(conn, worker, results, now, share_lease_ms).await?;
        let share = match batch.share_counts {
            Some(counts) => counts
                .demand(lease_max_jobs)?
                .map_or(0, |demand| evo::lease::lease_share(&demand)),
            None => 0,
        };
        let mut completed = batch.completed;
        completed.sort_unstable();
        Ok(RoundTrip {
            worker_known: batch.worker_known,
            stored: batch.stored,
            completed,
            share,
        })
    }

    /// Workers seen since `since` (Unix ms), with the jobs they hold now.
    pub async fn workers_seen_since(&self, since: i64, now: i64) -> Result<Vec<WorkerSeen>> {
        let rows = sqlx::query(
            "SELECT w.worker_id, w.hostname, w.threads, w.last_seen_unix_ms, w.jobs_done, \
             (SELECT COUNT(*) FROM jobs j WHERE j.worker_id = w.worker_id AND j.state = 'leased' \
              AND j.deadline_unix_ms >= $1) AS held \
             FROM workers w WHERE w.last_seen_unix_ms >= $2 ORDER BY w.worker_id",
        )
        .bind(now)
        .bind(since)
        .fetch_all(&self.reader)
        .await?;
        rows.iter()
            .map(|row| {
                Ok(WorkerSeen {
                    worker_id: row.try_get("worker_id")?,
                    hostname: row.try_get("hostname")?,
                    threads: row.try_get::<i64, _>("threads")? as u32,
                    last_seen_unix_ms: row.try_get("last_seen_unix_ms")?,
                    jobs_held: row.try_get::<i64, _>("held")? as u32,
                    jobs_done: row.try_get::<i64, _>("jobs_done")? as u64,
                })
            })
            .collect()
    }

    /// Counts of jobs by state.
    pub async fn job_counts(&self) -> Result<JobCounts> {
        let rows = sqlx::query("SELECT state, COUNT(*) AS n FROM jobs GROUP BY state")
            .fetch_all(&self.reader)
            .await?;
        let mut counts = JobCounts::default();
        for row in rows {
            let state: String = row.try_get("state")?;
            let n = row.try_get::<i64, _>("n")? as u64;
            match parse_job_state(&state)? {
                JobState::Pending => counts.pending = n,
                JobState::Leased => counts.leased = n,
                JobState::Done => counts.done = n,
            }
        }
        Ok(counts)
    }
}

/// What [`crate::Store::submission_round_trip`] found.
#[derive(Default)]
struct RoundTrip {
    worker_known: bool,
    /// Results stored.
    stored: usize,
    /// (run, generation) whose last job the batch was, in order.
    completed: Vec<(RunId, u32)>,
    /// The worker's share of the pending jobs once the results are stored (0 without a lease).
    share: u64,
}

/// The condition, on a `jobs` row being stored from a result row `r` (column `cylinders`), that
/// a foraging trial's result carries its foraging summary: it may lack one only when the job is
/// not a foraging trial (a salience run's, or a selection round's run in the foraging arena).
pub(super) const FORAGING_SUMMARY_WHERE_NEEDED: &str = "(r.cylinders IS NOT NULL OR NOT EXISTS (SELECT 1 FROM runs x \
     JOIN generations n ON n.run_id = x.run_id WHERE x.run_id = jobs.run_id \
     AND n.generation = jobs.generation AND (x.behaviour = 'salience' \
     OR (x.selection_in_foraging = 1 AND n.kind = 'selection'))))";

/// What an engine's `store_results` found.
#[derive(Default)]
pub(super) struct StoredBatch {
    /// The worker is registered with the secret it presented.
    pub(super) worker_known: bool,
    /// Results stored.
    pub(super) stored: usize,
    /// (run, generation) whose last job the batch was.
    pub(super) completed: Vec<(RunId, u32)>,
    /// The counts of the worker's share of a lease once the results are stored, when asked for.
    pub(super) share_counts: Option<ShareCounts>,
}

/// The counts a worker's share of a lease is computed from (see [`push_share_counts`]).
#[derive(Clone, Copy, Debug)]
pub(super) struct ShareCounts {
    /// The worker's threads; `None` for an unknown worker.
    pub(super) threads: Option<i64>,
    /// Threads of the live workers and the worker's own.
    pub(super) live_threads: i64,
    /// Jobs not yet done in the open generations.
    pub(super) open_jobs: i64,
    /// Jobs the worker holds.
    pub(super) held: i64,
}

impl ShareCounts {
    /// The four counts in columns `first..first + 4` of `row`.
    pub(super) fn from_row(row: &DbRow, first: usize) -> Result<ShareCounts> {
        Ok(ShareCounts {
            threads: row.try_get(first)?,
            live_threads: row.try_get(first + 1)?,
            open_jobs: row.try_get(first + 2)?,
            held: row.try_get(first + 3)?,
        })
    }

    /// The demand of a lease of up to `max_jobs` (capped at [`MAX_JOBS_PER_LEASE`]); `None` for
    /// an unknown worker.
    fn demand(&self, max_jobs: u32) -> Result<Option<LeaseDemand>> {
        let Some(threads) = self.threads else {
            return Ok(None);
        };
        let count = |value: i64| -> Result<u64> {
            u64::try_from(value)
                .map_err(|_| Error::Corrupt(format!("a negative job count {value}")))
        };
        Ok(Some(LeaseDemand {
            asked: u64::from(max_jobs.min(MAX_JOBS_PER_LEASE)),
            threads: u64::try_from(threads)
                .map_err(|_| Error::Corrupt(format!("a worker with {threads} threads")))?,
            live_threads: count(self.live_threads)?,
            open_jobs: count(self.open_jobs)?,
            held: count(self.held)?,
        }))
    }
}

/// One job a lease marked, as its UPDATE returned it.
struct LeasedRow {
    job_id: JobId,
    seed: u64,
    run_id: RunId,
    genes: Vec<f64>,
    /// The job belongs to its run's selection round.
    selection_round: bool,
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

/// Job ids as a JSON array (for `json_each`).
fn json_of_ids(ids: &[JobId]) -> String {
    let ids: Vec<String> = ids.iter().map(|id| id.0.to_string()).collect();
    format!("[{}]", ids.join(","))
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
/// is computed from ([`ShareCounts`]): its threads (NULL for an unknown worker), the threads of
/// the live workers (seen within `lease_ms` of `now`) and its own, the jobs not yet done in the
/// open generations, and the jobs it holds.
pub(super) fn push_share_counts(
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
    query.push(
        "), 0), (SELECT CAST(coalesce(sum(jobs_total - jobs_done), 0) AS BIGINT) FROM generations \
         WHERE completed_unix_ms IS NULL), (SELECT count(*) FROM jobs \
         WHERE state = 'leased' AND worker_id = ",
    );
    query.push_bind(worker_id.to_owned());
    query.push(")");
    query.end_statement();
}

/// Appends the statement that leases `share` pending jobs at or above `floor` (oldest first;
/// fewer if fewer are pending) to a worker under `token` for `lease_ms` from `now`, returning them tagged `'job'`
/// with their genomes' weights.
fn push_lease(
    query: &mut Statements,
    worker_id: &str,
    share: u64,
    token: &str,
    now: i64,
    lease_ms: i64,
    floor: i64,
) {
    query.push("UPDATE jobs SET state = 'leased', lease_token = ");
    query.push_bind(token.to_owned());
    query.push(", worker_id = ");
    query.push_bind(worker_id.to_owned());
    query.push(", deadline_unix_ms = ");
    query.push_bind(now + lease_ms);
    query.push(" WHERE job_id IN (SELECT job_id FROM jobs WHERE state = 'pending' AND job_id >= ");
    query.push_bind(floor);
    query.push(" ORDER BY job_id LIMIT ");
    query.push_bind(i64::try_from(share).unwrap_or(i64::MAX));
    query.push(
        ") RETURNING 'job', job_id, seed, run_id, \
         (SELECT weights FROM genomes g WHERE g.genome_id = jobs.genome_id), \
         (SELECT kind FROM generations n WHERE n.run_id = jobs.run_id \
         AND n.generation = jobs.generation)",
    );
    query.end_statement();
}

/// A leased job from its `'job'` row.
fn leased_row(row: &DbRow) -> Result<LeasedRow> {
    let job_id = JobId(row.try_get(1)?);
    let weights: Option<Vec<u8>> = row.try_get(4)?;
    let weights = weights.ok_or_else(|| Error::Corrupt(format!("job {job_id} has no genome")))?;
    Ok(LeasedRow {
        job_id,
        seed: row.try_get::<i64, _>(2)? as u64,
        run_id: RunId(row.try_get(3)?),
        genes: weights_from_blob(&weights)?,
        selection_round: row.try_get::<Option<String>, _>(5)?.as_deref() == Some("selection"),
    })
}

/// Why a batch that was not stored in full is at fault: each result checked against its job
/// (no such job, not this worker's current lease or expired, already stored, a foraging trial
/// without a summary).
async fn diagnose_batch(
    conn: &mut Conn,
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
        "SELECT j.job_id, j.state, j.lease_token, j.worker_id, j.deadline_unix_ms, \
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
        let deadline: Option<i64> = row.try_get("deadline_unix_ms")?;
        let foraging: bool = row.try_get("foraging")?;
        let same_lease = token.as_deref() == Some(result.lease_token.as_str())
            && holder.as_deref() == Some(worker_id);
        let id = result.job_id;
        match parse_job_state(&state)? {
            JobState::Done if same_lease => {
                problems.push(Problem::Duplicate(format!(
                    "job {id}: duplicate submission"
                )));
                continue;
            }
            JobState::Leased if same_lease && deadline.is_some_and(|d| d >= now) => {}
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
