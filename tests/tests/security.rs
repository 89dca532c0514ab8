//! The clients' side of authentication and TLS, with the real binaries: with the files of
//! `evolve-server tls init` a worker and the CLI reach a TLS server and a small run completes; a
//! client with the wrong URL scheme, a CA that did not sign the server's certificate, another
//! name than the certificate's, a CA certificate served as the server's or an expired one is
//! told what to change; a worker with a wrong token, or none, stops at once with a non-zero exit
//! and a message, and the server stored nothing from it. The logs written to files have no
//! colour codes.

use std::{
    os::unix::fs::PermissionsExt,
    path::Path,
    process::{Child, Command, Output},
    time::{Duration, SystemTime},
};

use evolve_server::certificates::{self, TlsInit};
use evolve_tests::{
    ServerOptions, ServerProcess, Store, TEST_TOKEN, TlsFiles, WorkerProcess, binary,
    check_jobs_and_fitness, cli, create_run, server_with_run, small_run, wait_exit, wait_finished,
};
use evolve_worker::ClientConfig;
use proto::v1::{Behaviour, GetStatusRequest};
use tonic::Code;

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// `evolve-cli status` against `url` with the test token and `more` flags.
async fn status(url: &str, more: &[&str]) -> Output {
    let mut args = vec!["status", "--server", url, "--token", TEST_TOKEN];
    args.extend_from_slice(more);
    cli(None, &args).await.expect("evolve-cli runs")
}

/// The command failed with exit 1 and a message containing every one of `parts`.
fn fails_saying(output: &Output, parts: &[&str]) {
    let stderr = text(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    for part in parts {
        assert!(stderr.contains(part), "{part:?} missing from: {stderr}");
    }
}

/// An `evolve-worker` started with `flags` (and the test token), run until it exits (at most
/// 20 s): its exit code and standard error.
async fn worker_exit(flags: &[&str]) -> (Option<i32>, String) {
    let mut child = Command::new(binary("evolve-worker"))
        .args(flags)
        .args(["--token", TEST_TOKEN, "--threads", "1"])
        .env_remove("EVOLVE_TOKEN")
        .env_remove("EVOLVE_SERVER")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("worker starts");
    exit_and_stderr(&mut child).await
}

/// Waits (at most 20 s) for a worker started with its standard error piped: its exit code and
/// standard error.
async fn exit_and_stderr(child: &mut Child) -> (Option<i32>, String) {
    let status = wait_exit(child, Duration::from_secs(20))
        .await
        .expect("worker exits");
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().expect("stderr"), &mut stderr)
        .expect("read stderr");
    (status.code(), stderr)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_readme_recipe_works_and_wrong_settings_are_explained() {
    let dir = tempfile::tempdir().expect("temp dir");
    let tls = TlsFiles::init(&dir.path().join("tls"), "coordinator.example,10.0.0.5")
        .expect("evolve-server tls init");
    let key_mode = std::fs::metadata(&tls.key)
        .expect("key")
        .permissions()
        .mode();
    assert_eq!(key_mode & 0o777, 0o600, "the server's key is owner-only");
    let options = ServerOptions {
        tls: Some(tls.clone()),
        ..ServerOptions::default()
    };
    let server = ServerProcess::start(dir.path(), options)
        .await
        .expect("TLS server");
    let url = server.url();
    assert!(url.starts_with("https://"));
    let ca = tls.ca.to_str().expect("utf-8 path");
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
    assert!(output.status.success(), "{}", text(&output.stderr));
    let file = evo::GenomeFile::from_json(&text(&output.stdout), "stdout")
        .expect("a genome file on stdout");
    assert_eq!(file.weights.len(), 40);

    // `status` over https, by the IP address in the URL and by a DNS name of the certificate.
    for more in [
        vec!["--tls-ca", ca],
        vec!["--tls-ca", ca, "--tls-domain", "coordinator.example"],
    ] {
        let output = status(&url, &more).await;
        assert!(
            output.status.success(),
            "{more:?}: {}",
            text(&output.stderr)
        );
        assert!(text(&output.stdout).contains(&format!("server {url}")));
        assert!(
            text(&output.stdout).contains("live workers: 1"),
            "{}",
            text(&output.stdout)
        );
    }

    // http:// against the TLS server: the CLI and a worker say to use https:// and the CA.
    let http_url = format!("http://127.0.0.1:{}", server.port);
    let advice = ["speaks TLS", &url, "--tls-ca"];
    fails_saying(&status(&http_url, &[]).await, &advice);
    let (code, stderr) = worker_exit(&["--server", &http_url]).await;
    assert_eq!(code, Some(1), "{stderr}");
    assert!(advice.iter().all(|part| stderr.contains(part)), "{stderr}");

    // A CA that did not sign the server's certificate, a name the certificate does not have.
    let stranger = TlsFiles::init(&dir.path().join("stranger"), "").expect("another CA");
    let stranger_ca = stranger.ca.to_str().expect("utf-8 path");
    fails_saying(
        &status(&url, &["--tls-ca", stranger_ca]).await,
        &["not signed by the CA in", stranger_ca, "tls init"],
    );
    let (code, stderr) = worker_exit(&["--server", &url, "--tls-ca", stranger_ca]).await;
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("not signed by the CA"), "{stderr}");
    fails_saying(
        &status(&url, &["--tls-ca", ca, "--tls-domain", "elsewhere.example"]).await,
        &[
            "not valid for the name \"elsewhere.example\"",
            "coordinator.example, 10.0.0.5, localhost, 127.0.0.1, ::1",
            "--names elsewhere.example",
        ],
    );

    worker.stop_cleanly().await;
    for (what, log) in [("server", server.log()), ("worker", worker.log())] {
        assert!(log.contains("INFO"), "{what} log:\n{log}");
        assert!(
            !log.contains('\x1b'),
            "colour codes in the {what} log:\n{log}"
        );
    }
}

/// Starts a TLS server with `cert` and `key` that clients check against `ca`, waiting only for
/// its port (no client trusts it).
async fn untrusted_server(dir: &Path, ca: &Path, cert: &Path, key: &Path) -> ServerProcess {
    let options = ServerOptions {
        tls: Some(TlsFiles {
            ca: ca.to_owned(),
            cert: cert.to_owned(),
            key: key.to_owned(),
        }),
        ..ServerOptions::default()
    };
    ServerProcess::start_listening(dir, options)
        .await
        .expect("TLS server")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ca_certificate_served_as_the_servers_or_an_expired_one_is_explained() {
    // What `openssl req -x509` makes: a self-signed certificate that is a CA.
    let dir = tempfile::tempdir().expect("temp dir");
    let mut params =
        rcgen::CertificateParams::new(vec!["localhost".to_owned(), "127.0.0.1".to_owned()])
            .expect("params");
    params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    let key = rcgen::KeyPair::generate().expect("key");
    let cert = params.self_signed(&key).expect("self-signed");
    let (cert_path, key_path) = (dir.path().join("cert.pem"), dir.path().join("key.pem"));
    std::fs::write(&cert_path, cert.pem()).expect("write cert");
    std::fs::write(&key_path, key.serialize_pem()).expect("write key");
    let mut server = untrusted_server(dir.path(), &cert_path, &cert_path, &key_path).await;
    let ca = cert_path.to_str().expect("utf-8 path");
    fails_saying(
        &status(&server.url(), &["--tls-ca", ca]).await,
        &["CaUsedAsEndEntity", "evolve-server tls init --names HOST"],
    );
    server.stop().await.expect("server stops");

    // Certificates made ten days ago for one day.
    let dir = tempfile::tempdir().expect("temp dir");
    let tls = dir.path().join("tls");
    let ten_days_ago = SystemTime::now() - Duration::from_secs(10 * 86_400);
    let request = TlsInit {
        names: Vec::new(),
        out: tls.clone(),
        days: 1,
        force: false,
    };
    let written = certificates::init(&request, ten_days_ago).expect("expired certificates");
    let server = untrusted_server(dir.path(), &written.ca, &written.cert, &written.key).await;
    let ca = written.ca.to_str().expect("utf-8 path");
    fails_saying(
        &status(&server.url(), &["--tls-ca", ca]).await,
        &[
            "has expired",
            &format!("valid until {}", written.valid_until),
            "--force",
        ],
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_with_a_wrong_or_no_token_stops_and_changes_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (server, run) = server_with_run(
        dir.path(),
        "auth",
        small_run(Behaviour::WallSeek, 6, 2, 1, 300, 8),
    )
    .await;
    let mut client = server.user_client().await.expect("client");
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
        let (code, stderr) = exit_and_stderr(&mut child).await;
        assert_eq!(code, Some(1), "token {token:?}: {stderr}");
        assert!(stderr.contains("credentials"), "token {token:?}: {stderr}");
    }
    // https:// against the plain-text server: the CLI and a worker say to use http://.
    let https_url = format!("https://127.0.0.1:{}", server.port);
    let tls = TlsFiles::init(&dir.path().join("tls"), "").expect("evolve-server tls init");
    let ca = tls.ca.to_str().expect("utf-8 path");
    let advice = ["speaks plain text", &server.url(), "without --tls-ca"];
    fails_saying(&status(&https_url, &["--tls-ca", ca]).await, &advice);
    let (code, stderr) = worker_exit(&["--server", &https_url, "--tls-ca", ca]).await;
    assert_eq!(code, Some(1), "{stderr}");
    assert!(advice.iter().all(|part| stderr.contains(part)), "{stderr}");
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
