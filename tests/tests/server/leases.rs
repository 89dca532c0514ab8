//! Leases against the real server: the reaper re-queues what a stalled worker held, a late or
//! repeated result never counts twice, and a run with several workers completes exactly.

use super::common;

use std::time::Duration;

use common::*;
use proto::v1 as pb;
use tonic::Code;

#[tokio::test]
async fn a_stalled_workers_jobs_are_reaped_and_its_late_results_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path().join("evolve.db"));
    config.lease_seconds = 10;
    let clock = manual_clock(&mut config);
    let server = TestServer::start(config).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    let run = users
        .create_run(tiny_run(4, 2, 1, 3))
        .await
        .unwrap()
        .into_inner();

    let stalled = register(&mut workers).await;
    // Alone, it gets every job it asks for (see the guided shares in `server/src/store`).
    let held = lease(&mut workers, &stalled, 10).await;
    assert_eq!(held.len(), 4);
    let healthy = register(&mut workers).await;
    assert!(lease(&mut workers, &healthy, 10).await.is_empty());

    // The stalled worker stops heartbeating; the healthy one keeps going.
    clock.advance_ms(10_001);
    let mut reaped = Vec::new();
    for _ in 0..500 {
        reaped = lease(&mut workers, &healthy, 10).await;
        if !reaped.is_empty() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(
        reaped.iter().map(|j| j.job_id).collect::<Vec<_>>(),
        held.iter().map(|j| j.job_id).collect::<Vec<_>>(),
        "the reaper re-queued the stalled worker's jobs"
    );
    let held_ids: Vec<i64> = held.iter().map(|j| j.job_id).collect();
    let heartbeat = workers
        .heartbeat(stalled.heartbeat(&held_ids))
        .await
        .unwrap()
        .into_inner();
    assert!(heartbeat.held_job_ids.is_empty());

    workers
        .submit_results(pb::SubmitResultsRequest {
            worker_id: healthy.id.clone(),
            worker_secret: healthy.secret.clone(),
            results: reaped.iter().map(result_for).collect(),
            lease_max_jobs: 0,
        })
        .await
        .unwrap();
    let late = workers
        .submit_results(pb::SubmitResultsRequest {
            worker_id: stalled.id.clone(),
            worker_secret: stalled.secret.clone(),
            results: held.iter().map(result_for).collect(),
            lease_max_jobs: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(late.code(), Code::FailedPrecondition);
    let again = workers
        .submit_results(pb::SubmitResultsRequest {
            worker_id: healthy.id.clone(),
            worker_secret: healthy.secret.clone(),
            results: reaped.iter().map(result_for).collect(),
            lease_max_jobs: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(again.code(), Code::AlreadyExists);

    let now = users
        .get_run_history(pb::GetRunHistoryRequest {
            run_id: run.run_id,
            include_genomes: false,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let state = now.run.unwrap();
    assert_eq!(
        (state.generation, state.jobs_done, state.jobs_total),
        (1, 4, 8)
    );
    assert_eq!(now.generations.len(), 1);
    let status = users
        .get_status(pb::GetStatusRequest {})
        .await
        .unwrap()
        .into_inner();
    let done: Vec<(String, u64)> = status
        .workers
        .iter()
        .map(|w| (w.worker_id.clone(), w.jobs_done))
        .collect();
    assert!(
        done.contains(&(healthy.id.clone(), 4)) && done.contains(&(stalled.id.clone(), 0)),
        "{done:?}"
    );
    server.stop().await.unwrap();
}

#[tokio::test]
async fn heartbeats_keep_a_lease_alive_past_its_first_deadline() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path().join("evolve.db"));
    config.lease_seconds = 10;
    let clock = manual_clock(&mut config);
    let server = TestServer::start(config).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    users.create_run(tiny_run(4, 1, 1, 3)).await.unwrap();
    let worker = register(&mut workers).await;
    let held = lease(&mut workers, &worker, 2).await;
    let held_ids: Vec<i64> = held.iter().map(|j| j.job_id).collect();
    for _ in 0..5 {
        clock.advance_ms(6_000);
        let beat = workers
            .heartbeat(worker.heartbeat(&held_ids))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(beat.held_job_ids.len(), 2);
    }
    // 30 s after the lease, well past its first deadline: still accepted.
    workers
        .submit_results(pb::SubmitResultsRequest {
            worker_id: worker.id.clone(),
            worker_secret: worker.secret.clone(),
            results: held.iter().map(result_for).collect(),
            lease_max_jobs: 0,
        })
        .await
        .unwrap();
    server.stop().await.unwrap();
}

#[tokio::test]
async fn a_lease_whose_reply_was_lost_expires_while_the_worker_heartbeats() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path().join("evolve.db"));
    config.lease_seconds = 10;
    let clock = manual_clock(&mut config);
    let server = TestServer::start(config).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    users.create_run(tiny_run(2, 1, 1, 3)).await.unwrap();
    let worker = register(&mut workers).await;
    // The worker asks for jobs and the reply never reaches it (a timeout, a reset): the server
    // leased them, the worker holds nothing.
    let lost: Vec<i64> = lease(&mut workers, &worker, 10)
        .await
        .iter()
        .map(|j| j.job_id)
        .collect();
    assert_eq!(lost.len(), 2);
    // It goes on heartbeating every few seconds, naming the jobs it holds: none.
    let mut requeued = Vec::new();
    for _ in 0..100 {
        clock.advance_ms(3_000);
        let beat = workers
            .heartbeat(worker.heartbeat(&[]))
            .await
            .unwrap()
            .into_inner();
        assert!(beat.held_job_ids.is_empty(), "{beat:?}");
        tokio::time::sleep(Duration::from_millis(30)).await;
        requeued = lease(&mut workers, &worker, 10).await;
        if !requeued.is_empty() {
            break;
        }
    }
    // Past the lease's deadline the reaper re-queued the jobs, and they are offered again.
    assert_eq!(requeued.iter().map(|j| j.job_id).collect::<Vec<_>>(), lost);
    workers
        .submit_results(worker.submit(requeued.iter().map(result_for).collect()))
        .await
        .unwrap();
    server.stop().await.unwrap();
}

#[tokio::test]
async fn several_workers_finish_a_run_with_every_job_counted_once() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    let run = users
        .create_run(tiny_run(10, 5, 2, 11))
        .await
        .unwrap()
        .into_inner();
    let mut tasks = Vec::new();
    for _ in 0..4 {
        let mut workers = server.workers().await;
        let mut watcher = server.users().await;
        tasks.push(tokio::spawn(async move {
            let worker = register(&mut workers).await;
            let mut evaluated = 0;
            // Idle answers are normal while another worker finishes a generation.
            for _ in 0..2000 {
                let jobs = lease(&mut workers, &worker, 3).await;
                if jobs.is_empty() {
                    let runs = watcher.list_runs(pb::ListRunsRequest {}).await.unwrap();
                    if runs.into_inner().runs[0].state == pb::RunState::Finished as i32 {
                        break;
                    }
                    tokio::time::sleep(Duration::from_millis(5)).await;
                    continue;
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
                // A repeated submission of the same batch is refused, never counted.
                let repeat = workers
                    .submit_results(pb::SubmitResultsRequest {
                        worker_id: worker.id.clone(),
                        worker_secret: worker.secret.clone(),
                        results: jobs.iter().map(result_for).collect(),
                        lease_max_jobs: 0,
                    })
                    .await
                    .unwrap_err();
                assert_eq!(repeat.code(), Code::AlreadyExists);
            }
            evaluated
        }));
    }
    let mut total = 0;
    for task in tasks {
        total += task.await.unwrap();
    }
    assert_eq!(total, 5 * 10 * 2);
    let finished = users
        .get_run_history(pb::GetRunHistoryRequest {
            run_id: run.run_id,
            include_genomes: true,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let state = finished.run.unwrap();
    assert_eq!(state.state, pb::RunState::Finished as i32);
    assert_eq!((state.jobs_done, state.jobs_total), (100, 100));
    assert_eq!(finished.generations.len(), 5);
    assert!(finished.genomes.iter().all(|g| g.fitness.is_some()));
    server.stop().await.unwrap();
}

#[tokio::test]
async fn a_large_batch_of_expired_results_is_refused_with_a_status_that_arrives() {
    // Every one of 5000 results is stale: the status names a few and counts the rest, so its
    // message stays far below HTTP/2's header limit and the worker gets the status (and can
    // drop the results), not a broken connection it would retry forever.
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path().join("evolve.db"));
    config.lease_seconds = 10;
    let clock = manual_clock(&mut config);
    let server = TestServer::start(config).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    users.create_run(tiny_run(5000, 2, 1, 9)).await.unwrap();
    let worker = register(&mut workers).await;
    let mut held = Vec::new();
    while held.len() < 5000 {
        let jobs = lease(&mut workers, &worker, 1000).await;
        assert!(!jobs.is_empty(), "leased {} of 5000", held.len());
        held.extend(jobs);
    }
    clock.advance_ms(10_001);
    let before = all_runs(&mut users).await;
    let status = workers
        .submit_results(worker.submit(held.iter().map(result_for).collect()))
        .await
        .expect_err("every lease expired");
    assert_eq!(status.code(), Code::FailedPrecondition, "{status:?}");
    assert!(
        status.message().ends_with("; and 4990 more problems"),
        "{}",
        status.message()
    );
    assert!(status.message().len() < 4096, "{}", status.message().len());
    assert_eq!(all_runs(&mut users).await, before, "nothing stored");
    // The connection still serves.
    assert!(
        workers
            .heartbeat(worker.heartbeat(&[]))
            .await
            .unwrap()
            .into_inner()
            .held_job_ids
            .is_empty()
    );
}
