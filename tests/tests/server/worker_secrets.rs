//! Worker identity against the real server: a worker id (which `GetStatus` lists) without its
//! registration's secret can neither heartbeat, lease, submit nor hand back; a hand-back needs
//! the lease token; a worker's declared threads are bounded; and the worker and admin tokens
//! each open only their own service.

use super::common;

use common::*;
use proto::v1::{
    self as pb, user_service_client::UserServiceClient, worker_service_client::WorkerServiceClient,
};
use tonic::{Code, Request};

fn with_token<T>(message: T, token: &str) -> Request<T> {
    let mut request = Request::new(message);
    request
        .metadata_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    request
}

#[tokio::test]
async fn a_worker_id_from_the_status_does_not_let_anyone_act_as_the_worker() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    users.create_run(tiny_run(4, 2, 1, 3)).await.unwrap();
    let victim = register(&mut workers).await;
    let held = lease(&mut workers, &victim, 2).await;
    assert_eq!(held.len(), 2);
    let held_ids: Vec<i64> = held.iter().map(|j| j.job_id).collect();

    // What the status lists is the id and nothing that acts as a secret.
    let status = users
        .get_status(pb::GetStatusRequest {})
        .await
        .unwrap()
        .into_inner();
    let listed = status
        .workers
        .iter()
        .find(|w| w.worker_id == victim.id)
        .expect("the worker is listed");
    assert!(!format!("{listed:?}").contains(&victim.secret));
    let impostor = TestWorker {
        id: listed.worker_id.clone(),
        secret: "0".repeat(64),
    };

    let refused = workers
        .heartbeat(impostor.heartbeat(&held_ids))
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::NotFound, "{refused:?}");
    let refused = workers
        .lease_jobs(pb::LeaseJobsRequest {
            worker_id: impostor.id.clone(),
            max_jobs: 10,
            wait_ms: 0,
            worker_secret: impostor.secret.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::NotFound);
    // Even with the lease tokens (say, from a captured reply), not without the secret.
    let refused = workers
        .submit_results(impostor.submit(held.iter().map(result_for).collect()))
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::NotFound);
    let release = |worker: &TestWorker, tokens: Vec<String>| pb::ReleaseJobsRequest {
        worker_id: worker.id.clone(),
        job_ids: held_ids.clone(),
        worker_secret: worker.secret.clone(),
        lease_tokens: tokens,
    };
    let tokens: Vec<String> = held.iter().map(|j| j.lease_token.clone()).collect();
    let refused = workers
        .release_jobs(release(&impostor, tokens.clone()))
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::NotFound);
    // The worker itself hands back nothing without the leases' tokens, or without one each.
    let wrong = vec!["0".repeat(32); 2];
    let answer = workers
        .release_jobs(release(&victim, wrong))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(answer.released, 0);
    let refused = workers
        .release_jobs(release(&victim, tokens[..1].to_vec()))
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::InvalidArgument, "{refused:?}");

    // None of that touched the victim's leases: it still holds both and its results count.
    let beat = workers
        .heartbeat(victim.heartbeat(&held_ids))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(beat.held_job_ids, held_ids);
    let accepted = workers
        .submit_results(victim.submit(held.iter().map(result_for).collect()))
        .await
        .unwrap()
        .into_inner()
        .accepted;
    assert_eq!(accepted, 2);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn a_worker_declares_between_one_and_1024_threads() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut workers = server.workers().await;
    for threads in [0, 1025, u32::MAX] {
        let refused = workers
            .register(pb::RegisterRequest {
                hostname: "greedy".into(),
                threads,
                version: "v".into(),
            })
            .await
            .unwrap_err();
        assert_eq!(refused.code(), Code::InvalidArgument, "{threads}");
        assert!(refused.message().contains("1..=1024"), "{refused:?}");
    }
    for threads in [1, 1024] {
        workers
            .register(pb::RegisterRequest {
                hostname: "fair".into(),
                threads,
                version: "v".into(),
            })
            .await
            .unwrap();
    }
    server.stop().await.unwrap();
}

#[tokio::test]
async fn the_worker_token_makes_worker_calls_only_and_the_admin_token_user_calls_only() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path().join("evolve.db"));
    config.worker_token = Some("w0rker".into());
    config.admin_token = Some("adm1n".into());
    let server = TestServer::start(config).await;
    let channel = server.channel().await;
    let mut users = UserServiceClient::new(channel.clone());
    let mut workers = WorkerServiceClient::new(channel);
    let register = || pb::RegisterRequest {
        hostname: "h".into(),
        threads: 1,
        version: "v".into(),
    };

    let refused = users
        .list_runs(with_token(pb::ListRunsRequest {}, "w0rker"))
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::Unauthenticated);
    let refused = users
        .create_run(with_token(tiny_run(4, 2, 1, 1), "w0rker"))
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::Unauthenticated);
    let refused = workers
        .register(with_token(register(), "adm1n"))
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::Unauthenticated);

    users
        .create_run(with_token(tiny_run(4, 2, 1, 1), "adm1n"))
        .await
        .unwrap();
    let registered = workers
        .register(with_token(register(), "w0rker"))
        .await
        .unwrap()
        .into_inner();
    assert!(!registered.worker_secret.is_empty());
    let jobs = workers
        .lease_jobs(with_token(
            pb::LeaseJobsRequest {
                worker_id: registered.worker_id,
                max_jobs: 4,
                wait_ms: 0,
                worker_secret: registered.worker_secret,
            },
            "w0rker",
        ))
        .await
        .unwrap()
        .into_inner()
        .jobs;
    assert_eq!(jobs.len(), 4);
    server.stop().await.unwrap();
}
