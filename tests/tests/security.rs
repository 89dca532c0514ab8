//! The clients' side of authentication and TLS, with the real binaries: a worker and the CLI
//! reach a TLS server through a CA made in the test and a small run completes; a client that
//! trusts another CA cannot connect; a worker with a wrong token, or none, stops at once with a
//! non-zero exit and a message, and the server stored nothing from it.

use std::{process::Command, time::Duration};

use evolve_tests::{
    ServerOptions, ServerProcess, Store, TlsFiles, WorkerProcess, binary, check_jobs_and_fitness,
    cli, create_run, small_run, wait_exit, wait_finished,
};
use evolve_worker::ClientConfig;
use proto::v1::{Behaviour, GetStatusRequest};
use tonic::Code;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_and_the_cli_work_over_tls_with_the_given_ca() {
    let dir = tempfile::tempdir().expect("temp dir");
    let tls = TlsFiles::generate(dir.path(), "").expect("test PKI");
    let options = ServerOptions {
        tls: Some(tls.clone()),
        ..ServerOptions::default()
    };
    let server = ServerProcess::start(dir.path(), options)
        .await
        .expect("TLS server");
    assert!(server.url().starts_with("https://"));
    let mut client = server.user_client().await.expect("TLS client");
    let run = create_run(
        &mut client,
        "tls",
        small_run(Behaviour::CornerSeek, 6, 2, 1, 300, 3),
    )
    .await
    .expect("run");
    let mut worker =
        WorkerProcess::start(&server, 2, dir.path().join("worker.log")).expect("worker");
    wait_finished(&server.client_config(), run.run_id, Duration::from_secs(60))
        .await
        .unwrap_or_else(|e| panic!("{e}\nworker log:\n{}", worker.log()));
    let output = cli(Some(&server), &["fetch-best", "--behaviour", "corner-seek"])
        .await
        .expect("evolve-cli runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let file = evo::GenomeFile::from_json(&String::from_utf8_lossy(&output.stdout), "stdout")
        .expect("a genome file on stdout");
    assert_eq!(file.weights.len(), 40);

    // A client trusting another CA is refused by the TLS handshake.
    let stranger = TlsFiles::generate(dir.path(), "stranger-").expect("second PKI");
    let mut wrong_ca = server.client_config();
    wrong_ca.tls_ca = Some(stranger.ca);
    let refused = match wrong_ca.user_client().await {
        Err(error) => error.to_string(),
        Ok(mut client) => client
            .get_status(GetStatusRequest {})
            .await
            .expect_err("a server certificate from an untrusted CA is refused")
            .to_string(),
    };
    assert!(!refused.is_empty());
    // A plain-text client gets nothing from a TLS port.
    let plain = ClientConfig::new(format!("http://127.0.0.1:{}", server.port))
        .with_token(evolve_tests::TEST_TOKEN);
    if let Ok(mut client) = plain.user_client().await {
        client
            .get_status(GetStatusRequest {})
            .await
            .expect_err("plain text on a TLS port fails");
    }

    worker.stop_cleanly().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_with_a_wrong_or_no_token_stops_and_changes_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let server = ServerProcess::start(dir.path(), ServerOptions::default())
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    let run = create_run(
        &mut client,
        "auth",
        small_run(Behaviour::WallSeek, 6, 2, 1, 300, 8),
    )
    .await
    .expect("run");
    for token in [Some("not-the-token"), None] {
        let mut command = Command::new(binary("evolve-worker"));
        command
            .arg("--server")
            .arg(server.url())
            .env_remove("EVOLVE_TOKEN")
            .env_remove("EVOLVE_SERVER")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped());
        if let Some(token) = token {
            command.arg("--token").arg(token);
        }
        let mut child = command.spawn().expect("worker starts");
        let status = wait_exit(&mut child, Duration::from_secs(20))
            .await
            .expect("worker exits");
        let mut stderr = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().expect("stderr"), &mut stderr)
            .expect("read stderr");
        assert_eq!(status.code(), Some(1), "token {token:?}: {stderr}");
        assert!(stderr.contains("credentials"), "token {token:?}: {stderr}");
    }
    // Nothing was leased or registered by them.
    let status = client
        .get_status(GetStatusRequest {})
        .await
        .expect("status")
        .into_inner();
    assert!(status.workers.is_empty(), "{:?}", status.workers);
    let unauthenticated = ClientConfig::new(server.url())
        .user_client()
        .await
        .expect("connects")
        .get_status(GetStatusRequest {})
        .await
        .expect_err("no token, no answer");
    assert_eq!(unauthenticated.code(), Code::Unauthenticated);

    // A worker with the right token then runs the whole run, from the untouched queue.
    let mut worker =
        WorkerProcess::start(&server, 2, dir.path().join("worker.log")).expect("worker");
    wait_finished(&server.client_config(), run.run_id, Duration::from_secs(60))
        .await
        .unwrap_or_else(|e| panic!("{e}\nworker log:\n{}", worker.log()));
    let store = Store::open(&server.db_path).await.expect("store");
    let jobs = store.jobs(run.run_id).await.expect("jobs");
    let genomes = store.genomes(run.run_id).await.expect("genomes");
    assert_eq!(
        check_jobs_and_fitness(&jobs, &genomes, 1).expect("bookkeeping"),
        12
    );
    store.close().await;
    let status = worker
        .terminate(Duration::from_secs(20))
        .await
        .expect("worker exits");
    assert!(status.success());
}
