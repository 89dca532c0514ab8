//! The server killed mid-run and restarted on the same database: the run continues where it was,
//! nothing completed is lost or evaluated twice, and the history is the one an uninterrupted run
//! with the same seed produces.

use super::common;

use std::path::Path;

use common::*;
use proto::v1 as pb;

async fn history(server: &TestServer, run_id: i64) -> pb::RunHistory {
    history_with_genomes(&mut server.users().await, run_id).await
}

/// Evaluates `batches` lease-and-submit rounds (or fewer if the queue runs dry), leaving a last
/// lease unsubmitted when `leave_leased` is set.
async fn work_some(server: &TestServer, batches: usize, leave_leased: bool) -> usize {
    let mut workers = server.workers().await;
    let worker = register(&mut workers).await;
    let mut evaluated = 0;
    for _ in 0..batches {
        let jobs = workers
            .lease_jobs(pb::LeaseJobsRequest {
                worker_id: worker.id.clone(),
                worker_secret: worker.secret.clone(),
                max_jobs: 4,
                wait_ms: 0,
            })
            .await
            .unwrap()
            .into_inner()
            .jobs;
        if jobs.is_empty() {
            break;
        }
        evaluated += jobs.len();
        workers
            .submit_results(pb::SubmitResultsRequest {
                worker_id: worker.id.clone(),
                worker_secret: worker.secret.clone(),
                results: jobs.iter().map(result_for).collect(),
                lease_max_jobs: 0,
            })
            .await
            .unwrap();
    }
    if leave_leased {
        workers
            .lease_jobs(pb::LeaseJobsRequest {
                worker_id: worker.id.clone(),
                worker_secret: worker.secret.clone(),
                max_jobs: 3,
                wait_ms: 0,
            })
            .await
            .unwrap();
    }
    evaluated
}

async fn run_to_the_end(db: &Path, interruptions: &[usize]) -> (pb::RunHistory, usize) {
    let mut evaluated = 0;
    let mut run_id = None;
    for &batches in interruptions {
        let server = TestServer::start(test_config(db.to_path_buf())).await;
        if run_id.is_none() {
            let run = server
                .users()
                .await
                .create_run(tiny_run(8, 6, 2, 99))
                .await
                .unwrap();
            run_id = Some(run.into_inner().run_id);
        }
        evaluated += work_some(&server, batches, true).await;
        server.kill().await;
    }
    let server = TestServer::start(test_config(db.to_path_buf())).await;
    let run_id = match run_id {
        Some(id) => id,
        None => {
            server
                .users()
                .await
                .create_run(tiny_run(8, 6, 2, 99))
                .await
                .unwrap()
                .into_inner()
                .run_id
        }
    };
    evaluated += work_some(&server, usize::MAX, false).await;
    let history = history(&server, run_id).await;
    server.stop().await.unwrap();
    (history, evaluated)
}

#[tokio::test]
async fn a_killed_server_resumes_and_the_history_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let (reference, evaluated) = run_to_the_end(&dir.path().join("reference.db"), &[]).await;
    assert_eq!(evaluated, 6 * 8 * 2);
    // Killed at several points: mid-generation, right after one, with jobs leased each time.
    let (resumed, evaluated) =
        run_to_the_end(&dir.path().join("resumed.db"), &[1, 3, 2, 5, 1]).await;
    assert_eq!(
        evaluated,
        6 * 8 * 2,
        "every job evaluated exactly once across the restarts"
    );
    let run = resumed.run.clone().unwrap();
    assert_eq!(run.state, pb::RunState::Finished as i32);
    assert_eq!((run.jobs_done, run.jobs_total), (96, 96));
    assert_eq!(resumed.generations, reference.generations);
    assert_eq!(resumed.genomes, reference.genomes);

    let db = dir.path().join("resumed.db");
    let store = evolve_server::Store::open(&db, 30).await.unwrap();
    assert_eq!(store.integrity_check().await.unwrap(), "ok");
}

async fn run_with_workers(db: &Path, count: usize) -> pb::RunHistory {
    let server = TestServer::start(test_config(db.to_path_buf())).await;
    let run_id = server
        .users()
        .await
        .create_run(tiny_run(8, 6, 2, 99))
        .await
        .unwrap()
        .into_inner()
        .run_id;
    let mut tasks = Vec::new();
    for index in 0..count {
        let mut workers = server.workers().await;
        let mut users = server.users().await;
        tasks.push(tokio::spawn(async move {
            let worker = register(&mut workers).await;
            loop {
                let jobs = workers
                    .lease_jobs(pb::LeaseJobsRequest {
                        worker_id: worker.id.clone(),
                        worker_secret: worker.secret.clone(),
                        max_jobs: 1 + index as u32 % 3,
                        wait_ms: 0,
                    })
                    .await
                    .unwrap()
                    .into_inner()
                    .jobs;
                if jobs.is_empty() {
                    let runs = users
                        .list_runs(pb::ListRunsRequest {})
                        .await
                        .unwrap()
                        .into_inner()
                        .runs;
                    if runs[0].state == pb::RunState::Finished as i32 {
                        return;
                    }
                    tokio::time::sleep(std::time::Duration::from_millis(2)).await;
                    continue;
                }
                // Submit in reverse order, one at a time: arrival order must not matter.
                for job in jobs.iter().rev() {
                    workers
                        .submit_results(pb::SubmitResultsRequest {
                            worker_id: worker.id.clone(),
                            worker_secret: worker.secret.clone(),
                            results: vec![result_for(job)],
                            lease_max_jobs: 0,
                        })
                        .await
                        .unwrap();
                }
            }
        }));
    }
    for task in tasks {
        task.await.unwrap();
    }
    let history = history(&server, run_id).await;
    server.stop().await.unwrap();
    history
}

#[tokio::test]
async fn the_history_is_the_same_with_one_or_four_workers() {
    let dir = tempfile::tempdir().unwrap();
    let one = run_with_workers(&dir.path().join("one.db"), 1).await;
    let four = run_with_workers(&dir.path().join("four.db"), 4).await;
    assert_eq!(
        one.run.as_ref().unwrap().state,
        pb::RunState::Finished as i32
    );
    assert_eq!(one.generations.len(), 6);
    assert_eq!(one.generations, four.generations);
    assert_eq!(one.genomes, four.genomes);
}
