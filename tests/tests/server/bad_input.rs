//! Every kind of bad request gets a precise status and changes nothing (a table of cases against
//! the real server), and the bearer token is enforced on both services.

use super::common;

use common::*;
use proto::v1::{
    self as pb, user_service_client::UserServiceClient, worker_service_client::WorkerServiceClient,
};
use tonic::{Code, Request, transport::Channel};

/// Everything a request could have changed.
async fn fingerprint(users: &mut UserServiceClient<Channel>) -> Vec<pb::Run> {
    all_runs(users).await
}

/// A worker as a request may name it, registered or not.
fn as_worker(id: &str, secret: &str) -> TestWorker {
    TestWorker {
        id: id.into(),
        secret: secret.into(),
    }
}

fn submit(worker_id: &TestWorker, results: Vec<pb::JobResult>) -> pb::SubmitResultsRequest {
    pb::SubmitResultsRequest {
        worker_id: worker_id.id.clone(),
        worker_secret: worker_id.secret.clone(),
        results,
        lease_max_jobs: 0,
    }
}

#[tokio::test]
async fn bad_requests_get_precise_statuses_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path().join("evolve.db"));
    config.lease_seconds = 10;
    let clock = manual_clock(&mut config);
    let server = TestServer::start(config).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    users.create_run(tiny_run(4, 3, 1, 5)).await.unwrap();
    let worker = register(&mut workers).await;
    let jobs = workers
        .lease_jobs(pb::LeaseJobsRequest {
            worker_id: worker.id.clone(),
            worker_secret: worker.secret.clone(),
            max_jobs: 3,
            wait_ms: 0,
        })
        .await
        .unwrap()
        .into_inner()
        .jobs;
    assert_eq!(jobs.len(), 3);
    // Job 0 is submitted once, so that a second submission is a duplicate.
    workers
        .submit_results(submit(&worker, vec![result_for(&jobs[0])]))
        .await
        .unwrap();
    let good = result_for(&jobs[1]);
    let before = fingerprint(&mut users).await;

    let with = |change: &dyn Fn(&mut pb::JobResult)| {
        let mut result = good.clone();
        change(&mut result);
        result
    };
    let submissions: Vec<(&str, pb::SubmitResultsRequest, Code, String)> = vec![
        (
            "unknown worker",
            submit(&as_worker("w-nobody", &worker.secret), vec![good.clone()]),
            Code::NotFound,
            "no worker \"w-nobody\" registered with this secret".into(),
        ),
        (
            "the worker's id with another secret",
            submit(&as_worker(&worker.id, "guessed"), vec![good.clone()]),
            Code::NotFound,
            "registered with this secret".into(),
        ),
        (
            "no secret",
            submit(&as_worker(&worker.id, ""), vec![good.clone()]),
            Code::InvalidArgument,
            "worker_secret is empty".into(),
        ),
        (
            "empty worker id",
            submit(&as_worker("", &worker.secret), vec![good.clone()]),
            Code::InvalidArgument,
            "worker_id".into(),
        ),
        (
            "a worker id of a megabyte, not echoed",
            submit(
                &as_worker(&"w".repeat(1 << 20), &worker.secret),
                vec![good.clone()],
            ),
            Code::InvalidArgument,
            "worker_id is 1048576 bytes long".into(),
        ),
        (
            "unknown job",
            submit(&worker, vec![good.clone(), with(&|r| r.job_id = 999_999)]),
            Code::NotFound,
            "job 999999".into(),
        ),
        (
            "wrong lease token",
            submit(&worker, vec![with(&|r| r.lease_token = "forged".into())]),
            Code::FailedPrecondition,
            format!("job {}: lease expired", good.job_id),
        ),
        (
            "duplicate submission",
            submit(&worker, vec![good.clone(), result_for(&jobs[0])]),
            Code::AlreadyExists,
            format!("job {}: duplicate submission", jobs[0].job_id),
        ),
        (
            "twice in one batch",
            submit(&worker, vec![good.clone(), good.clone()]),
            Code::AlreadyExists,
            "duplicate".into(),
        ),
        (
            "NaN fitness",
            submit(&worker, vec![with(&|r| r.fitness = f64::NAN)]),
            Code::InvalidArgument,
            format!("job {}: fitness NaN", good.job_id),
        ),
        (
            "infinite fitness",
            submit(&worker, vec![with(&|r| r.fitness = f64::INFINITY)]),
            Code::InvalidArgument,
            "not finite".into(),
        ),
        (
            "empty lease token",
            submit(&worker, vec![with(&|r| r.lease_token.clear())]),
            Code::InvalidArgument,
            "lease_token".into(),
        ),
        (
            "bad foraging summary",
            submit(
                &worker,
                vec![with(&|r| {
                    r.foraging = Some(pb::ForagingSummary {
                        none_fraction: 2.0,
                        ..Default::default()
                    })
                })],
            ),
            Code::InvalidArgument,
            "none_fraction".into(),
        ),
        (
            "oversized message",
            submit(
                &worker,
                vec![with(&|r| r.termination = "x".repeat(5 * 1024 * 1024))],
            ),
            // Over the server's message size limit: rejected before any handler runs.
            Code::ResourceExhausted,
            "too large".into(),
        ),
    ];
    for (case, request, code, words) in submissions {
        let status = workers.submit_results(request).await.expect_err(case);
        assert_eq!(status.code(), code, "{case}: {status:?}");
        assert!(
            status.message().contains(&words),
            "{case}: {:?} should say {words:?}",
            status.message()
        );
        assert!(
            status.message().len() < 1000,
            "{case}: the message echoes the request at length"
        );
        assert_eq!(
            fingerprint(&mut users).await,
            before,
            "{case} changed something"
        );
    }

    let status = workers
        .lease_jobs(pb::LeaseJobsRequest {
            worker_id: "w-nobody".into(),
            max_jobs: 1,
            wait_ms: 0,
            worker_secret: worker.secret.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::NotFound);
    let status = workers
        .lease_jobs(pb::LeaseJobsRequest {
            worker_id: worker.id.clone(),
            worker_secret: worker.secret.clone(),
            max_jobs: 0,
            wait_ms: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let status = workers
        .heartbeat(pb::HeartbeatRequest {
            worker_id: "w-nobody".into(),
            job_ids: Vec::new(),
            worker_secret: worker.secret.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::NotFound);

    let create = |change: &dyn Fn(&mut pb::RunParameters)| {
        let mut request = tiny_run(4, 3, 1, 5);
        change(request.parameters.as_mut().unwrap());
        request
    };
    let creations: Vec<(&str, pb::CreateRunRequest, &str)> = vec![
        ("no behaviour", create(&|p| p.behaviour = 0), "behaviour"),
        (
            "unknown behaviour",
            create(&|p| p.behaviour = 99),
            "unknown behaviour 99",
        ),
        (
            "negative mutation rate",
            create(&|p| p.mutation_probability = -0.1),
            "mutation_probability",
        ),
        (
            "negative per-gene rate",
            create(&|p| p.per_gene_mutation_rate = -1.0),
            "per_gene_mutation_rate",
        ),
        (
            "crossover above 1",
            create(&|p| p.crossover_probability = 1.5),
            "crossover_probability",
        ),
        (
            "NaN range",
            create(&|p| p.initial_range = f64::NAN),
            "initial_range",
        ),
        (
            "population below the elites",
            create(&|p| p.population = 1),
            "elites",
        ),
        (
            "tournament of one",
            create(&|p| p.tournament_size = 1),
            "tournament",
        ),
        (
            "tournament above the population",
            create(&|p| p.tournament_size = 9),
            "tournament_size",
        ),
        (
            "infinite target",
            create(&|p| p.target_fitness = Some(f64::INFINITY)),
            "target_fitness",
        ),
    ];
    for (case, request, words) in creations {
        let status = users.create_run(request).await.expect_err(case);
        assert_eq!(status.code(), Code::InvalidArgument, "{case}: {status:?}");
        assert!(
            status.message().contains(words),
            "{case}: {:?} should say {words:?}",
            status.message()
        );
        assert_eq!(
            fingerprint(&mut users).await,
            before,
            "{case} changed something"
        );
    }

    let best = |behaviour: pb::Behaviour, run_id: i64| pb::GetBestGenomeRequest {
        behaviour: behaviour as i32,
        run_id,
    };
    let lookups = [
        (
            "unknown run",
            best(pb::Behaviour::Unspecified, 4242),
            Code::NotFound,
            "no run 4242",
        ),
        (
            "no genome yet",
            best(pb::Behaviour::WallSeek, 0),
            Code::NotFound,
            "no wall-seek genome",
        ),
        (
            "never run",
            best(pb::Behaviour::Salience, 0),
            Code::NotFound,
            "salience",
        ),
        (
            "nothing asked",
            best(pb::Behaviour::Unspecified, 0),
            Code::InvalidArgument,
            "behaviour or a run",
        ),
        (
            "wrong behaviour for the run",
            best(pb::Behaviour::CornerSeek, 1),
            Code::InvalidArgument,
            "run 1 evolves wall-seek",
        ),
    ];
    for (case, request, code, words) in lookups {
        let status = users.get_best_genome(request).await.expect_err(case);
        assert_eq!(status.code(), code, "{case}: {status:?}");
        assert!(
            status.message().contains(words),
            "{case}: {:?} should say {words:?}",
            status.message()
        );
    }
    let status = users
        .get_best_genome(pb::GetBestGenomeRequest {
            behaviour: 57,
            run_id: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let status = users
        .get_run_history(pb::GetRunHistoryRequest {
            run_id: 4242,
            include_genomes: false,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::NotFound);

    // Finally the lease of job 1 expires (no reaper needed to refuse it).
    clock.advance_ms(10_001);
    let status = workers
        .submit_results(submit(&worker, vec![good.clone()]))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::FailedPrecondition);
    assert!(status.message().contains("lease expired"));
    assert_eq!(fingerprint(&mut users).await, before);
    server.stop().await.unwrap();
}

fn authorised<T>(message: T, token: Option<&str>) -> Request<T> {
    match token {
        Some(token) => with_token(message, token),
        None => Request::new(message),
    }
}

fn with_token<T>(message: T, token: &str) -> Request<T> {
    let mut request = Request::new(message);
    request
        .metadata_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    request
}

#[tokio::test]
async fn without_the_token_every_call_is_unauthenticated_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path().join("evolve.db"));
    config.token = Some("s3cret".into());
    let server = TestServer::start(config).await;
    let channel = server.channel().await;
    let mut users = UserServiceClient::new(channel.clone());
    let mut workers = WorkerServiceClient::new(channel.clone());

    for token in [None, Some("wrong"), Some("")] {
        let status = users
            .create_run(authorised(tiny_run(4, 2, 1, 1), token))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::Unauthenticated, "{token:?}");
        let status = users
            .list_runs(authorised(pb::ListRunsRequest {}, token))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::Unauthenticated);
        let register = pb::RegisterRequest {
            hostname: "h".into(),
            threads: 1,
            version: "v".into(),
        };
        let status = workers
            .register(authorised(register, token))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::Unauthenticated);
    }
    let runs = users
        .list_runs(with_token(pb::ListRunsRequest {}, "s3cret"))
        .await
        .unwrap();
    assert!(
        runs.into_inner().runs.is_empty(),
        "an unauthenticated call created a run"
    );
    users
        .create_run(with_token(tiny_run(4, 2, 1, 1), "s3cret"))
        .await
        .unwrap();
    let register = pb::RegisterRequest {
        threads: 1,
        ..Default::default()
    };
    workers
        .register(with_token(register, "s3cret"))
        .await
        .unwrap();

    // Health stays open, so probes need no token.
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let answer = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: "evolve.v1.WorkerService".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        answer.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    server.stop().await.unwrap();
}
