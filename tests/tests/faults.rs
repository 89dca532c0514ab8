//! Fault injection with real processes: the same run seed gives the identical stored history
//! (every genome's weights and fitness, every job's seed and fitness, the best genome) with 1, 2
//! and 4 workers and under repeated SIGKILLs of workers and of the server; a stalled worker
//! (SIGSTOP) loses its leases, which are re-queued, and its late results are refused; a result
//! submitted after its lease expired is refused with FAILED_PRECONDITION and nothing is stored.
//! Every run ends complete, with each job done once and the database passing
//! `PRAGMA integrity_check`. On a PostgreSQL store the history is the same, bit for bit, as on
//! SQLite, with 1 and 3 workers and under the same SIGKILLs.

use std::time::Duration;

use evolve_tests::{
    History, ServerOptions, ServerProcess, Store, WorkerProcess, check_jobs_and_fitness,
    create_run, run_status, small_run, wait_finished, wait_for, wait_jobs_done,
};
use proto::v1::{
    Behaviour, Genome, GetBestGenomeRequest, GetStatusRequest, JobResult, LeaseJobsRequest,
    RegisterRequest, RunParameters, SubmitResultsRequest,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tonic::Code;

const POPULATION: u32 = 16;
const GENERATIONS: u32 = 6;
const TRIALS: u32 = 2;
const TOTAL_JOBS: u64 = (POPULATION * GENERATIONS * TRIALS) as u64;

fn parameters() -> RunParameters {
    small_run(
        Behaviour::WallSeek,
        POPULATION,
        GENERATIONS,
        TRIALS,
        3000,
        0x5eed,
    )
}

/// What a finished run left behind, for comparison.
#[derive(Debug, PartialEq)]
struct Outcome {
    history: History,
    best_weights: Vec<u64>,
    best_fitness: Option<u64>,
    best_place: (u32, u32),
}

fn best_of(genome: &Genome) -> (Vec<u64>, Option<u64>, (u32, u32)) {
    (
        genome.weights.iter().map(|w| w.to_bits()).collect(),
        genome.fitness.map(f64::to_bits),
        (genome.generation, genome.index),
    )
}

async fn finish_and_collect(server: &ServerProcess, run_id: i64) -> Outcome {
    let config = server.client_config();
    let finished = wait_finished(&config, run_id, Duration::from_secs(120))
        .await
        .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.log()));
    assert_eq!(
        finished.jobs_done, TOTAL_JOBS,
        "no job counted twice or lost"
    );
    let mut client = server.user_client().await.expect("client");
    let best = client
        .get_best_genome(GetBestGenomeRequest {
            behaviour: Behaviour::WallSeek as i32,
            run_id,
        })
        .await
        .expect("best genome")
        .into_inner();
    let store = server.store().await.expect("store");
    let jobs = store.jobs(run_id).await.expect("jobs");
    let genomes = store.genomes(run_id).await.expect("genomes");
    let count = check_jobs_and_fitness(&jobs, &genomes, i64::from(TRIALS)).expect("bookkeeping");
    assert_eq!(count as u64, TOTAL_JOBS);
    assert_eq!(
        store.integrity_check().await.expect("integrity check"),
        "ok"
    );
    let history = store.history(run_id).await.expect("history");
    store.close().await;
    let (best_weights, best_fitness, best_place) = best_of(&best);
    Outcome {
        history,
        best_weights,
        best_fitness,
        best_place,
    }
}

/// Where a run's state lives: a SQLite file, or a fresh PostgreSQL database.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    Sqlite,
    Postgres,
}

impl Engine {
    fn options(self) -> ServerOptions {
        ServerOptions {
            postgres: (self == Engine::Postgres).then(|| testpg::tests().fresh_database()),
            ..ServerOptions::default()
        }
    }
}

/// Runs the reference parameters on `workers` workers, undisturbed.
async fn undisturbed(workers: usize, engine: Engine) -> Outcome {
    let dir = tempfile::tempdir().expect("temp dir");
    let server = ServerProcess::start(dir.path(), engine.options())
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    let run = create_run(&mut client, "reference", parameters())
        .await
        .expect("run");
    let mut processes: Vec<WorkerProcess> = (0..workers)
        .map(|i| {
            WorkerProcess::start(&server, 1, dir.path().join(format!("worker{i}.log")))
                .expect("worker")
        })
        .collect();
    let outcome = finish_and_collect(&server, run.run_id).await;
    for worker in &mut processes {
        worker.stop_cleanly().await;
    }
    outcome
}

/// Runs the reference parameters on two workers while SIGKILLing workers and the server at
/// seeded random points; returns the outcome and the number of kills.
async fn under_fire(seed: u64, engine: Engine) -> (Outcome, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dir = tempfile::tempdir().expect("temp dir");
    let options = ServerOptions {
        lease_seconds: 1,
        ..engine.options()
    };
    let mut server = ServerProcess::start(dir.path(), options)
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    let run = create_run(&mut client, "under fire", parameters())
        .await
        .expect("run");
    drop(client);
    let mut spawned = 0;
    let mut spawn = |server: &ServerProcess| {
        spawned += 1;
        WorkerProcess::start(server, 1, dir.path().join(format!("worker{spawned}.log")))
            .expect("worker")
    };
    let mut workers = vec![spawn(&server), spawn(&server)];
    let config = server.client_config();
    let mut kills = 0;
    let mut threshold = 0;
    for round in 0..6 {
        threshold += rng.random_range(8..24);
        let progress = wait_jobs_done(&config, run.run_id, threshold, Duration::from_secs(60))
            .await
            .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.log()));
        if progress.jobs_done >= TOTAL_JOBS {
            break;
        }
        if round % 2 == 0 {
            let victim = rng.random_range(0..workers.len());
            workers[victim].kill9();
            workers[victim] = spawn(&server);
        } else {
            server.kill9();
            tokio::time::sleep(Duration::from_millis(rng.random_range(0..400))).await;
            server.restart().await.expect("server restarts");
        }
        kills += 1;
    }
    let outcome = finish_and_collect(&server, run.run_id).await;
    for worker in &mut workers {
        worker.stop_cleanly().await;
    }
    (outcome, kills)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_history_is_identical_whatever_the_workers_and_the_crashes() {
    let reference = undisturbed(1, Engine::Sqlite).await;
    assert_eq!(
        reference.history.genomes.len() as u32,
        POPULATION * GENERATIONS
    );
    let two = undisturbed(2, Engine::Sqlite).await;
    assert!(two == reference, "2 workers changed the history");
    let four = undisturbed(4, Engine::Sqlite).await;
    assert!(four == reference, "4 workers changed the history");
    let (crashed, kills) = under_fire(17, Engine::Sqlite).await;
    assert_same_history(&crashed, kills, &reference);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_postgres_the_history_is_sqlites_whatever_the_workers_and_the_crashes() {
    let reference = undisturbed(1, Engine::Sqlite).await;
    let one = undisturbed(1, Engine::Postgres).await;
    assert!(one == reference, "PostgreSQL changed the history");
    let three = undisturbed(3, Engine::Postgres).await;
    assert!(
        three == reference,
        "3 workers on PostgreSQL changed the history"
    );
    let (crashed, kills) = under_fire(23, Engine::Postgres).await;
    assert_same_history(&crashed, kills, &reference);
}

/// Panics unless a run under `kills` crashes (at least 4) left the reference's history.
fn assert_same_history(crashed: &Outcome, kills: usize, reference: &Outcome) {
    assert!(
        kills >= 4,
        "only {kills} kills landed before the run finished"
    );
    if crashed != reference {
        let first = crashed
            .history
            .genomes
            .iter()
            .zip(&reference.history.genomes)
            .position(|(a, b)| a != b);
        panic!("crashes changed the history (first differing genome: {first:?})");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_worker_loses_its_leases_and_its_late_results_are_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let options = ServerOptions {
        lease_seconds: 2,
        ..ServerOptions::default()
    };
    let server = ServerProcess::start(dir.path(), options)
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    let parameters = small_run(Behaviour::WallSeek, 12, 3, 1, 3000, 4);
    let run = create_run(&mut client, "stall", parameters)
        .await
        .expect("run");
    let config = server.client_config();

    // The staller starts alone and is stopped while it holds leased jobs (two at most, so that
    // others are left pending).
    let staller = WorkerProcess::start_with(
        &server,
        1,
        dir.path().join("staller.log"),
        &["--batch", "2"],
    )
    .expect("worker");
    let mut held = 0;
    for _ in 0..20 {
        wait_jobs_done(&config, run.run_id, 1, Duration::from_secs(30))
            .await
            .expect("progress");
        staller.pause();
        let status = client
            .get_status(GetStatusRequest {})
            .await
            .expect("status")
            .into_inner();
        held = status.workers.iter().map(|w| w.jobs_held).sum::<u32>();
        // Caught holding jobs with others of its generation still pending (not at the end of a
        // generation, where the next one waits for the held jobs).
        let pending = status
            .runs
            .iter()
            .find(|r| r.run_id == run.run_id)
            .map_or(0, |r| {
                r.generation_jobs_total
                    .saturating_sub(r.generation_jobs_done + u64::from(held))
            });
        if held > 0 && pending > 0 {
            break;
        }
        held = 0;
        staller.resume();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(
        held > 0,
        "the staller was never caught holding a job with others pending"
    );
    let done_at_stall = run_status(&config, run.run_id)
        .await
        .expect("status")
        .jobs_done;

    // A client that leases a job and submits only after the lease expired.
    let mut late = config.worker_client().await.expect("worker client");
    let registration = late
        .register(RegisterRequest {
            hostname: "late".into(),
            threads: 1,
            version: "test".into(),
        })
        .await
        .expect("register")
        .into_inner();
    let leased = late
        .lease_jobs(LeaseJobsRequest {
            worker_id: registration.worker_id.clone(),
            max_jobs: 1,
            wait_ms: 0,
            worker_secret: registration.worker_secret.clone(),
        })
        .await
        .expect("lease")
        .into_inner();
    let job = leased.jobs.first().expect("a pending job").clone();
    tokio::time::sleep(Duration::from_millis(2600)).await;

    // The leases of both have expired; a healthy worker takes over and finishes the run.
    let mut healthy =
        WorkerProcess::start(&server, 2, dir.path().join("healthy.log")).expect("worker");
    let late_result = JobResult {
        job_id: job.job_id,
        lease_token: job.lease_token.clone(),
        fitness: 1.0,
        steps: 1,
        termination: "completed".into(),
        foraging: None,
    };
    let refused = late
        .submit_results(SubmitResultsRequest {
            worker_id: registration.worker_id.clone(),
            results: vec![late_result],
            lease_max_jobs: 0,
            worker_secret: registration.worker_secret.clone(),
        })
        .await
        .expect_err("a result after the lease expired is refused");
    assert_eq!(refused.code(), Code::FailedPrecondition, "{refused:?}");

    wait_finished(&config, run.run_id, Duration::from_secs(90))
        .await
        .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.log()));
    assert!(done_at_stall < 36);

    // The staller wakes up: whatever it finished or still holds is refused or dropped.
    staller.resume();
    let log = wait_for(
        "the staller to drop its stale jobs",
        Duration::from_secs(20),
        || async {
            let log = staller.log();
            log.contains("dropping").then_some(log)
        },
    )
    .await
    .unwrap_or_else(|e| panic!("{e}; staller log:\n{}", staller.log()));
    assert!(!log.contains("panicked"), "{log}");

    let store = Store::open(&server.db_path).await.expect("store");
    let jobs = store.jobs(run.run_id).await.expect("jobs");
    let genomes = store.genomes(run.run_id).await.expect("genomes");
    assert_eq!(
        check_jobs_and_fitness(&jobs, &genomes, 1).expect("bookkeeping"),
        36
    );
    let late_job = jobs
        .iter()
        .find(|j| j.job_id == job.job_id)
        .expect("the late job");
    assert_ne!(
        late_job.fitness,
        Some(1.0),
        "the late result was not stored"
    );
    assert_eq!(
        run_status(&config, run.run_id)
            .await
            .expect("status")
            .jobs_done,
        36
    );
    assert_eq!(store.integrity_check().await.expect("integrity"), "ok");
    store.close().await;
    let status = healthy
        .terminate(Duration::from_secs(20))
        .await
        .expect("worker exits");
    assert!(status.success());
    let mut staller = staller;
    staller.stop_cleanly().await;
}
