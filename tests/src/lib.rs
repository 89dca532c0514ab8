//! Test harness for the integration tests: finds the built binaries, starts them on loopback
//! ports with temporary databases, sends them signals, reads the store read-only, and waits with
//! deadlines. Every child process is killed when its handle is dropped, and every wait has a
//! deadline, so a failing test fails instead of hanging.
//!
//! Not a test itself, and not a client library (the tests use `evolve_worker::connect` for that).
//!
//! The binaries are taken from the test executable's own profile folder (`target/<profile>/`).
//! `cargo test --workspace [--release]` builds all three first (each binary's package has
//! integration tests of its own, which makes cargo build the binary); after `cargo test -p
//! evolve-tests` alone they may be missing or stale, so build them with `cargo build [--release]
//! -p evolve-server -p evolve-worker -p evolve-cli` first. Servers run with `[experiment] skip = true` (no default experiment) unless
//! told otherwise, a token ([`TEST_TOKEN`]) and short leases, on a port picked free just before.

use std::{
    collections::BTreeMap,
    fs::File,
    future::Future,
    net::TcpListener,
    path::{Path, PathBuf},
    process::{Child, Command, ExitStatus, Stdio},
    time::{Duration, Instant},
};

use anyhow::{Context, Result, bail};
use evolve_worker::{ClientConfig, UserClient};
use proto::v1::{Behaviour, CreateRunRequest, GetStatusRequest, Run, RunParameters, RunState};
use sqlx::{
    PgPool, Row,
    postgres::PgPoolOptions,
    sqlite::{SqliteConnectOptions, SqlitePool, SqlitePoolOptions},
};

/// The token every test server is started with.
pub const TEST_TOKEN: &str = "integration-test-token";

/// The target directory's profile folder (`target/<profile>/`) of the running test executable.
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable has a path");
    let mut dir = exe
        .parent()
        .expect("the test executable is in a folder")
        .to_path_buf();
    // Test executables live in target/<profile>/deps, binaries of `cargo run` in target/<profile>.
    if dir.ends_with("deps") {
        dir.pop();
    }
    dir
}

/// The path of a built workspace binary (`evolve-server`, `evolve-worker`, `evolve-cli`).
pub fn binary(name: &str) -> PathBuf {
    let path = profile_dir().join(name);
    assert!(
        path.is_file(),
        "{} not found: build it first (cargo test --workspace [--release] builds every binary; or \
         cargo build [--release] -p {name})",
        path.display()
    );
    path
}

/// A port on 127.0.0.1 that was free a moment ago.
pub fn free_port() -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    listener.local_addr().expect("bound address").port()
}

/// Polls `check` every 50 ms until it yields a value or `timeout` passes.
pub async fn wait_for<T, F, Fut>(what: &str, timeout: Duration, mut check: F) -> Result<T>
where
    F: FnMut() -> Fut,
    Fut: Future<Output = Option<T>>,
{
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(value) = check().await {
            return Ok(value);
        }
        if Instant::now() >= deadline {
            bail!(
                "timed out after {:.0} s waiting for {what}",
                timeout.as_secs_f64()
            );
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Sends `signal` to a child process.
pub fn signal(child: &Child, signal: libc::c_int) {
    let pid = libc::pid_t::try_from(child.id()).expect("pid fits");
    // SAFETY: kill(2) with a pid we own and a valid signal number has no memory effects.
    let _ = unsafe { libc::kill(pid, signal) };
}

/// Waits for a child to exit, killing it (SIGKILL) at the deadline.
pub async fn wait_exit(child: &mut Child, timeout: Duration) -> Result<ExitStatus> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "process {} did not exit within {:.0} s",
                child.id(),
                timeout.as_secs_f64()
            );
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn kill_and_reap(child: &mut Option<Child>) {
    if let Some(mut child) = child.take() {
        let _ = child.kill();
        let _ = child.wait();
    }
}

fn log_file(path: &Path) -> Result<(File, File)> {
    let file = File::options().create(true).append(true).open(path)?;
    let clone = file.try_clone()?;
    Ok((file, clone))
}

/// Settings of a test server.
#[derive(Clone, Debug)]
pub struct ServerOptions {
    /// Seconds a lease lasts without a heartbeat.
    pub lease_seconds: u32,
    /// Start with an empty database (no default experiment): writes a config file with
    /// `[experiment] skip = true` and passes it with `--config`.
    pub empty: bool,
    /// More flags for `evolve-server start`.
    pub extra_args: Vec<String>,
    /// Serve TLS with these files (clients then use `https://` and trust the CA).
    pub tls: Option<TlsFiles>,
    /// Keep the state in this PostgreSQL database (a `postgres://` URL) instead of a SQLite
    /// file in the test's folder.
    pub postgres: Option<String>,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            lease_seconds: 3,
            empty: true,
            extra_args: Vec::new(),
            tls: None,
            postgres: None,
        }
    }
}

/// PEM files of a test PKI: a CA and a server certificate it signed.
#[derive(Clone, Debug)]
pub struct TlsFiles {
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
}

impl TlsFiles {
    /// Makes the files as the README says, with `evolve-server tls init --names NAMES --out
    /// DIR` (`names` comma-separated; empty: the loopback names only), into `dir`.
    pub fn init(dir: &Path, names: &str) -> Result<TlsFiles> {
        let mut command = Command::new(binary("evolve-server"));
        command.args(["tls", "init", "--out"]).arg(dir);
        if !names.is_empty() {
            command.args(["--names", names]);
        }
        let output = command.output().context("run evolve-server tls init")?;
        if !output.status.success() {
            bail!(
                "evolve-server tls init failed with {}: {}",
                output.status,
                String::from_utf8_lossy(&output.stderr)
            );
        }
        Ok(TlsFiles {
            ca: dir.join("ca.pem"),
            cert: dir.join("server.pem"),
            key: dir.join("server.key"),
        })
    }

    /// Makes a fresh CA and a certificate for `localhost` and `127.0.0.1` signed by it, and
    /// writes the three PEM files into `dir` (names prefixed with `prefix`).
    pub fn generate(dir: &Path, prefix: &str) -> Result<TlsFiles> {
        use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair, KeyUsagePurpose};
        let mut ca_params = CertificateParams::new(Vec::<String>::new())?;
        ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        ca_params.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        let ca_key = KeyPair::generate()?;
        let ca_cert = ca_params.self_signed(&ca_key)?;
        let issuer = Issuer::new(ca_params, ca_key);
        let server_params =
            CertificateParams::new(vec!["localhost".to_owned(), "127.0.0.1".to_owned()])?;
        let server_key = KeyPair::generate()?;
        let server_cert = server_params.signed_by(&server_key, &issuer)?;
        let files = TlsFiles {
            ca: dir.join(format!("{prefix}ca.pem")),
            cert: dir.join(format!("{prefix}server.pem")),
            key: dir.join(format!("{prefix}server.key")),
        };
        std::fs::write(&files.ca, ca_cert.pem())?;
        std::fs::write(&files.cert, server_cert.pem())?;
        std::fs::write(&files.key, server_key.serialize_pem())?;
        Ok(files)
    }
}

/// A real `evolve-server` process on a loopback port with a database in a temporary folder.
pub struct ServerProcess {
    child: Option<Child>,
    pub port: u16,
    pub db_path: PathBuf,
    pub log_path: PathBuf,
    options: ServerOptions,
}

impl ServerProcess {
    /// Starts a server with its database in `dir` and waits until it answers.
    pub async fn start(dir: &Path, options: ServerOptions) -> Result<ServerProcess> {
        let mut server = ServerProcess::new(dir, options);
        server.spawn().await?;
        Ok(server)
    }

    /// Starts a server with its database in `dir` and waits only until its port accepts
    /// connections (for servers whose certificate no client trusts).
    pub async fn start_listening(dir: &Path, options: ServerOptions) -> Result<ServerProcess> {
        let mut server = ServerProcess::new(dir, options);
        server.spawn_child()?;
        let port = server.port;
        let listening = wait_for(
            "the server's port to accept connections",
            Duration::from_secs(20),
            || async move {
                tokio::net::TcpStream::connect(("127.0.0.1", port))
                    .await
                    .ok()
                    .map(drop)
            },
        )
        .await;
        listening.with_context(|| format!("log:\n{}", server.log()))?;
        Ok(server)
    }

    fn new(dir: &Path, options: ServerOptions) -> ServerProcess {
        ServerProcess {
            child: None,
            port: free_port(),
            db_path: dir.join("evolve.db"),
            log_path: dir.join("server.log"),
            options,
        }
    }

    /// The command line after `evolve-server`.
    pub fn args(&self) -> Vec<String> {
        let mut args = vec![
            "start".to_owned(),
            "--listen".to_owned(),
            format!("127.0.0.1:{}", self.port),
            "--db".to_owned(),
            self.db_url(),
            "--token".to_owned(),
            TEST_TOKEN.to_owned(),
            "--lease-seconds".to_owned(),
            self.options.lease_seconds.to_string(),
        ];
        if self.options.empty {
            args.push("--config".to_owned());
            args.push(self.config_path().display().to_string());
        }
        if let Some(tls) = &self.options.tls {
            args.push("--tls-cert".to_owned());
            args.push(tls.cert.display().to_string());
            args.push("--tls-key".to_owned());
            args.push(tls.key.display().to_string());
        }
        args.extend(self.options.extra_args.iter().cloned());
        args
    }

    /// What `--db` names: the PostgreSQL URL, or the SQLite file in the test's folder.
    pub fn db_url(&self) -> String {
        match &self.options.postgres {
            Some(url) => url.clone(),
            None => self.db_path.display().to_string(),
        }
    }

    /// The server's store, opened read-only (SQLite) or on a connection of its own (PostgreSQL).
    pub async fn store(&self) -> Result<Store> {
        match &self.options.postgres {
            Some(url) => Store::open_postgres(url).await,
            None => Store::open(&self.db_path).await,
        }
    }

    fn config_path(&self) -> PathBuf {
        self.db_path.with_file_name("server.toml")
    }

    async fn spawn(&mut self) -> Result<()> {
        self.spawn_child()?;
        self.wait_ready(Duration::from_secs(20)).await
    }

    fn spawn_child(&mut self) -> Result<()> {
        if self.options.empty {
            std::fs::write(self.config_path(), "[experiment]\nskip = true\n")?;
        }
        let (out, err) = log_file(&self.log_path)?;
        let child = Command::new(binary("evolve-server"))
            .args(self.args())
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .context("start evolve-server")?;
        self.child = Some(child);
        Ok(())
    }

    /// Waits until the server answers a status request.
    pub async fn wait_ready(&mut self, timeout: Duration) -> Result<()> {
        let config = self.client_config();
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(child) = &mut self.child
                && let Some(status) = child.try_wait()?
            {
                bail!(
                    "evolve-server exited with {status} at start; log:\n{}",
                    self.log()
                );
            }
            if let Ok(mut client) = config.user_client().await
                && client.get_status(GetStatusRequest {}).await.is_ok()
            {
                return Ok(());
            }
            if Instant::now() >= deadline {
                bail!(
                    "evolve-server did not answer within {timeout:?}; log:\n{}",
                    self.log()
                );
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// `http://127.0.0.1:<port>` (`https://` when the server serves TLS).
    pub fn url(&self) -> String {
        let scheme = if self.options.tls.is_some() {
            "https"
        } else {
            "http"
        };
        format!("{scheme}://127.0.0.1:{}", self.port)
    }

    /// The CA file clients must trust, when the server serves TLS.
    pub fn tls_ca(&self) -> Option<&Path> {
        self.options.tls.as_ref().map(|tls| tls.ca.as_path())
    }

    /// How to reach this server (with the test token, and the CA when it serves TLS).
    pub fn client_config(&self) -> ClientConfig {
        let mut config = ClientConfig::new(self.url()).with_token(TEST_TOKEN);
        config.tls_ca = self.tls_ca().map(Path::to_path_buf);
        config
    }

    /// A connected user-service client.
    pub async fn user_client(&self) -> Result<UserClient> {
        Ok(self.client_config().user_client().await?)
    }

    /// The server's process id while it runs.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// Kills the server with SIGKILL and reaps it.
    pub fn kill9(&mut self) {
        kill_and_reap(&mut self.child);
    }

    /// Starts the server again on the same port and database.
    pub async fn restart(&mut self) -> Result<()> {
        self.kill9();
        self.spawn().await
    }

    /// Stops the server with SIGTERM and waits for it to exit.
    pub async fn stop(&mut self) -> Result<ExitStatus> {
        let Some(mut child) = self.child.take() else {
            bail!("server not running")
        };
        signal(&child, libc::SIGTERM);
        wait_exit(&mut child, Duration::from_secs(15)).await
    }

    /// The server's log so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log_path).unwrap_or_default()
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        kill_and_reap(&mut self.child);
    }
}

/// A real `evolve-worker` process.
pub struct WorkerProcess {
    child: Option<Child>,
    pub log_path: PathBuf,
}

impl WorkerProcess {
    /// Starts a worker with `threads` threads against `server`, logging to `log_path`.
    pub fn start(server: &ServerProcess, threads: u32, log_path: PathBuf) -> Result<WorkerProcess> {
        WorkerProcess::start_with(server, threads, log_path, &[])
    }

    /// As [`WorkerProcess::start`], with more flags.
    pub fn start_with(
        server: &ServerProcess,
        threads: u32,
        log_path: PathBuf,
        extra_args: &[&str],
    ) -> Result<WorkerProcess> {
        WorkerProcess::spawn(server, threads, log_path, extra_args, None)
    }

    /// As [`WorkerProcess::start`], in the working folder `cwd`.
    pub fn start_in(
        server: &ServerProcess,
        threads: u32,
        log_path: PathBuf,
        cwd: &Path,
    ) -> Result<WorkerProcess> {
        WorkerProcess::spawn(server, threads, log_path, &[], Some(cwd))
    }

    fn spawn(
        server: &ServerProcess,
        threads: u32,
        log_path: PathBuf,
        extra_args: &[&str],
        cwd: Option<&Path>,
    ) -> Result<WorkerProcess> {
        let (out, err) = log_file(&log_path)?;
        let mut command = Command::new(binary("evolve-worker"));
        if let Some(ca) = server.tls_ca() {
            command.arg("--tls-ca").arg(ca);
        }
        if let Some(cwd) = cwd {
            command.current_dir(cwd);
        }
        let child = command
            .arg("--server")
            .arg(server.url())
            .arg("--token")
            .arg(TEST_TOKEN)
            .arg("--threads")
            .arg(threads.to_string())
            .args(extra_args)
            .env("RUST_LOG", "info")
            .env_remove("EVOLVE_SERVER")
            .env_remove("EVOLVE_TOKEN")
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .context("start evolve-worker")?;
        Ok(WorkerProcess {
            child: Some(child),
            log_path,
        })
    }

    fn child(&self) -> &Child {
        self.child.as_ref().expect("worker running")
    }

    /// The worker's process id.
    pub fn pid(&self) -> u32 {
        self.child().id()
    }

    /// Kills the worker with SIGKILL and reaps it.
    pub fn kill9(&mut self) {
        kill_and_reap(&mut self.child);
    }

    /// Stops the process (SIGSTOP): it keeps its connections but does nothing.
    pub fn pause(&self) {
        signal(self.child(), libc::SIGSTOP);
    }

    /// Lets a paused process run again (SIGCONT).
    pub fn resume(&self) {
        signal(self.child(), libc::SIGCONT);
    }

    /// Asks the worker to shut down (SIGTERM) and waits for its exit status.
    pub async fn terminate(&mut self, timeout: Duration) -> Result<ExitStatus> {
        let Some(mut child) = self.child.take() else {
            bail!("worker not running")
        };
        signal(&child, libc::SIGTERM);
        wait_exit(&mut child, timeout).await
    }

    /// Waits for the worker to exit by itself, at most `timeout`; returns its exit status.
    pub async fn wait_exit(&mut self, timeout: Duration) -> Result<ExitStatus> {
        let Some(child) = self.child.as_mut() else {
            bail!("worker not running")
        };
        let status = wait_exit(child, timeout).await?;
        self.child = None;
        Ok(status)
    }

    /// Stops the worker with SIGTERM and panics, showing its log, unless it exits 0 within 20 s.
    pub async fn stop_cleanly(&mut self) {
        let status = self
            .terminate(Duration::from_secs(20))
            .await
            .expect("worker exits");
        assert!(
            status.success(),
            "worker exit {status}; log:\n{}",
            self.log()
        );
    }

    /// Whether the process has exited.
    pub fn has_exited(&mut self) -> bool {
        match &mut self.child {
            Some(child) => !matches!(child.try_wait(), Ok(None)),
            None => true,
        }
    }

    /// The worker's log so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log_path).unwrap_or_default()
    }
}

impl Drop for WorkerProcess {
    fn drop(&mut self) {
        if let Some(child) = &self.child {
            // A stopped process must be continued to die promptly on some kernels' accounting.
            signal(child, libc::SIGCONT);
        }
        kill_and_reap(&mut self.child);
    }
}

/// Runs `evolve-cli` with `args` (plus `--server` and `--token` of `server` when given) and
/// returns its output, killing it after 60 s.
pub async fn cli(server: Option<&ServerProcess>, args: &[&str]) -> Result<std::process::Output> {
    let mut command = tokio::process::Command::new(binary("evolve-cli"));
    command
        .args(args)
        .env_remove("EVOLVE_SERVER")
        .env_remove("EVOLVE_TOKEN")
        .kill_on_drop(true);
    if let Some(server) = server {
        command
            .arg("--server")
            .arg(server.url())
            .arg("--token")
            .arg(TEST_TOKEN);
        if let Some(ca) = server.tls_ca() {
            command.arg("--tls-ca").arg(ca);
        }
    }
    let output = tokio::time::timeout(Duration::from_secs(60), command.output())
        .await
        .context("evolve-cli did not finish within 60 s")??;
    Ok(output)
}

/// CPU seconds (user + system) a live process has used so far, from `/proc/<pid>/stat`.
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no memory effects.
    let per_second = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(ticks / per_second)
}

/// CPU time (user + system, seconds) of each thread of process `pid`, summed by thread name
/// (`tokio-runtime-w`, `sqlx-sqlite-wor`, ...), from `/proc/<pid>/task/*/stat`.
pub fn thread_cpu_seconds(pid: u32) -> BTreeMap<String, f64> {
    // SAFETY: sysconf has no memory effects.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    let mut by_name = BTreeMap::new();
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return by_name;
    };
    for task in tasks.flatten() {
        let Ok(stat) = std::fs::read_to_string(task.path().join("stat")) else {
            continue;
        };
        // "tid (name) state ppid ... utime stime ...": fields 14 and 15, counting from 1.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = stat[open + 1..close].to_owned();
        let fields: Vec<&str> = stat[close + 1..].split_whitespace().collect();
        let field = |i: usize| {
            fields
                .get(i)
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0)
        };
        // After the name, field 3 (state) is index 0, so utime (14) is index 11, stime index 12.
        *by_name.entry(name).or_insert(0.0) += (field(11) + field(12)) as f64 / ticks;
    }
    by_name
}

/// Small but real run parameters: `population` genomes, `generations` generations, one
/// `trials`-trial evaluation of `control_steps` steps each.
pub fn small_run(
    behaviour: Behaviour,
    population: u32,
    generations: u32,
    trials: u32,
    control_steps: u32,
    seed: u64,
) -> RunParameters {
    RunParameters {
        behaviour: behaviour as i32,
        population,
        generations,
        trials_per_genome: trials,
        seed,
        control_steps,
        ..RunParameters::default()
    }
}

/// Creates a run through `UserService.CreateRun`.
pub async fn create_run(
    client: &mut UserClient,
    name: &str,
    parameters: RunParameters,
) -> Result<Run> {
    let request = CreateRunRequest {
        name: name.to_owned(),
        parameters: Some(parameters),
    };
    Ok(client
        .create_run(request)
        .await
        .context("CreateRun")?
        .into_inner())
}

/// A server with default options on a fresh SQLite database in `dir`, and one run created on it
/// through `UserService.CreateRun`.
pub async fn server_with_run(
    dir: &Path,
    name: &str,
    parameters: RunParameters,
) -> (ServerProcess, Run) {
    let server = ServerProcess::start(dir, ServerOptions::default())
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    let run = create_run(&mut client, name, parameters)
        .await
        .expect("run");
    (server, run)
}

/// The run `run_id` as the server reports it (a fresh connection each time, so it survives
/// server restarts).
pub async fn run_status(config: &ClientConfig, run_id: i64) -> Result<Run> {
    let mut client = config.user_client().await?;
    let status = client.get_status(GetStatusRequest {}).await?.into_inner();
    status
        .runs
        .into_iter()
        .find(|run| run.run_id == run_id)
        .with_context(|| format!("run {run_id} not in the status"))
}

/// Waits until the run is finished (polling the server; tolerant of it being away for a while).
pub async fn wait_finished(config: &ClientConfig, run_id: i64, timeout: Duration) -> Result<Run> {
    wait_for(&format!("run {run_id} to finish"), timeout, || async {
        match run_status(config, run_id).await {
            Ok(run) if run.state == RunState::Finished as i32 => Some(run),
            _ => None,
        }
    })
    .await
}

/// Waits until the run has `jobs` or more jobs done.
pub async fn wait_jobs_done(
    config: &ClientConfig,
    run_id: i64,
    jobs: u64,
    timeout: Duration,
) -> Result<Run> {
    wait_for(
        &format!("run {run_id} to have {jobs} jobs done"),
        timeout,
        || async {
            match run_status(config, run_id).await {
                Ok(run) if run.jobs_done >= jobs || run.state == RunState::Finished as i32 => {
                    Some(run)
                }
                _ => None,
            }
        },
    )
    .await
}

/// One row of the `jobs` table.
#[derive(Clone, Debug, PartialEq)]
pub struct JobRow {
    pub job_id: i64,
    pub genome_id: i64,
    pub generation: i64,
    pub trial: i64,
    pub seed: u64,
    pub state: String,
    pub fitness: Option<f64>,
    pub steps: Option<i64>,
    pub termination: Option<String>,
}

/// One row of the `genomes` table, weights decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct GenomeRow {
    pub genome_id: i64,
    pub generation: i64,
    pub index: i64,
    pub weights: Vec<f64>,
    pub fitness: Option<f64>,
    pub parent_a: Option<i64>,
    pub parent_b: Option<i64>,
}

/// A run's history in a form that compares bit for bit across runs: per genome, its place,
/// the bits of its weights and fitness, its parents by place, and per job its seed and the bits
/// of its fitness.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct History {
    pub genomes: Vec<GenomeHistory>,
    pub jobs: Vec<JobHistory>,
}

/// (generation, index, weight bits, fitness bits, parents as (generation, index)).
pub type GenomeHistory = (i64, i64, Vec<u64>, Option<u64>, Vec<(i64, i64)>);
/// (generation, index, trial, seed, state, fitness bits).
pub type JobHistory = (i64, i64, i64, u64, String, Option<u64>);

/// The store, opened read-only (SQLite) or on a connection of its own (PostgreSQL).
pub struct Store {
    pool: Pool,
}

enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// Runs one query with its binds on whichever engine the store is, mapping every row.
macro_rules! rows {
    ($store:expr, $sql:expr, [$($bind:expr),*], |$row:ident| $map:expr) => {
        match &$store.pool {
            Pool::Sqlite(pool) => sqlx::query($sql)$(.bind($bind))*.fetch_all(pool).await?
                .iter().map(|$row| $map).collect::<Vec<_>>(),
            Pool::Postgres(pool) => sqlx::query($sql)$(.bind($bind))*.fetch_all(pool).await?
                .iter().map(|$row| $map).collect::<Vec<_>>(),
        }
    };
}

impl Store {
    /// Opens the SQLite database at `path` read-only.
    pub async fn open(path: &Path) -> Result<Store> {
        let options = SqliteConnectOptions::new().filename(path).read_only(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options)
            .await
            .with_context(|| format!("open {} read-only", path.display()))?;
        Ok(Store {
            pool: Pool::Sqlite(pool),
        })
    }

    /// Connects to the PostgreSQL database at `url`.
    pub async fn open_postgres(url: &str) -> Result<Store> {
        let pool = PgPoolOptions::new()
            .max_connections(1)
            .connect(url)
            .await
            .with_context(|| format!("connect to {url}"))?;
        Ok(Store {
            pool: Pool::Postgres(pool),
        })
    }

    /// `PRAGMA integrity_check`'s answer (`"ok"` when sound); on PostgreSQL, `"ok"` when every
    /// table reads through and every reference the schema leaves to the writer holds.
    pub async fn integrity_check(&self) -> Result<String> {
        match &self.pool {
            Pool::Sqlite(pool) => {
                let rows = sqlx::query("PRAGMA integrity_check")
                    .fetch_all(pool)
                    .await?;
                let lines: Vec<String> = rows.iter().map(|row| row.get::<String, _>(0)).collect();
                Ok(lines.join("\n"))
            }
            Pool::Postgres(pool) => {
                for table in ["runs", "generations", "genomes", "jobs", "workers"] {
                    sqlx::query(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM {table}")))
                        .fetch_one(pool)
                        .await?;
                }
                let rows = sqlx::query(evolve_server::store::postgres::REFERENCE_CHECK)
                    .fetch_all(pool)
                    .await?;
                Ok(evolve_server::store::postgres::broken_references(
                    rows.iter().map(|row| (row.get(0), row.get(1))).collect(),
                ))
            }
        }
    }

    /// Every job of a run, by job id.
    pub async fn jobs(&self, run_id: i64) -> Result<Vec<JobRow>> {
        Ok(rows!(
            self,
            "SELECT job_id, genome_id, generation, trial, seed, state, fitness, steps, \
             termination FROM jobs WHERE run_id = $1 ORDER BY job_id",
            [run_id],
            |row| JobRow {
                job_id: row.get(0),
                genome_id: row.get(1),
                generation: row.get(2),
                trial: row.get(3),
                seed: row.get::<i64, _>(4) as u64,
                state: row.get(5),
                fitness: row.get(6),
                steps: row.get(7),
                termination: row.get(8),
            }
        ))
    }

    /// Every genome of a run, by generation and index.
    pub async fn genomes(&self, run_id: i64) -> Result<Vec<GenomeRow>> {
        rows!(
            self,
            "SELECT genome_id, generation, idx, weights, fitness, parent_a, parent_b \
             FROM genomes WHERE run_id = $1 ORDER BY generation, idx",
            [run_id],
            |row| {
                let blob: Vec<u8> = row.get(3);
                Ok(GenomeRow {
                    genome_id: row.get(0),
                    generation: row.get(1),
                    index: row.get(2),
                    weights: weights_of(&blob)?,
                    fitness: row.get(4),
                    parent_a: row.get(5),
                    parent_b: row.get(6),
                })
            }
        )
        .into_iter()
        .collect()
    }

    /// The weights of a genome.
    pub async fn genome_weights(&self, genome_id: i64) -> Result<Vec<f64>> {
        let blobs = rows!(
            self,
            "SELECT weights FROM genomes WHERE genome_id = $1",
            [genome_id],
            |row| row.get::<Vec<u8>, _>(0)
        );
        let blob = blobs.first().context("no such genome")?;
        weights_of(blob)
    }

    /// A salience run's behaviour genome ids: wall-seek, corner-seek, cylinder-seek.
    pub async fn behaviour_genome_ids(&self, run_id: i64) -> Result<[Option<i64>; 3]> {
        rows!(
            self,
            "SELECT wall_seek_genome_id, corner_seek_genome_id, cylinder_seek_genome_id \
             FROM runs WHERE run_id = $1",
            [run_id],
            |row| [row.get(0), row.get(1), row.get(2)]
        )
        .into_iter()
        .next()
        .context("no such run")
    }

    /// A run's state column (`waiting`, `running`, `finished`).
    pub async fn run_state(&self, run_id: i64) -> Result<String> {
        rows!(
            self,
            "SELECT state FROM runs WHERE run_id = $1",
            [run_id],
            |row| row.get::<String, _>(0)
        )
        .into_iter()
        .next()
        .context("no such run")
    }

    /// The run's history in comparable form.
    pub async fn history(&self, run_id: i64) -> Result<History> {
        let genomes = self.genomes(run_id).await?;
        let place: std::collections::BTreeMap<i64, (i64, i64)> = genomes
            .iter()
            .map(|g| (g.genome_id, (g.generation, g.index)))
            .collect();
        let jobs = self.jobs(run_id).await?;
        let mut job_rows: Vec<_> = jobs
            .iter()
            .map(|job| {
                let (generation, index) = place.get(&job.genome_id).copied().unwrap_or((-1, -1));
                (
                    generation,
                    index,
                    job.trial,
                    job.seed,
                    job.state.clone(),
                    job.fitness.map(f64::to_bits),
                )
            })
            .collect();
        job_rows.sort_by_key(|job| (job.0, job.1, job.2));
        Ok(History {
            genomes: genomes
                .iter()
                .map(|g| {
                    let parents = [g.parent_a, g.parent_b]
                        .into_iter()
                        .flatten()
                        .map(|id| place.get(&id).copied().unwrap_or((-1, -1)))
                        .collect();
                    (
                        g.generation,
                        g.index,
                        g.weights.iter().map(|w| w.to_bits()).collect(),
                        g.fitness.map(f64::to_bits),
                        parents,
                    )
                })
                .collect(),
            jobs: job_rows,
        })
    }

    /// Closes the pool.
    pub async fn close(self) {
        match self.pool {
            Pool::Sqlite(pool) => pool.close().await,
            Pool::Postgres(pool) => pool.close().await,
        }
    }
}

/// Weights as stored: little-endian f64s.
fn weights_of(blob: &[u8]) -> Result<Vec<f64>> {
    if !blob.len().is_multiple_of(8) {
        bail!("genome weights blob of {} bytes", blob.len());
    }
    Ok(blob
        .chunks_exact(8)
        .map(|chunk| f64::from_le_bytes(chunk.try_into().expect("8 bytes")))
        .collect())
}

/// Checks the bookkeeping of a finished run: every job done exactly once with a finite fitness
/// and every evaluated genome's fitness the mean of its jobs (summed in trial order). Returns the
/// number of jobs.
pub fn check_jobs_and_fitness(
    jobs: &[JobRow],
    genomes: &[GenomeRow],
    trials: i64,
) -> Result<usize> {
    let mut by_genome: std::collections::BTreeMap<i64, Vec<&JobRow>> = Default::default();
    for job in jobs {
        if job.state != "done" {
            bail!("job {} is {} at the end", job.job_id, job.state);
        }
        let Some(fitness) = job.fitness else {
            bail!("job {} done without fitness", job.job_id)
        };
        if !fitness.is_finite() {
            bail!("job {} has fitness {fitness}", job.job_id);
        }
        by_genome.entry(job.genome_id).or_default().push(job);
    }
    for genome in genomes {
        let Some(list) = by_genome.get_mut(&genome.genome_id) else {
            // A genome of a generation never evaluated (the run stopped before it).
            if genome.fitness.is_some() {
                bail!("genome {} has a fitness but no jobs", genome.genome_id);
            }
            continue;
        };
        list.sort_by_key(|job| job.trial);
        let trial_numbers: Vec<i64> = list.iter().map(|job| job.trial).collect();
        let expected: Vec<i64> = (0..trials).collect();
        if trial_numbers != expected {
            bail!(
                "genome {} has trials {trial_numbers:?}, expected {expected:?}",
                genome.genome_id
            );
        }
        let sum: f64 = list.iter().map(|job| job.fitness.unwrap_or(f64::NAN)).sum();
        let mean = sum / trials as f64;
        match genome.fitness {
            Some(fitness) if fitness.to_bits() == mean.to_bits() => {}
            other => bail!(
                "genome {} (generation {}, index {}) has fitness {other:?}, its jobs' mean is {mean}",
                genome.genome_id,
                genome.generation,
                genome.index
            ),
        }
    }
    Ok(jobs.len())
}

/// A benchmark's list of seeds or seed sets: `LOW-HIGH` (inclusive) or `A,B,C`; `flag` names
/// the option in errors.
pub fn parse_seed_list(flag: &str, text: &str) -> Result<Vec<u64>> {
    if let Some((low, high)) = text.split_once('-') {
        let low: u64 = low
            .parse()
            .with_context(|| format!("{flag}: a range is LOW-HIGH"))?;
        let high: u64 = high
            .parse()
            .with_context(|| format!("{flag}: a range is LOW-HIGH"))?;
        if low > high {
            bail!("{flag}: empty range {text}");
        }
        return Ok((low..=high).collect());
    }
    text.split(',')
        .map(|value| {
            value
                .trim()
                .parse()
                .with_context(|| format!("{flag}: whole numbers"))
        })
        .collect()
}
