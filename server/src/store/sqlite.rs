//! The SQLite engine: the schema in `migrations/`, a file on the coordinator's disk.
//!
//! **Durability** [choice]: WAL journal, `synchronous = NORMAL`, foreign keys on, a 5 s busy
//! timeout. A crash of the process (`kill -9`) loses nothing that was committed. What a person
//! is told succeeded (a run created, the default experiment) is committed with `synchronous =
//! FULL` ([`Engine::durable_write`]), so a power loss or an OS crash cannot take it back either.
//! The workers' writes (results, heartbeats' last-seen times) are not: a power loss can roll back the
//! last of them (those not yet synced with the WAL at a checkpoint, about
//! [`CHECKPOINT_INTERVAL`]'s worth), never corrupt the file and never half-write a generation: a
//! generation's last result, its statistics and its successor commit together. What rolls back
//! is results, whose jobs are then evaluated again with the same seed and so give the same
//! fitness. Run ids are AUTOINCREMENT: never handed out twice.
//!
//! **A corrupt file is refused at open**: `PRAGMA quick_check` runs before the migrations, and a
//! file that fails it stops the server with SQLite's findings, not an INTERNAL error on
//! whichever request later reads the bad page.
//!
//! **One writer**: the write pool holds exactly one connection, so transactions never contend
//! for SQLite's write lock (leases are the lease book's, in memory). WAL checkpoints run on a
//! connection of their own in the background ([`Engine::checkpoint`]), not inside the writer's
//! commits.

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
pub use work::PENDING_JOBS;
#[path = "worker_cleanup.rs"]
#[allow(clippy::duplicate_mod)] // the same statements, compiled for this engine too
mod worker_cleanup;

use std::{
    collections::BTreeMap,
    path::Path,
    sync::{
        Arc, Mutex,
        atomic::{AtomicU64, Ordering},
    },
    time::Duration,
};

use evo::RunId;
use sqlx::{
    QueryBuilder, Row, SqlitePool,
    sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous},
};

use super::book::SharedBook;
#[allow(unused_imports)]
use super::*;

/// The engine's database, connection and row types, as the shared modules name them.
pub(super) type Db = sqlx::Sqlite;
pub(super) type Conn = sqlx::SqliteConnection;
pub(super) type DbRow = sqlx::sqlite::SqliteRow;

/// "Is one of the ids in the JSON array text bound between the two": `job_id ` OPEN `$1` CLOSE.
pub(super) const IN_JSON_IDS_OPEN: &str = "IN (SELECT value FROM json_each(";
pub(super) const IN_JSON_IDS_CLOSE: &str = "))";

/// A generation's genomes (run `$1`, generation `$2`) with their trials' results, in index and
/// trial order. SQLite's planner looks each genome's jobs up by `(genome_id, trial)`.
pub(super) const GENERATION_TRIALS: &str = "SELECT g.genome_id, g.idx, g.weights, g.parent_a, \
    j.trial, j.fitness FROM genomes g JOIN jobs j ON j.genome_id = g.genome_id \
    WHERE g.run_id = $1 AND g.generation = $2 ORDER BY g.idx, j.trial";

/// "Is one of the ids in the JSON array text bound at `param`" (e.g. `"$1"`), after a column.
pub(super) fn in_json_ids(param: &str) -> String {
    format!("{IN_JSON_IDS_OPEN}{param}{IN_JSON_IDS_CLOSE}")
}

/// "Is one of the strings in the JSON array text bound at `param`", after a column.
pub(super) fn in_json_texts(param: &str) -> String {
    format!("IN (SELECT value FROM json_each({param}))")
}

/// Several statements sent as one query: sqlx's SQLite driver runs the statements of one query
/// string in order on SQLite's thread, binding the parameters across them, so the batch costs
/// one call to that thread (two wake-ups), whatever its length. Rows come back in statement order.
pub(super) struct Statements {
    query: QueryBuilder<Db>,
}

impl Statements {
    pub(super) fn new(init: &str) -> Statements {
        Statements {
            query: QueryBuilder::new(init),
        }
    }

    /// Ends the statement being written; what is pushed next starts another.
    pub(super) fn end_statement(&mut self) {
        self.query.push(";");
    }

    pub(super) async fn fetch_all(mut self, conn: &mut Conn) -> Result<Vec<DbRow>> {
        Ok(self.query.build().fetch_all(&mut *conn).await?)
    }
}

statements_write_to_the_current_query!();

/// Rows per multi-row INSERT or UPDATE (at most 9 parameters each, 4 500 in all, far below
/// SQLite's 32 766).
const INSERT_CHUNK: usize = 500;

/// The first of `count` ids for new rows of `table` (key `column`): one past the largest, the ids
/// SQLite itself would choose for a rowid key without AUTOINCREMENT. The caller binds them
/// explicitly: the one writer is inside its transaction, so no other insert comes between.
async fn first_free_id(conn: &mut Conn, table: &str, column: &str, count: i64) -> Result<i64> {
    let largest: i64 = sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
        "SELECT coalesce(max({column}), 0) FROM {table}"
    )))
    .fetch_one(&mut *conn)
    .await?;
    largest
        .checked_add(1)
        .filter(|first| first.checked_add(count - 1).is_some())
        .ok_or_else(|| Error::Corrupt(format!("{table} ids run out past {largest}")))
}

/// Inserts a generation's genomes (index = place in `rows`) in multi-row INSERTs; returns each
/// one's (index, genome id), from [`first_free_id`] (so no row has to come back).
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
    let first = first_free_id(conn, "genomes", "genome_id", count).await?;
    for (chunk_index, chunk) in rows.chunks(INSERT_CHUNK).enumerate() {
        let mut insert = QueryBuilder::<Db>::new(
            "INSERT INTO genomes (genome_id, run_id, generation, idx, weights, parent_a, \
             parent_b) ",
        );
        insert.push_values(chunk.iter().enumerate(), |mut row, (i, genome)| {
            let index = (chunk_index * INSERT_CHUNK + i) as i64;
            row.push_bind(first + index)
                .push_bind(run_id)
                .push_bind(generation)
                .push_bind(index)
                .push_bind(genome.weights.as_slice())
                .push_bind(genome.parent_a)
                .push_bind(genome.parent_b);
        });
        insert.build().execute(&mut *conn).await?;
    }
    Ok((0..count).map(|index| (index, first + index)).collect())
}

/// Inserts a generation's jobs, pending, in multi-row INSERTs; returns their ids in order, from
/// [`first_free_id`].
pub(super) async fn insert_pending_jobs(
    conn: &mut Conn,
    run_id: i64,
    generation: i64,
    rows: &[JobInsert],
) -> Result<Vec<i64>> {
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let count = rows.len() as i64;
    let first = first_free_id(conn, "jobs", "job_id", count).await?;
    for (chunk_index, chunk) in rows.chunks(INSERT_CHUNK).enumerate() {
        let mut insert = QueryBuilder::<Db>::new(
            "INSERT INTO jobs (job_id, genome_id, run_id, generation, trial, seed, state) ",
        );
        let chunk_first = first + (chunk_index * INSERT_CHUNK) as i64;
        insert.push_values(chunk.iter().enumerate(), |mut row, (i, job)| {
            row.push_bind(chunk_first + i as i64)
                .push_bind(job.genome_id)
                .push_bind(run_id)
                .push_bind(generation)
                .push_bind(job.trial)
                .push_bind(job.seed)
                .push_bind(evo::run::JobState::Pending.as_str());
        });
        insert.build().execute(&mut *conn).await?;
    }
    Ok((first..first + count).collect())
}

/// Sets genomes' fitness, (genome id, fitness) each, in multi-row UPDATEs.
pub(super) async fn set_genome_fitness(conn: &mut Conn, fitness: &[(i64, f64)]) -> Result<()> {
    for chunk in fitness.chunks(INSERT_CHUNK) {
        let mut update = QueryBuilder::<Db>::new("WITH f(id, fitness) AS (");
        update.push_values(chunk, |mut row, &(genome_id, fitness)| {
            row.push_bind(genome_id).push_bind(fitness);
        });
        update
            .push(") UPDATE genomes SET fitness = f.fitness FROM f WHERE genomes.genome_id = f.id");
        update.build().execute(&mut *conn).await?;
    }
    Ok(())
}

/// Stores a batch of results, the common case of a submission but its lease, in one call to
/// SQLite's thread (each call is two thread wake-ups, which cost more than the statements): the
/// worker's counters, the results (one multi-row UPDATE per chunk, every value bound so floats
/// are stored exactly, each on a job that is pending, with the token and worker of its lease;
/// `changes()` counts them, with no row back per job), the counters of their generations and
/// runs (`per_generation`: the batch's jobs per generation, from the lease book, so that no job
/// is looked up again), and the worker's and the live workers' threads a share of a lease is
/// computed from (workers seen within `lease_ms` are live). The caller rolls it all back unless
/// every result was stored.
///
/// The statements go as one query string whose rows are told apart by a tag in their first
/// column; sqlx's SQLite driver runs the statements of one query in order, binding the
/// parameters across them (the store's tests exercise it on every submission, so a driver that
/// stopped doing so would fail them, not corrupt data: the transaction is rolled back on any
/// error).
async fn store_results(
    conn: &mut Conn,
    worker: &WorkerKey,
    results: &[JobResult],
    per_generation: &BTreeMap<(RunId, u32), i64>,
    now: i64,
    lease_ms: i64,
) -> Result<work::StoredBatch> {
    let worker_id = worker.id.as_str();
    let mut query = Statements::new("UPDATE workers SET last_seen_unix_ms = ");
    query.push_bind(now);
    query.push(", jobs_done = jobs_done + ");
    query.push_bind(results.len() as i64);
    query.push(" WHERE worker_id = ");
    query.push_bind(worker_id);
    query.push(" AND secret_sha256 = ");
    query.push_bind(worker.secret_hash());
    query.push(" RETURNING 'worker'");
    query.end_statement();
    for chunk in results.chunks(INSERT_CHUNK) {
        query.push(
            "WITH r(id, token, fitness, steps, termination, cylinders, last_deposit, \
             switches, none_fraction) AS (",
        );
        query.push_values(chunk, |mut row, result| {
            let summary = result.foraging.as_ref();
            row.push_bind(result.job_id.0)
                .push_bind(result.lease_token.clone())
                .push_bind(result.fitness)
                .push_bind(i64::from(result.steps))
                .push_bind(result.termination.clone())
                .push_bind(summary.map(|s| i64::from(s.cylinders_deposited)))
                .push_bind(summary.map(|s| s.last_deposit_seconds))
                .push_bind(summary.map(|s| i64::from(s.behaviour_switches)))
                .push_bind(summary.map(|s| s.none_fraction));
        });
        query.push(
            ") UPDATE jobs SET state = 'done', fitness = r.fitness, steps = r.steps, \
             termination = r.termination, cylinders_deposited = r.cylinders, \
             last_deposit_seconds = r.last_deposit, behaviour_switches = r.switches, \
             none_fraction = r.none_fraction, lease_token = r.token, worker_id = ",
        );
        query.push_bind(worker_id);
        query.push(", done_unix_ms = ");
        query.push_bind(now);
        query.push(" FROM r WHERE jobs.job_id = r.id AND jobs.state = 'pending'");
        query.end_statement();
        // How many rows the UPDATE stored, without a row back per job.
        query.push("SELECT 'stored', changes()");
        query.end_statement();
    }
    // The counters count the batch's jobs (their generations are the lease book's); were any
    // of them not stored, the caller rolls everything back.
    let mut per_run: BTreeMap<RunId, i64> = BTreeMap::new();
    for (&(run_id, generation), &jobs) in per_generation {
        *per_run.entry(run_id).or_default() += jobs;
        query.push("UPDATE generations SET jobs_done = jobs_done + ");
        query.push_bind(jobs);
        query.push(" WHERE run_id = ");
        query.push_bind(run_id.0);
        query.push(" AND generation = ");
        query.push_bind(i64::from(generation));
        query.push(" RETURNING 'generation', run_id, generation, jobs_done = jobs_total");
        query.end_statement();
    }
    for (run_id, jobs) in per_run {
        query.push("UPDATE runs SET jobs_done = jobs_done + ");
        query.push_bind(jobs);
        query.push(" WHERE run_id = ");
        query.push_bind(run_id.0);
        query.end_statement();
    }
    work::push_worker_counts(&mut query, worker, now, lease_ms);
    let mut batch = work::StoredBatch::default();
    for row in query.fetch_all(&mut *conn).await? {
        let part: &str = row.try_get(0)?;
        match part {
            "worker" => batch.worker_known = true,
            "stored" => batch.stored += row.try_get::<i64, _>(1)? as usize,
            "generation" => {
                if row.try_get::<bool, _>(3)? {
                    let generation = row.try_get::<i64, _>(2)? as u32;
                    batch.completed.push((RunId(row.try_get(1)?), generation));
                }
            }
            "share" => batch.counts = work::WorkerCounts::from_row(&row, 1)?,
            other => return Err(Error::Corrupt(format!("unexpected row {other:?}"))),
        }
    }
    Ok(batch)
}

/// The writer's own automatic checkpoint starts at this many WAL pages (about 40 MB), a backstop:
/// the background checkpoint normally keeps the WAL far shorter.
pub const WRITER_AUTOCHECKPOINT_PAGES: u32 = 10_000;

/// How often the server checkpoints the WAL in the background [choice]: every second. A page a
/// second's transactions changed many times (a generation's counters, a worker's row, the
/// pages of the jobs being leased) is copied back once per checkpoint, so a longer interval
/// copies less, and at a second the WAL stays a few megabytes. What a power loss can roll back
/// is at most about this much of committed work.
pub const CHECKPOINT_INTERVAL: Duration = Duration::from_secs(1);

/// A store on a SQLite file.
#[derive(Clone, Debug)]
pub struct Engine {
    pub(super) writer: SqlitePool,
    pub(super) reader: SqlitePool,
    /// One connection that copies the WAL back into the database file (see [`Engine::checkpoint`]).
    pub(super) checkpointer: SqlitePool,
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
    /// Opens (creating it if needed) the database at `path` and applies the migrations.
    pub async fn open(path: &Path, lease_seconds: u32) -> Result<Engine> {
        no_bulk_page_cache();
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(5))
            .foreign_keys(true);
        quick_check(&options).await?;
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .min_connections(1)
            .acquire_timeout(Duration::from_secs(60))
            .test_before_acquire(false)
            .after_connect(|conn, _| Box::pin(stable_query_plans(conn)))
            .connect_with(options.clone().pragma(
                "wal_autocheckpoint",
                WRITER_AUTOCHECKPOINT_PAGES.to_string(),
            ))
            .await?;
        migrations::migrator(migrations::MIGRATIONS)
            .run(&writer)
            .await?;
        let checkpointer = SqlitePoolOptions::new()
            .max_connections(1)
            .after_connect(|conn, _| Box::pin(stable_query_plans(conn)))
            .acquire_timeout(Duration::from_secs(60))
            .test_before_acquire(false)
            .connect_with(options.clone())
            .await?;
        let reader = SqlitePoolOptions::new()
            .max_connections(4)
            .acquire_timeout(Duration::from_secs(60))
            .test_before_acquire(false)
            .after_connect(|conn, _| Box::pin(stable_query_plans(conn)))
            .connect_with(options.read_only(true))
            .await?;
        let engine = Engine {
            writer,
            reader,
            checkpointer,
            lease_ms: i64::from(lease_seconds) * 1000,
            templates: Arc::default(),
            book: Arc::default(),
            requeued_at_open: Arc::default(),
        };
        let requeued = engine.open_book().await?;
        engine.requeued_at_open.store(requeued, Ordering::Relaxed);
        Ok(engine)
    }

    /// Runs `write` in one transaction on the writer committed with `synchronous = FULL` (the
    /// WAL synced to disk before the commit returns), for what a person is told succeeded; the
    /// writer is back at `NORMAL` afterwards, whatever the outcome.
    pub(super) async fn durable_write<T>(
        &self,
        write: impl AsyncFnOnce(&mut Conn) -> Result<T>,
    ) -> Result<T> {
        use sqlx::Connection;
        let mut conn = self.writer.acquire().await?;
        // SQLite refuses to change the setting inside a transaction: it is set around it.
        sqlx::query("PRAGMA synchronous = FULL")
            .execute(&mut *conn)
            .await?;
        let outcome = async {
            let mut tx = conn.begin().await?;
            let value = write(&mut tx).await?;
            tx.commit().await?;
            Ok::<T, Error>(value)
        }
        .await;
        let reset = sqlx::query("PRAGMA synchronous = NORMAL")
            .execute(&mut *conn)
            .await;
        let value = outcome?;
        reset?;
        Ok(value)
    }

    /// Closes the pools, waiting for running transactions.
    pub(super) async fn close(&self) {
        self.writer.close().await;
        self.reader.close().await;
        self.checkpointer.close().await;
    }

    /// Copies what it can of the WAL back into the database file without blocking the writer
    /// (`PRAGMA wal_checkpoint(PASSIVE)`, on a connection of its own); returns the frames
    /// checkpointed. The server calls it every [`CHECKPOINT_INTERVAL`], so that the writer,
    /// whose own automatic checkpoint waits for [`WRITER_AUTOCHECKPOINT_PAGES`], does not spend
    /// its transactions' time (and fsyncs) on it.
    pub(super) async fn checkpoint(&self) -> Result<i64> {
        let row = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
            .fetch_one(&self.checkpointer)
            .await?;
        Ok(row.try_get(2)?)
    }

    /// `PRAGMA integrity_check`'s answer ("ok" when the file is sound).
    pub(super) async fn integrity_check(&self) -> Result<String> {
        Ok(sqlx::query_scalar("PRAGMA integrity_check")
            .fetch_one(&self.reader)
            .await?)
    }
}

/// `PRAGMA quick_check` on the file `options` names, on a connection of its own, before anything
/// else touches it: `Error::Corrupt` with SQLite's findings unless it answers "ok". A file that
/// is not a database at all fails here too.
async fn quick_check(options: &SqliteConnectOptions) -> Result<()> {
    use sqlx::ConnectOptions;
    let mut conn = options.connect().await?;
    let findings: Vec<String> = sqlx::query_scalar("PRAGMA quick_check(20)")
        .fetch_all(&mut conn)
        .await
        .map_err(|error| {
            Error::Corrupt(format!(
                "the file fails SQLite's quick check ({error}); restore it from a backup"
            ))
        })?;
    use sqlx::Connection;
    conn.close().await?;
    if findings != ["ok"] {
        return Err(Error::Corrupt(format!(
            "the file fails SQLite's quick check ({}); restore it from a backup",
            findings.join("; ")
        )));
    }
    Ok(())
}

/// Turns on SQLite's query planner stability guarantee (`SQLITE_DBCONFIG_ENABLE_QPSG`) for a
/// connection. Without it SQLite plans some statements with the values bound to their
/// parameters (a `LIMIT ?`, a comparison that a partial index's condition might match) and so
/// compiles them again each time new values are bound: every lease, every submission and every
/// generation's read would be compiled anew at each execution. With it, a statement's plan is
/// fixed when it is first prepared, and sqlx's statement cache does its job.
async fn stable_query_plans(conn: &mut Conn) -> std::result::Result<(), sqlx::Error> {
    match query_planner_stability(conn, 1).await? {
        (libsqlite3_sys::SQLITE_OK, 1) => Ok(()),
        (code, _) => Err(sqlx::Error::Configuration(
            format!("cannot enable SQLite's query planner stability guarantee (code {code})")
                .into(),
        )),
    }
}

/// Turns off SQLite's initial bulk allocation of page-cache memory, once per process and before
/// its first connection (`sqlite3_config(SQLITE_CONFIG_PAGECACHE, NULL, 0, 0)`; afterwards
/// SQLite refuses it and nothing changes). Every page cache, and so every temporary b-tree a
/// statement builds (an `IN (SELECT …)`, a materialised `VALUES`, the rows of a `RETURNING`),
/// otherwise starts with a ~90 kB allocation that is given back when the statement ends: on
/// glibc that memory goes back to the kernel and is faulted in again for the next statement,
/// page faults that would take a large share of the SQLite thread's time. Without the bulk
/// allocation, pages are allocated one by one as used.
pub fn no_bulk_page_cache() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // SAFETY: SQLITE_CONFIG_PAGECACHE takes a pointer and two ints; a null pointer with a
        // count of 0 asks for no bulk allocation. sqlite3_config is not thread-safe with other
        // SQLite calls, but runs before this process opens any connection (or returns
        // SQLITE_MISUSE, changing nothing, if SQLite is already initialised).
        let code = unsafe {
            libsqlite3_sys::sqlite3_config(
                libsqlite3_sys::SQLITE_CONFIG_PAGECACHE,
                std::ptr::null_mut::<std::ffi::c_void>(),
                0 as std::ffi::c_int,
                0 as std::ffi::c_int,
            )
        };
        if code != libsqlite3_sys::SQLITE_OK {
            tracing::debug!("SQLite's page-cache configuration left as it is (code {code})");
        }
    });
}

/// `sqlite3_db_config(SQLITE_DBCONFIG_ENABLE_QPSG, setting)` on a connection (1 on, 0 off, −1
/// leave as it is): the result code and the setting now.
pub async fn query_planner_stability(
    conn: &mut Conn,
    setting: std::ffi::c_int,
) -> std::result::Result<(std::ffi::c_int, std::ffi::c_int), sqlx::Error> {
    let mut handle = conn.lock_handle().await?;
    let db = handle.as_raw_handle().as_ptr();
    let mut now: std::ffi::c_int = -1;
    // SAFETY: `db` is an open connection, locked for this call so that sqlx's worker thread makes
    // no other call on it; SQLITE_DBCONFIG_ENABLE_QPSG takes an int and an int* that SQLite
    // writes the resulting setting to, here a live local.
    let code = unsafe {
        libsqlite3_sys::sqlite3_db_config(
            db,
            libsqlite3_sys::SQLITE_DBCONFIG_ENABLE_QPSG,
            setting,
            &mut now as *mut std::ffi::c_int,
        )
    };
    Ok((code, now))
}
