//! A property test of the store's invariants on each engine, a real SQLite file and a real
//! PostgreSQL database: random sequences of leases
//! (some whose reply is lost), heartbeats, submissions (some with a stale lease), hand-backs
//! (some under a forged token), lease timeouts with the reaper, and crashes (the store dropped
//! and opened again on the same database, as at a server's start: its leases, which live in
//! memory, are gone). The
//! store's every answer is checked against a model of the leases; after every step no job is lost
//! (every job is pending, leased or done), none is counted twice, a refused call changed nothing
//! in the database, and the completed part of the history is unchanged. At the end the run is
//! finished and its history equals that of a clean run with the same seed, which is the same on
//! both engines.

use std::{
    collections::{BTreeMap, BTreeSet},
    path::{Path, PathBuf},
};

use evo::run::RunState;
use evo::{Behaviour, JobId, RunId};
use evolve_server::{
    Error, Store,
    params::RunParams,
    store::{GenomePage, JobResult, LeasedJob, RunHistory, TaskSpec, WorkerKey},
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use sqlx::Connection;

use super::every_rpc::database_fingerprint;

/// A history's genomes, all on one page.
const EVERY_GENOME: GenomePage = GenomePage {
    offset: 0,
    limit: u64::MAX,
};

const T0: i64 = 1_800_000_000_000;
const LEASE_SECONDS: u32 = 10;
const LEASE_MS: i64 = LEASE_SECONDS as i64 * 1000;
const WORKERS: usize = 2;

/// A small corner-seek run with a selection round: 3 generations of 6 genomes × 2 trials, then 2
/// candidates × 2 held-out trials (40 jobs).
fn params() -> RunParams {
    RunParams {
        population: 6,
        generations: 3,
        trials_per_genome: 2,
        elites: 1,
        tournament_size: 2,
        seed: 77,
        target_fitness: None,
        selection_candidates: 2,
        selection_trials: 2,
        ..RunParams::defaults(Behaviour::CornerSeek)
    }
}

/// One thing that happens to the store.
#[derive(Clone, Debug)]
enum Step {
    /// A worker leases up to `max` jobs; with `reply_lost` the answer never reaches it.
    Lease {
        worker: usize,
        max: u32,
        reply_lost: bool,
    },
    /// A worker heartbeats naming the jobs it holds picked by `names` (bit i: its i-th job), and
    /// with `stale` also one whose lease it lost.
    Heartbeat {
        worker: usize,
        names: u8,
        stale: bool,
    },
    /// A worker submits up to `count` of its jobs (with `stale`, also one whose lease it lost) and
    /// leases up to `lease_more` jobs with the submission; with `reply_lost` it never hears the
    /// answer and sends the same batch again.
    Submit {
        worker: usize,
        count: usize,
        stale: bool,
        lease_more: u32,
        reply_lost: bool,
    },
    /// A worker hands back up to `count` of its jobs, the first under a forged token if `forged`;
    /// with `stale`, also one whose lease it lost (a hand-back sent again after a lost reply).
    Release {
        worker: usize,
        count: usize,
        forged: bool,
        stale: bool,
    },
    /// Time passes and the reaper runs.
    Wait { ms: i64 },
    /// The process dies; a new one opens the file and re-queues every lease.
    Crash,
}

fn step() -> impl Strategy<Value = Step> {
    let worker = 0..WORKERS;
    prop_oneof![
        4 => (worker.clone(), 1..8u32, prop::bool::weighted(0.15)).prop_map(
            |(worker, max, reply_lost)| Step::Lease { worker, max, reply_lost }
        ),
        2 => (worker.clone(), any::<u8>(), prop::bool::weighted(0.2))
            .prop_map(|(worker, names, stale)| Step::Heartbeat { worker, names, stale }),
        5 => (
            worker.clone(),
            1..6usize,
            prop::bool::weighted(0.15),
            0..4u32,
            prop::bool::weighted(0.1),
        )
            .prop_map(|(worker, count, stale, lease_more, reply_lost)| Step::Submit {
                worker,
                count,
                stale,
                lease_more,
                reply_lost,
            }),
        1 => (worker, 1..3usize, prop::bool::weighted(0.3), prop::bool::weighted(0.3)).prop_map(
            |(worker, count, forged, stale)| Step::Release { worker, count, forged, stale }
        ),
        2 => prop::sample::select(vec![1_000i64, 6_000, 11_000]).prop_map(|ms| Step::Wait { ms }),
        1 => Just(Step::Crash),
    ]
}

/// The trial's fitness as a worker would compute it: a pure function of the job.
fn fitness_of(job: &LeasedJob) -> f64 {
    let genes = match &job.task {
        TaskSpec::Fitness(trial) => &trial.weights,
        TaskSpec::Foraging(trial) => &trial.corner_seek_weights,
    };
    genes.iter().sum::<f64>() + (job.seed % 1000) as f64 * 1e-6
}

fn result_of(job: &LeasedJob) -> JobResult {
    JobResult {
        job_id: job.job_id,
        lease_token: job.lease_token.clone(),
        fitness: fitness_of(job),
        steps: 3000,
        termination: "completed".into(),
        foraging: None,
    }
}

/// A lease as the store holds it.
#[derive(Clone, Debug)]
struct Lease {
    worker: usize,
    token: String,
    deadline: i64,
}

/// What the store must hold, kept beside it.
struct Model {
    now: i64,
    /// Every job in state `leased` (expired or not, until the reaper or a restart re-queues it).
    leases: BTreeMap<JobId, Lease>,
    /// The jobs each worker knows it holds (it got the lease's reply).
    held: [BTreeMap<JobId, LeasedJob>; WORKERS],
    /// Jobs a worker once held whose lease is gone (re-queued or handed back).
    stale: [Vec<LeasedJob>; WORKERS],
    /// Jobs whose result was accepted.
    done: BTreeSet<JobId>,
}

impl Model {
    /// A lease the store no longer holds (re-queued or handed back): a worker's copy of the job
    /// becomes stale.
    fn lose(&mut self, job_id: JobId) {
        self.leases.remove(&job_id);
        for worker in 0..WORKERS {
            if let Some(job) = self.held[worker].remove(&job_id) {
                self.stale[worker].push(job);
            }
        }
    }

    fn add_lease(&mut self, worker: usize, job: &LeasedJob, known: bool) {
        assert!(
            !self.leases.contains_key(&job.job_id),
            "job {} leased while already leased",
            job.job_id
        );
        assert!(
            !self.done.contains(&job.job_id),
            "job {} leased after it was done",
            job.job_id
        );
        self.leases.insert(
            job.job_id,
            Lease {
                worker,
                token: job.lease_token.clone(),
                deadline: self.now + LEASE_MS,
            },
        );
        if known {
            self.held[worker].insert(job.job_id, job.clone());
        }
    }

    /// The store would accept `job`'s result from `worker` now.
    fn valid(&self, worker: usize, job: &LeasedJob) -> bool {
        self.leases.get(&job.job_id).is_some_and(|lease| {
            lease.worker == worker && lease.token == job.lease_token && lease.deadline >= self.now
        })
    }
}

/// The engine a case runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    Sqlite,
    Postgres,
}

/// Where a store's database lives.
#[derive(Clone, Debug)]
enum Database {
    Sqlite(PathBuf),
    Postgres(String),
}

impl Database {
    /// A new, empty database on `engine` (a file in `dir`, or a database on the test cluster).
    fn fresh(engine: Engine, dir: &Path, name: &str) -> Database {
        match engine {
            Engine::Sqlite => Database::Sqlite(dir.join(format!("{name}.db"))),
            Engine::Postgres => Database::Postgres(testpg::tests().fresh_database()),
        }
    }

    /// Opens the store as a server's start does (leases live in a process's memory: every open
    /// job is pending again). Returns the store and how many rows left leased it re-queued. (On PostgreSQL the session of a store
    /// just dropped holds the one-coordinator lock until the server sees it closed; the store
    /// waits for that.)
    async fn open(&self) -> (Store, u64) {
        let store = match self {
            Database::Sqlite(path) => Store::open(path, LEASE_SECONDS).await.unwrap(),
            Database::Postgres(url) => Store::open_postgres(url, LEASE_SECONDS).await.unwrap(),
        };
        let requeued = store.requeue_all_leases().await.unwrap();
        (store, requeued)
    }

    /// Every row of every table, as text, in order.
    async fn fingerprint(&self) -> Vec<String> {
        match self {
            Database::Sqlite(path) => database_fingerprint(path).await,
            Database::Postgres(url) => postgres_fingerprint(url).await,
        }
    }
}

/// Every row of every table of the PostgreSQL database at `url`, as text, in order.
async fn postgres_fingerprint(url: &str) -> Vec<String> {
    let mut conn = sqlx::PgConnection::connect(url).await.unwrap();
    let tables: Vec<String> = sqlx::query_scalar(
        "SELECT CAST(table_name AS TEXT) FROM information_schema.tables \
         WHERE table_schema = 'public' AND table_type = 'BASE TABLE' ORDER BY 1",
    )
    .fetch_all(&mut conn)
    .await
    .unwrap();
    let mut rows = Vec::new();
    for table in tables {
        let query = format!("SELECT '{table}: ' || CAST(t AS TEXT) FROM \"{table}\" t ORDER BY 1");
        let table_rows: Vec<String> = sqlx::query_scalar(sqlx::AssertSqlSafe(query))
            .fetch_all(&mut conn)
            .await
            .unwrap();
        rows.extend(table_rows);
    }
    conn.close().await.unwrap();
    rows
}

/// A fresh store with the run and two registered workers.
async fn start(database: &Database) -> (Store, RunId, Vec<WorkerKey>) {
    let (store, _) = database.open().await;
    let (run_id, _) = store.create_run("p", &params(), &[], T0).await.unwrap();
    let mut workers = Vec::new();
    for _ in 0..WORKERS {
        workers.push(store.register_worker("h", 1, "v", T0).await.unwrap());
    }
    (store, run_id, workers)
}

/// Leases and submits with one worker until the run has finished; returns its history.
async fn finish(store: &Store, run_id: RunId, worker: &WorkerKey, now: i64) -> RunHistory {
    for _ in 0..1000 {
        if store.run(run_id).await.unwrap().state == RunState::Finished {
            return store.history(run_id, Some(EVERY_GENOME)).await.unwrap();
        }
        let jobs = store.lease_jobs(worker, 100, now).await.unwrap();
        assert!(
            !jobs.is_empty(),
            "the run is not finished but no job is pending"
        );
        let results: Vec<JobResult> = jobs.iter().map(result_of).collect();
        store.submit_results(worker, &results, now).await.unwrap();
    }
    panic!("the run did not finish");
}

/// The history of a clean run with the same seed.
async fn reference_history(engine: Engine, dir: &Path) -> RunHistory {
    let (store, run_id, workers) = start(&Database::fresh(engine, dir, "reference")).await;
    let history = finish(&store, run_id, &workers[0], T0).await;
    store.close().await;
    history
}

/// The invariants after a step: no job lost, none counted twice, the completed part of the
/// history as it was.
async fn check(store: &Store, run_id: RunId, model: &Model, last: &mut RunHistory) {
    let counts = store.job_counts().await.unwrap();
    let run = store.run(run_id).await.unwrap();
    assert_eq!(counts.leased, model.leases.len() as u64, "leased jobs");
    assert_eq!(counts.done, model.done.len() as u64, "done jobs");
    assert_eq!(run.jobs_done, model.done.len() as u64, "jobs counted done");
    assert_eq!(
        counts.pending + counts.leased + counts.done,
        run.jobs_total,
        "a job is neither pending, leased nor done"
    );
    let history = store.history(run_id, Some(EVERY_GENOME)).await.unwrap();
    assert!(
        history.generations.starts_with(&last.generations),
        "a completed generation's statistics changed"
    );
    for genome in last.genomes.iter().filter(|g| g.fitness.is_some()) {
        assert!(
            history.genomes.contains(genome),
            "evaluated genome {} changed or vanished",
            genome.genome_id
        );
    }
    *last = history;
}

async fn play(steps: &[Step], database: &Database, reference: &RunHistory) {
    let (mut store, run_id, workers) = start(database).await;
    let mut model = Model {
        now: T0,
        leases: BTreeMap::new(),
        held: Default::default(),
        stale: Default::default(),
        done: BTreeSet::new(),
    };
    let mut last = store.history(run_id, Some(EVERY_GENOME)).await.unwrap();
    for step in steps {
        let now = model.now;
        match *step {
            Step::Lease {
                worker,
                max,
                reply_lost,
            } => {
                let jobs = store.lease_jobs(&workers[worker], max, now).await.unwrap();
                assert!(jobs.len() <= max as usize);
                for job in &jobs {
                    model.add_lease(worker, job, !reply_lost);
                }
            }
            Step::Heartbeat {
                worker,
                names,
                stale,
            } => {
                let mut named: Vec<JobId> = model.held[worker]
                    .keys()
                    .enumerate()
                    .filter(|(index, _)| *index >= 8 || names & (1 << index) != 0)
                    .map(|(_, id)| *id)
                    .collect();
                if stale && let Some(job) = model.stale[worker].last() {
                    named.push(job.job_id);
                }
                let mut expected: Vec<JobId> = named
                    .iter()
                    .copied()
                    .filter(|id| {
                        model
                            .leases
                            .get(id)
                            .is_some_and(|lease| lease.worker == worker && lease.deadline >= now)
                    })
                    .collect();
                expected.sort_unstable();
                expected.dedup();
                let held = store
                    .heartbeat(&workers[worker], &named, now)
                    .await
                    .unwrap();
                assert_eq!(held, expected, "the leases a heartbeat holds");
                for id in held {
                    model.leases.get_mut(&id).unwrap().deadline = now + LEASE_MS;
                }
            }
            Step::Submit {
                worker,
                count,
                stale,
                lease_more,
                reply_lost,
            } => {
                let mut batch: Vec<LeasedJob> =
                    model.held[worker].values().take(count).cloned().collect();
                if stale && let Some(job) = model.stale[worker].last() {
                    // A stale copy of a job the batch also holds anew would be the same job
                    // twice in one batch: a different fault, left to bad_input.rs.
                    if !batch.iter().any(|b| b.job_id == job.job_id) {
                        batch.push(job.clone());
                    }
                }
                if batch.is_empty() {
                    continue;
                }
                let results: Vec<JobResult> = batch.iter().map(result_of).collect();
                let acceptable = batch.iter().all(|job| model.valid(worker, job));
                let before = if acceptable {
                    None
                } else {
                    Some(database.fingerprint().await)
                };
                let outcome = store
                    .submit_and_lease(&workers[worker], &results, lease_more, now)
                    .await;
                match outcome {
                    Ok(outcome) => {
                        assert!(acceptable, "a batch with an expired lease was accepted");
                        assert_eq!(outcome.accepted as usize, batch.len());
                        for job in &batch {
                            model.leases.remove(&job.job_id);
                            model.held[worker].remove(&job.job_id);
                            assert!(
                                model.done.insert(job.job_id),
                                "job {} counted twice",
                                job.job_id
                            );
                        }
                        for job in &outcome.jobs {
                            model.add_lease(worker, job, !reply_lost);
                        }
                        if reply_lost {
                            // The same batch again: refused as a duplicate, nothing changes.
                            let before = database.fingerprint().await;
                            let again = store
                                .submit_results(&workers[worker], &results, now)
                                .await
                                .unwrap_err();
                            assert!(
                                matches!(&again, Error::AlreadyExists(m) if m.contains("duplicate submission")),
                                "{again}"
                            );
                            assert_eq!(
                                database.fingerprint().await,
                                before,
                                "a repeated batch changed the database"
                            );
                        }
                    }
                    Err(Error::FailedPrecondition(message)) => {
                        assert!(!acceptable, "a valid batch was refused: {message}");
                        assert!(message.contains("lease expired"), "{message}");
                        assert_eq!(
                            database.fingerprint().await,
                            before.unwrap(),
                            "a refused batch changed the database"
                        );
                    }
                    Err(error) => panic!("unexpected error: {error}"),
                }
            }
            Step::Release {
                worker,
                count,
                forged,
                stale,
            } => {
                let mut leases: Vec<(JobId, String)> = model.held[worker]
                    .values()
                    .take(count)
                    .map(|job| (job.job_id, job.lease_token.clone()))
                    .collect();
                if forged && let Some(first) = leases.first_mut() {
                    first.1 = "forged".into();
                }
                if stale && let Some(job) = model.stale[worker].last() {
                    leases.push((job.job_id, job.lease_token.clone()));
                }
                let expected: Vec<JobId> = leases
                    .iter()
                    .filter(|(id, token)| {
                        model
                            .leases
                            .get(id)
                            .is_some_and(|lease| lease.worker == worker && &lease.token == token)
                    })
                    .map(|(id, _)| *id)
                    .collect();
                let released = store
                    .release_jobs(&workers[worker], &leases, now)
                    .await
                    .unwrap();
                assert_eq!(released as usize, expected.len(), "jobs handed back");
                for id in expected {
                    model.lose(id);
                }
            }
            Step::Wait { ms } => {
                model.now += ms;
                let expired: Vec<JobId> = model
                    .leases
                    .iter()
                    .filter(|(_, lease)| lease.deadline < model.now)
                    .map(|(id, _)| *id)
                    .collect();
                let requeued = store.requeue_expired(model.now).await.unwrap();
                assert_eq!(
                    requeued,
                    expired.len() as u64,
                    "leases the reaper re-queued"
                );
                for id in expired {
                    model.lose(id);
                }
            }
            Step::Crash => {
                // No graceful close: the pools are dropped with whatever they hold.
                drop(store);
                // Leases live in the process's memory: the new one starts with every open job
                // pending, and finds no row left leased.
                let (reopened, requeued) = database.open().await;
                store = reopened;
                assert_eq!(requeued, 0, "rows left leased after a crash");
                let ids: Vec<JobId> = model.leases.keys().copied().collect();
                for id in ids {
                    model.lose(id);
                }
            }
        }
        check(&store, run_id, &model, &mut last).await;
    }
    // Every lease left runs out, and one worker finishes the run.
    let now = model.now + 2 * LEASE_MS;
    store.requeue_expired(now).await.unwrap();
    let history = finish(&store, run_id, &workers[0], now).await;
    assert_eq!(
        &history, reference,
        "the history differs from a clean run's with the same seed"
    );
    store.close().await;
}

/// A panic's message.
fn panic_text(panic: &Box<dyn std::any::Any + Send>) -> String {
    panic
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "a panic".into())
}

/// Plays `cases` random sequences of steps on `engine`, each on a fresh database, with a fixed
/// seed (every run of the test plays the same sequences); returns the clean run's history.
fn no_job_is_lost_or_counted_twice(engine: Engine, cases: u32) -> RunHistory {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let reference = runtime.block_on(reference_history(engine, dir.path()));
    assert_eq!(reference.run.jobs_done, 40, "the reference run's jobs");
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    let rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut runner = TestRunner::new_with_rng(config, rng);
    runner
        .run(&prop::collection::vec(step(), 1..60), |steps| {
            let case = tempfile::tempdir().unwrap();
            let database = Database::fresh(engine, case.path(), "evolve");
            // A failed assertion is a failed case, which the runner then shrinks to a shortest
            // failing sequence (the proptest build here has no std feature to catch it itself).
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                runtime.block_on(play(&steps, &database, &reference))
            }))
            .map_err(|panic| TestCaseError::fail(panic_text(&panic)))
        })
        .unwrap();
    reference
}

#[test]
fn no_job_is_lost_or_counted_twice_whatever_the_leases_timeouts_and_crashes() {
    no_job_is_lost_or_counted_twice(Engine::Sqlite, 24);
}

#[test]
fn on_postgres_no_job_is_lost_or_counted_twice_whatever_the_leases_timeouts_and_crashes() {
    let postgres = no_job_is_lost_or_counted_twice(Engine::Postgres, 24);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let sqlite = runtime.block_on(reference_history(Engine::Sqlite, dir.path()));
    assert_eq!(
        (postgres.generations, postgres.genomes),
        (sqlite.generations, sqlite.genomes),
        "the clean run's history differs between the engines"
    );
}
