//! The job queue: workers, leases (a random token and a deadline per leased job), heartbeats,
//! atomic result batches, hand-backs and the reaper's re-queueing of expired leases.

use std::{
    collections::{BTreeMap, BTreeSet},
    sync::PoisonError,
};

use evo::Behaviour;
use proto::v1 as pb;
use sqlx::{QueryBuilder, Row, Sqlite};

/// Results per multi-row UPDATE (9 parameters each, far below SQLite's 32766).
const UPDATE_CHUNK: usize = 500;

use super::{
    Changes, Store, load_params,
    runs::{complete_generation, genome_weights, proto_behaviour, salience_inputs_of},
    weights_from_blob,
};
use crate::error::{Error, Result};

/// Most jobs a single lease call hands out.
pub const MAX_JOBS_PER_LEASE: u32 = 1000;

/// Most results a single submission may carry.
pub const MAX_RESULTS_PER_SUBMISSION: usize = 5000;

/// What an accepted batch did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SubmitOutcome {
    pub accepted: u32,
    pub changes: Changes,
    /// Jobs leased with the submission.
    pub jobs: Vec<pb::Job>,
}

fn random_token() -> String {
    format!("{:032x}", rand::random::<u128>())
}

fn check_worker_id(worker_id: &str) -> Result<()> {
    if worker_id.is_empty() {
        return Err(Error::InvalidArgument(
            "worker_id is empty; call Register first".into(),
        ));
    }
    Ok(())
}

/// Checks the fields of one result on their own (before any lookup).
fn check_result_fields(result: &pb::JobResult) -> Option<String> {
    if result.job_id <= 0 {
        return Some(format!("job {}: job ids are positive", result.job_id));
    }
    if !result.fitness.is_finite() {
        return Some(format!(
            "job {}: fitness {} is not finite",
            result.job_id, result.fitness
        ));
    }
    if result.lease_token.is_empty() {
        return Some(format!("job {}: lease_token is empty", result.job_id));
    }
    if result.termination.len() > 200 {
        return Some(format!(
            "job {}: termination is longer than 200 bytes",
            result.job_id
        ));
    }
    if let Some(summary) = &result.foraging {
        if !(summary.last_deposit_seconds.is_finite() && summary.last_deposit_seconds >= 0.0) {
            return Some(format!(
                "job {}: foraging last_deposit_seconds {} is not a finite non-negative number",
                result.job_id, summary.last_deposit_seconds
            ));
        }
        if !(0.0..=1.0).contains(&summary.none_fraction) {
            return Some(format!(
                "job {}: foraging none_fraction {} is not in [0, 1]",
                result.job_id, summary.none_fraction
            ));
        }
    }
    None
}

/// One problem found in a batch, with the status it maps to.
enum Problem {
    NotFound(String),
    Invalid(String),
    Expired(String),
    Duplicate(String),
}

impl Problem {
    fn rank(&self) -> u8 {
        match self {
            Problem::NotFound(_) => 0,
            Problem::Invalid(_) => 1,
            Problem::Expired(_) => 2,
            Problem::Duplicate(_) => 3,
        }
    }

    fn text(&self) -> &str {
        match self {
            Problem::NotFound(t)
            | Problem::Invalid(t)
            | Problem::Expired(t)
            | Problem::Duplicate(t) => t,
        }
    }
}

/// The error of a rejected batch: the most severe problem's status, every problem in the text.
fn batch_error(mut problems: Vec<Problem>) -> Error {
    problems.sort_by_key(Problem::rank);
    let text = format!(
        "batch rejected, nothing stored: {}",
        problems
            .iter()
            .map(Problem::text)
            .collect::<Vec<_>>()
            .join("; ")
    );
    match problems[0] {
        Problem::NotFound(_) => Error::NotFound(text),
        Problem::Invalid(_) => Error::InvalidArgument(text),
        Problem::Expired(_) => Error::FailedPrecondition(text),
        Problem::Duplicate(_) => Error::AlreadyExists(text),
    }
}

impl Store {
    /// Records a new worker and returns its id.
    pub async fn register_worker(
        &self,
        hostname: &str,
        threads: u32,
        version: &str,
        now: i64,
    ) -> Result<String> {
        if hostname.len() > 255 || version.len() > 255 {
            return Err(Error::InvalidArgument(
                "hostname and version are limited to 255 bytes".into(),
            ));
        }
        let worker_id = format!("w-{:016x}", rand::random::<u64>());
        sqlx::query(
            "INSERT INTO workers (worker_id, hostname, threads, version, registered_unix_ms, \
             last_seen_unix_ms) VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(&worker_id)
        .bind(hostname)
        .bind(i64::from(threads))
        .bind(version)
        .bind(now)
        .bind(now)
        .execute(&self.writer)
        .await?;
        Ok(worker_id)
    }

    /// Marks a worker as seen; NOT_FOUND for an unknown one.
    async fn touch_worker(
        conn: &mut sqlx::SqliteConnection,
        worker_id: &str,
        now: i64,
    ) -> Result<()> {
        check_worker_id(worker_id)?;
        let updated = sqlx::query("UPDATE workers SET last_seen_unix_ms = ? WHERE worker_id = ?")
            .bind(now)
            .bind(worker_id)
            .execute(&mut *conn)
            .await?
            .rows_affected();
        if updated == 0 {
            return Err(Error::NotFound(format!(
                "unknown worker {worker_id:?}; register first"
            )));
        }
        Ok(())
    }

    /// Leases up to `max_jobs` pending jobs, oldest first, to a worker. The jobs of one lease
    /// share its random token; a result is accepted only with the token and worker of the job's
    /// current lease. When nothing is pending the transaction is rolled back, so an empty lease
    /// writes nothing (nor refreshes the worker's last-seen time: heartbeats and results do).
    pub async fn lease_jobs(
        &self,
        worker_id: &str,
        max_jobs: u32,
        now: i64,
    ) -> Result<Vec<pb::Job>> {
        if max_jobs == 0 {
            return Err(Error::InvalidArgument("max_jobs must be at least 1".into()));
        }
        let mut tx = self.writer.begin().await?;
        Self::touch_worker(&mut tx, worker_id, now).await?;
        let jobs = self.lease_in(&mut tx, worker_id, max_jobs, now).await?;
        if jobs.is_empty() {
            tx.rollback().await?;
        } else {
            tx.commit().await?;
        }
        Ok(jobs)
    }

    /// Leases up to `max_jobs` pending jobs inside a transaction (the caller has checked the worker):
    /// one UPDATE marks them and returns them with their genomes' weights; the rest of each job
    /// comes from its run's cached task template.
    async fn lease_in(
        &self,
        conn: &mut sqlx::SqliteConnection,
        worker_id: &str,
        max_jobs: u32,
        now: i64,
    ) -> Result<Vec<pb::Job>> {
        let limit = max_jobs.min(MAX_JOBS_PER_LEASE);
        let token = random_token();
        let rows = sqlx::query(
            "UPDATE jobs SET state = 'leased', lease_token = ?, worker_id = ?, \
             deadline_unix_ms = ? WHERE job_id IN (SELECT job_id FROM jobs \
             WHERE state = 'pending' ORDER BY job_id LIMIT ?) \
             RETURNING job_id, seed, run_id, genome_id, \
             (SELECT weights FROM genomes g WHERE g.genome_id = jobs.genome_id) AS weights",
        )
        .bind(&token)
        .bind(worker_id)
        .bind(now + self.lease_ms)
        .bind(i64::from(limit))
        .fetch_all(&mut *conn)
        .await?;
        let mut leased = Vec::with_capacity(rows.len());
        for row in &rows {
            let job_id: i64 = row.try_get("job_id")?;
            let seed = row.try_get::<i64, _>("seed")? as u64;
            let run_id: i64 = row.try_get("run_id")?;
            let weights: Option<Vec<u8>> = row.try_get("weights")?;
            let weights =
                weights.ok_or_else(|| Error::Corrupt(format!("job {job_id} has no genome")))?;
            leased.push((job_id, seed, run_id, weights_from_blob(&weights)?));
        }
        leased.sort_unstable_by_key(|l| l.0);
        let mut jobs = Vec::with_capacity(leased.len());
        for (job_id, seed, run_id, genes) in leased {
            let mut task = self.task_template(conn, run_id).await?;
            match &mut task {
                pb::job::Task::FitnessTrial(trial) => trial.weights = genes,
                pb::job::Task::ForagingTrial(trial) => trial.salience_weights = genes,
            }
            jobs.push(pb::Job {
                job_id,
                lease_token: token.clone(),
                seed,
                task: Some(task),
            });
        }
        Ok(jobs)
    }

    /// The task of a run's jobs with everything but the job's own genome filled in, cached: it
    /// never changes once the run has jobs (a salience run's behaviour genomes are fixed when it
    /// starts, before its first job exists).
    async fn task_template(
        &self,
        conn: &mut sqlx::SqliteConnection,
        run_id: i64,
    ) -> Result<pb::job::Task> {
        if let Some(task) = self.cached_template(run_id) {
            return Ok(task);
        }
        let task = task_template(conn, run_id).await?;
        self.templates
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .insert(run_id, task.clone());
        Ok(task)
    }

    fn cached_template(&self, run_id: i64) -> Option<pb::job::Task> {
        self.templates
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(&run_id)
            .cloned()
    }

    /// Extends every valid lease of a worker; returns the ids of the jobs it still holds.
    pub async fn heartbeat(&self, worker_id: &str, now: i64) -> Result<Vec<i64>> {
        let mut tx = self.writer.begin().await?;
        Self::touch_worker(&mut tx, worker_id, now).await?;
        sqlx::query(
            "UPDATE jobs SET deadline_unix_ms = ? WHERE worker_id = ? AND state = 'leased' \
             AND deadline_unix_ms >= ?",
        )
        .bind(now + self.lease_ms)
        .bind(worker_id)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        let held: Vec<i64> = sqlx::query_scalar(
            "SELECT job_id FROM jobs WHERE worker_id = ? AND state = 'leased' \
             AND deadline_unix_ms >= ? ORDER BY job_id",
        )
        .bind(worker_id)
        .bind(now)
        .fetch_all(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(held)
    }

    /// Hands jobs back to the queue; returns how many this worker held.
    pub async fn release_jobs(&self, worker_id: &str, job_ids: &[i64], now: i64) -> Result<u32> {
        let mut tx = self.writer.begin().await?;
        Self::touch_worker(&mut tx, worker_id, now).await?;
        let mut released = 0;
        for &job_id in job_ids {
            released += sqlx::query(
                "UPDATE jobs SET state = 'pending', lease_token = NULL, worker_id = NULL, \
                 deadline_unix_ms = NULL WHERE job_id = ? AND worker_id = ? AND state = 'leased'",
            )
            .bind(job_id)
            .bind(worker_id)
            .execute(&mut *tx)
            .await?
            .rows_affected() as u32;
        }
        tx.commit().await?;
        Ok(released)
    }

    /// Re-queues every lease whose deadline has passed; returns how many.
    pub async fn requeue_expired(&self, now: i64) -> Result<u64> {
        Ok(sqlx::query(
            "UPDATE jobs SET state = 'pending', lease_token = NULL, worker_id = NULL, \
             deadline_unix_ms = NULL WHERE state = 'leased' AND deadline_unix_ms < ?",
        )
        .bind(now)
        .execute(&self.writer)
        .await?
        .rows_affected())
    }

    /// Re-queues every lease (at start: the previous server's leases are void).
    pub async fn requeue_all_leases(&self) -> Result<u64> {
        self.requeue_expired(i64::MAX).await
    }

    /// Stores a batch of results atomically (see [`Store::submit_and_lease`]) without leasing.
    pub async fn submit_results(
        &self,
        worker_id: &str,
        results: &[pb::JobResult],
        now: i64,
    ) -> Result<SubmitOutcome> {
        self.submit_and_lease(worker_id, results, 0, now).await
    }

    /// Stores a batch of results atomically: nothing is stored when any result is at fault, and
    /// the error names every fault. Completes the generations whose last job this was, and then
    /// leases up to `lease_max_jobs` pending jobs to the worker, all in one transaction (so the
    /// jobs of a generation the batch completed are already offered).
    ///
    /// The common case costs one UPDATE per chunk of results: it stores exactly the results that
    /// are valid (current lease of this worker, not expired, a foraging summary for a foraging
    /// trial). When it stores fewer than the batch, the transaction is rolled back and the batch
    /// is checked result by result to say what is wrong.
    pub async fn submit_and_lease(
        &self,
        worker_id: &str,
        results: &[pb::JobResult],
        lease_max_jobs: u32,
        now: i64,
    ) -> Result<SubmitOutcome> {
        if results.len() > MAX_RESULTS_PER_SUBMISSION {
            return Err(Error::InvalidArgument(format!(
                "a submission carries at most {MAX_RESULTS_PER_SUBMISSION} results, got {}",
                results.len()
            )));
        }
        check_worker_id(worker_id)?;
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
        let mut tx = self.writer.begin().await?;
        let known = sqlx::query(
            "UPDATE workers SET last_seen_unix_ms = ?, jobs_done = jobs_done + ? \
             WHERE worker_id = ?",
        )
        .bind(now)
        .bind(results.len() as i64)
        .bind(worker_id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if known == 0 {
            return Err(Error::NotFound(format!(
                "unknown worker {worker_id:?}; register first"
            )));
        }
        if !problems.is_empty() {
            return Err(batch_error(problems));
        }
        // (run, generation) → results of the batch in it.
        let mut touched: BTreeMap<(i64, u32), i64> = BTreeMap::new();
        let mut stored = 0;
        // One multi-row UPDATE per chunk; every value is bound, so floats are stored exactly.
        for chunk in results.chunks(UPDATE_CHUNK) {
            let mut update = QueryBuilder::<Sqlite>::new(
                "WITH r(id, token, fitness, steps, termination, cylinders, last_deposit, \
                 switches, none_fraction) AS (",
            );
            update.push_values(chunk, |mut row, result| {
                let summary = result.foraging.as_ref();
                row.push_bind(result.job_id)
                    .push_bind(result.lease_token.clone())
                    .push_bind(result.fitness)
                    .push_bind(i64::from(result.steps))
                    .push_bind(result.termination.clone())
                    .push_bind(summary.map(|s| i64::from(s.cylinders_deposited)))
                    .push_bind(summary.map(|s| s.last_deposit_seconds))
                    .push_bind(summary.map(|s| i64::from(s.behaviour_switches)))
                    .push_bind(summary.map(|s| s.none_fraction));
            });
            update.push(
                ") UPDATE jobs SET state = 'done', fitness = r.fitness, steps = r.steps, \
                 termination = r.termination, cylinders_deposited = r.cylinders, \
                 last_deposit_seconds = r.last_deposit, behaviour_switches = r.switches, \
                 none_fraction = r.none_fraction, deadline_unix_ms = NULL, done_unix_ms = ",
            );
            update.push_bind(now);
            update.push(
                " FROM r WHERE jobs.job_id = r.id AND jobs.state = 'leased' \
                 AND jobs.lease_token = r.token AND jobs.worker_id = ",
            );
            update.push_bind(worker_id);
            update.push(" AND jobs.deadline_unix_ms >= ");
            update.push_bind(now);
            update.push(
                " AND (r.cylinders IS NOT NULL OR jobs.run_id NOT IN \
                 (SELECT run_id FROM runs WHERE behaviour = 'salience')) \
                 RETURNING jobs.run_id, jobs.generation",
            );
            for row in update.build().fetch_all(&mut *tx).await? {
                let run_id: i64 = row.try_get(0)?;
                let generation = row.try_get::<i64, _>(1)? as u32;
                *touched.entry((run_id, generation)).or_default() += 1;
                stored += 1;
            }
        }
        if stored != results.len() {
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
        let mut changes = Changes::default();
        for (&(run_id, generation), &count) in &touched {
            sqlx::query("UPDATE runs SET jobs_done = jobs_done + ? WHERE run_id = ?")
                .bind(count)
                .bind(run_id)
                .execute(&mut *tx)
                .await?;
            let row = sqlx::query(
                "UPDATE generations SET jobs_done = jobs_done + ? WHERE run_id = ? AND \
                 generation = ? RETURNING jobs_done, jobs_total",
            )
            .bind(count)
            .bind(run_id)
            .bind(i64::from(generation))
            .fetch_one(&mut *tx)
            .await?;
            let (done, total): (i64, i64) = (row.try_get(0)?, row.try_get(1)?);
            if done == total {
                changes
                    .runs
                    .extend(complete_generation(&mut tx, run_id, generation, now).await?);
            }
        }
        let jobs = if lease_max_jobs > 0 {
            self.lease_in(&mut tx, worker_id, lease_max_jobs, now)
                .await?
        } else {
            Vec::new()
        };
        tx.commit().await?;
        changes.runs.sort_unstable();
        changes.runs.dedup();
        Ok(SubmitOutcome {
            accepted: results.len() as u32,
            changes,
            jobs,
        })
    }

    /// Workers seen since `since` (Unix ms), with the jobs they hold now.
    pub async fn workers_seen_since(&self, since: i64, now: i64) -> Result<Vec<pb::WorkerInfo>> {
        let rows = sqlx::query(
            "SELECT w.worker_id, w.hostname, w.threads, w.last_seen_unix_ms, w.jobs_done, \
             (SELECT COUNT(*) FROM jobs j WHERE j.worker_id = w.worker_id AND j.state = 'leased' \
              AND j.deadline_unix_ms >= ?) AS held \
             FROM workers w WHERE w.last_seen_unix_ms >= ? ORDER BY w.worker_id",
        )
        .bind(now)
        .bind(since)
        .fetch_all(&self.reader)
        .await?;
        rows.iter()
            .map(|row| {
                Ok(pb::WorkerInfo {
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

    /// Counts of jobs by state: (pending, leased, done).
    pub async fn job_counts(&self) -> Result<(u64, u64, u64)> {
        let rows = sqlx::query("SELECT state, COUNT(*) AS n FROM jobs GROUP BY state")
            .fetch_all(&self.reader)
            .await?;
        let mut counts = (0, 0, 0);
        for row in rows {
            let state: String = row.try_get("state")?;
            let n = row.try_get::<i64, _>("n")? as u64;
            match state.as_str() {
                "pending" => counts.0 = n,
                "leased" => counts.1 = n,
                _ => counts.2 = n,
            }
        }
        Ok(counts)
    }
}

/// Why a batch that was not stored in full is at fault: each result checked against its job
/// (no such job, not this worker's current lease or expired, already stored, a foraging trial
/// without a summary).
async fn diagnose_batch(
    conn: &mut sqlx::SqliteConnection,
    worker_id: &str,
    results: &[pb::JobResult],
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
    let mut found: BTreeMap<i64, sqlx::sqlite::SqliteRow> = BTreeMap::new();
    for row in sqlx::query(
        "SELECT j.job_id, j.state, j.lease_token, j.worker_id, j.deadline_unix_ms, \
         r.behaviour FROM jobs j JOIN runs r ON r.run_id = j.run_id \
         WHERE j.job_id IN (SELECT value FROM json_each(?))",
    )
    .bind(ids)
    .fetch_all(&mut *conn)
    .await?
    {
        found.insert(row.try_get("job_id")?, row);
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
        let behaviour: String = row.try_get("behaviour")?;
        let same_lease = token.as_deref() == Some(result.lease_token.as_str())
            && holder.as_deref() == Some(worker_id);
        let id = result.job_id;
        match state.as_str() {
            "done" if same_lease => {
                problems.push(Problem::Duplicate(format!(
                    "job {id}: duplicate submission"
                )));
                continue;
            }
            "leased" if same_lease && deadline.is_some_and(|d| d >= now) => {}
            _ => {
                problems.push(Problem::Expired(format!(
                    "job {id}: lease expired (the job was re-queued or handed to another worker)"
                )));
                continue;
            }
        }
        if behaviour == Behaviour::Salience.name() && result.foraging.is_none() {
            problems.push(Problem::Invalid(format!(
                "job {id}: a foraging trial's result needs a foraging summary"
            )));
        }
    }
    Ok(problems)
}

/// The task of a run's jobs with everything but the job's own genome filled in.
async fn task_template(conn: &mut sqlx::SqliteConnection, run_id: i64) -> Result<pb::job::Task> {
    let params = load_params(conn, run_id).await?;
    Ok(match params.behaviour {
        Behaviour::Salience => {
            let inputs = salience_inputs_of(conn, run_id).await?;
            pb::job::Task::ForagingTrial(pb::ForagingTrial {
                wall_seek_weights: genome_weights(conn, inputs.wall_seek).await?,
                corner_seek_weights: genome_weights(conn, inputs.corner_seek).await?,
                cylinder_seek_weights: genome_weights(conn, inputs.cylinder_seek).await?,
                salience_weights: Vec::new(),
                duration_seconds: params.foraging_duration_seconds,
            })
        }
        behaviour => pb::job::Task::FitnessTrial(pb::FitnessTrial {
            behaviour: proto_behaviour(behaviour) as i32,
            weights: Vec::new(),
            control_steps: params.control_steps,
        }),
    })
}
