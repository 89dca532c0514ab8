//! The server killed mid-run and restarted on the same database: the run continues where it was,
//! nothing completed is lost or evaluated twice, and the history is the one an uninterrupted run
//! with the same seed produces.

mod common;

use std::path::Path;

use common::*;
use proto::v1 as pb;

async fn history(server: &TestServer, run_id: i64) -> pb::RunHistory {
    server
        .users()
        .await
        .get_run_history(pb::GetRunHistoryRequest {
            run_id,
            include_genomes: true,
        })
        .await
        .unwrap()
        .into_inner()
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
                worker_id: worker.clone(),
                max_jobs: 4,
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
                worker_id: worker.clone(),
                results: jobs.iter().map(result_for).collect(),
            })
            .await
            .unwrap();
    }
    if leave_leased {
        workers
            .lease_jobs(pb::LeaseJobsRequest {
                worker_id: worker.clone(),
                max_jobs: 3,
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
