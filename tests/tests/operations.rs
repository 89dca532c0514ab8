//! Operations of the real binaries: every `evolve-server start` and `evolve-worker` flag from its
//! `EVOLVE_*` environment variable (a flag winning over its variable), JSON log lines, the
//! Prometheus endpoint scraped during and after a load and checked against the store, and the
//! plaintext health port (no token, no TLS, health only) turning NOT_SERVING when shutdown
//! begins, and workers that stop by themselves once no run is open (`--exit-when-done`).

use std::{
    collections::BTreeMap,
    fs::File,
    io::{Read, Write},
    net::TcpStream,
    path::Path,
    process::{Child, Command, Stdio},
    time::Duration,
};

use evolve_tests::{
    ServerOptions, ServerProcess, Store, TEST_TOKEN, TlsFiles, WorkerProcess, binary, create_run,
    free_port, run_status, server_with_run, small_run, wait_exit, wait_finished, wait_for,
};
use evolve_worker::ClientConfig;
use proto::v1::{
    Behaviour, GetStatusRequest, LeaseJobsRequest, RegisterRequest,
    user_service_client::UserServiceClient, worker_service_client::WorkerServiceClient,
};
use tonic::{Code, transport::Endpoint};
use tonic_health::pb::{
    HealthCheckRequest, health_check_response::ServingStatus, health_client::HealthClient,
};

use crate::load::coordinator_load::{LoadOptions, run_load};

/// A child process killed and reaped when dropped.
struct Reaped(Option<Child>);

impl Reaped {
    fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("running")
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// `binary` with none of the `EVOLVE_*` variables this process may have inherited.
fn command(binary_name: &str) -> Command {
    let mut command = Command::new(binary(binary_name));
    for (name, _) in std::env::vars_os() {
        if name.to_string_lossy().starts_with("EVOLVE_") {
            command.env_remove(name);
        }
    }
    command.env("RUST_LOG", "info").stdin(Stdio::null());
    command
}

/// Starts `command` with standard output and error appended to `log`.
fn spawn_logged(mut command: Command, log: &Path) -> Reaped {
    let file = File::options()
        .create(true)
        .append(true)
        .open(log)
        .expect("log file");
    let child = command
        .stdout(file.try_clone().expect("log file"))
        .stderr(file)
        .spawn()
        .expect("the binary starts");
    Reaped(Some(child))
}

/// A config file that skips the default experiment.
fn empty_experiment_config(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("server.toml");
    std::fs::write(&path, "[experiment]\nskip = true\n").expect("config file");
    path
}

/// Waits until the server at `config` answers a status request.
async fn wait_answering(config: &ClientConfig, log: &Path) {
    let answered = wait_for("the server to answer", Duration::from_secs(20), || async {
        let mut client = config.user_client().await.ok()?;
        client.get_status(GetStatusRequest {}).await.ok().map(drop)
    })
    .await;
    if let Err(error) = answered {
        panic!(
            "{error}; log:\n{}",
            std::fs::read_to_string(log).unwrap_or_default()
        );
    }
}

/// Every line of `log` as a JSON object (each must be one).
fn json_lines(log: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(log).expect("log");
    text.lines()
        .filter(|line| !line.trim().is_empty())
        .map(|line| {
            serde_json::from_str(line).unwrap_or_else(|error| {
                panic!("log line is not JSON ({error}): {line:?}\nlog:\n{text}")
            })
        })
        .collect()
}

/// Checks a JSON log line's fields: an RFC 3339 timestamp, a level, a target of `crate_name`,
/// and its fields (a message, or other fields).
fn check_json_line(line: &serde_json::Value, crate_name: &str) {
    let timestamp = line["timestamp"].as_str().expect("a timestamp");
    assert!(
        timestamp.len() >= 20 && timestamp.starts_with("20") && timestamp.contains('T'),
        "{line}"
    );
    assert!(
        ["TRACE", "DEBUG", "INFO", "WARN", "ERROR"].contains(&line["level"].as_str().unwrap_or("")),
        "{line}"
    );
    assert!(line["fields"].is_object(), "{line}");
    let target = line["target"].as_str().expect("a target");
    assert!(!target.is_empty(), "{line}");
    if target.starts_with(crate_name) {
        assert!(
            line["fields"]
                .as_object()
                .is_some_and(|fields| !fields.is_empty()),
            "{line}"
        );
    }
}

/// The messages of the JSON lines whose target is in `crate_name`.
fn messages(lines: &[serde_json::Value], crate_name: &str) -> Vec<String> {
    lines
        .iter()
        .filter(|line| {
            line["target"]
                .as_str()
                .is_some_and(|t| t.starts_with(crate_name))
        })
        .filter_map(|line| line["fields"]["message"].as_str().map(str::to_owned))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_and_a_worker_set_up_by_environment_variables_alone_finish_a_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let port = free_port();
    let health_port = free_port();
    let metrics_port = free_port();
    let db = dir.path().join("from-env.db");
    let server_log = dir.path().join("server.log");
    let mut server = command("evolve-server");
    server
        .arg("start")
        .env("EVOLVE_LISTEN", format!("127.0.0.1:{port}"))
        .env("EVOLVE_DB", &db)
        .env("EVOLVE_CONFIG", empty_experiment_config(dir.path()))
        .env("EVOLVE_TOKEN", TEST_TOKEN)
        .env("EVOLVE_LEASE_SECONDS", "5")
        .env("EVOLVE_HEALTH_LISTEN", format!("127.0.0.1:{health_port}"))
        .env("EVOLVE_METRICS_LISTEN", format!("127.0.0.1:{metrics_port}"))
        .env("EVOLVE_LOG_FORMAT", "json");
    let mut server = spawn_logged(server, &server_log);
    let config = ClientConfig::new(format!("http://127.0.0.1:{port}")).with_token(TEST_TOKEN);
    wait_answering(&config, &server_log).await;
    assert!(db.exists(), "the database is where EVOLVE_DB says");

    let mut client = config.user_client().await.expect("client");
    let run = create_run(
        &mut client,
        "from the environment",
        small_run(Behaviour::WallSeek, 6, 2, 1, 300, 17),
    )
    .await
    .expect("run created");
    let worker_log = dir.path().join("worker.log");
    let mut worker = command("evolve-worker");
    worker
        .env("EVOLVE_SERVER", format!("http://127.0.0.1:{port}"))
        .env("EVOLVE_TOKEN", TEST_TOKEN)
        .env("EVOLVE_THREADS", "2")
        .env("EVOLVE_TRIALS_TOGETHER", "3")
        .env("EVOLVE_DRAIN_TIMEOUT", "5")
        .env("EVOLVE_LOG_FORMAT", "json");
    let mut worker = spawn_logged(worker, &worker_log);
    let finished = wait_finished(&config, run.run_id, Duration::from_secs(120))
        .await
        .expect("the run finishes");
    assert!(finished.jobs_done > 0);

    // The worker registered with the threads EVOLVE_THREADS gave.
    let status = client
        .get_status(GetStatusRequest {})
        .await
        .expect("status")
        .into_inner();
    assert_eq!(status.workers.len(), 1, "{:?}", status.workers);
    assert_eq!(status.workers[0].threads, 2);

    // The health port and the metrics endpoint the variables asked for.
    let channel = Endpoint::from_shared(format!("http://127.0.0.1:{health_port}"))
        .expect("endpoint")
        .connect()
        .await
        .expect("health port");
    let health = HealthClient::new(channel)
        .check(HealthCheckRequest {
            service: String::new(),
        })
        .await
        .expect("health check")
        .into_inner();
    assert_eq!(health.status, ServingStatus::Serving as i32);
    let metrics = parse_exposition(&scrape(metrics_port).await);
    let run_id = run.run_id.to_string();
    assert_eq!(
        value(
            &metrics,
            "evolve_run_jobs",
            &[("run_id", run_id.as_str()), ("state", "done")]
        ),
        Some(finished.jobs_done as f64)
    );

    evolve_tests::signal(worker.child(), libc::SIGTERM);
    let exit = wait_exit(worker.child(), Duration::from_secs(20))
        .await
        .expect("the worker exits");
    assert!(exit.success(), "worker: {exit}");
    evolve_tests::signal(server.child(), libc::SIGTERM);
    let exit = wait_exit(server.child(), Duration::from_secs(20))
        .await
        .expect("the server exits");
    assert!(exit.success(), "server: {exit}");

    let store = Store::open(&db).await.expect("the store EVOLVE_DB named");
    let jobs = store.jobs(run.run_id).await.expect("jobs");
    assert_eq!(
        jobs.iter().filter(|job| job.state == "done").count() as u64,
        finished.jobs_done
    );

    // Both logged JSON lines only, with their fields.
    let server_lines = json_lines(&server_log);
    for line in &server_lines {
        check_json_line(line, "evolve_server");
    }
    let server_messages = messages(&server_lines, "evolve_server");
    assert!(
        server_messages
            .iter()
            .any(|m| m.contains(&format!("listening on 127.0.0.1:{port}"))),
        "{server_messages:?}"
    );
    assert!(
        server_messages.iter().any(|m| m.contains("stopped")),
        "{server_messages:?}"
    );
    let worker_lines = json_lines(&worker_log);
    assert!(!worker_lines.is_empty());
    for line in &worker_lines {
        check_json_line(line, "evolve_worker");
    }
    assert!(
        worker_lines.iter().any(|line| line["level"] == "INFO"
            && line["target"]
                .as_str()
                .is_some_and(|t| t.starts_with("evolve_worker"))),
        "{worker_lines:?}"
    );
    // It registered with the fitness trials per take EVOLVE_TRIALS_TOGETHER gave.
    assert!(
        worker_lines
            .iter()
            .any(|line| line["fields"]["trials_together"] == 3),
        "{worker_lines:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flag_wins_over_its_variable_and_help_names_every_variable() {
    let dir = tempfile::tempdir().expect("temp dir");
    // A variable alone is read: an invalid lease length from it stops the server.
    let output = command("evolve-server")
        .arg("start")
        .env("EVOLVE_LEASE_SECONDS", "0")
        .env("EVOLVE_DB", dir.path().join("refused.db"))
        .env("EVOLVE_LISTEN", format!("127.0.0.1:{}", free_port()))
        .output()
        .expect("evolve-server runs");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("lease_seconds must be in 1..=86400, got 0"),
        "{stderr}"
    );
    assert!(!dir.path().join("refused.db").exists(), "nothing created");

    // With both, the flags win.
    let (env_port, flag_port) = (free_port(), free_port());
    let log = dir.path().join("server.log");
    let mut server = command("evolve-server");
    server
        .env("EVOLVE_LISTEN", format!("127.0.0.1:{env_port}"))
        .env("EVOLVE_DB", dir.path().join("env.db"))
        .env("EVOLVE_LEASE_SECONDS", "0")
        .env("EVOLVE_TOKEN", "not-the-token")
        .args([
            "start",
            "--listen",
            &format!("127.0.0.1:{flag_port}"),
            "--db",
        ])
        .arg(dir.path().join("flag.db"))
        .args(["--lease-seconds", "7", "--token", TEST_TOKEN, "--config"])
        .arg(empty_experiment_config(dir.path()));
    let _server = spawn_logged(server, &log);
    let config = ClientConfig::new(format!("http://127.0.0.1:{flag_port}")).with_token(TEST_TOKEN);
    wait_answering(&config, &log).await;
    assert!(dir.path().join("flag.db").exists());
    assert!(!dir.path().join("env.db").exists());
    assert!(
        TcpStream::connect(("127.0.0.1", env_port)).is_err(),
        "nothing listens where EVOLVE_LISTEN said"
    );
    let mut worker = config.worker_client().await.expect("worker client");
    let registered = worker
        .register(RegisterRequest {
            hostname: "test".to_owned(),
            threads: 1,
            version: "test".to_owned(),
        })
        .await
        .expect("register with the flag's token")
        .into_inner();
    assert_eq!(registered.lease_seconds, 7);

    // Every flag of both binaries names its variable in --help.
    for (binary_name, args, prefix_free) in [
        ("evolve-server", vec!["start", "--help"], &["help"][..]),
        ("evolve-worker", vec!["--help"], &["help", "version"][..]),
    ] {
        let output = command(binary_name).args(&args).output().expect("--help");
        assert!(output.status.success());
        let help = String::from_utf8_lossy(&output.stdout);
        let flags: Vec<&str> = help
            .lines()
            .filter_map(|line| {
                let option = line.trim_start();
                let option = option
                    .strip_prefix("-V, ")
                    .or(option.strip_prefix("-h, "))
                    .unwrap_or(option);
                option.strip_prefix("--")
            })
            .map(|rest| rest.split([' ', '=', '<']).next().unwrap_or(""))
            .filter(|flag| !prefix_free.contains(flag))
            .collect();
        assert!(flags.len() >= 4, "{binary_name}: {flags:?}\n{help}");
        for flag in flags {
            let variable = format!("EVOLVE_{}", flag.to_uppercase().replace('-', "_"));
            assert!(
                help.contains(&format!("[env: {variable}]"))
                    || help.contains(&format!("[env: {variable}=")),
                "{binary_name} --{flag} has no {variable} in --help:\n{help}"
            );
        }
    }
}

/// `GET /metrics` on `port`: the body.
async fn scrape(port: u16) -> String {
    tokio::task::spawn_blocking(move || {
        let mut stream = TcpStream::connect(("127.0.0.1", port)).expect("metrics port");
        stream
            .set_read_timeout(Some(Duration::from_secs(10)))
            .expect("timeout");
        stream
            .write_all(b"GET /metrics HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
            .expect("request");
        let mut response = String::new();
        stream.read_to_string(&mut response).expect("response");
        let (head, body) = response.split_once("\r\n\r\n").expect("an HTTP response");
        assert!(head.starts_with("HTTP/1.1 200"), "{head}");
        assert!(
            head.to_lowercase().contains("content-type: text/plain"),
            "{head}"
        );
        body.to_owned()
    })
    .await
    .expect("scrape")
}

/// One sample of the exposition: its name, labels and value.
#[derive(Clone, Debug, PartialEq)]
struct Sample {
    name: String,
    labels: BTreeMap<String, String>,
    value: f64,
}

/// The samples of a Prometheus text exposition (comments left out); every other line must
/// parse.
fn parse_exposition(text: &str) -> Vec<Sample> {
    text.lines()
        .filter(|line| !line.is_empty() && !line.starts_with('#'))
        .map(|line| {
            let (series, value) = line.rsplit_once(' ').expect("a value");
            let value: f64 = value
                .parse()
                .unwrap_or_else(|_| panic!("not a number in {line:?}"));
            let (name, labels) = match series.split_once('{') {
                Some((name, labels)) => {
                    let labels = labels.strip_suffix('}').expect("closed labels");
                    let labels = labels
                        .split(',')
                        .filter(|pair| !pair.is_empty())
                        .map(|pair| {
                            let (key, value) = pair.split_once('=').expect("label=value");
                            let value = value
                                .strip_prefix('"')
                                .and_then(|v| v.strip_suffix('"'))
                                .expect("a quoted value");
                            (key.to_owned(), value.to_owned())
                        })
                        .collect();
                    (name, labels)
                }
                None => (series, BTreeMap::new()),
            };
            Sample {
                name: name.to_owned(),
                labels,
                value,
            }
        })
        .collect()
}

/// The value of the sample `name` with (at least) `labels`, if exactly one matches.
fn value(samples: &[Sample], name: &str, labels: &[(&str, &str)]) -> Option<f64> {
    let matching: Vec<&Sample> = samples
        .iter()
        .filter(|sample| {
            sample.name == name
                && labels
                    .iter()
                    .all(|(key, value)| sample.labels.get(*key).map(String::as_str) == Some(value))
        })
        .collect();
    match matching.as_slice() {
        [one] => Some(one.value),
        [] => None,
        more => panic!("{} samples of {name} {labels:?}: {more:?}", more.len()),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_metrics_endpoint_agrees_with_the_store_during_and_after_a_load() {
    const WORKERS: usize = 20;
    let dir = tempfile::tempdir().expect("temp dir");
    let metrics_port = free_port();
    let server = ServerProcess::start(
        dir.path(),
        ServerOptions {
            lease_seconds: 6,
            extra_args: vec![
                "--metrics-listen".to_owned(),
                format!("127.0.0.1:{metrics_port}"),
            ],
            ..ServerOptions::default()
        },
    )
    .await
    .expect("server");
    let mut client = server.user_client().await.expect("client");
    let run = create_run(
        &mut client,
        "scraped",
        small_run(Behaviour::WallSeek, 300, 1000, 1, 3000, 23),
    )
    .await
    .expect("run created");
    let run_id = run.run_id.to_string();
    let run_label = [("run_id", run_id.as_str())];
    let options = LoadOptions {
        workers: WORKERS,
        batch: 8,
        duration: Duration::from_secs(8),
        max_retry_wait: Duration::from_millis(100),
    };
    let during = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_secs(4)).await;
        scrape(metrics_port).await
    });
    let pid = server.pid().expect("server running");
    let report = run_load(&server.client_config(), &options, pid, run.run_id)
        .await
        .expect("load ran");
    assert_eq!(report.failed_to_start, 0, "{:?}", report.tally.errors);

    // During the load: the run moving, every worker live, RPCs timed.
    let during = parse_exposition(&during.await.expect("scrape during the load"));
    let done_during = value(
        &during,
        "evolve_run_jobs",
        &[run_label[0], ("state", "done")],
    )
    .expect("done jobs during the load");
    assert!(done_during > 0.0, "{during:?}");
    assert!(
        value(&during, "evolve_run_evaluations_per_second", &run_label).expect("run rate") > 0.0
    );
    assert!(value(&during, "evolve_evaluations_per_second", &[]).expect("rate") > 0.0);
    assert_eq!(
        value(&during, "evolve_live_workers", &[]),
        Some(WORKERS as f64)
    );
    assert_eq!(
        value(&during, "evolve_live_worker_threads", &[]),
        Some(WORKERS as f64),
        "each simulated worker has one thread"
    );
    let live_for_run = value(&during, "evolve_run_live_workers", &run_label).expect("run workers");
    assert!(live_for_run >= 1.0 && live_for_run <= WORKERS as f64);

    // After: the gauges are the store's, the counters what the workers were told. Leases live
    // in the coordinator's memory: a leased job's row stays pending until its result is stored.
    let after = parse_exposition(&scrape(metrics_port).await);
    let store = Store::open(&server.db_path).await.expect("store");
    let jobs = store.jobs(run.run_id).await.expect("jobs");
    let count = |state: &str| jobs.iter().filter(|job| job.state == state).count() as f64;
    let (done, open) = (count("done"), count("pending"));
    assert_eq!(count("leased"), 0.0, "no row is ever leased");
    assert!(done >= done_during);
    let gauge = |state: &str| {
        value(&after, "evolve_run_jobs", &[run_label[0], ("state", state)])
            .unwrap_or_else(|| panic!("no {state} gauge"))
    };
    assert_eq!(gauge("done"), done);
    let (leased, pending) = (gauge("leased"), gauge("pending"));
    assert_eq!(leased + pending, open);
    assert_eq!(
        value(&after, "evolve_results_accepted_total", &[]),
        Some(done),
        "accepted results are the results stored"
    );
    assert_eq!(done as usize, report.tally.accepted.len());
    let refused = value(&after, "evolve_results_refused_total", &[]).unwrap_or(0.0);
    assert!(refused >= 0.0);
    let status = run_status(&server.client_config(), run.run_id)
        .await
        .expect("status");
    assert_eq!(
        value(&after, "evolve_run_generation", &run_label),
        Some(f64::from(status.generation))
    );
    assert!(status.generation >= 1, "a generation completed");
    assert_eq!(
        value(&after, "evolve_run_best_fitness", &run_label),
        status.best_fitness
    );
    assert_eq!(
        value(&after, "evolve_run_mean_fitness", &run_label),
        status.mean_fitness
    );
    // Every call the workers made was timed, under its method.
    let calls = |method: &str| {
        value(
            &after,
            "evolve_rpc_duration_seconds_count",
            &[("service", "evolve.v1.WorkerService"), ("method", method)],
        )
        .unwrap_or(0.0)
    };
    assert_eq!(calls("LeaseJobs"), report.tally.lease_us.len() as f64);
    assert_eq!(calls("SubmitResults"), report.tally.submit_us.len() as f64);
    assert!(calls("LeaseJobs") > 0.0 && calls("SubmitResults") > 0.0);
    assert_eq!(calls("Register"), WORKERS as f64);
    let lease_buckets = after
        .iter()
        .filter(|s| {
            s.name == "evolve_rpc_duration_seconds_bucket"
                && s.labels.get("method").map(String::as_str) == Some("LeaseJobs")
        })
        .count();
    assert!(lease_buckets > 1, "a histogram with buckets");
    // Every submission held the store's writer, and was timed.
    let held = |operation: &str| {
        value(
            &after,
            "evolve_store_writer_seconds_count",
            &[("operation", operation)],
        )
        .unwrap_or(0.0)
    };
    assert_eq!(
        held("submit") + held("generation"),
        calls("SubmitResults"),
        "one writer hold per submission"
    );
    assert!(
        held("generation") >= 1.0,
        "a submission completed a generation"
    );

    // The leases the stopped workers still held expire and are re-queued, and counted.
    let requeued_before = value(
        &after,
        "evolve_leases_requeued_total",
        &[("reason", "expired")],
    )
    .unwrap_or(0.0);
    wait_for(
        "the held leases to expire",
        Duration::from_secs(30),
        || async {
            let now = parse_exposition(&scrape(metrics_port).await);
            let leased = value(
                &now,
                "evolve_run_jobs",
                &[run_label[0], ("state", "leased")],
            );
            (leased == Some(0.0)).then_some(())
        },
    )
    .await
    .expect("leases expired");
    let expired = parse_exposition(&scrape(metrics_port).await);
    let requeued = value(
        &expired,
        "evolve_leases_requeued_total",
        &[("reason", "expired")],
    )
    .unwrap_or(0.0);
    assert_eq!(requeued - requeued_before, leased);
    assert_eq!(
        value(
            &expired,
            "evolve_run_jobs",
            &[run_label[0], ("state", "pending")]
        ),
        Some(pending + leased)
    );
    assert_eq!(
        value(
            &expired,
            "evolve_run_jobs",
            &[run_label[0], ("state", "leased")]
        ),
        Some(0.0)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_health_port_needs_no_token_serves_health_alone_and_says_not_serving_at_shutdown() {
    let dir = tempfile::tempdir().expect("temp dir");
    let tls = TlsFiles::generate(dir.path(), "").expect("TLS files");
    let health_port = free_port();
    let mut server = ServerProcess::start(
        dir.path(),
        ServerOptions {
            tls: Some(tls),
            extra_args: vec![
                "--health-listen".to_owned(),
                format!("127.0.0.1:{health_port}"),
            ],
            ..ServerOptions::default()
        },
    )
    .await
    .expect("server");
    // Plaintext, no token.
    let channel = Endpoint::from_shared(format!("http://127.0.0.1:{health_port}"))
        .expect("endpoint")
        .connect()
        .await
        .expect("health port");
    let mut health = HealthClient::new(channel.clone());
    for service in ["", "evolve.v1.WorkerService", "evolve.v1.UserService"] {
        let check = health
            .check(HealthCheckRequest {
                service: service.to_owned(),
            })
            .await
            .unwrap_or_else(|status| panic!("check {service:?}: {status:?}"))
            .into_inner();
        assert_eq!(check.status, ServingStatus::Serving as i32, "{service:?}");
    }
    // Nothing else is served there, not even to a caller with the token.
    let refused = UserServiceClient::new(channel.clone())
        .get_status(GetStatusRequest {})
        .await
        .expect_err("no user service on the health port");
    assert_eq!(refused.code(), Code::Unimplemented, "{refused:?}");
    let refused = WorkerServiceClient::new(channel.clone())
        .register(RegisterRequest {
            hostname: "probe".to_owned(),
            threads: 1,
            version: "probe".to_owned(),
        })
        .await
        .expect_err("no worker service on the health port");
    assert_eq!(refused.code(), Code::Unimplemented, "{refused:?}");
    // The main port still wants TLS: a plaintext call there fails.
    let plaintext = Endpoint::from_shared(format!("http://127.0.0.1:{}", server.port))
        .expect("endpoint")
        .connect()
        .await;
    if let Ok(channel) = plaintext {
        let mut health = HealthClient::new(channel);
        assert!(
            health
                .check(HealthCheckRequest {
                    service: String::new()
                })
                .await
                .is_err(),
            "the main port answered plaintext"
        );
    }

    // A worker holds a lease when shutdown begins.
    let config = server.client_config();
    let mut user = config.user_client().await.expect("user client");
    let run = create_run(
        &mut user,
        "held",
        small_run(Behaviour::WallSeek, 10, 2, 1, 3000, 29),
    )
    .await
    .expect("run created");
    let mut worker = config.worker_client().await.expect("worker client");
    let registered = worker
        .register(RegisterRequest {
            hostname: "holder".to_owned(),
            threads: 1,
            version: "test".to_owned(),
        })
        .await
        .expect("register")
        .into_inner();
    let leased = worker
        .lease_jobs(LeaseJobsRequest {
            worker_id: registered.worker_id.clone(),
            max_jobs: 4,
            wait_ms: 2000,
            worker_secret: registered.worker_secret.clone(),
        })
        .await
        .expect("lease")
        .into_inner();
    assert!(!leased.jobs.is_empty(), "run {} has jobs", run.run_id);

    let mut watch = health
        .watch(HealthCheckRequest {
            service: String::new(),
        })
        .await
        .expect("watch")
        .into_inner();
    let first = watch.message().await.expect("watch").expect("a status");
    assert_eq!(first.status, ServingStatus::Serving as i32);
    // SAFETY: a plain signal to the server process this test started.
    let pid = server.pid().expect("server running") as libc::pid_t;
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let next = tokio::time::timeout(Duration::from_secs(10), watch.message())
        .await
        .expect("a status change within 10 s")
        .expect("the watch stream")
        .expect("a status before the stream ends");
    assert_eq!(next.status, ServingStatus::NotServing as i32);
    let exit = server.stop().await.expect("the server exits");
    assert!(exit.success(), "{exit}; log:\n{}", server.log());
    assert!(
        server.log().contains("health port: NOT_SERVING"),
        "{}",
        server.log()
    );
}

/// Workers started with `--exit-when-done` (a Kubernetes Job's, a Slurm array's) do a run's
/// work alone and stop by themselves, exit code 0, once it is finished, and at once when no run is
/// open; a worker without the flag goes on waiting for work.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn workers_told_to_exit_when_done_stop_once_no_run_is_open() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (server, run) = server_with_run(
        dir.path(),
        "bounded",
        small_run(Behaviour::WallSeek, 8, 3, 1, 50, 11),
    )
    .await;
    let start_bounded = |name: &str| {
        WorkerProcess::start_with(
            &server,
            1,
            dir.path().join(format!("{name}.log")),
            &["--exit-when-done"],
        )
        .expect("worker")
    };
    // Only these two work on the run: one that stopped early would leave it unfinished.
    let mut bounded = [start_bounded("bounded0"), start_bounded("bounded1")];
    wait_finished(
        &server.client_config(),
        run.run_id,
        Duration::from_secs(120),
    )
    .await
    .expect("the run finishes");
    for worker in &mut bounded {
        let status = worker
            .wait_exit(Duration::from_secs(30))
            .await
            .unwrap_or_else(|e| panic!("{e:#}; log:\n{}", worker.log()));
        assert!(status.success(), "exit {status}; log:\n{}", worker.log());
        assert!(
            worker.log().contains("no run is open on the server"),
            "{}",
            worker.log()
        );
    }
    let store = server.store().await.expect("store");
    let jobs = store.jobs(run.run_id).await.expect("jobs");
    assert!(!jobs.is_empty() && jobs.iter().all(|job| job.state == "done"));
    store.close().await;

    // With nothing open, a worker with the flag stops at once; one without it stays.
    let mut lasting =
        WorkerProcess::start(&server, 1, dir.path().join("lasting.log")).expect("worker");
    let mut late = start_bounded("late");
    let status = late
        .wait_exit(Duration::from_secs(30))
        .await
        .unwrap_or_else(|e| panic!("{e:#}; log:\n{}", late.log()));
    assert!(status.success(), "exit {status}; log:\n{}", late.log());
    assert!(late.log().contains("submitted=0"), "{}", late.log());
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert!(
        !lasting.has_exited(),
        "a worker without the flag stopped:\n{}",
        lasting.log()
    );
    lasting.stop_cleanly().await;
}
