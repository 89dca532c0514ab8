//! Fewer calls per job: a `LeaseJobs` call may wait at the server for the next job (a long poll),
//! and a submission may lease the next batch in its own transaction, including the jobs of the
//! generation it completes. A refused submission leases nothing.

use super::common;

use std::time::Duration;

use common::*;
use proto::v1::{self as pb, worker_service_client::WorkerServiceClient};
use tonic::{Code, transport::Channel};

type Workers = WorkerServiceClient<Channel>;

fn lease_request(worker: &TestWorker, max_jobs: u32, wait_ms: u32) -> pb::LeaseJobsRequest {
    pb::LeaseJobsRequest {
        worker_id: worker.id.clone(),
        worker_secret: worker.secret.clone(),
        max_jobs,
        wait_ms,
    }
}

/// Leases at once (no wait); the jobs.
async fn lease(workers: &mut Workers, worker: &TestWorker, max_jobs: u32) -> Vec<pb::Job> {
    workers
        .lease_jobs(lease_request(worker, max_jobs, 0))
        .await
        .unwrap()
        .into_inner()
        .jobs
}

/// Submits `results`, leasing up to `lease_max_jobs` with them.
async fn submit(
    workers: &mut Workers,
    worker: &TestWorker,
    results: Vec<pb::JobResult>,
    lease_max_jobs: u32,
) -> Result<pb::SubmitResultsResponse, tonic::Status> {
    workers
        .submit_results(pb::SubmitResultsRequest {
            worker_id: worker.id.clone(),
            worker_secret: worker.secret.clone(),
            results,
            lease_max_jobs,
        })
        .await
        .map(tonic::Response::into_inner)
}

fn results_for(jobs: &[pb::Job]) -> Vec<pb::JobResult> {
    jobs.iter().map(result_for).collect()
}

#[tokio::test]
async fn a_held_lease_gets_the_next_generation_the_moment_it_exists() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    users.create_run(tiny_run(4, 3, 1, 5)).await.unwrap();
    let busy = register(&mut workers).await;
    let generation_0 = lease(&mut workers, &busy, 10).await;
    assert_eq!(generation_0.len(), 4);
    let idle = register(&mut workers).await;

    // Nothing is pending: a short wait ends empty, with the usual advice to ask again later.
    let empty = workers
        .lease_jobs(lease_request(&idle, 10, 200))
        .await
        .unwrap()
        .into_inner();
    assert!(empty.jobs.is_empty());
    assert_eq!(empty.retry_after_ms, 500);

    // A long wait is still held when the busy worker submits generation 0 ...
    let mut held_client = server.workers().await;
    let idle_id = idle.clone();
    let held = tokio::spawn(async move {
        held_client
            .lease_jobs(lease_request(&idle_id, 10, 5000))
            .await
            .map(|response| response.into_inner())
    });
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(!held.is_finished(), "the server answered before the wait");
    submit(&mut workers, &busy, results_for(&generation_0), 0)
        .await
        .unwrap();
    // ... and then gets generation 1's first job: with two workers live, its guided share of
    // the 4 new jobs is a quarter.
    let generation_1 = held.await.unwrap().unwrap().jobs;
    assert_eq!(generation_1.len(), 1);
    let newest_of_0 = generation_0.iter().map(|j| j.job_id).max().unwrap();
    assert!(generation_1.iter().all(|job| job.job_id > newest_of_0));
}

#[tokio::test]
async fn a_submission_leases_the_generation_it_completes() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    users.create_run(tiny_run(4, 3, 2, 6)).await.unwrap();
    let worker = register(&mut workers).await;
    let first = lease(&mut workers, &worker, 5).await;
    assert_eq!(first.len(), 5);
    // Results for 5 of generation 0's 8 jobs, and a lease of up to 5 more: the other 3.
    let response = submit(&mut workers, &worker, results_for(&first), 5)
        .await
        .unwrap();
    assert_eq!(response.accepted, 5);
    assert_eq!(response.jobs.len(), 3);
    // Their results complete generation 0; the same call leases generation 1's first jobs.
    let response = submit(&mut workers, &worker, results_for(&response.jobs), 6)
        .await
        .unwrap();
    assert_eq!(response.accepted, 3);
    assert_eq!(response.jobs.len(), 6);
    let run = users
        .get_status(pb::GetStatusRequest {})
        .await
        .unwrap()
        .into_inner()
        .runs
        .remove(0);
    assert_eq!(run.generation, 1);
    // The leased jobs are this worker's: their results are accepted.
    let response = submit(&mut workers, &worker, results_for(&response.jobs), 0)
        .await
        .unwrap();
    assert_eq!(response.accepted, 6);
    assert!(response.jobs.is_empty());
}

#[tokio::test]
async fn a_refused_submission_leases_nothing_and_an_unknown_worker_is_not_found() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    users.create_run(tiny_run(8, 2, 1, 7)).await.unwrap();
    let worker = register(&mut workers).await;
    let jobs = lease(&mut workers, &worker, 4).await;
    assert_eq!(jobs.len(), 4);
    let mut results = results_for(&jobs);
    results[2].lease_token = "not-the-token".into();
    let error = workers
        .submit_results(pb::SubmitResultsRequest {
            worker_id: worker.id.clone(),
            worker_secret: worker.secret.clone(),
            results,
            lease_max_jobs: 4,
        })
        .await
        .unwrap_err();
    assert_eq!(error.code(), Code::FailedPrecondition, "{error:?}");
    assert!(error.message().contains(&format!("job {}", jobs[2].job_id)));
    // The 4 jobs still pending were not leased by the refused call: of the generation's 8 jobs
    // the worker holds its 4.
    let every_job: Vec<i64> = (1..=8).collect();
    let held = workers
        .heartbeat(worker.heartbeat(&every_job))
        .await
        .unwrap()
        .into_inner()
        .held_job_ids;
    assert_eq!(held, jobs.iter().map(|j| j.job_id).collect::<Vec<_>>());
    // The good results of the refused batch were not stored either: they are accepted now.
    let response = submit(&mut workers, &worker, results_for(&jobs), 0)
        .await
        .unwrap();
    assert_eq!(response.accepted, 4);

    let error = workers
        .lease_jobs(lease_request(
            &TestWorker {
                id: "w-nobody".into(),
                secret: worker.secret.clone(),
            },
            1,
            5000,
        ))
        .await
        .unwrap_err();
    assert_eq!(error.code(), Code::NotFound);
}
