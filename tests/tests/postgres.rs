//! The coordinator on a PostgreSQL store, with the real binaries: one coordinator per database
//! (a second one is refused while the first lives, and takes over once it is killed), database
//! URLs that cannot be used fail at start with what is wrong, and bad worker input changes
//! nothing stored. `faults.rs` checks that the history is the same as on SQLite.

use std::{process::Command, time::Duration};

use evolve_tests::{
    ServerOptions, ServerProcess, TEST_TOKEN, binary, create_run, free_port, small_run,
};
use proto::v1::{Behaviour, JobResult, LeaseJobsRequest, RegisterRequest, SubmitResultsRequest};
use tonic::Code;

fn on_postgres() -> ServerOptions {
    ServerOptions {
        postgres: Some(testpg::tests().fresh_database()),
        ..ServerOptions::default()
    }
}

/// `evolve-server start --db DB` on a free port: its exit status and what it printed.
async fn start_fails(db: &str) -> (std::process::ExitStatus, String) {
    let mut child = tokio::process::Command::new(binary("evolve-server"))
        .args(["start", "--listen"])
        .arg(format!("127.0.0.1:{}", free_port()))
        .args(["--db", db, "--token", TEST_TOKEN])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("evolve-server starts");
    tokio::time::timeout(Duration::from_secs(30), async {
        let status = child.wait().await.expect("wait");
        let mut text = String::new();
        use tokio::io::AsyncReadExt;
        if let Some(mut stderr) = child.stderr.take() {
            stderr.read_to_string(&mut text).await.expect("stderr");
        }
        (status, text)
    })
    .await
    .expect("the server gives up within 30 s")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_coordinator_on_the_same_database_is_refused_until_the_first_dies() {
    let dir = tempfile::tempdir().expect("temp dir");
    let options = on_postgres();
    let url = options.postgres.clone().expect("a URL");
    let mut first = ServerProcess::start(dir.path(), options.clone())
        .await
        .expect("first server");
    let (status, stderr) = start_fails(&url).await;
    assert!(!status.success(), "{stderr}");
    assert!(
        stderr.contains("another evolve-server holds this database")
            && stderr.contains("one coordinator per database"),
        "{stderr}"
    );
    // kill -9: PostgreSQL ends the dead coordinator's session and with it the lock.
    first.kill9();
    let second_dir = tempfile::tempdir().expect("temp dir");
    let mut second = ServerProcess::start(second_dir.path(), options)
        .await
        .expect("a coordinator starts once the first is dead");
    let status = second.stop().await.expect("stops");
    assert!(status.success(), "{}", second.log());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn database_urls_that_cannot_be_used_fail_at_start_and_say_why() {
    let (status, stderr) = start_fails("mysql://evolve@127.0.0.1/evolve").await;
    assert!(!status.success());
    assert!(
        stderr.contains("unknown database scheme mysql://"),
        "{stderr}"
    );

    // Nothing listens on port 1.
    let (status, stderr) = start_fails("postgres://evolve@127.0.0.1:1/evolve").await;
    assert!(!status.success());
    assert!(
        stderr.contains("postgres://evolve@127.0.0.1:1/evolve"),
        "{stderr}"
    );
    assert!(
        stderr.to_lowercase().contains("connection refused"),
        "{stderr}"
    );

    // A database the cluster does not have.
    let missing = testpg::tests().url("no_such_database");
    let (status, stderr) = start_fails(&missing).await;
    assert!(!status.success());
    assert!(stderr.contains("no_such_database"), "{stderr}");

    // The password never reaches the log.
    let with_password = format!(
        "postgres://evolve:hunter2@127.0.0.1:{}/no_such_database",
        testpg::tests().port()
    );
    let (status, stderr) = start_fails(&with_password).await;
    assert!(!status.success());
    assert!(!stderr.contains("hunter2"), "{stderr}");

    // The binary's --help names both kinds of database.
    let help = Command::new(binary("evolve-server"))
        .args(["start", "--help"])
        .output()
        .expect("help");
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(help.contains("postgres://"), "{help}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_worker_input_on_postgres_changes_nothing_stored() {
    let dir = tempfile::tempdir().expect("temp dir");
    let server = ServerProcess::start(dir.path(), on_postgres())
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    let run = create_run(
        &mut client,
        "bad input",
        small_run(Behaviour::WallSeek, 4, 2, 1, 300, 9),
    )
    .await
    .expect("run");
    let mut worker = server
        .client_config()
        .worker_client()
        .await
        .expect("worker client");
    let registration = worker
        .register(RegisterRequest {
            hostname: "h".into(),
            threads: 1,
            version: "test".into(),
        })
        .await
        .expect("register")
        .into_inner();
    let leased = worker
        .lease_jobs(LeaseJobsRequest {
            worker_id: registration.worker_id.clone(),
            max_jobs: 2,
            wait_ms: 0,
            worker_secret: registration.worker_secret.clone(),
        })
        .await
        .expect("lease")
        .into_inner();
    assert_eq!(leased.jobs.len(), 2);
    let store = server.store().await.expect("store");
    let before = (
        store.history(run.run_id).await.expect("history"),
        store.jobs(run.run_id).await.expect("jobs"),
    );
    let good = |job: &proto::v1::Job| JobResult {
        job_id: job.job_id,
        lease_token: job.lease_token.clone(),
        fitness: 1.0,
        steps: 1,
        termination: "completed".into(),
        foraging: None,
    };
    let cases: Vec<(Vec<JobResult>, Code, &str)> = vec![
        (
            vec![
                good(&leased.jobs[0]),
                JobResult {
                    fitness: f64::NAN,
                    ..good(&leased.jobs[1])
                },
            ],
            Code::InvalidArgument,
            "is not finite",
        ),
        (
            vec![JobResult {
                job_id: 999_999,
                ..good(&leased.jobs[0])
            }],
            Code::NotFound,
            "999999",
        ),
        (
            vec![JobResult {
                lease_token: "0".repeat(32),
                ..good(&leased.jobs[0])
            }],
            Code::FailedPrecondition,
            "lease",
        ),
        (
            vec![good(&leased.jobs[0]), good(&leased.jobs[0])],
            Code::AlreadyExists,
            "duplicate",
        ),
    ];
    for (results, code, needle) in cases {
        let error = worker
            .submit_results(SubmitResultsRequest {
                worker_id: registration.worker_id.clone(),
                results,
                lease_max_jobs: 0,
                worker_secret: registration.worker_secret.clone(),
            })
            .await
            .expect_err("refused");
        assert_eq!(error.code(), code, "{error:?}");
        assert!(error.message().contains(needle), "{error:?}");
        let after = (
            store.history(run.run_id).await.expect("history"),
            store.jobs(run.run_id).await.expect("jobs"),
        );
        assert_eq!(after, before, "a refused batch changed the store");
    }
    // The good batch is stored.
    worker
        .submit_results(SubmitResultsRequest {
            worker_id: registration.worker_id.clone(),
            results: leased.jobs.iter().map(good).collect(),
            lease_max_jobs: 0,
            worker_secret: registration.worker_secret.clone(),
        })
        .await
        .expect("a good batch is stored");
    let done = store
        .jobs(run.run_id)
        .await
        .expect("jobs")
        .iter()
        .filter(|job| job.state == "done")
        .count();
    assert_eq!(done, 2);
    store.close().await;
}
