//! The Slurm job array of `deploy/slurm/evolve-workers.sbatch` on a real one-node Slurm cluster
//! started here (munged, slurmctld and slurmd with a generated `slurm.conf` in a temporary
//! folder, on loopback ports): submitted against a loopback coordinator (the real
//! `evolve-server`), its workers finish the run with the same history, bit for bit, as local
//! worker processes give the same run seed; cancelled, they drain and the array ends. The
//! daemons are stopped at the end. Needs Debian's `slurm-wlm` and `munge` (`.ci/slurm-packages`
//! installs them); without them the test fails.

use std::{
    path::{Path, PathBuf},
    process::{Child, Command, Output, Stdio},
    time::Duration,
};

use evolve_tests::{
    ServerOptions, ServerProcess, Store, TEST_TOKEN, WorkerProcess, binary, create_run, free_port,
    server_with_run, small_run, wait_exit, wait_finished, wait_for,
};
use proto::v1::{Behaviour, GetStatusRequest, RunParameters};

/// The programs of the two packages this test runs.
const SLURM_PROGRAMS: [&str; 8] = [
    "munged",
    "mungekey",
    "slurmctld",
    "slurmd",
    "sbatch",
    "squeue",
    "scancel",
    "sinfo",
];

fn parameters() -> RunParameters {
    small_run(Behaviour::WallSeek, 8, 3, 2, 1000, 0x5107)
}

/// A program on PATH or in the system folders Debian puts daemons in.
fn program(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/sbin", "/sbin", "/usr/bin"].map(PathBuf::from))
        .map(|folder| folder.join(name))
        .find(|candidate| candidate.is_file())
}

/// A one-node Slurm cluster in a folder of its own; its daemons stop when it is dropped.
struct SlurmCluster {
    dir: PathBuf,
    conf: PathBuf,
    daemons: Vec<(&'static str, Child)>,
}

/// Start-ups of the cluster tried before the test gives up. A start-up fails when a daemon
/// cannot take its port (the loopback ports are picked free, but another test's process may
/// take one before the daemon binds it); each try has fresh ports and a folder of its own.
const START_TRIES: usize = 3;

impl SlurmCluster {
    /// A running cluster in a folder under `dir`, after up to [`START_TRIES`] start-ups.
    async fn start(dir: &Path) -> SlurmCluster {
        let mut failures = Vec::new();
        for attempt in 1..=START_TRIES {
            let folder = dir.join(format!("start-{attempt}"));
            std::fs::create_dir_all(&folder).expect("the start-up's folder");
            match SlurmCluster::try_start(&folder).await {
                Ok(cluster) => return cluster,
                Err(failure) => {
                    eprintln!("Slurm start-up {attempt} of {START_TRIES} failed: {failure}");
                    failures.push(failure);
                }
            }
        }
        panic!(
            "the Slurm cluster did not start in {START_TRIES} tries:\n{}",
            failures.join("\n\n")
        );
    }

    /// One start-up: munged, slurmctld and slurmd on fresh ports, until the node is idle; why
    /// not, with the daemons' logs, if it is not (the daemons are stopped then).
    async fn try_start(dir: &Path) -> Result<SlurmCluster, String> {
        let missing: Vec<&str> = SLURM_PROGRAMS
            .into_iter()
            .filter(|name| program(name).is_none())
            .collect();
        assert!(
            missing.is_empty(),
            "Slurm is not installed here ({} missing): run .ci/slurm-packages, which installs \
             Debian's slurm-wlm and munge",
            missing.join(", ")
        );
        let cpus = std::thread::available_parallelism().map_or(1, usize::from);
        for folder in ["state", "spool"] {
            std::fs::create_dir_all(dir.join(folder)).expect("Slurm folders");
        }
        let mut cluster = SlurmCluster {
            dir: dir.to_path_buf(),
            conf: dir.join("slurm.conf"),
            daemons: Vec::new(),
        };
        let key = dir.join("munge.key");
        let created = Command::new(program("mungekey").unwrap())
            .arg("--create")
            .arg("--keyfile")
            .arg(&key)
            .output()
            .expect("mungekey runs");
        assert!(
            created.status.success(),
            "mungekey: {}",
            text(&created.stderr)
        );
        let socket = dir.join("munge.socket");
        cluster.spawn(
            "munged",
            Command::new(program("munged").unwrap())
                .arg("--foreground")
                // munged refuses to run as root without it; the test's key and socket are its own.
                .arg("--force")
                .arg("--key-file")
                .arg(&key)
                .arg("--socket")
                .arg(&socket)
                .arg("--pid-file")
                .arg(dir.join("munged.pid"))
                .arg("--log-file")
                .arg(dir.join("munged.log"))
                .arg("--seed-file")
                .arg(dir.join("munge.seed")),
        );
        let socket_ready = socket.clone();
        wait_for("munged's socket", Duration::from_secs(20), || {
            let ready = socket_ready.exists();
            async move { ready.then_some(()) }
        })
        .await
        .map_err(|e| format!("{e}\n{}", cluster.logs()))?;

        let d = dir.display();
        let conf = format!(
            "ClusterName=evolvetest\n\
             SlurmctldHost=localhost(127.0.0.1)\n\
             SlurmUser=root\n\
             SlurmdUser=root\n\
             SlurmctldPort={ctld_port}\n\
             SlurmdPort={slurmd_port}\n\
             AuthType=auth/munge\n\
             AuthInfo=socket={socket}\n\
             CredType=cred/munge\n\
             StateSaveLocation={d}/state\n\
             SlurmdSpoolDir={d}/spool\n\
             SlurmctldPidFile={d}/slurmctld.pid\n\
             SlurmdPidFile={d}/slurmd.pid\n\
             SlurmctldLogFile={d}/slurmctld.log\n\
             SlurmdLogFile={d}/slurmd.log\n\
             ProctrackType=proctrack/linuxproc\n\
             TaskPlugin=task/none\n\
             SelectType=select/cons_tres\n\
             SelectTypeParameters=CR_CPU\n\
             SchedulerType=sched/builtin\n\
             ReturnToService=2\n\
             MpiDefault=none\n\
             JobAcctGatherType=jobacct_gather/none\n\
             AccountingStorageType=accounting_storage/none\n\
             KillWait=30\n\
             NodeName=localhost NodeAddr=127.0.0.1 CPUs={cpus} State=UNKNOWN\n\
             PartitionName=test Nodes=localhost Default=YES MaxTime=INFINITE State=UP\n",
            ctld_port = free_port(),
            slurmd_port = free_port(),
            socket = socket.display(),
        );
        std::fs::write(&cluster.conf, conf).expect("slurm.conf");
        let conf_path = cluster.conf.clone();
        cluster.spawn(
            "slurmctld",
            Command::new(program("slurmctld").unwrap())
                .args(["-D", "-c", "-f"])
                .arg(&conf_path),
        );
        cluster.spawn(
            "slurmd",
            Command::new(program("slurmd").unwrap())
                .args(["-D", "-N", "localhost", "-f"])
                .arg(&conf_path),
        );
        // Until the node is idle, or a daemon has exited (one that could not bind its port).
        let idle = wait_for("the Slurm node to be idle", Duration::from_secs(60), || {
            let exited = cluster.exited_daemon();
            let state = cluster.command("sinfo", &["-h", "-N", "-o", "%t"]);
            async move {
                match exited {
                    Some(name) => Some(Err(format!("{name} exited"))),
                    None => (text(&state.stdout).trim() == "idle").then_some(Ok(())),
                }
            }
        })
        .await;
        match idle {
            Ok(Ok(())) => Ok(cluster),
            Ok(Err(exited)) => Err(format!("{exited}\n{}", cluster.logs())),
            Err(timeout) => Err(format!("{timeout}\n{}", cluster.logs())),
        }
    }

    /// The name of a daemon that has exited, if one has.
    fn exited_daemon(&mut self) -> Option<&'static str> {
        self.daemons
            .iter_mut()
            .find_map(|(name, child)| (!matches!(child.try_wait(), Ok(None))).then_some(*name))
    }

    fn spawn(&mut self, name: &'static str, command: &mut Command) {
        let log = std::fs::File::create(self.dir.join(format!("{name}.out"))).expect("log");
        let child = command
            .env("SLURM_CONF", &self.conf)
            .stdin(Stdio::null())
            .stdout(log.try_clone().expect("log"))
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        self.daemons.push((name, child));
    }

    /// A Slurm client command against this cluster.
    fn command(&self, name: &str, args: &[&str]) -> Output {
        let mut command = Command::new(program(name).expect("a Slurm program"));
        for (key, _) in std::env::vars_os() {
            if key.to_string_lossy().starts_with("SLURM_") {
                command.env_remove(key);
            }
        }
        command
            .args(args)
            .env("SLURM_CONF", &self.conf)
            .output()
            .unwrap_or_else(|e| panic!("cannot run {name}: {e}"))
    }

    fn jobs_in_queue(&self) -> String {
        text(&self.command("squeue", &["-h", "-o", "%i %t"]).stdout)
    }

    /// The daemons' own logs, for a failure message.
    fn logs(&self) -> String {
        [
            "munged.out",
            "slurmctld.out",
            "slurmctld.log",
            "slurmd.out",
            "slurmd.log",
        ]
        .iter()
        .map(|name| {
            let log = std::fs::read_to_string(self.dir.join(name)).unwrap_or_default();
            let tail: Vec<&str> = log.lines().rev().take(15).collect();
            let tail: Vec<&str> = tail.into_iter().rev().collect();
            format!("--- {name}\n{}", tail.join("\n"))
        })
        .collect::<Vec<_>>()
        .join("\n")
    }

    /// Stops the daemons (SIGTERM, slurmd first, munged last) and waits for each.
    async fn stop(mut self) {
        while let Some((name, mut child)) = self.daemons.pop() {
            evolve_tests::signal(&child, libc::SIGTERM);
            if let Err(error) = wait_exit(&mut child, Duration::from_secs(20)).await {
                panic!("{name} did not stop: {error}");
            }
        }
    }
}

impl Drop for SlurmCluster {
    fn drop(&mut self) {
        while let Some((_, mut child)) = self.daemons.pop() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// The run's stored history after local worker processes evolved it.
async fn history_with_local_workers() -> evolve_tests::History {
    let dir = tempfile::tempdir().expect("temp dir");
    let (server, run) = server_with_run(dir.path(), "local", parameters()).await;
    let mut workers: Vec<WorkerProcess> = (0..2)
        .map(|i| {
            WorkerProcess::start(&server, 1, dir.path().join(format!("worker{i}.log")))
                .expect("worker")
        })
        .collect();
    wait_finished(
        &server.client_config(),
        run.run_id,
        Duration::from_secs(300),
    )
    .await
    .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.log()));
    for worker in &mut workers {
        worker.stop_cleanly().await;
    }
    let store = Store::open(&server.db_path).await.expect("store");
    let history = store.history(run.run_id).await.expect("history");
    store.close().await;
    history
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slurm_job_array_of_workers_finishes_a_run_with_the_local_workers_history() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cluster = SlurmCluster::start(&dir.path().join("slurm")).await;

    let coordinator_dir = dir.path().join("coordinator");
    std::fs::create_dir_all(&coordinator_dir).expect("folder");
    let server = ServerProcess::start(&coordinator_dir, ServerOptions::default())
        .await
        .expect("server");
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, TEST_TOKEN).expect("token file");

    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/slurm/evolve-workers.sbatch");
    let logs = dir.path().join("array");
    std::fs::create_dir_all(&logs).expect("folder");
    let output_pattern = logs.join("worker-%A_%a.log");
    let worker = binary("evolve-worker");
    let submitted = cluster.command(
        "sbatch",
        &[
            "--parsable",
            "--array=0-1",
            "--cpus-per-task=1",
            "--time=10:00",
            &format!("--output={}", output_pattern.display()),
            &format!(
                "--export=ALL,EVOLVE_WORKER={},RUST_LOG=info",
                worker.display()
            ),
            script.to_str().expect("a UTF-8 path"),
            &server.url(),
            token_file.to_str().expect("a UTF-8 path"),
        ],
    );
    assert!(
        submitted.status.success(),
        "sbatch: {}\n{}",
        text(&submitted.stderr),
        cluster.logs()
    );
    let job_id = text(&submitted.stdout)
        .trim()
        .split(';')
        .next()
        .expect("a job id")
        .to_owned();

    let array_logs = || {
        std::fs::read_dir(&logs)
            .map(|entries| {
                entries
                    .flatten()
                    .map(|entry| {
                        let log = std::fs::read_to_string(entry.path()).unwrap_or_default();
                        format!("--- {}\n{log}", entry.path().display())
                    })
                    .collect::<Vec<_>>()
                    .join("\n")
            })
            .unwrap_or_default()
    };
    // The run starts once both array tasks' workers have registered, so that both take part.
    let registered = wait_for(
        "both array tasks' workers to register",
        Duration::from_secs(120),
        || async {
            let mut client = server.user_client().await.ok()?;
            let status = client.get_status(GetStatusRequest {}).await.ok()?;
            (status.into_inner().workers.len() == 2).then_some(())
        },
    )
    .await;
    registered.unwrap_or_else(|e| {
        panic!(
            "{e}\nqueue: {}\narray logs:\n{}\n{}",
            cluster.jobs_in_queue(),
            array_logs(),
            cluster.logs()
        )
    });
    let mut client = server.user_client().await.expect("client");
    let run = create_run(&mut client, "slurm", parameters())
        .await
        .expect("run");
    let finished = wait_finished(
        &server.client_config(),
        run.run_id,
        Duration::from_secs(300),
    )
    .await
    .unwrap_or_else(|e| {
        panic!(
            "{e}\nqueue: {}\narray logs:\n{}\nserver log:\n{}\n{}",
            cluster.jobs_in_queue(),
            array_logs(),
            server.log(),
            cluster.logs()
        )
    });
    assert_eq!(finished.jobs_done, 8 * 3 * 2);

    // Both array tasks ran a worker under srun with the CPUs Slurm gave them.
    let ran = array_logs();
    for task in 0..2 {
        assert!(
            ran.contains(&format!("array task {task} of job {job_id}"))
                && ran.contains("1 threads"),
            "{ran}"
        );
    }

    // Cancelled, the workers drain and the array leaves the queue well before KillWait.
    let cancelled = cluster.command("scancel", &[&job_id]);
    assert!(
        cancelled.status.success(),
        "scancel: {}",
        text(&cancelled.stderr)
    );
    wait_for(
        "the array to leave the queue",
        Duration::from_secs(25),
        || {
            let queue = cluster.jobs_in_queue();
            async move { queue.trim().is_empty().then_some(()) }
        },
    )
    .await
    .unwrap_or_else(|e| panic!("{e}\nqueue: {}\n{}", cluster.jobs_in_queue(), array_logs()));

    let store = Store::open(&server.db_path).await.expect("store");
    let history = store.history(run.run_id).await.expect("history");
    store.close().await;
    assert_eq!(history, history_with_local_workers().await);
    cluster.stop().await;
}
