//! The PostgreSQL engine: the schema in `migrations/postgres/`, a database on a PostgreSQL server
//! named by a `postgres://` URL, for a coordinator whose state should live apart from its
//! machine (a managed database, backups, a coordinator that moves between hosts).
//!
//! **Durability** [choice], the same promise as the SQLite engine's: what a person is told
//! succeeded (a run created, the default experiment) is committed with `synchronous_commit = on`
//! ([`Engine::durable_write`]): flushed to the server's disk before the commit returns. The
//! workers' writes (results, heartbeats' last-seen times) are committed with
//! `synchronous_commit = off`: a crash of the PostgreSQL server or its machine can roll back the
//! last of them (PostgreSQL bounds it at three times `wal_writer_delay`, 600 ms by default), never
//! corrupt the database and never half-write a generation. A `kill -9` of the coordinator loses nothing committed.
//! What rolls back is results, whose jobs are then evaluated again with the same seed and so give
//! the same fitness.
//!
//! **One coordinator per database**: the engine holds a session-level advisory lock
//! ([`COORDINATOR_LOCK`]) on a connection of its own for its whole life. A second coordinator
//! on the same database is refused at open; the lock goes with the session, so a coordinator
//! that dies (even by `kill -9`) never blocks its restart: PostgreSQL ends the session once it
//! sees the connection closed, and a coordinator started in the meantime waits for that (up to
//! [`COORDINATOR_LOCK_WAIT`]).
//!
//! **One writer**, as on SQLite: the write pool holds exactly one connection.

#[path = "export.rs"]
#[allow(clippy::duplicate_mod)] // the same statements, compiled for this engine too
mod export;
#[path = "metrics.rs"]
#[allow(clippy::duplicate_mod)] // the same statements, compiled for this engine too
mod metrics;
#[path = "replays.rs"]
#[allow(clippy::duplicate_mod)] // the same statements, compiled for this engine too
mod replays;
#[path = "runs.rs"]
#[allow(clippy::duplicate_mod)] // the same statements, compiled for this engine too
mod runs;
#[path = "work.rs"]
#[allow(clippy::duplicate_mod)] // the same statements, compiled for this engine too
mod work;
#[path = "worker_cleanup.rs"]
#[allow(clippy::duplicate_mod)] // the same statements, compiled for this engine too
mod worker_cleanup;

use std::{
    collections::BTreeMap,
    str::FromStr,
    sync::{
        Arc, Mutex,
        atomic::{AtomicU64, Ordering},
    },
    time::Duration,
};

use evo::RunId;
use sqlx::{
    Connection, PgConnection, PgPool, QueryBuilder, Row,
    postgres::{PgConnectOptions, PgPoolOptions},
};

use super::book::SharedBook;
#[allow(unused_imports)]
use super::*;

/// The engine's database, connection and row types, as the shared modules name them.
pub(super) type Db = sqlx::Postgres;
pub(super) type Conn = sqlx::PgConnection;
pub(super) type DbRow = sqlx::postgres::PgRow;

/// "Is one of the ids in the JSON array text bound between the two": `job_id ` OPEN `$1` CLOSE.
/// An array comparison (the JSON `[1,2]` read as the array `{1,2}`), not `IN (SELECT …)`: the
/// planner then probes the primary key whatever its statistics say, where a semi-join over a set
/// of unknown size can choose to scan the whole table (it did, 5–11 ms per submission).
pub(super) const IN_JSON_IDS_OPEN: &str = "= ANY(CAST(translate(";
pub(super) const IN_JSON_IDS_CLOSE: &str = ", '[]', '{}') AS BIGINT[]))";

/// A generation's genomes (run `$1`, generation `$2`) with their trials' results, in index and
/// trial order. Each genome's jobs are looked up by `(genome_id, trial)` in a subquery the
/// planner may not flatten (`OFFSET 0`): the plan PostgreSQL keeps for the prepared statement
/// otherwise joins by hashing every job of the database, a cost that grows with each generation.
pub(super) const GENERATION_TRIALS: &str = "SELECT g.genome_id, g.idx, g.weights, g.parent_a, \
    j.trial, j.fitness FROM genomes g CROSS JOIN LATERAL (SELECT trial, fitness FROM jobs \
    WHERE jobs.genome_id = g.genome_id ORDER BY trial OFFSET 0) AS j \
    WHERE g.run_id = $1 AND g.generation = $2 ORDER BY g.idx, j.trial";

/// "Is one of the ids in the JSON array text bound at `param`" (e.g. `"$1"`), after a column.
pub(super) fn in_json_ids(param: &str) -> String {
    format!("{IN_JSON_IDS_OPEN}{param}{IN_JSON_IDS_CLOSE}")
}

/// "Is one of the strings in the JSON array text bound at `param`", after a column.
pub(super) fn in_json_texts(param: &str) -> String {
    format!("IN (SELECT json_array_elements_text(CAST({param} AS JSON)))")
}

/// Several statements, each sent on its own: PostgreSQL prepares one statement per query, so
/// the statements of a batch go one after another on the same connection (in the caller's
/// transaction). Rows come back in statement order.
pub(super) struct Statements {
    done: Vec<QueryBuilder<Db>>,
    query: QueryBuilder<Db>,
}

impl Statements {
    pub(super) fn new(init: &str) -> Statements {
        Statements {
            done: Vec::new(),
            query: QueryBuilder::new(init),
        }
    }

    /// Ends the statement being written; what is pushed next starts another.
    pub(super) fn end_statement(&mut self) {
        let finished = std::mem::replace(&mut self.query, QueryBuilder::new(""));
        self.done.push(finished);
    }

    pub(super) async fn fetch_all(mut self, conn: &mut Conn) -> Result<Vec<DbRow>> {
        if !self.query.sql().as_str().trim().is_empty() {
            self.end_statement();
        }
        let mut rows = Vec::new();
        for mut statement in self.done {
            rows.extend(statement.build().fetch_all(&mut *conn).await?);
        }
        Ok(rows)
    }
}

statements_write_to_the_current_query!();

/// A table's rows in PostgreSQL's binary `COPY` format, written as they are added.
struct BinaryCopy {
    data: Vec<u8>,
}

impl BinaryCopy {
    /// The signature, no flags, no header extension.
    fn new(capacity: usize) -> BinaryCopy {
        let mut data = Vec::with_capacity(capacity + 21);
        data.extend_from_slice(b"PGCOPY\n\xff\r\n\0");
        data.extend_from_slice(&0i32.to_be_bytes());
        data.extend_from_slice(&0i32.to_be_bytes());
        BinaryCopy { data }
    }

    /// Starts a row of `fields` fields.
    fn row(&mut self, fields: i16) -> &mut Self {
        self.data.extend_from_slice(&fields.to_be_bytes());
        self
    }

    /// A BIGINT field.
    fn bigint(&mut self, value: i64) -> &mut Self {
        self.data.extend_from_slice(&8i32.to_be_bytes());
        self.data.extend_from_slice(&value.to_be_bytes());
        self
    }

    /// A BIGINT field that may be NULL.
    fn optional_bigint(&mut self, value: Option<i64>) -> &mut Self {
        match value {
            Some(value) => self.bigint(value),
            None => {
                self.data.extend_from_slice(&(-1i32).to_be_bytes());
                self
            }
        }
    }

    /// A BYTEA or TEXT field: its bytes.
    fn bytes(&mut self, value: &[u8]) -> &mut Self {
        let length = i32::try_from(value.len()).expect("a field under 2 GiB");
        self.data.extend_from_slice(&length.to_be_bytes());
        self.data.extend_from_slice(value);
        self
    }

    /// Sends the rows to `COPY … FROM STDIN (FORMAT binary)` as `statement` names it; returns
    /// the rows copied.
    async fn send(mut self, conn: &mut Conn, statement: &str) -> Result<u64> {
        self.data.extend_from_slice(&(-1i16).to_be_bytes());
        let mut copy = conn.copy_in_raw(statement).await?;
        for chunk in self.data.chunks(COPY_CHUNK_BYTES) {
            copy.send(chunk).await?;
        }
        Ok(copy.finish().await?)
    }
}

/// The bytes of one CopyData message of a bulk insert.
const COPY_CHUNK_BYTES: usize = 1 << 20;

/// `count` ids for new rows of `table` (identity column `column`), taken from its sequence as one
/// block, in order: the ids an `INSERT` would have given them. The store's one writer is the only
/// session that inserts rows, so nothing draws from the sequence between the two calls of the
/// statement.
async fn reserve_ids(conn: &mut Conn, table: &str, column: &str, count: i64) -> Result<Vec<i64>> {
    let last: i64 = sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
        "SELECT setval(pg_get_serial_sequence('{table}', '{column}'), \
         nextval(pg_get_serial_sequence('{table}', '{column}')) + $1 - 1)"
    )))
    .bind(count)
    .fetch_one(&mut *conn)
    .await?;
    Ok((last - count + 1..=last).collect())
}

/// Inserts a generation's genomes (index = place in `rows`) by `COPY`, PostgreSQL's bulk load,
/// which writes thousands of rows in about half the time of an `INSERT` of column arrays, with
/// ids from [`reserve_ids`]. Returns each one's (index, genome id).
pub(super) async fn insert_genomes(
    conn: &mut Conn,
    run_id: i64,
    generation: i64,
    rows: Vec<GenomeInsert>,
) -> Result<Vec<(i64, i64)>> {
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let count = rows.len() as i64;
    let ids = reserve_ids(conn, "genomes", "genome_id", count).await?;
    let weights_bytes: usize = rows.iter().map(|row| row.weights.len()).sum();
    let mut copy = BinaryCopy::new(weights_bytes + rows.len() * 80);
    for ((index, row), &id) in rows.iter().enumerate().zip(&ids) {
        copy.row(7)
            .bigint(id)
            .bigint(run_id)
            .bigint(generation)
            .bigint(index as i64)
            .bytes(&row.weights)
            .optional_bigint(row.parent_a)
            .optional_bigint(row.parent_b);
    }
    copy.send(
        conn,
        "COPY genomes (genome_id, run_id, generation, idx, weights, parent_a, parent_b) \
         FROM STDIN (FORMAT binary)",
    )
    .await?;
    Ok((0..count).zip(ids).collect())
}

/// Inserts a generation's jobs, pending, in order, by `COPY`, with ids from [`reserve_ids`];
/// returns them in order.
pub(super) async fn insert_pending_jobs(
    conn: &mut Conn,
    run_id: i64,
    generation: i64,
    rows: &[JobInsert],
) -> Result<Vec<i64>> {
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let ids = reserve_ids(conn, "jobs", "job_id", rows.len() as i64).await?;
    let pending = evo::run::JobState::Pending.as_str().as_bytes();
    let mut copy = BinaryCopy::new(rows.len() * 88);
    for (job, &id) in rows.iter().zip(&ids) {
        copy.row(7)
            .bigint(id)
            .bigint(job.genome_id)
            .bigint(run_id)
            .bigint(generation)
            .bigint(job.trial)
            .bigint(job.seed)
            .bytes(pending);
    }
    copy.send(
        conn,
        "COPY jobs (job_id, genome_id, run_id, generation, trial, seed, state) \
         FROM STDIN (FORMAT binary)",
    )
    .await?;
    Ok(ids)
}

/// Sets genomes' fitness, (genome id, fitness) each, in one statement of column arrays.
pub(super) async fn set_genome_fitness(conn: &mut Conn, fitness: &[(i64, f64)]) -> Result<()> {
    let ids: Vec<i64> = fitness.iter().map(|&(id, _)| id).collect();
    let values: Vec<f64> = fitness.iter().map(|&(_, value)| value).collect();
    sqlx::query(
        "UPDATE genomes SET fitness = f.fitness \
         FROM unnest($1::BIGINT[], $2::DOUBLE PRECISION[]) AS f(id, fitness) \
         WHERE genomes.genome_id = f.id",
    )
    .bind(ids)
    .bind(values)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// Stores a batch of results, the common case of a submission but its lease, in one statement
/// (one round trip to the server, which costs more than the rows): data-modifying `WITH` parts
/// update the worker's counters, the jobs (the results bound as column arrays, so the
/// statement's text is the same for every batch and every float is stored exactly), and the
/// counters of the generations and runs of the jobs stored. The statement returns one row: the
/// worker known, the results stored, the generations whose last job this was, and the worker's
/// and the live workers' threads a share of a lease is computed from (workers seen within
/// `lease_ms` are live). The caller rolls it all back unless every result was stored. (The
/// statement counts the jobs stored per generation itself, so the book's count of them, which
/// SQLite's statements bind, goes unused.)
async fn store_results(
    conn: &mut Conn,
    worker: &WorkerKey,
    results: &[JobResult],
    _per_generation: &BTreeMap<(RunId, u32), i64>,
    now: i64,
    lease_ms: i64,
) -> Result<work::StoredBatch> {
    let mut ids = Vec::with_capacity(results.len());
    let mut tokens = Vec::with_capacity(results.len());
    let mut fitnesses = Vec::with_capacity(results.len());
    let mut steps = Vec::with_capacity(results.len());
    let mut terminations = Vec::with_capacity(results.len());
    let mut cylinders = Vec::with_capacity(results.len());
    let mut last_deposits = Vec::with_capacity(results.len());
    let mut switches = Vec::with_capacity(results.len());
    let mut none_fractions = Vec::with_capacity(results.len());
    for result in results {
        let summary = result.foraging.as_ref();
        ids.push(result.job_id.0);
        tokens.push(result.lease_token.as_str());
        fitnesses.push(result.fitness);
        steps.push(i64::from(result.steps));
        terminations.push(result.termination.as_str());
        cylinders.push(summary.map(|s| i64::from(s.cylinders_deposited)));
        last_deposits.push(summary.map(|s| s.last_deposit_seconds));
        switches.push(summary.map(|s| i64::from(s.behaviour_switches)));
        none_fractions.push(summary.map(|s| s.none_fraction));
    }
    let sql = "WITH w AS (UPDATE workers SET last_seen_unix_ms = $1, jobs_done = jobs_done + $2 \
         WHERE worker_id = $3 AND secret_sha256 = $4 RETURNING threads), \
         r AS (SELECT * FROM unnest($5::BIGINT[], $6::TEXT[], $7::DOUBLE PRECISION[], \
         $8::BIGINT[], $9::TEXT[], $10::BIGINT[], $11::DOUBLE PRECISION[], $12::BIGINT[], \
         $13::DOUBLE PRECISION[]) AS r(id, token, fitness, steps, termination, cylinders, \
         last_deposit, switches, none_fraction)), \
         stored AS (UPDATE jobs SET state = 'done', fitness = r.fitness, steps = r.steps, \
         termination = r.termination, cylinders_deposited = r.cylinders, \
         last_deposit_seconds = r.last_deposit, behaviour_switches = r.switches, \
         none_fraction = r.none_fraction, lease_token = r.token, worker_id = $3, \
         done_unix_ms = $1 FROM r WHERE jobs.job_id = r.id AND jobs.state = 'pending' \
         RETURNING jobs.run_id, jobs.generation), \
         counts AS (SELECT run_id, generation, COUNT(*) AS n FROM stored \
         GROUP BY run_id, generation), \
         g AS (UPDATE generations SET jobs_done = generations.jobs_done + counts.n FROM counts \
         WHERE generations.run_id = counts.run_id AND generations.generation = counts.generation \
         RETURNING generations.run_id, generations.generation, \
         generations.jobs_done = generations.jobs_total AS complete), \
         u AS (UPDATE runs SET jobs_done = runs.jobs_done + b.n FROM (SELECT run_id, \
         SUM(n) AS n FROM counts GROUP BY run_id) AS b WHERE runs.run_id = b.run_id \
         RETURNING runs.run_id), \
         n AS (SELECT COUNT(*) AS n FROM stored) \
         SELECT EXISTS (SELECT 1 FROM w), n.n, \
         ARRAY(SELECT run_id FROM g WHERE complete ORDER BY run_id, generation), \
         ARRAY(SELECT generation FROM g WHERE complete ORDER BY run_id, generation), \
         (SELECT threads FROM w), \
         coalesce((SELECT CAST(sum(threads) AS BIGINT) FROM workers WHERE worker_id = $3 \
         OR last_seen_unix_ms >= $14), 0) \
         FROM n";
    let row = sqlx::query(sql)
        .bind(now)
        .bind(results.len() as i64)
        .bind(worker.id.as_str())
        .bind(worker.secret_hash())
        .bind(ids)
        .bind(tokens)
        .bind(fitnesses)
        .bind(steps)
        .bind(terminations)
        .bind(cylinders)
        .bind(last_deposits)
        .bind(switches)
        .bind(none_fractions)
        .bind(now - lease_ms)
        .fetch_one(&mut *conn)
        .await?;
    let stored: i64 = row.try_get(1)?;
    let runs: Vec<i64> = row.try_get(2)?;
    let generations: Vec<i64> = row.try_get(3)?;
    Ok(work::StoredBatch {
        worker_known: row.try_get(0)?,
        stored: stored as usize,
        completed: runs
            .into_iter()
            .zip(generations)
            .map(|(run, generation)| (RunId(run), generation as u32))
            .collect(),
        counts: work::WorkerCounts::from_row(&row, 4)?,
    })
}

/// Counts, per reference the schema does not declare (`migrations/postgres/0002_…`), the rows
/// whose reference leads nowhere: rows of (reference, count), every count 0 in a sound store.
/// Reads every genome and job: for checks, not for the hot path.
pub const REFERENCE_CHECK: &str = "\
    SELECT 'genomes.run_id', COUNT(*) FROM genomes g \
    WHERE NOT EXISTS (SELECT 1 FROM runs r WHERE r.run_id = g.run_id) \
    UNION ALL SELECT 'genomes.parent_a', COUNT(*) FROM genomes g WHERE g.parent_a IS NOT NULL \
    AND NOT EXISTS (SELECT 1 FROM genomes p WHERE p.genome_id = g.parent_a) \
    UNION ALL SELECT 'genomes.parent_b', COUNT(*) FROM genomes g WHERE g.parent_b IS NOT NULL \
    AND NOT EXISTS (SELECT 1 FROM genomes p WHERE p.genome_id = g.parent_b) \
    UNION ALL SELECT 'jobs.genome_id', COUNT(*) FROM jobs j \
    WHERE NOT EXISTS (SELECT 1 FROM genomes g WHERE g.genome_id = j.genome_id) \
    UNION ALL SELECT 'jobs.run_id', COUNT(*) FROM jobs j \
    WHERE NOT EXISTS (SELECT 1 FROM runs r WHERE r.run_id = j.run_id) \
    UNION ALL SELECT 'jobs.worker_id', COUNT(*) FROM jobs j WHERE j.worker_id IS NOT NULL \
    AND NOT EXISTS (SELECT 1 FROM workers w WHERE w.worker_id = j.worker_id)";

/// `"ok"` when every count of [`REFERENCE_CHECK`]'s rows is 0; otherwise each broken reference
/// with its count of rows.
pub fn broken_references(counts: Vec<(String, i64)>) -> String {
    let broken: Vec<String> = counts
        .into_iter()
        .filter(|&(_, count)| count != 0)
        .map(|(reference, count)| format!("{count} rows whose {reference} leads nowhere"))
        .collect();
    if broken.is_empty() {
        "ok".into()
    } else {
        broken.join("; ")
    }
}

/// The key of the advisory lock a coordinator holds on its database: "evolve" in ASCII.
pub const COORDINATOR_LOCK: i64 = 0x65_76_6f_6c_76_65;

/// How long a starting coordinator waits for [`COORDINATOR_LOCK`] before it gives up [choice]: 5 s.
/// A coordinator killed a moment ago holds the lock until PostgreSQL sees its connection closed
/// and ends its session, milliseconds on a quiet machine and longer on a loaded one; a restart
/// right after a crash waits for that instead of failing. A second coordinator beside a live one
/// is refused after this long.
pub const COORDINATOR_LOCK_WAIT: Duration = Duration::from_secs(5);

/// How often a starting coordinator asks for the lock again while another session holds it.
const COORDINATOR_LOCK_RETRY: Duration = Duration::from_millis(100);

/// A store on a PostgreSQL database.
#[derive(Clone, Debug)]
pub struct Engine {
    pub(super) writer: PgPool,
    pub(super) reader: PgPool,
    /// The session that holds [`COORDINATOR_LOCK`]; `None` once closed.
    lock: Arc<tokio::sync::Mutex<Option<PgConnection>>>,
    pub(super) lease_ms: i64,
    /// Each running run's job task without the genome (see `Engine::task_template`).
    templates: Arc<Mutex<BTreeMap<(RunId, bool), work::TaskTemplate>>>,
    /// The open jobs and their leases (see [`super::book`]).
    pub(super) book: Arc<SharedBook>,
    /// Rows a previous version left leased, re-queued when the store was opened (reported once
    /// by `requeue_all_leases`).
    pub(super) requeued_at_open: Arc<AtomicU64>,
}

impl Engine {
    /// Connects to the database at `url`, takes the one-coordinator lock and applies the
    /// migrations.
    pub async fn open(url: &str, lease_seconds: u32) -> Result<Engine> {
        let options = PgConnectOptions::from_str(url)
            .map_err(|error| Error::InvalidArgument(format!("the database URL: {error}")))?
            .application_name("evolve-server");
        let mut lock = PgConnection::connect_with(&options).await?;
        let deadline = tokio::time::Instant::now() + COORDINATOR_LOCK_WAIT;
        let mut said_waiting = false;
        let held = loop {
            let held: bool = sqlx::query_scalar("SELECT pg_try_advisory_lock($1)")
                .bind(COORDINATOR_LOCK)
                .fetch_one(&mut lock)
                .await?;
            if held || tokio::time::Instant::now() >= deadline {
                break held;
            }
            if !said_waiting {
                tracing::info!(
                    "another session holds this database's coordinator lock; waiting up to {} s \
                     for it to end (a coordinator that just died holds it until PostgreSQL \
                     notices)",
                    COORDINATOR_LOCK_WAIT.as_secs()
                );
                said_waiting = true;
            }
            tokio::time::sleep(COORDINATOR_LOCK_RETRY).await;
        };
        if !held {
            let holder: Option<String> = sqlx::query_scalar(
                "SELECT a.client_addr::text || ' (pid ' || a.pid || ')' FROM pg_locks l \
                 JOIN pg_stat_activity a ON a.pid = l.pid WHERE l.locktype = 'advisory' \
                 AND l.granted AND l.objid = $1 AND l.database = \
                 (SELECT oid FROM pg_database WHERE datname = current_database()) LIMIT 1",
            )
            .bind(COORDINATOR_LOCK as i32)
            .fetch_optional(&mut lock)
            .await
            .ok()
            .flatten();
            return Err(Error::FailedPrecondition(format!(
                "another evolve-server holds this database{} and kept it for {} s: one \
                 coordinator per database; stop it first",
                holder
                    .map(|h| format!(" (session {h})"))
                    .unwrap_or_default(),
                COORDINATOR_LOCK_WAIT.as_secs()
            )));
        }
        let writer = PgPoolOptions::new()
            .max_connections(1)
            .min_connections(1)
            .acquire_timeout(Duration::from_secs(60))
            .test_before_acquire(false)
            .after_connect(|conn, _| {
                Box::pin(async move {
                    sqlx::query("SET synchronous_commit = off")
                        .execute(&mut *conn)
                        .await?;
                    Ok(())
                })
            })
            .connect_with(options.clone())
            .await?;
        migrations::migrator(migrations::POSTGRES_MIGRATIONS)
            .run(&writer)
            .await?;
        let reader = PgPoolOptions::new()
            .max_connections(4)
            .acquire_timeout(Duration::from_secs(60))
            .test_before_acquire(false)
            .connect_with(options)
            .await?;
        let engine = Engine {
            writer,
            reader,
            lock: Arc::new(tokio::sync::Mutex::new(Some(lock))),
            lease_ms: i64::from(lease_seconds) * 1000,
            templates: Arc::default(),
            book: Arc::default(),
            requeued_at_open: Arc::default(),
        };
        let requeued = engine.open_book().await?;
        engine.requeued_at_open.store(requeued, Ordering::Relaxed);
        Ok(engine)
    }

    /// Runs `write` in one transaction on the writer committed with `synchronous_commit = on`
    /// (flushed to the server's disk before the commit returns), for what a person is told
    /// succeeded.
    pub(super) async fn durable_write<T>(
        &self,
        write: impl AsyncFnOnce(&mut Conn) -> Result<T>,
    ) -> Result<T> {
        let mut conn = self.writer.acquire().await?;
        let mut tx = conn.begin().await?;
        sqlx::query("SET LOCAL synchronous_commit = on")
            .execute(&mut *tx)
            .await?;
        let value = write(&mut tx).await?;
        tx.commit().await?;
        Ok(value)
    }

    /// Closes the pools, waiting for running transactions, then releases the lock.
    pub(super) async fn close(&self) {
        self.writer.close().await;
        self.reader.close().await;
        if let Some(lock) = self.lock.lock().await.take() {
            // Ending the session releases its advisory locks.
            let _ = lock.close().await;
        }
    }

    /// PostgreSQL moves committed work to its files itself: nothing to do.
    pub(super) async fn checkpoint(&self) -> Result<i64> {
        Ok(0)
    }

    /// `"ok"` when every table of the schema reads through (PostgreSQL checks its own pages, with
    /// checksums when the cluster has them) and every reference the schema leaves to the writer
    /// holds ([`REFERENCE_CHECK`]); otherwise what is wrong.
    pub(super) async fn integrity_check(&self) -> Result<String> {
        for table in ["runs", "generations", "genomes", "jobs", "workers"] {
            sqlx::query(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM {table}")))
                .fetch_one(&self.reader)
                .await?;
        }
        let rows = sqlx::query(REFERENCE_CHECK).fetch_all(&self.reader).await?;
        Ok(broken_references(
            rows.iter()
                .map(|row| Ok((row.try_get(0)?, row.try_get(1)?)))
                .collect::<Result<Vec<(String, i64)>>>()?,
        ))
    }
}
