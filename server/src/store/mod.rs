//! The SQLite store: schema in `migrations/`, every state change of the coordinator as one
//! transaction on a single writer connection, reads on a small pool of their own.
//!
//! **Durability** [choice]: WAL journal, `synchronous = NORMAL`, foreign keys on, a 5 s busy
//! timeout. A crash of the process (`kill -9`) loses nothing that was committed. What a person
//! is told succeeded (a run created, the default experiment) is committed with `synchronous =
//! FULL` ([`Store::durable_write`]), so a power loss or an OS crash cannot take it back either.
//! The workers' writes (leases, heartbeats, results) are not: a power loss can roll back the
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
//! for SQLite's write lock and a lease is never handed out twice. WAL checkpoints run on a
//! connection of their own in the background ([`Store::checkpoint`]), not inside the writer's
//! commits.

mod activity;
mod metrics;
mod migrations;
mod records;
mod replays;
mod runs;
mod work;
mod worker_cleanup;

use std::{
    collections::BTreeMap,
    path::Path,
    str::FromStr,
    sync::{Arc, Mutex},
    time::Duration,
};

use evo::{Behaviour, RunId};
use sqlx::{
    Row, SqliteConnection, SqlitePool,
    sqlite::{
        SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteRow, SqliteSynchronous,
    },
};

use crate::{
    error::{Error, Result},
    params::RunParams,
};

pub use records::{
    FitnessTask, ForagingSummary, ForagingTask, GenerationRecord, GenomeRecord, JobCounts,
    JobResult, LeasedJob, RunHistory, RunSummary, TaskSpec, WorkerSeen,
};
pub use runs::GenomePage;
pub use work::{SubmitOutcome, WorkerKey};
pub use worker_cleanup::{RetiredWorkers, WORKER_RETENTION_MS};

/// The writer's own automatic checkpoint starts at this many WAL pages (about 40 MB), a backstop:
/// the background checkpoint normally keeps the WAL far shorter.
pub const WRITER_AUTOCHECKPOINT_PAGES: u32 = 10_000;

/// How often the server checkpoints the WAL in the background [choice]: every second. A page a
/// second's transactions changed many times (a generation's counters, a worker's row, the
/// pages of the jobs being leased) is copied back once per checkpoint, so a longer interval
/// copies less, and at a second the WAL stays a few megabytes. What a power loss can roll back
/// is at most about this much of committed work.
pub const CHECKPOINT_INTERVAL: Duration = Duration::from_secs(1);

/// The coordinator's database.
#[derive(Clone, Debug)]
pub struct Store {
    writer: SqlitePool,
    reader: SqlitePool,
    /// One connection that copies the WAL back into the database file (see [`Store::checkpoint`]).
    checkpointer: SqlitePool,
    lease_ms: i64,
    /// Each running run's job task without the genome (see `Store::task_template`).
    templates: Arc<Mutex<BTreeMap<(RunId, bool), work::TaskTemplate>>>,
}

/// What a state change did to runs, for the progress feed.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Changes {
    /// Runs whose state or generation changed.
    pub runs: Vec<RunId>,
}

impl Store {
    /// Opens (creating it if needed) the database at `path` and applies the migrations.
    pub async fn open(path: &Path, lease_seconds: u32) -> Result<Store> {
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
        migrations::migrator().run(&writer).await?;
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
        Ok(Store {
            writer,
            reader,
            checkpointer,
            lease_ms: i64::from(lease_seconds) * 1000,
            templates: Arc::default(),
        })
    }

    /// Runs `write` in one transaction on the writer committed with `synchronous = FULL` (the
    /// WAL synced to disk before the commit returns), for what a person is told succeeded; the
    /// writer is back at `NORMAL` afterwards, whatever the outcome.
    pub(crate) async fn durable_write<T>(
        &self,
        write: impl AsyncFnOnce(&mut SqliteConnection) -> Result<T>,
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

    /// How long a lease lasts, in milliseconds.
    pub fn lease_ms(&self) -> i64 {
        self.lease_ms
    }

    /// Closes the pools, waiting for running transactions.
    pub async fn close(&self) {
        self.writer.close().await;
        self.reader.close().await;
        self.checkpointer.close().await;
    }

    /// Copies what it can of the WAL back into the database file without blocking the writer
    /// (`PRAGMA wal_checkpoint(PASSIVE)`, on a connection of its own); returns the frames
    /// checkpointed. The server calls it every [`CHECKPOINT_INTERVAL`], so that the writer,
    /// whose own automatic checkpoint waits for [`WRITER_AUTOCHECKPOINT_PAGES`], does not spend
    /// its transactions' time (and fsyncs) on it.
    pub async fn checkpoint(&self) -> Result<i64> {
        let row = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
            .fetch_one(&self.checkpointer)
            .await?;
        Ok(row.try_get(2)?)
    }

    /// True when the database holds no run at all.
    pub async fn is_empty(&self) -> Result<bool> {
        let count: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM runs")
            .fetch_one(&self.writer)
            .await?;
        Ok(count == 0)
    }

    /// `PRAGMA integrity_check`'s answer ("ok" when the file is sound).
    pub async fn integrity_check(&self) -> Result<String> {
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
async fn stable_query_plans(conn: &mut SqliteConnection) -> std::result::Result<(), sqlx::Error> {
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
async fn query_planner_stability(
    conn: &mut SqliteConnection,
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

/// Weights as stored: little-endian f64s.
pub(crate) fn weights_to_blob(weights: &[f64]) -> Vec<u8> {
    weights.iter().flat_map(|w| w.to_le_bytes()).collect()
}

pub(crate) fn weights_from_blob(blob: &[u8]) -> Result<Vec<f64>> {
    if !blob.len().is_multiple_of(8) {
        return Err(Error::Corrupt(format!(
            "a weights blob of {} bytes",
            blob.len()
        )));
    }
    Ok(blob
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .collect())
}

pub(crate) fn behaviour_from_text(text: &str) -> Result<Behaviour> {
    Behaviour::from_str(text).map_err(|e| Error::Corrupt(e.to_string()))
}

/// A run's parameters from its row.
pub(crate) fn params_from_row(row: &SqliteRow) -> Result<RunParams> {
    let behaviour: String = row.try_get("behaviour")?;
    Ok(RunParams {
        behaviour: behaviour_from_text(&behaviour)?,
        population: row.try_get::<i64, _>("population")? as u32,
        generations: row.try_get::<i64, _>("generations")? as u32,
        trials_per_genome: row.try_get::<i64, _>("trials_per_genome")? as u32,
        seed: row.try_get::<i64, _>("seed")? as u64,
        mutation_probability: row.try_get("mutation_probability")?,
        per_gene_mutation_rate: row.try_get("per_gene_mutation_rate")?,
        crossover_probability: row.try_get("crossover_probability")?,
        elites: row.try_get::<i64, _>("elites")? as u32,
        tournament_size: row.try_get::<i64, _>("tournament_size")? as u32,
        target_fitness: row.try_get("target_fitness")?,
        control_steps: row.try_get::<i64, _>("control_steps")? as u32,
        foraging_duration_seconds: row.try_get("foraging_duration_seconds")?,
        initial_range: row.try_get("initial_range")?,
        selection_candidates: row.try_get::<i64, _>("selection_candidates")? as u32,
        selection_trials: row.try_get::<i64, _>("selection_trials")? as u32,
        selection_finalists: row.try_get::<i64, _>("selection_finalists")? as u32,
        selection_final_trials: row.try_get::<i64, _>("selection_final_trials")? as u32,
        selection_in_foraging: row.try_get::<i64, _>("selection_in_foraging")? != 0,
        islands: row.try_get::<i64, _>("islands")? as u32,
    })
}

/// Loads one run's parameters.
pub(crate) async fn load_params(conn: &mut SqliteConnection, run_id: RunId) -> Result<RunParams> {
    let row = sqlx::query("SELECT * FROM runs WHERE run_id = ?")
        .bind(run_id.0)
        .fetch_optional(&mut *conn)
        .await?
        .ok_or_else(|| Error::NotFound(format!("no run {run_id}")))?;
    params_from_row(&row)
}

#[cfg(test)]
mod tests;
