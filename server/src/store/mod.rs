//! The coordinator's store: every state change of the coordinator as one transaction on a single
//! writer connection, reads on a small pool of their own, behind one API ([`Store`]) over two
//! engines, an embedded SQLite file ([`sqlite`]) and a PostgreSQL server ([`postgres`]).
//!
//! Both engines run the same statements, compiled once for each (`runs.rs`, `work.rs`,
//! `export.rs`, `metrics.rs`, `replays.rs`, `worker_cleanup.rs` are modules of both `sqlite`
//! and `postgres`, each with its own `Db`, `Conn`, `DbRow` and `Engine`). Where the SQL dialects differ, the
//! engine module says it once: the set of ids in a JSON array, how several statements go to the
//! database ([`sqlite::Statements`], [`postgres::Statements`]), durable commits, the schema's
//! migrations (`migrations/` and `migrations/postgres/`) and the one-coordinator rule.
//!
//! **One writer**: the write pool holds exactly one connection, so transactions never contend
//! for a write lock, on either engine. **Leases in memory**: the open jobs and their leases are
//! the engine's lease book ([`book`]), which hands each job to one lease at a time; a lease reads
//! the workers' rows and writes nothing.

/// An engine's `Statements` is pushed to as the query of the statement being written.
macro_rules! statements_write_to_the_current_query {
    () => {
        impl std::ops::Deref for Statements {
            type Target = QueryBuilder<Db>;
            fn deref(&self) -> &QueryBuilder<Db> {
                &self.query
            }
        }

        impl std::ops::DerefMut for Statements {
            fn deref_mut(&mut self) -> &mut QueryBuilder<Db> {
                &mut self.query
            }
        }
    };
}

mod book;
#[doc(hidden)]
pub mod migrations;
pub mod postgres;
mod records;
mod requests;
pub mod sqlite;

use std::{path::Path, str::FromStr};

use evo::{Behaviour, GenomeId, JobId, RunId};

use crate::{
    config::Database,
    error::{Error, Result},
    params::RunParams,
};

pub use records::{
    FitnessTask, ForagingSummary, ForagingTask, GenerationRecord, GenomePage, GenomeRecord,
    JobCounts, JobResult, LeasedJob, RetiredWorkers, RunHistory, RunSummary, TaskSpec,
    WORKER_RETENTION_MS, WorkerSeen,
};
pub use requests::{
    MAX_JOBS_PER_CALL, MAX_JOBS_PER_LEASE, MAX_RESULTS_PER_SUBMISSION, MAX_WORKER_ID_BYTES,
    MAX_WORKER_THREADS, SubmitOutcome, WorkerKey,
};
pub use sqlite::{CHECKPOINT_INTERVAL, WRITER_AUTOCHECKPOINT_PAGES, no_bulk_page_cache};

/// The coordinator's database, on whichever engine it was opened.
#[derive(Clone, Debug)]
pub struct Store {
    engine: Backend,
}

#[derive(Clone, Debug)]
enum Backend {
    Sqlite(sqlite::Engine),
    Postgres(postgres::Engine),
}

/// What a state change did to runs, for the progress feed.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Changes {
    /// Runs whose state or generation changed.
    pub runs: Vec<RunId>,
}

/// Calls the same method on whichever engine the store runs on.
macro_rules! on_engine {
    ($store:expr, $engine:ident => $call:expr) => {
        match &$store.engine {
            Backend::Sqlite($engine) => $call,
            Backend::Postgres($engine) => $call,
        }
    };
}

/// The store's methods, each the engine's method of the same name (documented there, in the
/// shared `runs.rs`, `work.rs`, `replays.rs` and `worker_cleanup.rs`).
macro_rules! delegate {
    ($($(#[$attr:meta])* pub async fn $name:ident(&self $(, $arg:ident: $ty:ty)*) -> $ret:ty;)*) => {
        impl Store {
            $(
                $(#[$attr])*
                pub async fn $name(&self $(, $arg: $ty)*) -> $ret {
                    on_engine!(self, engine => engine.$name($($arg),*).await)
                }
            )*
        }
    };
}

delegate! {
    /// Creates a run (waiting for `depends_on` runs that have not finished).
    pub async fn create_run(&self, name: &str, params: &RunParams, depends_on: &[RunId], now: i64) -> Result<(RunId, Changes)>;
    /// Creates a run that is already finished, its one genome trained elsewhere.
    pub async fn create_trained_run(&self, name: &str, params: &RunParams, weights: &[f64], now: i64) -> Result<(RunId, Changes)>;
    /// Creates the four runs of an experiment in one durable transaction.
    pub async fn create_experiment(&self, runs: &[RunParams; 4], cylinder_weights: Option<&[f64]>, now: i64) -> Result<(Vec<RunId>, Changes)>;
    /// The newest run of a behaviour.
    pub async fn newest_run_of(&self, behaviour: Behaviour) -> Result<Option<RunId>>;
    /// Every run with its progress.
    pub async fn list_runs(&self) -> Result<Vec<RunSummary>>;
    /// One run with its progress.
    pub async fn run(&self, run_id: RunId) -> Result<RunSummary>;
    /// The best genome of a run, or of the newest finished run of a behaviour.
    pub async fn best_genome(&self, behaviour: Option<Behaviour>, run_id: Option<RunId>) -> Result<GenomeRecord>;
    /// A run's generations and (a page of) its genomes.
    pub async fn history(&self, run_id: RunId, genomes: Option<GenomePage>) -> Result<RunHistory>;
    /// Registers a worker; its key names it on every later call.
    pub async fn register_worker(&self, hostname: &str, threads: u32, version: &str, now: i64) -> Result<WorkerKey>;
    /// Leases up to `max_jobs` pending jobs to a worker, within its share.
    pub async fn lease_jobs(&self, worker: &WorkerKey, max_jobs: u32, now: i64) -> Result<Vec<LeasedJob>>;
    /// Extends the leases a worker names and still holds.
    pub async fn heartbeat(&self, worker: &WorkerKey, job_ids: &[JobId], now: i64) -> Result<Vec<JobId>>;
    /// Hands jobs back to the queue under their lease tokens.
    pub async fn release_jobs(&self, worker: &WorkerKey, leases: &[(JobId, String)], now: i64) -> Result<u32>;
    /// Re-queues every lease whose deadline has passed.
    pub async fn requeue_expired(&self, now: i64) -> Result<u64>;
    /// Re-queues every lease (at start: the previous server's leases are void).
    pub async fn requeue_all_leases(&self) -> Result<u64>;
    /// Stores a batch of results atomically, without leasing.
    pub async fn submit_results(&self, worker: &WorkerKey, results: &[JobResult], now: i64) -> Result<SubmitOutcome>;
    /// Stores a batch of results atomically, then leases up to `lease_max_jobs` jobs.
    pub async fn submit_and_lease(&self, worker: &WorkerKey, results: &[JobResult], lease_max_jobs: u32, now: i64) -> Result<SubmitOutcome>;
    /// Workers seen since `since`, with the jobs they hold now.
    pub async fn workers_seen_since(&self, since: i64, now: i64) -> Result<Vec<WorkerSeen>>;
    /// The jobs by state.
    pub async fn job_counts(&self) -> Result<JobCounts>;
    /// The workers holding an unexpired lease on a job of each run.
    pub async fn lease_holders(&self, now: i64) -> Result<Vec<(RunId, String)>>;
    /// The done trials' fitnesses of each of a page of a run's genomes, for an export.
    pub async fn trial_fitnesses(&self, run_id: RunId, genomes: &[GenomeId]) -> Result<std::collections::BTreeMap<GenomeId, Vec<(u32, f64)>>>;
    /// The pending and leased jobs of every run that has any, for the metrics endpoint.
    pub async fn open_job_counts_by_run(&self) -> Result<std::collections::BTreeMap<RunId, JobCounts>>;
    /// The job of one stored trial, for a replay.
    pub async fn trial_job(&self, genome_id: GenomeId, trial: u32) -> Result<Option<LeasedJob>>;
    /// Retires the registrations unseen for [`WORKER_RETENTION_MS`] that hold no lease.
    pub async fn retire_idle_workers(&self, now: i64) -> Result<RetiredWorkers>;
    /// True when the database holds no run at all.
    pub async fn is_empty(&self) -> Result<bool>;
    /// True when some run is running or waiting.
    pub async fn has_open_runs(&self) -> Result<bool>;
    /// The engine's own check of the database: `"ok"` when it is sound.
    pub async fn integrity_check(&self) -> Result<String>;
    /// Moves committed work to its final place in the background (SQLite: a WAL checkpoint; the
    /// frames copied back); PostgreSQL does this itself and this returns 0.
    pub async fn checkpoint(&self) -> Result<i64>;
}

impl Store {
    /// Opens (creating it if needed) the SQLite database file at `path` and applies the
    /// migrations.
    pub async fn open(path: &Path, lease_seconds: u32) -> Result<Store> {
        Ok(Store {
            engine: Backend::Sqlite(sqlite::Engine::open(path, lease_seconds).await?),
        })
    }

    /// Connects to a PostgreSQL database by its URL, takes the one-coordinator lock and applies
    /// the migrations.
    pub async fn open_postgres(url: &str, lease_seconds: u32) -> Result<Store> {
        Ok(Store {
            engine: Backend::Postgres(postgres::Engine::open(url, lease_seconds).await?),
        })
    }

    /// Opens the database a configuration names.
    pub async fn connect(database: &Database, lease_seconds: u32) -> Result<Store> {
        match database {
            Database::Sqlite(path) => Store::open(path, lease_seconds).await,
            Database::Postgres(url) => Store::open_postgres(url, lease_seconds).await,
        }
    }

    /// How long a lease lasts, in milliseconds.
    pub fn lease_ms(&self) -> i64 {
        on_engine!(self, engine => engine.lease_ms)
    }

    /// Closes the pools, waiting for running transactions (and, on PostgreSQL, releases the
    /// one-coordinator lock).
    pub async fn close(&self) {
        on_engine!(self, engine => engine.close().await)
    }

    /// The engine's name, for logs: `sqlite` or `postgres`.
    pub fn engine_name(&self) -> &'static str {
        match self.engine {
            Backend::Sqlite(_) => "sqlite",
            Backend::Postgres(_) => "postgres",
        }
    }
}

/// A genome of a new generation, as the bulk insert writes it (its index is its place in the
/// list).
pub(crate) struct GenomeInsert {
    pub weights: Vec<u8>,
    pub parent_a: Option<i64>,
    pub parent_b: Option<i64>,
}

/// A pending job of a new generation, as the bulk insert writes it.
pub(crate) struct JobInsert {
    pub genome_id: i64,
    pub trial: i64,
    pub seed: i64,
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

/// The connection pools of a store's engine, for the tests that read and write its database
/// behind its back with their own SQL. The coordinator's own code never uses them.
#[doc(hidden)]
pub enum EnginePools<'a> {
    /// SQLite's writer, reader and checkpointer pools.
    Sqlite {
        /// The one writer connection.
        writer: &'a sqlx::SqlitePool,
        /// The readers.
        reader: &'a sqlx::SqlitePool,
        /// The WAL checkpointer's connection.
        checkpointer: &'a sqlx::SqlitePool,
    },
    /// PostgreSQL's writer and reader pools.
    Postgres {
        /// The writer pool.
        writer: &'a sqlx::PgPool,
        /// The readers.
        reader: &'a sqlx::PgPool,
    },
}

impl Store {
    /// The pools of the engine the store runs on (see [`EnginePools`]).
    #[doc(hidden)]
    pub fn engine_pools(&self) -> EnginePools<'_> {
        match &self.engine {
            Backend::Sqlite(engine) => EnginePools::Sqlite {
                writer: &engine.writer,
                reader: &engine.reader,
                checkpointer: &engine.checkpointer,
            },
            Backend::Postgres(engine) => EnginePools::Postgres {
                writer: &engine.writer,
                reader: &engine.reader,
            },
        }
    }
}
