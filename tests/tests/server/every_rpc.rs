//! Every RPC of the three services against bad input: a table of cases (unknown ids, wrong
//! secrets and tokens, empty and oversized fields, numbers out of range, the wrong run state),
//! each answered with its exact status and a precise message, and none changing a byte of what
//! the database holds (every table's rows compared before and after). Then every RPC without
//! its role's token: UNAUTHENTICATED before any handler runs.

use std::path::Path;

use super::common;

use common::*;
use proto::v1::{
    self as pb, replay_service_client::ReplayServiceClient, user_service_client::UserServiceClient,
    worker_service_client::WorkerServiceClient,
};
use sqlx::{Connection, Row, sqlite::SqliteConnectOptions};
use tonic::{Code, Request, Status, transport::Channel};

/// Every row of every table of the database at `db`, as SQLite quotes its values: what a request
/// that changed nothing must leave exactly as it was.
pub async fn database_fingerprint(db: &Path) -> Vec<String> {
    let options = SqliteConnectOptions::new().filename(db).read_only(true);
    let mut conn = sqlx::SqliteConnection::connect_with(&options)
        .await
        .unwrap();
    let tables: Vec<String> = sqlx::query_scalar(
        "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_stat%' \
         ORDER BY name",
    )
    .fetch_all(&mut conn)
    .await
    .unwrap();
    let mut rows = Vec::new();
    for table in tables {
        let columns: Vec<String> = sqlx::query(sqlx::AssertSqlSafe(format!(
            "PRAGMA table_info(\"{table}\")"
        )))
        .fetch_all(&mut conn)
        .await
        .unwrap()
        .iter()
        .map(|row| row.get::<String, _>("name"))
        .collect();
        let values = columns
            .iter()
            .map(|column| format!("quote(\"{column}\")"))
            .collect::<Vec<_>>()
            .join(" || ',' || ");
        let query = format!("SELECT '{table}: ' || {values} FROM \"{table}\" ORDER BY 1");
        let table_rows: Vec<String> = sqlx::query_scalar(sqlx::AssertSqlSafe(query))
            .fetch_all(&mut conn)
            .await
            .unwrap();
        rows.extend(table_rows);
    }
    conn.close().await.unwrap();
    rows
}

/// One call of any RPC of the three services, with its request.
#[derive(Clone, Debug)]
enum Call {
    Register(pb::RegisterRequest),
    LeaseJobs(pb::LeaseJobsRequest),
    Heartbeat(pb::HeartbeatRequest),
    SubmitResults(pb::SubmitResultsRequest),
    ReleaseJobs(pb::ReleaseJobsRequest),
    CreateRun(pb::CreateRunRequest),
    ListRuns,
    GetStatus,
    WatchProgress,
    GetBestGenome(pb::GetBestGenomeRequest),
    GetRunHistory(pb::GetRunHistoryRequest),
    ExportRun(pb::ExportRunRequest),
    LeaseReplay(pb::LeaseReplayRequest),
    SubmitReplay(pb::SubmitReplayRequest),
}

impl Call {
    /// The RPC's name.
    fn rpc(&self) -> &'static str {
        match self {
            Call::Register(_) => "Register",
            Call::LeaseJobs(_) => "LeaseJobs",
            Call::Heartbeat(_) => "Heartbeat",
            Call::SubmitResults(_) => "SubmitResults",
            Call::ReleaseJobs(_) => "ReleaseJobs",
            Call::CreateRun(_) => "CreateRun",
            Call::ListRuns => "ListRuns",
            Call::GetStatus => "GetStatus",
            Call::WatchProgress => "WatchProgress",
            Call::GetBestGenome(_) => "GetBestGenome",
            Call::GetRunHistory(_) => "GetRunHistory",
            Call::ExportRun(_) => "ExportRun",
            Call::LeaseReplay(_) => "LeaseReplay",
            Call::SubmitReplay(_) => "SubmitReplay",
        }
    }

    /// Makes the call over `channel`, with `token` as the bearer token when given; a progress
    /// stream that opens is dropped at once.
    async fn invoke(self, channel: &Channel, token: Option<&str>) -> Result<(), Status> {
        fn request<T>(message: T, token: Option<&str>) -> Request<T> {
            let mut request = Request::new(message);
            if let Some(token) = token {
                request
                    .metadata_mut()
                    .insert("authorization", format!("Bearer {token}").parse().unwrap());
            }
            request
        }
        let mut workers = WorkerServiceClient::new(channel.clone());
        let mut users = UserServiceClient::new(channel.clone());
        let mut replays = ReplayServiceClient::new(channel.clone());
        match self {
            Call::Register(m) => workers.register(request(m, token)).await.map(drop),
            Call::LeaseJobs(m) => workers.lease_jobs(request(m, token)).await.map(drop),
            Call::Heartbeat(m) => workers.heartbeat(request(m, token)).await.map(drop),
            Call::SubmitResults(m) => workers.submit_results(request(m, token)).await.map(drop),
            Call::ReleaseJobs(m) => workers.release_jobs(request(m, token)).await.map(drop),
            Call::CreateRun(m) => users.create_run(request(m, token)).await.map(drop),
            Call::ListRuns => users
                .list_runs(request(pb::ListRunsRequest::default(), token))
                .await
                .map(drop),
            Call::GetStatus => users
                .get_status(request(pb::GetStatusRequest::default(), token))
                .await
                .map(drop),
            Call::WatchProgress => users
                .watch_progress(request(pb::WatchProgressRequest::default(), token))
                .await
                .map(drop),
            Call::GetBestGenome(m) => users.get_best_genome(request(m, token)).await.map(drop),
            Call::GetRunHistory(m) => users.get_run_history(request(m, token)).await.map(drop),
            Call::ExportRun(m) => users.export_run(request(m, token)).await.map(drop),
            Call::LeaseReplay(m) => replays.lease_replay(request(m, token)).await.map(drop),
            Call::SubmitReplay(m) => replays.submit_replay(request(m, token)).await.map(drop),
        }
    }
}

/// A request as a worker would send it, under any id and secret.
fn as_worker(id: &str, secret: &str) -> TestWorker {
    TestWorker {
        id: id.into(),
        secret: secret.into(),
    }
}

fn lease_as(worker: &TestWorker, max_jobs: u32) -> Call {
    Call::LeaseJobs(pb::LeaseJobsRequest {
        worker_id: worker.id.clone(),
        worker_secret: worker.secret.clone(),
        max_jobs,
        ..Default::default()
    })
}

fn heartbeat_as(worker: &TestWorker, job_ids: &[i64]) -> Call {
    Call::Heartbeat(pb::HeartbeatRequest {
        worker_id: worker.id.clone(),
        worker_secret: worker.secret.clone(),
        job_ids: job_ids.to_vec(),
    })
}

fn submit_as(worker: &TestWorker, results: Vec<pb::JobResult>) -> Call {
    Call::SubmitResults(pb::SubmitResultsRequest {
        worker_id: worker.id.clone(),
        worker_secret: worker.secret.clone(),
        results,
        ..Default::default()
    })
}

fn release_as(worker: &TestWorker, job_ids: &[i64], tokens: &[&str]) -> Call {
    Call::ReleaseJobs(pb::ReleaseJobsRequest {
        worker_id: worker.id.clone(),
        worker_secret: worker.secret.clone(),
        job_ids: job_ids.to_vec(),
        lease_tokens: tokens.iter().map(|t| t.to_string()).collect(),
    })
}

fn register_with(hostname: &str, threads: u32, version: &str) -> Call {
    Call::Register(pb::RegisterRequest {
        hostname: hostname.into(),
        threads,
        version: version.into(),
    })
}

fn best_of(behaviour: pb::Behaviour, run_id: i64) -> Call {
    Call::GetBestGenome(pb::GetBestGenomeRequest {
        behaviour: behaviour as i32,
        run_id,
    })
}

fn history_of(run_id: i64, include_genomes: bool) -> Call {
    Call::GetRunHistory(pb::GetRunHistoryRequest {
        run_id,
        include_genomes,
        ..Default::default()
    })
}

fn export_of(run_id: i64) -> Call {
    Call::ExportRun(pb::ExportRunRequest {
        run_id,
        include_weights: true,
    })
}

fn replay_answer(replay_id: u64, trace_json: &str, error: &str) -> Call {
    Call::SubmitReplay(pb::SubmitReplayRequest {
        replay_id,
        trace_json: trace_json.into(),
        error: error.into(),
    })
}

const TRACE: &str = r#"{"format":"evolve-replay/1","frames":[{"t":0}]}"#;

#[tokio::test]
async fn every_rpc_answers_bad_input_with_its_exact_status_and_stores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("evolve.db");
    let mut config = test_config(db.clone());
    config.lease_seconds = 10;
    // The clock stands still: a call that only touches a worker's last-seen time writes the
    // value it already has.
    let _clock = manual_clock(&mut config);
    let server = TestServer::start(config).await;
    let channel = server.channel().await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    users.create_run(tiny_run(4, 3, 1, 5)).await.unwrap();
    let worker = register(&mut workers).await;
    // Leased while the worker is the only one live, so that its share is the whole request.
    let jobs = lease(&mut workers, &worker, 3).await;
    assert_eq!(jobs.len(), 3);
    let other = register(&mut workers).await;
    workers
        .submit_results(worker.submit(vec![result_for(&jobs[0])]))
        .await
        .unwrap();
    let done = &jobs[0];
    let held = &jobs[1];
    let good = result_for(held);
    let with = |change: &dyn Fn(&mut pb::JobResult)| {
        let mut result = good.clone();
        change(&mut result);
        result
    };
    let before = database_fingerprint(&db).await;
    assert!(
        before.iter().any(|row| row.starts_with("jobs: ")),
        "the fingerprint sees the jobs"
    );

    let long_id = "w".repeat(65);
    let megabyte = "x".repeat(5 * 1024 * 1024);
    let unknown = "no worker \"w-nobody\" registered with this secret; register first";
    let with_foreign_secret = format!(
        "no worker {:?} registered with this secret; register first",
        worker.id
    );
    let empty_secret = "worker_secret is empty; give the secret Register answered";
    let empty_id = "worker_id is empty; call Register first";
    let long_id_text = "worker_id is 65 bytes long; this server's ids are at most 64";
    let too_large = "message length too large";
    let nobody = as_worker("w-nobody", &worker.secret);
    let foreign = as_worker(&worker.id, &other.secret);
    let no_secret = as_worker(&worker.id, "");
    let no_id = as_worker("", &worker.secret);
    let long = as_worker(&long_id, &worker.secret);
    let many_ids: Vec<i64> = (1..=100_001).collect();
    let many_tokens: Vec<&str> = vec!["t"; 100_001];
    let invalid = Code::InvalidArgument;
    let cases: Vec<(&str, Call, Code, String)> = vec![
        // Register
        (
            "no threads",
            register_with("h", 0, "v"),
            invalid,
            "threads must be in 1..=1024, got 0".into(),
        ),
        (
            "a thread over the bound",
            register_with("h", 1025, "v"),
            invalid,
            "threads must be in 1..=1024, got 1025".into(),
        ),
        (
            "u32::MAX threads",
            register_with("h", u32::MAX, "v"),
            invalid,
            "threads must be in 1..=1024, got 4294967295".into(),
        ),
        (
            "a hostname of 256 bytes",
            register_with(&"h".repeat(256), 1, "v"),
            invalid,
            "hostname and version are limited to 255 bytes".into(),
        ),
        (
            "a version of 256 bytes",
            register_with("h", 1, &"v".repeat(256)),
            invalid,
            "hostname and version are limited to 255 bytes".into(),
        ),
        (
            "a hostname over the message limit",
            register_with(&megabyte, 1, "v"),
            Code::ResourceExhausted,
            too_large.into(),
        ),
        // LeaseJobs
        (
            "lease: unknown worker",
            lease_as(&nobody, 1),
            Code::NotFound,
            unknown.into(),
        ),
        (
            "lease: the worker's id with another worker's secret",
            lease_as(&foreign, 1),
            Code::NotFound,
            with_foreign_secret.clone(),
        ),
        (
            "lease: no secret",
            lease_as(&no_secret, 1),
            invalid,
            empty_secret.into(),
        ),
        (
            "lease: no worker id",
            lease_as(&no_id, 1),
            invalid,
            empty_id.into(),
        ),
        (
            "lease: a worker id over 64 bytes",
            lease_as(&long, 1),
            invalid,
            long_id_text.into(),
        ),
        (
            "lease: zero jobs",
            lease_as(&worker, 0),
            invalid,
            "max_jobs must be at least 1".into(),
        ),
        // Heartbeat
        (
            "heartbeat: unknown worker",
            heartbeat_as(&nobody, &[held.job_id]),
            Code::NotFound,
            unknown.into(),
        ),
        (
            "heartbeat: the worker's id with another worker's secret",
            heartbeat_as(&foreign, &[held.job_id]),
            Code::NotFound,
            with_foreign_secret.clone(),
        ),
        (
            "heartbeat: no secret",
            heartbeat_as(&no_secret, &[]),
            invalid,
            empty_secret.into(),
        ),
        (
            "heartbeat: no worker id",
            heartbeat_as(&no_id, &[]),
            invalid,
            empty_id.into(),
        ),
        (
            "heartbeat: a worker id over 64 bytes",
            heartbeat_as(&long, &[]),
            invalid,
            long_id_text.into(),
        ),
        (
            "heartbeat: 100001 jobs",
            heartbeat_as(&worker, &many_ids),
            invalid,
            "a heartbeat names at most 100000 jobs, got 100001".into(),
        ),
        // SubmitResults (more cases in bad_input.rs)
        (
            "submit: unknown worker",
            submit_as(&nobody, vec![good.clone()]),
            Code::NotFound,
            unknown.into(),
        ),
        (
            "submit: unknown worker, no results",
            submit_as(&nobody, vec![]),
            Code::NotFound,
            unknown.into(),
        ),
        (
            "submit: the worker's id with another worker's secret",
            submit_as(&foreign, vec![good.clone()]),
            Code::NotFound,
            with_foreign_secret.clone(),
        ),
        (
            "submit: another worker's job under its lease token",
            submit_as(&other, vec![good.clone()]),
            Code::FailedPrecondition,
            format!(
                "batch rejected, nothing stored: job {}: lease expired (the job was re-queued \
                 or handed to another worker)",
                held.job_id
            ),
        ),
        (
            "submit: 5001 results",
            submit_as(&worker, vec![good.clone(); 5001]),
            invalid,
            "a submission carries at most 5000 results, got 5001".into(),
        ),
        (
            "submit: job id 0",
            submit_as(&worker, vec![with(&|r| r.job_id = 0)]),
            invalid,
            "job 0: job ids are positive".into(),
        ),
        (
            "submit: a negative job id",
            submit_as(&worker, vec![with(&|r| r.job_id = i64::MIN)]),
            invalid,
            format!("job {}: job ids are positive", i64::MIN),
        ),
        (
            "submit: an unknown job",
            submit_as(&worker, vec![with(&|r| r.job_id = i64::MAX)]),
            Code::NotFound,
            format!("job {}: no such job", i64::MAX),
        ),
        (
            "submit: a job done already",
            submit_as(&worker, vec![result_for(done)]),
            Code::AlreadyExists,
            format!("job {}: duplicate submission", done.job_id),
        ),
        (
            "submit: a huge fitness",
            submit_as(&worker, vec![with(&|r| r.fitness = 1.7e308)]),
            invalid,
            format!(
                "job {}: fitness 1.7e308 exceeds the bound of ±{:e} on a trial's fitness",
                held.job_id,
                evo::run::MAX_FITNESS_MAGNITUDE
            ),
        ),
        (
            "submit: a huge negative fitness",
            submit_as(&worker, vec![with(&|r| r.fitness = -1.7e308)]),
            invalid,
            "exceeds the bound".into(),
        ),
        (
            "submit: fitness -inf",
            submit_as(&worker, vec![with(&|r| r.fitness = f64::NEG_INFINITY)]),
            invalid,
            format!("job {}: fitness -inf is not finite", held.job_id),
        ),
        (
            "submit: a termination of 201 bytes",
            submit_as(&worker, vec![with(&|r| r.termination = "t".repeat(201))]),
            invalid,
            format!("job {}: termination is longer than 200 bytes", held.job_id),
        ),
        (
            "submit: a lease token of 65 bytes",
            submit_as(&worker, vec![with(&|r| r.lease_token = "t".repeat(65))]),
            invalid,
            format!(
                "job {}: lease_token is 65 bytes long; this server's are at most 64",
                held.job_id
            ),
        ),
        (
            "submit: a NaN last deposit",
            submit_as(
                &worker,
                vec![with(&|r| {
                    r.foraging = Some(pb::ForagingSummary {
                        last_deposit_seconds: f64::NAN,
                        ..Default::default()
                    })
                })],
            ),
            invalid,
            format!(
                "job {}: foraging last_deposit_seconds NaN is not a finite non-negative number",
                held.job_id
            ),
        ),
        (
            "submit: a negative last deposit",
            submit_as(
                &worker,
                vec![with(&|r| {
                    r.foraging = Some(pb::ForagingSummary {
                        last_deposit_seconds: -1.0,
                        ..Default::default()
                    })
                })],
            ),
            invalid,
            "last_deposit_seconds -1 is not a finite non-negative number".into(),
        ),
        (
            "submit: a NaN none fraction",
            submit_as(
                &worker,
                vec![with(&|r| {
                    r.foraging = Some(pb::ForagingSummary {
                        none_fraction: f64::NAN,
                        ..Default::default()
                    })
                })],
            ),
            invalid,
            format!(
                "job {}: foraging none_fraction NaN is not in [0, 1]",
                held.job_id
            ),
        ),
        // ReleaseJobs
        (
            "release: unknown worker",
            release_as(&nobody, &[held.job_id], &[held.lease_token.as_str()]),
            Code::NotFound,
            unknown.into(),
        ),
        (
            "release: the worker's id with another worker's secret",
            release_as(&foreign, &[held.job_id], &[held.lease_token.as_str()]),
            Code::NotFound,
            with_foreign_secret.clone(),
        ),
        (
            "release: no secret",
            release_as(&no_secret, &[], &[]),
            invalid,
            empty_secret.into(),
        ),
        (
            "release: no worker id",
            release_as(&no_id, &[], &[]),
            invalid,
            empty_id.into(),
        ),
        (
            "release: a worker id over 64 bytes",
            release_as(&long, &[], &[]),
            invalid,
            long_id_text.into(),
        ),
        (
            "release: a job without its token",
            release_as(
                &worker,
                &[held.job_id, jobs[2].job_id],
                &[held.lease_token.as_str()],
            ),
            invalid,
            "2 job ids and 1 lease tokens: each job is handed back under its lease token".into(),
        ),
        (
            "release: an empty token",
            release_as(&worker, &[held.job_id], &[""]),
            invalid,
            format!("job {}: lease_token is empty", held.job_id),
        ),
        (
            "release: a token of 65 bytes",
            release_as(&worker, &[held.job_id], &["t".repeat(65).as_str()]),
            invalid,
            format!(
                "job {}: lease_token is 65 bytes long; this server's are at most 64",
                held.job_id
            ),
        ),
        (
            "release: 100001 jobs",
            release_as(&worker, &many_ids, &many_tokens),
            invalid,
            "a hand-back names at most 100000 jobs, got 100001".into(),
        ),
        // CreateRun (every numeric parameter at its extremes: parameter_bounds.rs and below)
        (
            "create: no parameters",
            Call::CreateRun(pb::CreateRunRequest {
                name: "x".into(),
                ..Default::default()
            }),
            invalid,
            "parameters.behaviour is unspecified".into(),
        ),
        (
            "create: an unknown behaviour",
            Call::CreateRun(pb::CreateRunRequest {
                parameters: Some(pb::RunParameters {
                    behaviour: i32::MIN,
                    ..Default::default()
                }),
                ..Default::default()
            }),
            invalid,
            format!("unknown behaviour {}", i32::MIN),
        ),
        (
            "create: a name of 201 bytes",
            Call::CreateRun(pb::CreateRunRequest {
                name: "n".repeat(201),
                ..tiny_run(4, 3, 1, 5)
            }),
            invalid,
            "a run name is limited to 200 bytes".into(),
        ),
        (
            "create: a salience run without a corner-seek run",
            Call::CreateRun(pb::CreateRunRequest {
                parameters: Some(pb::RunParameters {
                    behaviour: pb::Behaviour::Salience as i32,
                    ..Default::default()
                }),
                ..Default::default()
            }),
            Code::FailedPrecondition,
            "a salience run needs a corner-seek run to take its genome from; there is none".into(),
        ),
        (
            "create: a foraging selection round without a corner-seek run",
            Call::CreateRun(pb::CreateRunRequest {
                parameters: Some(pb::RunParameters {
                    behaviour: pb::Behaviour::WallSeek as i32,
                    selection_candidates: 2,
                    selection_trials: 2,
                    selection_in_foraging: true,
                    foraging_duration_seconds: 10.0,
                    ..Default::default()
                }),
                ..Default::default()
            }),
            Code::FailedPrecondition,
            "a wall-seek run that selects in foraging trials needs a corner-seek run to take \
             its genome from; there is none"
                .into(),
        ),
        (
            "create: a name over the message limit",
            Call::CreateRun(pb::CreateRunRequest {
                name: megabyte.clone(),
                ..tiny_run(4, 3, 1, 5)
            }),
            Code::ResourceExhausted,
            too_large.into(),
        ),
        // GetBestGenome
        (
            "best: an unknown behaviour",
            Call::GetBestGenome(pb::GetBestGenomeRequest {
                behaviour: 57,
                ..Default::default()
            }),
            invalid,
            "unknown behaviour 57".into(),
        ),
        (
            "best: an unknown run",
            best_of(pb::Behaviour::Unspecified, i64::MAX),
            Code::NotFound,
            format!("no run {}", i64::MAX),
        ),
        (
            "best: a negative run id",
            best_of(pb::Behaviour::WallSeek, -1),
            invalid,
            "run_id -1 is negative; run ids are positive (0: the newest run of the behaviour)"
                .into(),
        ),
        (
            "best: neither a behaviour nor a run",
            best_of(pb::Behaviour::Unspecified, 0),
            invalid,
            "give a behaviour or a run id".into(),
        ),
        (
            "best: a run before its first generation completed",
            best_of(pb::Behaviour::Unspecified, 1),
            Code::NotFound,
            "run 1 has no evaluated genome yet (no finished generation)".into(),
        ),
        (
            "best: a behaviour never evolved",
            best_of(pb::Behaviour::CornerSeek, 0),
            Code::NotFound,
            "no corner-seek genome has been evaluated yet (no finished generation)".into(),
        ),
        (
            "best: a run of another behaviour",
            best_of(pb::Behaviour::Salience, 1),
            invalid,
            "run 1 evolves wall-seek, not salience".into(),
        ),
        // GetRunHistory
        (
            "history: an unknown run",
            history_of(4242, true),
            Code::NotFound,
            "no run 4242".into(),
        ),
        (
            "history: run 0",
            history_of(0, false),
            invalid,
            "run_id 0 is not a run id; run ids are positive".into(),
        ),
        (
            "history: a negative run",
            history_of(i64::MIN, true),
            invalid,
            format!("run_id {} is not a run id; run ids are positive", i64::MIN),
        ),
        // ExportRun
        (
            "export: an unknown run",
            export_of(4242),
            Code::NotFound,
            "no run 4242".into(),
        ),
        (
            "export: run 0",
            export_of(0),
            invalid,
            "run_id 0 is not a run id; run ids are positive".into(),
        ),
        (
            "export: a negative run",
            export_of(-3),
            invalid,
            "run_id -3 is not a run id; run ids are positive".into(),
        ),
        // SubmitReplay (LeaseReplay has only its wait, capped below)
        (
            "replay: an unknown replay",
            replay_answer(7, TRACE, ""),
            Code::NotFound,
            "no replay 7".into(),
        ),
        (
            "replay: an unknown replay's error",
            replay_answer(u64::MAX, "", "the trial failed"),
            Code::NotFound,
            format!("no replay {}", u64::MAX),
        ),
        (
            "replay: a trace and an error",
            replay_answer(7, TRACE, "the trial failed"),
            invalid,
            "a replay has a trace or an error, not both".into(),
        ),
        (
            "replay: neither a trace nor an error",
            replay_answer(7, "", ""),
            invalid,
            "the trace is not JSON".into(),
        ),
        (
            "replay: a trace that is not JSON",
            replay_answer(7, "{\"format\":", ""),
            invalid,
            "the trace is not JSON".into(),
        ),
        (
            "replay: a trace of another format",
            replay_answer(7, r#"{"format":"evolve-replay/0","frames":[{}]}"#, ""),
            invalid,
            "the trace is not of format evolve-replay/1".into(),
        ),
        (
            "replay: a trace without frames",
            replay_answer(7, r#"{"format":"evolve-replay/1","frames":[]}"#, ""),
            invalid,
            "the trace has no frames".into(),
        ),
        (
            "replay: a trace over the message limit",
            replay_answer(7, &megabyte, ""),
            Code::ResourceExhausted,
            too_large.into(),
        ),
    ];
    let mut rpcs_covered = std::collections::BTreeSet::new();
    for (case, call, code, words) in cases {
        rpcs_covered.insert(call.rpc());
        let status = call.invoke(&channel, None).await.expect_err(case);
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
            database_fingerprint(&db).await,
            before,
            "{case} changed the database"
        );
    }

    // Calls that are not errors but must change nothing either: naming jobs the worker does not
    // hold, handing back under a wrong token or someone else's jobs, an empty batch.
    let harmless: Vec<(&str, Call)> = vec![
        (
            "a heartbeat naming another worker's job, a done job and ids that exist nowhere",
            heartbeat_as(&other, &[held.job_id, done.job_id, 0, -1, i64::MAX]),
        ),
        (
            "a hand-back under a forged token",
            release_as(&worker, &[held.job_id], &["forged"]),
        ),
        (
            "another worker handing back this worker's job with its token",
            release_as(&other, &[held.job_id], &[held.lease_token.as_str()]),
        ),
        ("an empty submission", submit_as(&worker, vec![])),
        ("an empty hand-back", release_as(&worker, &[], &[])),
        ("listing the runs", Call::ListRuns),
        ("the status", Call::GetStatus),
        ("the progress feed", Call::WatchProgress),
        ("a history with genomes", history_of(1, true)),
    ];
    for (case, call) in harmless {
        rpcs_covered.insert(call.rpc());
        call.invoke(&channel, None)
            .await
            .unwrap_or_else(|status| panic!("{case}: {status:?}"));
        assert_eq!(
            database_fingerprint(&db).await,
            before,
            "{case} changed the database"
        );
    }
    let held_now = workers
        .heartbeat(other.heartbeat(&[held.job_id, done.job_id, 0, -1]))
        .await
        .unwrap()
        .into_inner()
        .held_job_ids;
    assert!(held_now.is_empty(), "{held_now:?}");

    // A wait of u32::MAX milliseconds for a replay is held at most the server's cap, and then
    // answered with no replay.
    let waited = tokio::time::timeout(
        std::time::Duration::from_secs(30),
        ReplayServiceClient::new(channel.clone())
            .lease_replay(pb::LeaseReplayRequest { wait_ms: u32::MAX }),
    )
    .await
    .expect("a replay lease is held at most the server's cap")
    .unwrap()
    .into_inner();
    assert!(waited.replay.is_none());
    rpcs_covered.insert("LeaseReplay");
    // A lease held for u32::MAX ms answers too: an unknown worker at once, whatever its wait.
    let status = workers
        .lease_jobs(pb::LeaseJobsRequest {
            worker_id: "w-nobody".into(),
            worker_secret: "s".into(),
            max_jobs: u32::MAX,
            wait_ms: u32::MAX,
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::NotFound);
    assert_eq!(database_fingerprint(&db).await, before);
    assert_eq!(
        rpcs_covered.len(),
        14,
        "every RPC of the three services: {rpcs_covered:?}"
    );

    // The worker's lease is still intact: its result is accepted, once.
    let accepted = workers
        .submit_results(worker.submit(vec![good.clone()]))
        .await
        .unwrap()
        .into_inner()
        .accepted;
    assert_eq!(accepted, 1);
    server.stop().await.unwrap();
}

/// One call of every RPC, each a request the right role's token lets through.
fn one_call_of_each_rpc() -> Vec<Call> {
    let worker = as_worker("w-0000000000000000", "s");
    vec![
        register_with("h", 1, "v"),
        lease_as(&worker, 1),
        heartbeat_as(&worker, &[]),
        submit_as(&worker, vec![]),
        release_as(&worker, &[], &[]),
        Call::CreateRun(tiny_run(4, 2, 1, 1)),
        Call::ListRuns,
        Call::GetStatus,
        Call::WatchProgress,
        best_of(pb::Behaviour::WallSeek, 0),
        history_of(1, false),
        export_of(1),
        Call::LeaseReplay(pb::LeaseReplayRequest::default()),
        replay_answer(1, TRACE, ""),
    ]
}

/// The token a call's service takes: the worker token for the worker and replay services, the
/// admin token for the user service.
fn role_of(call: &Call) -> &'static str {
    match call {
        Call::CreateRun(_)
        | Call::ListRuns
        | Call::GetStatus
        | Call::WatchProgress
        | Call::GetBestGenome(_)
        | Call::GetRunHistory(_)
        | Call::ExportRun(_) => "admin",
        _ => "worker",
    }
}

#[tokio::test]
async fn every_rpc_without_its_roles_token_is_unauthenticated_and_stores_nothing() {
    let missing = "missing authorization metadata: this server needs `authorization: Bearer \
                   <token>`";
    for roles in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("evolve.db");
        let mut config = test_config(db.clone());
        let (worker_token, admin_token) = if roles {
            config.worker_token = Some("w0rker".into());
            config.admin_token = Some("adm1n".into());
            ("w0rker", "adm1n")
        } else {
            config.token = Some("s3cret".into());
            ("s3cret", "s3cret")
        };
        let server = TestServer::start(config).await;
        let channel = server.channel().await;
        // Something stored, so that a call that got through could change it.
        let mut users = UserServiceClient::new(channel.clone());
        let mut request = Request::new(tiny_run(4, 2, 1, 1));
        request.metadata_mut().insert(
            "authorization",
            format!("Bearer {admin_token}").parse().unwrap(),
        );
        users.create_run(request).await.unwrap();
        let long_token = "t".repeat(4000);
        for call in one_call_of_each_rpc() {
            let before = database_fingerprint(&db).await;
            let (own, others) = match role_of(&call) {
                "admin" => (admin_token, worker_token),
                _ => (worker_token, admin_token),
            };
            let mut refused: Vec<(Option<&str>, &str)> = vec![
                (None, missing),
                (Some("wrong"), "wrong token"),
                (Some(""), "wrong token"),
                (Some(long_token.as_str()), "wrong token"),
            ];
            if roles {
                refused.push((Some(others), "wrong token"));
            }
            for (token, words) in refused {
                let label = format!(
                    "{} with {:?}",
                    call.rpc(),
                    token.map(|t| &t[..t.len().min(10)])
                );
                let status = call
                    .clone()
                    .invoke(&channel, token)
                    .await
                    .expect_err(&label);
                assert_eq!(status.code(), Code::Unauthenticated, "{label}: {status:?}");
                assert_eq!(status.message(), words, "{label}");
                assert_eq!(
                    database_fingerprint(&db).await,
                    before,
                    "{label} changed the database"
                );
            }
            // Its own token gets past the check (the call may still fail on its content).
            let outcome = call.clone().invoke(&channel, Some(own)).await;
            if let Err(status) = outcome {
                assert_ne!(
                    status.code(),
                    Code::Unauthenticated,
                    "{} refused its own role's token: {status:?}",
                    call.rpc()
                );
            }
        }
        server.stop().await.unwrap();
    }
}
