//! Unit tests of `evolve_server::store` with explicit times: leases, the reaper, duplicates, atomic batches.

use evo::run::RunState;
use evo::{Behaviour, JobId, RunId};

use evolve_server::store::{EnginePools, JobCounts, JobResult, LeasedJob, Store, WorkerKey};
use evolve_server::{error::Error, params::RunParams};

const T0: i64 = 1_800_000_000_000;

async fn store_with_run(
    kind: Kind,
    population: u32,
    generations: u32,
    lease_seconds: u32,
) -> (Fixture, Store, RunId) {
    let dir = Fixture::new(kind);
    let store = dir.open(lease_seconds).await;
    let params = small_run(population, generations);
    let (run_id, _) = store.create_run("t", &params, &[], T0).await.unwrap();
    (dir, store, run_id)
}

/// A corner-seek run of one trial per genome and no target fitness.
fn small_run(population: u32, generations: u32) -> RunParams {
    RunParams {
        population,
        generations,
        trials_per_genome: 1,
        target_fitness: None,
        ..RunParams::defaults(Behaviour::CornerSeek)
    }
}

/// The engine a test runs on.
#[derive(Clone, Copy, Debug)]
enum Kind {
    Sqlite,
    Postgres,
}

/// Where a test's store lives: a SQLite file in a temporary folder, or a fresh database on this
/// process's throwaway PostgreSQL cluster.
struct Fixture {
    dir: tempfile::TempDir,
    postgres: Option<String>,
}

impl Fixture {
    fn new(kind: Kind) -> Fixture {
        Fixture {
            dir: tempfile::tempdir().unwrap(),
            postgres: match kind {
                Kind::Sqlite => None,
                Kind::Postgres => Some(testpg::tests().fresh_database()),
            },
        }
    }

    fn sqlite_path(&self) -> std::path::PathBuf {
        self.dir.path().join("s.db")
    }

    async fn open(&self, lease_seconds: u32) -> Store {
        match &self.postgres {
            None => Store::open(&self.sqlite_path(), lease_seconds).await,
            Some(url) => Store::open_postgres(url, lease_seconds).await,
        }
        .unwrap()
    }
}

/// Runs each named test (an `async fn(Kind)`) on both engines.
macro_rules! on_both_engines {
    ($($name:ident),* $(,)?) => {
        mod on_sqlite {
            $(#[tokio::test]
            async fn $name() {
                super::$name(super::Kind::Sqlite).await
            })*
        }
        mod on_postgres {
            $(#[tokio::test]
            async fn $name() {
                super::$name(super::Kind::Postgres).await
            })*
        }
    };
}

on_both_engines!(
    the_reaper_requeues_only_expired_leases,
    heartbeats_extend_leases_and_an_expired_lease_is_refused_before_the_reaper_runs,
    a_batch_with_one_bad_result_stores_nothing,
    leases_never_hand_a_job_out_twice,
    leases_deal_a_generation_in_guided_shares_while_other_workers_are_live,
    a_guided_share_is_at_least_a_job_per_thread,
    every_lease_of_a_previous_process_is_requeued_at_start,
    a_lease_writes_nothing,
    a_run_id_is_never_handed_out_twice,
    idle_registrations_are_retired_and_provenance_is_kept,
    leases_take_the_oldest_pending_jobs_wherever_they_lie,
    a_submission_whose_caller_goes_away_still_ends,
    the_workers_seen_hold_their_own_unexpired_leases,
    a_submission_counts_its_results_for_their_own_runs,
);

/// On PostgreSQL the references written on the hot path are not declared
/// (`migrations/postgres/0002_…`): the integrity check finds one that leads nowhere.
#[tokio::test]
async fn on_postgres_the_integrity_check_finds_a_reference_leading_nowhere() {
    let (_dir, store, run_id) = store_with_run(Kind::Postgres, 4, 2, 10).await;
    assert_eq!(store.integrity_check().await.unwrap(), "ok");
    store
        .raw()
        .await
        .execute_with_i64(
            "UPDATE jobs SET genome_id = genome_id + 1000000 \
             WHERE job_id = (SELECT MIN(job_id) FROM jobs WHERE run_id = $1)",
            run_id.0,
        )
        .await;
    assert_eq!(
        store.integrity_check().await.unwrap(),
        "1 rows whose jobs.genome_id leads nowhere"
    );
}

fn counts(pending: u64, leased: u64, done: u64) -> JobCounts {
    JobCounts {
        pending,
        leased,
        done,
    }
}

fn result(job: &LeasedJob, fitness: f64) -> JobResult {
    JobResult {
        job_id: job.job_id,
        lease_token: job.lease_token.clone(),
        fitness,
        steps: 1,
        termination: "completed".into(),
        foraging: None,
    }
}

/// A submission whose future is dropped partway (its client gone, its RPC cancelled) still runs
/// to its end: its results are stored (or, refused, its leases stand as they were), and no job
/// is lost from the lease book, wherever the drop falls. Each batch completes a generation, so
/// a drop can also fall in the write of the next one.
async fn a_submission_whose_caller_goes_away_still_ends(kind: Kind) {
    let (_dir, store, run_id) = store_with_run(kind, 4, 6, 3600).await;
    let worker = store.register_worker("h", 1, "v", T0).await.unwrap();
    let total = |counts: JobCounts| counts.pending + counts.leased + counts.done;
    for polls in 0..5u64 {
        let jobs = store.lease_jobs(&worker, 4, T0).await.unwrap();
        assert_eq!(jobs.len(), 4, "a generation's jobs at drop {polls}");
        let results: Vec<JobResult> = jobs.iter().map(|job| result(job, 1.0)).collect();
        let done_before = store.job_counts().await.unwrap().done;
        {
            let mut submission = std::pin::pin!(store.submit_results(&worker, &results, T0));
            for _ in 0..1 + polls * 4 {
                if futures_poll_once(submission.as_mut()).await {
                    break;
                }
            }
        }
        // The submission has ended once its results are done and the next generation's jobs
        // are in the book: the counts read the done jobs from the database and the open ones
        // from the book, which the submission fills just after its commit.
        let ended = counts(4, 0, done_before + 4);
        let mut seen = store.job_counts().await.unwrap();
        for _ in 0..500 {
            if seen == ended {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
            seen = store.job_counts().await.unwrap();
        }
        assert_eq!(
            seen, ended,
            "the dropped submission {polls} did not end with its results stored and the next \
             generation open (a job lost or doubled?)"
        );
        assert_eq!(total(seen), 4 * (polls + 2), "jobs at drop {polls}");
    }
    assert_eq!(store.run(run_id).await.unwrap().jobs_done, 20);
}

/// Polls `future` once; true if it finished.
async fn futures_poll_once<F: std::future::Future>(future: std::pin::Pin<&mut F>) -> bool {
    let mut future = Some(future);
    std::future::poll_fn(|context| {
        let ready = future
            .take()
            .is_some_and(|future| future.poll(context).is_ready());
        std::task::Poll::Ready(ready)
    })
    .await
}

/// The status's workers each count the leases they hold whose deadline has not passed, and
/// only theirs.
async fn the_workers_seen_hold_their_own_unexpired_leases(kind: Kind) {
    let (_dir, store, _) = store_with_run(kind, 8, 2, 10).await;
    let first = store.register_worker("a", 1, "v", T0).await.unwrap();
    let second = store.register_worker("b", 1, "v", T0).await.unwrap();
    store.register_worker("c", 1, "v", T0).await.unwrap();
    let first_jobs = store.lease_jobs(&first, 2, T0).await.unwrap().len() as u32;
    let second_jobs = store
        .lease_jobs(&second, 3, T0 + 5_000)
        .await
        .unwrap()
        .len() as u32;
    assert!(
        first_jobs > 0 && second_jobs > 0,
        "leased {first_jobs} and {second_jobs}"
    );
    let held = |seen: Vec<evolve_server::store::WorkerSeen>| -> Vec<(String, u32)> {
        let mut held: Vec<(String, u32)> = seen
            .into_iter()
            .map(|worker| (worker.hostname, worker.jobs_held))
            .collect();
        held.sort();
        held
    };
    let at = |host: &str, jobs: u32| (host.to_owned(), jobs);
    assert_eq!(
        held(store.workers_seen_since(T0, T0 + 5_000).await.unwrap()),
        [at("a", first_jobs), at("b", second_jobs), at("c", 0)]
    );
    // Past the first lease's deadline (the reaper has not run), it no longer counts.
    assert_eq!(
        held(store.workers_seen_since(T0, T0 + 10_001).await.unwrap()),
        [at("a", 0), at("b", second_jobs), at("c", 0)]
    );
}

async fn the_reaper_requeues_only_expired_leases(kind: Kind) {
    let (_dir, store, _) = store_with_run(kind, 4, 2, 10).await;
    let worker = store.register_worker("h", 1, "v", T0).await.unwrap();
    let first = store.lease_jobs(&worker, 2, T0).await.unwrap();
    let second = store.lease_jobs(&worker, 2, T0 + 5_000).await.unwrap();
    assert_eq!((first.len(), second.len()), (2, 2));
    // At T0 + 10 s the first lease is at its deadline, not past it.
    assert_eq!(store.requeue_expired(T0 + 10_000).await.unwrap(), 0);
    assert_eq!(store.requeue_expired(T0 + 10_001).await.unwrap(), 2);
    assert_eq!(store.job_counts().await.unwrap(), counts(2, 2, 0));
    // The re-queued jobs are leased again, with new tokens; the old tokens are refused.
    let again = store.lease_jobs(&worker, 10, T0 + 10_001).await.unwrap();
    assert_eq!(
        again.iter().map(|j| j.job_id).collect::<Vec<_>>(),
        first.iter().map(|j| j.job_id).collect::<Vec<_>>()
    );
    assert_ne!(again[0].lease_token, first[0].lease_token);
    let late = store
        .submit_results(&worker, &[result(&first[0], 1.0)], T0 + 10_002)
        .await;
    assert!(
        matches!(late, Err(Error::FailedPrecondition(ref m)) if m.contains("lease expired")),
        "{late:?}"
    );
    assert_eq!(store.job_counts().await.unwrap(), counts(0, 4, 0));
}

async fn heartbeats_extend_leases_and_an_expired_lease_is_refused_before_the_reaper_runs(
    kind: Kind,
) {
    let (_dir, store, _) = store_with_run(kind, 4, 2, 10).await;
    let worker = store.register_worker("h", 1, "v", T0).await.unwrap();
    let jobs = store.lease_jobs(&worker, 4, T0).await.unwrap();
    let ids: Vec<JobId> = jobs.iter().map(|j| j.job_id).collect();
    let held = store.heartbeat(&worker, &ids, T0 + 9_000).await.unwrap();
    assert_eq!(held, ids);
    // The deadline moved to T0 + 19 s.
    assert_eq!(store.requeue_expired(T0 + 15_000).await.unwrap(), 0);
    store
        .submit_results(&worker, &[result(&jobs[0], 1.0)], T0 + 18_000)
        .await
        .unwrap();
    // Past the deadline, with no reaper pass yet: refused all the same, and nothing stored.
    let late = store
        .submit_results(&worker, &[result(&jobs[1], 1.0)], T0 + 19_001)
        .await;
    assert!(
        matches!(late, Err(Error::FailedPrecondition(_))),
        "{late:?}"
    );
    assert!(
        store
            .heartbeat(&worker, &ids, T0 + 19_001)
            .await
            .unwrap()
            .is_empty()
    );
    assert_eq!(store.job_counts().await.unwrap(), counts(0, 3, 1));
}

async fn a_batch_with_one_bad_result_stores_nothing(kind: Kind) {
    let (_dir, store, run_id) = store_with_run(kind, 4, 2, 10).await;
    let worker = store.register_worker("h", 1, "v", T0).await.unwrap();
    let jobs = store.lease_jobs(&worker, 4, T0).await.unwrap();
    let mut batch: Vec<JobResult> = jobs.iter().map(|j| result(j, 2.0)).collect();
    batch[3].fitness = f64::NAN;
    let error = store.submit_results(&worker, &batch, T0).await.unwrap_err();
    assert!(
        matches!(error, Error::InvalidArgument(ref m) if m.contains(&format!("job {}", jobs[3].job_id))),
        "{error}"
    );
    assert_eq!(store.job_counts().await.unwrap(), counts(0, 4, 0));
    assert_eq!(store.run(run_id).await.unwrap().jobs_done, 0);
    batch[3].fitness = 1.0;
    let outcome = store.submit_results(&worker, &batch, T0).await.unwrap();
    assert_eq!(outcome.accepted, 4);
    // The generation completed: generation 1 exists and is pending.
    assert_eq!(outcome.changes.runs, vec![run_id]);
    let run = store.run(run_id).await.unwrap();
    assert_eq!((run.generation, run.jobs_done, run.jobs_total), (1, 4, 8));
    let again = store
        .submit_results(&worker, &batch[..1], T0)
        .await
        .unwrap_err();
    assert!(
        matches!(again, Error::AlreadyExists(ref m) if m.contains("duplicate submission")),
        "{again}"
    );
    assert_eq!(store.run(run_id).await.unwrap().jobs_done, 4);
}

async fn leases_never_hand_a_job_out_twice(kind: Kind) {
    let (_dir, store, _) = store_with_run(kind, 10, 1, 10).await;
    let a = store.register_worker("a", 1, "v", T0).await.unwrap();
    let b = store.register_worker("b", 1, "v", T0).await.unwrap();
    // Each gets its guided share (a quarter of the 10 open jobs, rounded up), none twice.
    let (x, y) = tokio::join!(store.lease_jobs(&a, 7, T0), store.lease_jobs(&b, 7, T0));
    let (x, y) = (x.unwrap(), y.unwrap());
    assert_eq!((x.len(), y.len()), (3, 3));
    let mut ids: Vec<JobId> = x.iter().chain(&y).map(|j| j.job_id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), 6);
    // b cannot submit a's job even with a's token.
    let stolen = store.submit_results(&b, &[result(&x[0], 1.0)], T0).await;
    assert!(matches!(stolen, Err(Error::FailedPrecondition(_))));
    assert_eq!(
        store
            .release_jobs(
                &a,
                &[
                    (x[0].job_id, x[0].lease_token.clone()),
                    (y[0].job_id, y[0].lease_token.clone()),
                ],
                T0
            )
            .await
            .unwrap(),
        1
    );
    assert_eq!(store.job_counts().await.unwrap().pending, 5);
}

async fn a_submission_counts_its_results_for_their_own_runs(kind: Kind) {
    let (_dir, store, first_run) = store_with_run(kind, 4, 2, 10).await;
    let (second_run, _) = store
        .create_run("u", &small_run(5, 2), &[], T0)
        .await
        .unwrap();
    let a = store.register_worker("a", 1, "v", T0).await.unwrap();
    let mut jobs = Vec::new();
    for _ in 0..9 {
        jobs.extend(store.lease_jobs(&a, 9, T0).await.unwrap());
    }
    assert_eq!(jobs.len(), 9, "both runs' first generations");
    let results: Vec<JobResult> = jobs.iter().map(|job| result(job, 1.0)).collect();
    let outcome = store.submit_results(&a, &results, T0).await.unwrap();
    assert_eq!(outcome.accepted, 9);
    assert_eq!(
        outcome.accepted_per_run,
        vec![(first_run, 4), (second_run, 5)]
    );
    let refused = store.submit_results(&a, &results, T0).await;
    assert!(refused.is_err(), "a duplicate counts for no run");
}

async fn leases_take_the_oldest_pending_jobs_wherever_they_lie(kind: Kind) {
    let (dir, store, _) = store_with_run(kind, 6, 1, 10).await;
    let a = store.register_worker("a", 1, "v", T0).await.unwrap();
    let ids = |jobs: &[LeasedJob]| jobs.iter().map(|j| j.job_id.0).collect::<Vec<_>>();
    let first = store.lease_jobs(&a, 2, T0).await.unwrap();
    let second = store.lease_jobs(&a, 2, T0).await.unwrap();
    assert!(ids(&first)[1] < ids(&second)[0], "oldest first");
    // A released job goes to the next lease before the newer pending ones.
    let released = (first[0].job_id, first[0].lease_token.clone());
    assert_eq!(store.release_jobs(&a, &[released], T0).await.unwrap(), 1);
    let third = store.lease_jobs(&a, 1, T0).await.unwrap();
    assert_eq!(ids(&third), vec![ids(&first)[0]]);
    // A job an earlier version of the store left leased in its row (a hand edit here) is
    // pending again when the store is opened, as is every job leased in memory by the process
    // before, and the oldest is leased first.
    let oldest = ids(&third)[0];
    store
        .raw()
        .await
        .execute_with_i64(
            "UPDATE jobs SET state = 'leased', lease_token = 'old', deadline_unix_ms = 0 \
             WHERE job_id = $1",
            oldest,
        )
        .await;
    store.close().await;
    let store = dir.open(10).await;
    assert_eq!(
        store.requeue_all_leases().await.unwrap(),
        1,
        "the row left leased"
    );
    assert_eq!(store.job_counts().await.unwrap(), counts(6, 0, 0));
    let mut again = Vec::new();
    for _ in 0..6 {
        again.extend(ids(&store.lease_jobs(&a, 6, T0).await.unwrap()));
    }
    assert_eq!(again.len(), 6, "every job once: {again:?}");
    assert_eq!(again[0], oldest, "{again:?}");
    assert_eq!(store.job_counts().await.unwrap(), counts(0, 6, 0));
}

async fn leases_deal_a_generation_in_guided_shares_while_other_workers_are_live(kind: Kind) {
    let (_dir, store, _) = store_with_run(kind, 20, 2, 10).await;
    let a = store.register_worker("a", 1, "v", T0).await.unwrap();
    // Alone, a worker gets what it asks for.
    assert_eq!(store.lease_jobs(&a, 6, T0).await.unwrap().len(), 6);
    // With b live (one thread each): half of a's half of the 20 open jobs, less the 6 it holds.
    let b = store.register_worker("b", 1, "v", T0).await.unwrap();
    assert_eq!(store.lease_jobs(&a, 16, T0).await.unwrap().len(), 0);
    let b_jobs = store.lease_jobs(&b, 16, T0).await.unwrap();
    assert_eq!(b_jobs.len(), 5);
    // b hands in its 5: 15 jobs open, a holds 6 and gets none, b holds none and gets 4.
    let results: Vec<JobResult> = b_jobs.iter().map(|j| result(j, 1.0)).collect();
    let outcome = store.submit_and_lease(&b, &results, 16, T0).await.unwrap();
    assert_eq!(outcome.jobs.len(), 4);
    assert_eq!(store.lease_jobs(&a, 16, T0).await.unwrap().len(), 0);
    // A third worker, holding nothing: its part of the 15 open jobs is a third, half of it 3.
    let d = store.register_worker("d", 1, "v", T0).await.unwrap();
    assert_eq!(store.lease_jobs(&d, 100, T0).await.unwrap().len(), 3);
    // Workers not seen for a lease's time (10 s) no longer count: a, alone again, gets the rest.
    let later = T0 + 10_001;
    let rest = store.lease_jobs(&a, 100, later).await.unwrap();
    assert_eq!(rest.len(), 20 - 6 - 5 - 4 - 3);
    // An unknown worker gets nothing (and an error).
    let unknown = WorkerKey::new("w-unknown", "secret");
    assert!(store.lease_jobs(&unknown, 1, later).await.is_err());
    // A known id with another secret is no better.
    let impostor = WorkerKey::new(a.id.clone(), "not its secret");
    assert!(matches!(
        store.lease_jobs(&impostor, 1, later).await,
        Err(Error::NotFound(_))
    ));
}

async fn a_guided_share_is_at_least_a_job_per_thread(kind: Kind) {
    let (_dir, store, _) = store_with_run(kind, 20, 2, 10).await;
    let a = store.register_worker("a", 1, "v", T0).await.unwrap();
    assert_eq!(store.lease_jobs(&a, 4, T0).await.unwrap().len(), 4);
    let b = store.register_worker("b", 8, "v", T0).await.unwrap();
    let c = store.register_worker("c", 8, "v", T0).await.unwrap();
    // Half of b's part of the 20 open jobs is 5, but b has 8 threads to keep busy.
    assert_eq!(store.lease_jobs(&b, 16, T0).await.unwrap().len(), 8);
    assert_eq!(store.lease_jobs(&c, 16, T0).await.unwrap().len(), 8);
    assert_eq!(store.job_counts().await.unwrap(), counts(0, 20, 0));
}

async fn every_lease_of_a_previous_process_is_requeued_at_start(kind: Kind) {
    let (_dir, store, _) = store_with_run(kind, 4, 1, 3600).await;
    let worker = store.register_worker("h", 1, "v", T0).await.unwrap();
    store.lease_jobs(&worker, 3, T0).await.unwrap();
    assert_eq!(store.requeue_all_leases().await.unwrap(), 3);
    assert_eq!(store.job_counts().await.unwrap(), counts(4, 0, 0));
}

#[tokio::test]
async fn every_connection_plans_its_statements_once() {
    let (_dir, store, _) = store_with_run(Kind::Sqlite, 4, 2, 10).await;
    for pool in store.sqlite_pools() {
        let mut conn = pool.acquire().await.unwrap();
        let (code, setting) = evolve_server::store::sqlite::query_planner_stability(&mut conn, -1)
            .await
            .unwrap();
        assert_eq!((code, setting), (libsqlite3_sys::SQLITE_OK, 1));
    }
}

/// A starting server reads the pending jobs through the open generations by index: its cost
/// follows the open generations, not every job the store ever held (the jobs have no state
/// index but for the leased ones).
#[tokio::test]
async fn the_pending_jobs_are_read_through_the_open_generations_never_by_a_scan() {
    let (_dir, store, _) = store_with_run(Kind::Sqlite, 4, 2, 10).await;
    let rows = sqlx::query(sqlx::AssertSqlSafe(format!(
        "EXPLAIN QUERY PLAN {}",
        evolve_server::store::sqlite::PENDING_JOBS
    )))
    .fetch_all(store.sqlite_pools()[0])
    .await
    .unwrap();
    // EXPLAIN QUERY PLAN's rows: id, parent, unused, detail.
    let plan: Vec<String> = rows
        .iter()
        .map(|row| sqlx::Row::get::<String, _>(row, 3))
        .collect();
    assert!(
        plan.iter().any(|step| step.contains("generations_open")),
        "{plan:?}"
    );
    assert!(
        plan.iter().all(|step| !step.starts_with("SCAN j")),
        "the jobs are scanned: {plan:?}"
    );
    let indexes: Vec<String> = sqlx::query_scalar(
        "SELECT name FROM sqlite_master WHERE type = 'index' AND tbl_name = 'jobs' ORDER BY name",
    )
    .fetch_all(store.sqlite_pools()[0])
    .await
    .unwrap();
    assert_eq!(indexes, ["jobs_leased", "sqlite_autoindex_jobs_1"]);
}

async fn a_lease_writes_nothing(kind: Kind) {
    let (_dir, store, _) = store_with_run(kind, 2, 2, 10).await;
    let worker = store.register_worker("h", 1, "v", T0).await.unwrap();
    let seen = |store: Store, worker: WorkerKey| async move {
        store
            .raw()
            .await
            .i64_of_text(
                "SELECT last_seen_unix_ms FROM workers WHERE worker_id = $1",
                &worker.id,
            )
            .await
    };
    let leased = store.lease_jobs(&worker, 10, T0 + 1).await.unwrap();
    assert_eq!(leased.len(), 2);
    assert!(
        store
            .lease_jobs(&worker, 10, T0 + 2)
            .await
            .unwrap()
            .is_empty()
    );
    // The leases are in the lease book; the worker's row is as it registered.
    assert_eq!(store.job_counts().await.unwrap(), counts(0, 2, 0));
    assert_eq!(seen(store.clone(), worker.clone()).await, T0);
    // A submission marks it seen.
    store
        .submit_results(&worker, &[result(&leased[0], 1.0)], T0 + 3)
        .await
        .unwrap();
    assert_eq!(seen(store.clone(), worker.clone()).await, T0 + 3);
}

#[tokio::test]
async fn an_unknown_run_state_in_the_store_is_an_error_not_a_running_run() {
    let (_dir, store, run_id) = store_with_run(Kind::Sqlite, 4, 2, 10).await;
    assert_eq!(store.run(run_id).await.unwrap().state, RunState::Running);
    // Only a store written by something else can hold such a text: the schema's CHECK refuses it.
    let mut conn = store.sqlite_pools()[0].acquire().await.unwrap();
    sqlx::query("PRAGMA ignore_check_constraints = ON")
        .execute(&mut *conn)
        .await
        .unwrap();
    sqlx::query("UPDATE runs SET state = 'runing' WHERE run_id = $1")
        .bind(run_id.0)
        .execute(&mut *conn)
        .await
        .unwrap();
    sqlx::query("PRAGMA ignore_check_constraints = OFF")
        .execute(&mut *conn)
        .await
        .unwrap();
    drop(conn);
    match store.run(run_id).await {
        Err(Error::Corrupt(message)) => assert!(message.contains("\"runing\""), "{message}"),
        other => panic!("expected a corrupt-store error, got {other:?}"),
    }
}

async fn a_run_id_is_never_handed_out_twice(kind: Kind) {
    let (_dir, store, first) = store_with_run(kind, 4, 2, 10).await;
    // The newest run's rows gone (as a hand edit, or a restore of an older copy of the file,
    // would leave them): the next run still gets an id never used before.
    for table in ["jobs", "genomes", "generations", "runs"] {
        store
            .raw()
            .await
            .execute_with_i64(&format!("DELETE FROM {table} WHERE run_id = $1"), first.0)
            .await;
    }
    let (next, _) = store
        .create_run("again", &small_run(4, 2), &[], T0)
        .await
        .unwrap();
    assert!(next.0 > first.0, "run id {next} reused");
}

#[tokio::test]
async fn a_corrupt_page_is_refused_when_the_store_opens() {
    let (dir, store, _) = store_with_run(Kind::Sqlite, 200, 2, 10).await;
    store.checkpoint().await.unwrap();
    store.close().await;
    let path = dir.sqlite_path();
    let mut bytes = std::fs::read(&path).unwrap();
    assert!(bytes.len() > 4 * 4096, "{} bytes", bytes.len());
    // Page 3 onwards (past the schema's first page) overwritten with garbage.
    for byte in &mut bytes[2 * 4096..4 * 4096] {
        *byte = 0xA5;
    }
    std::fs::write(&path, &bytes).unwrap();
    let _ = std::fs::remove_file(path.with_extension("db-wal"));
    let _ = std::fs::remove_file(path.with_extension("db-shm"));
    let error = Store::open(&path, 10).await.unwrap_err();
    assert!(matches!(error, Error::Corrupt(_)), "{error:?}");
    assert!(error.to_string().contains("quick check"), "{error}");
}

async fn idle_registrations_are_retired_and_provenance_is_kept(kind: Kind) {
    use evolve_server::store::{RetiredWorkers, WORKER_RETENTION_MS};
    let (_dir, store, _) = store_with_run(kind, 4, 2, 10).await;
    let evaluated = store.register_worker("h", 1, "v", T0).await.unwrap();
    let idle = store.register_worker("h", 1, "v", T0).await.unwrap();
    let holding = store.register_worker("h", 1, "v", T0).await.unwrap();
    let done = store.lease_jobs(&evaluated, 1, T0).await.unwrap();
    store
        .submit_results(&evaluated, &[result(&done[0], 1.0)], T0)
        .await
        .unwrap();
    let held = store.lease_jobs(&holding, 1, T0).await.unwrap();
    assert_eq!(held.len(), 1);
    let workers = |store: Store| async move {
        store
            .raw()
            .await
            .text_bool_rows(
                "SELECT worker_id, secret_sha256 IS NOT NULL FROM workers ORDER BY worker_id",
            )
            .await
    };
    let everyone = workers(store.clone()).await;

    // Within the retention nothing changes.
    let within = T0 + WORKER_RETENTION_MS;
    assert_eq!(
        store.retire_idle_workers(within).await.unwrap(),
        RetiredWorkers::default()
    );
    assert_eq!(workers(store.clone()).await, everyone);

    // Past it: the idle registration goes, the one that evaluated a job stays without its
    // secret, and the one still holding a lease (however stale) is left to the reaper.
    let past = within + 1;
    assert_eq!(
        store.retire_idle_workers(past).await.unwrap(),
        RetiredWorkers {
            deleted: 1,
            revoked: 1
        }
    );
    let mut expected: Vec<(String, bool)> =
        vec![(evaluated.id.clone(), false), (holding.id.clone(), true)];
    expected.sort();
    assert_eq!(workers(store.clone()).await, expected);
    assert!(everyone.iter().any(|(id, _)| *id == idle.id));
    // A retired id is unknown to every worker call; registering again works.
    assert!(matches!(
        store.heartbeat(&evaluated, &[], past).await,
        Err(Error::NotFound(_))
    ));
    assert!(matches!(
        store.lease_jobs(&idle, 1, past).await,
        Err(Error::NotFound(_))
    ));
    let again = store.register_worker("h", 1, "v", past).await.unwrap();
    assert!(store.heartbeat(&again, &[], past).await.is_ok());
    // The done job still names the worker that evaluated it.
    let named = store
        .raw()
        .await
        .text_of_i64(
            "SELECT worker_id FROM jobs WHERE job_id = $1",
            done[0].job_id.0,
        )
        .await;
    assert_eq!(named, evaluated.id);
}

/// Reads and writes behind the store's back, on whichever engine it runs (a test's own SQL).
enum Raw {
    Sqlite(sqlx::SqlitePool),
    Postgres(sqlx::PgPool),
}

/// The store's pools, as the tests here reach them.
trait BehindTheStore {
    /// SQLite's writer, reader and checkpointer pools (panics on PostgreSQL).
    fn sqlite_pools(&self) -> [&sqlx::SqlitePool; 3];
    /// The writer's pool, on whichever engine.
    async fn raw(&self) -> Raw;
}

impl BehindTheStore for Store {
    fn sqlite_pools(&self) -> [&sqlx::SqlitePool; 3] {
        match self.engine_pools() {
            EnginePools::Sqlite {
                writer,
                reader,
                checkpointer,
            } => [writer, reader, checkpointer],
            EnginePools::Postgres { .. } => panic!("a SQLite test on a PostgreSQL store"),
        }
    }

    async fn raw(&self) -> Raw {
        match self.engine_pools() {
            EnginePools::Sqlite { writer, .. } => Raw::Sqlite(writer.clone()),
            EnginePools::Postgres { writer, .. } => Raw::Postgres(writer.clone()),
        }
    }
}

impl Raw {
    async fn i64_of_text(&self, sql: &'static str, bind: &str) -> i64 {
        match self {
            Raw::Sqlite(pool) => {
                sqlx::query_scalar(sql)
                    .bind(bind.to_owned())
                    .fetch_one(pool)
                    .await
            }
            Raw::Postgres(pool) => {
                sqlx::query_scalar(sql)
                    .bind(bind.to_owned())
                    .fetch_one(pool)
                    .await
            }
        }
        .unwrap()
    }

    async fn text_of_i64(&self, sql: &'static str, bind: i64) -> String {
        match self {
            Raw::Sqlite(pool) => sqlx::query_scalar(sql).bind(bind).fetch_one(pool).await,
            Raw::Postgres(pool) => sqlx::query_scalar(sql).bind(bind).fetch_one(pool).await,
        }
        .unwrap()
    }

    async fn execute_with_i64(&self, sql: &str, bind: i64) {
        let sql = sqlx::AssertSqlSafe(sql.to_owned());
        match self {
            Raw::Sqlite(pool) => sqlx::query(sql).bind(bind).execute(pool).await.map(drop),
            Raw::Postgres(pool) => sqlx::query(sql).bind(bind).execute(pool).await.map(drop),
        }
        .unwrap()
    }

    async fn text_bool_rows(&self, sql: &'static str) -> Vec<(String, bool)> {
        match self {
            Raw::Sqlite(pool) => sqlx::query_as(sql).fetch_all(pool).await,
            Raw::Postgres(pool) => sqlx::query_as(sql).fetch_all(pool).await,
        }
        .unwrap()
    }
}
