//! The server commands of `evolve-cli` against a real coordinator (the server library, run
//! in-process on 127.0.0.1:0 with a temporary database and a token).

use std::process::{Command, Output};

/// A gRPC channel to the coordinator at `url`.
pub(crate) async fn channel(url: &str) -> tonic::transport::Channel {
    tonic::transport::Channel::from_shared(url.to_owned())
        .expect("url")
        .connect()
        .await
        .expect("connect")
}

/// Evolves every pending job to the end, as a worker would but without the physics: each
/// fitness trial's result is `fitness(weights, seed)`; leases up to `max_jobs` at a time.
pub(crate) async fn evolve_with(url: &str, max_jobs: u32, fitness: impl Fn(&[f64], u64) -> f64) {
    use proto::v1 as pb;
    let mut workers = pb::worker_service_client::WorkerServiceClient::new(channel(url).await);
    let registered = workers
        .register(pb::RegisterRequest {
            hostname: "test".into(),
            threads: 1,
            version: "test".into(),
        })
        .await
        .expect("register")
        .into_inner();
    loop {
        let jobs = workers
            .lease_jobs(pb::LeaseJobsRequest {
                worker_id: registered.worker_id.clone(),
                worker_secret: registered.worker_secret.clone(),
                max_jobs,
                wait_ms: 0,
            })
            .await
            .expect("lease")
            .into_inner()
            .jobs;
        if jobs.is_empty() {
            break;
        }
        let results = jobs
            .iter()
            .map(|job| {
                let Some(pb::job::Task::FitnessTrial(trial)) = &job.task else {
                    panic!("a fitness trial");
                };
                pb::JobResult {
                    job_id: job.job_id,
                    lease_token: job.lease_token.clone(),
                    fitness: fitness(&trial.weights, job.seed),
                    steps: 1,
                    termination: "completed".into(),
                    foraging: None,
                }
            })
            .collect();
        workers
            .submit_results(pb::SubmitResultsRequest {
                worker_id: registered.worker_id.clone(),
                worker_secret: registered.worker_secret.clone(),
                results,
                lease_max_jobs: 0,
            })
            .await
            .expect("submit");
    }
}

/// A coordinator run in-process on 127.0.0.1 with a temporary database, stopped when dropped.
pub(crate) struct Server {
    pub(crate) url: String,
    pub(crate) runtime: tokio::runtime::Runtime,
    _dir: tempfile::TempDir,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
    }
}

const TOKEN: &str = "test-token";

fn start_server() -> Server {
    start_server_with(|config| config.token = Some(TOKEN.to_owned()))
}

/// A coordinator with the defaults but what `configure` changes.
pub(crate) fn start_server_with(
    configure: impl FnOnce(&mut evolve_server::ServerConfig),
) -> Server {
    let dir = tempfile::tempdir().expect("temp dir");
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .expect("bind");
    let url = format!("http://{}", listener.local_addr().expect("address"));
    let mut config = evolve_server::ServerConfig::new(dir.path().join("evolve.db"));
    configure(&mut config);
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    runtime.spawn(async move {
        let shutdown = async move {
            let _ = stopped.await;
        };
        if let Err(error) = evolve_server::run(config, listener, shutdown).await {
            eprintln!("server stopped: {error}");
        }
    });
    Server {
        url,
        runtime,
        _dir: dir,
        stop: Some(stop),
    }
}

fn cli(server: &Server, token: Option<&str>, args: &[&str]) -> Output {
    let mut command = Command::new(evolve_tests::binary("evolve-cli"));
    command
        .args(args)
        .env("EVOLVE_SERVER", &server.url)
        .env_remove("EVOLVE_TOKEN");
    if let Some(token) = token {
        command.env("EVOLVE_TOKEN", token);
    }
    command.output().expect("the binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// The command failed (exit 1) with a message that says `what`.
fn fails_with(output: &Output, what: &str) {
    assert_eq!(output.status.code(), Some(1), "{}", text(&output.stderr));
    assert!(
        text(&output.stderr).contains(what),
        "{}",
        text(&output.stderr)
    );
}

#[test]
fn the_server_commands_work_and_fail_clearly() {
    let server = start_server();

    // Without or with a wrong token: one line naming the server, exit 1.
    for token in [None, Some("wrong")] {
        let output = cli(&server, token, &["status"]);
        assert_eq!(output.status.code(), Some(1), "{}", text(&output.stderr));
        let message = text(&output.stderr);
        assert!(
            message.contains("UNAUTHENTICATED") && message.contains(&server.url),
            "{message}"
        );
    }

    let output = cli(&server, Some(TOKEN), &["status"]);
    assert!(output.status.success(), "{}", text(&output.stderr));
    let status = text(&output.stdout);
    assert!(
        status.contains("wall-seek") && status.contains("live workers: 0"),
        "{status}"
    );

    // Nothing evaluated yet: NOT_FOUND is a clear message and exit 1.
    let output = cli(
        &server,
        Some(TOKEN),
        &["fetch-best", "--behaviour", "corner-seek"],
    );
    fails_with(&output, "no corner-seek genome");

    // The server trains cylinder-seek itself: its genome is there at once.
    let dir = tempfile::tempdir().expect("temp dir");
    let genome = dir.path().join("cylinder-seek.json");
    let output = cli(
        &server,
        Some(TOKEN),
        &[
            "fetch-best",
            "--behaviour",
            "cylinder-seek",
            "--out",
            genome.to_str().expect("utf-8"),
        ],
    );
    assert!(output.status.success(), "{}", text(&output.stderr));
    let file = evo::GenomeFile::read(&genome).expect("a valid genome file");
    assert_eq!(file.behaviour, evo::Behaviour::CylinderSeek);
    // It was trained, not evolved in fitness trials: there is nothing to re-evaluate it in.
    let output = cli(
        &server,
        Some(TOKEN),
        &[
            "fetch-best",
            "--behaviour",
            "cylinder-seek",
            "--reevaluate",
            "2",
        ],
    );
    fails_with(&output, "wall-seek and corner-seek");
    let output = cli(
        &server,
        Some(TOKEN),
        &[
            "fetch-best",
            "--behaviour",
            "wall-seek",
            "--candidates",
            "3",
        ],
    );
    assert_eq!(
        output.status.code(),
        Some(2),
        "--candidates needs --reevaluate"
    );

    let output = cli(
        &server,
        Some(TOKEN),
        &[
            "runs",
            "create",
            "--behaviour",
            "wall-seek",
            "--population",
            "10",
            "--generations",
            "2",
            "--trials",
            "1",
            "--seed",
            "5",
            "--name",
            "tiny",
        ],
    );
    assert!(output.status.success(), "{}", text(&output.stderr));
    let created = text(&output.stdout);
    assert!(
        created.contains("\"tiny\"") && created.contains("population 10"),
        "{created}"
    );

    let output = cli(&server, Some(TOKEN), &["runs", "list"]);
    assert!(output.status.success());
    assert!(text(&output.stdout).contains("tiny"));

    // A run with no finished generation has nothing to plot.
    let png = dir.path().join("fitness.png");
    let output = cli(
        &server,
        Some(TOKEN),
        &[
            "plot",
            "fitness",
            "--behaviour",
            "wall-seek",
            "--out",
            png.to_str().expect("utf-8"),
        ],
    );
    fails_with(&output, "no completed generation");

    let output = cli(
        &server,
        Some(TOKEN),
        &[
            "runs",
            "create",
            "--behaviour",
            "wall-seek",
            "--mutation-rate",
            "2",
        ],
    );
    fails_with(&output, "--mutation-rate");

    // `watch` prints one line per run (no terminal here) and ends cleanly on Ctrl-C.
    let mut watch = Command::new(evolve_tests::binary("evolve-cli"))
        .arg("watch")
        .env("EVOLVE_SERVER", &server.url)
        .env("EVOLVE_TOKEN", TOKEN)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("watch starts");
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(
        watch.stdout.take().expect("stdout"),
    ));
    let first = lines.next().expect("a progress line").expect("utf-8");
    assert!(first.starts_with("run "), "{first}");
    let pid = i32::try_from(watch.id()).expect("pid");
    // SAFETY: sends SIGINT to the child this test started.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let status = watch.wait().expect("watch ends");
    assert!(status.success(), "watch exited with {status}");
    assert_eq!(
        rest.last().map(String::as_str),
        Some("interrupted"),
        "{rest:?}"
    );
}
