//! Throwaway PostgreSQL clusters for tests and benchmarks: one per process, started on first use
//! with the machine's own `initdb` and `pg_ctl` in a temporary folder, listening on a free
//! loopback port (and a Unix socket in that folder), and stopped and removed when the process
//! exits. Run as root, the cluster runs as the unprivileged user `nobody` (PostgreSQL refuses to
//! run as root). Each caller gets a database of its own ([`Cluster::fresh_database`]).
//!
//! No server found is an error that says how to install one, never a skipped test: PostgreSQL's
//! binaries are looked up in `EVOLVE_PG_BIN`, then beside `pg_ctl` on the `PATH`, then in
//! Debian's `/usr/lib/postgresql/<version>/bin`. `EVOLVE_PG_SETTINGS` adds server settings
//! (`-c name=value …`), for a diagnosis.

use std::{
    net::TcpListener,
    path::{Path, PathBuf},
    process::{Command, Output},
    sync::{
        Mutex, OnceLock,
        atomic::{AtomicU32, Ordering},
    },
};

/// The user id and group id the cluster runs as when this process is root: Debian's `nobody`.
const NOBODY: u32 = 65_534;

/// How a cluster is tuned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Durability {
    /// `fsync = off`: for tests, where a lost cluster is simply made again.
    Tests,
    /// PostgreSQL's defaults: for benchmarks, which should pay what a real server pays.
    Defaults,
}

/// A running cluster.
#[derive(Debug)]
pub struct Cluster {
    bin: PathBuf,
    folder: PathBuf,
    port: u16,
    as_nobody: bool,
    databases: AtomicU32,
}

static TESTS: OnceLock<Cluster> = OnceLock::new();
static BENCHMARKS: OnceLock<Cluster> = OnceLock::new();
/// The clusters to stop at exit.
static RUNNING: Mutex<Vec<(PathBuf, PathBuf, bool)>> = Mutex::new(Vec::new());

/// The cluster of this process for `durability`, started on first use. Panics with what to
/// install when PostgreSQL is missing or the cluster cannot start.
pub fn cluster(durability: Durability) -> &'static Cluster {
    let cell = match durability {
        Durability::Tests => &TESTS,
        Durability::Defaults => &BENCHMARKS,
    };
    cell.get_or_init(|| Cluster::start(durability).unwrap_or_else(|error| panic!("{error}")))
}

/// The cluster of this process for tests.
pub fn tests() -> &'static Cluster {
    cluster(Durability::Tests)
}

impl Cluster {
    /// The URL of a new, empty database on this cluster.
    pub fn fresh_database(&self) -> String {
        let n = self.databases.fetch_add(1, Ordering::Relaxed);
        let name = format!("evolve_{}_{n}", std::process::id());
        let output = self.run(
            Command::new(self.bin.join("createdb"))
                .arg("--host=127.0.0.1")
                .arg(format!("--port={}", self.port))
                .arg("--username=evolve")
                .arg(&name),
        );
        check(&output, "createdb").unwrap_or_else(|error| panic!("{error}"));
        self.url(&name)
    }

    /// The URL of database `name` on this cluster.
    pub fn url(&self, name: &str) -> String {
        format!("postgres://evolve@127.0.0.1:{}/{name}", self.port)
    }

    /// The loopback port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    fn start(durability: Durability) -> Result<Cluster, String> {
        let bin = binaries()?;
        let folder = std::env::temp_dir().join(format!(
            "evolve-postgres-{}-{}",
            std::process::id(),
            match durability {
                Durability::Tests => "tests",
                Durability::Defaults => "defaults",
            }
        ));
        let _ = std::fs::remove_dir_all(&folder);
        std::fs::create_dir_all(&folder)
            .map_err(|error| format!("cannot make {}: {error}", folder.display()))?;
        // SAFETY: geteuid has no preconditions.
        let as_nobody = unsafe { libc::geteuid() } == 0;
        if as_nobody {
            let path = std::ffi::CString::new(folder.as_os_str().as_encoded_bytes())
                .map_err(|_| "a temporary folder with a NUL byte".to_owned())?;
            // SAFETY: a valid C string; chown changes nothing else.
            if unsafe { libc::chown(path.as_ptr(), NOBODY, NOBODY) } != 0 {
                return Err(format!(
                    "cannot give {} to nobody: {}",
                    folder.display(),
                    std::io::Error::last_os_error()
                ));
            }
        }
        let mut cluster = Cluster {
            bin,
            folder,
            port: 0,
            as_nobody,
            databases: AtomicU32::new(0),
        };
        let data = cluster.folder.join("data");
        let output = cluster.run(
            Command::new(cluster.bin.join("initdb"))
                .arg("--pgdata")
                .arg(&data)
                .args(["--username=evolve", "--auth=trust", "--encoding=UTF8"])
                .args(["--locale=C", "--no-sync"]),
        );
        check(&output, "initdb")?;
        let mut settings = format!(
            "-c listen_addresses=127.0.0.1 -c unix_socket_directories={} -c max_connections=300",
            cluster.folder.display()
        );
        if durability == Durability::Tests {
            settings.push_str(" -c fsync=off -c full_page_writes=off");
        }
        // More server settings for a diagnosis, e.g. "-c log_min_duration_statement=10".
        if let Ok(extra) = std::env::var("EVOLVE_PG_SETTINGS") {
            settings.push(' ');
            settings.push_str(&extra);
        }
        // A port is free when bound and let go; another process could take it before the
        // server does, so a few are tried.
        let mut last = String::new();
        for _ in 0..5 {
            let port = free_port()?;
            let output = cluster.run(
                Command::new(cluster.bin.join("pg_ctl"))
                    .arg("--pgdata")
                    .arg(&data)
                    .arg("--log")
                    .arg(cluster.folder.join("server.log"))
                    .arg("--options")
                    .arg(format!("{settings} -c port={port}"))
                    .args(["--wait", "start"]),
            );
            match check(&output, "pg_ctl start") {
                Ok(()) => {
                    cluster.port = port;
                    RUNNING.lock().unwrap_or_else(|e| e.into_inner()).push((
                        cluster.bin.clone(),
                        cluster.folder.clone(),
                        as_nobody,
                    ));
                    register_stop_at_exit();
                    return Ok(cluster);
                }
                Err(error) => last = error,
            }
        }
        Err(format!(
            "{last}\n(server log: {})",
            std::fs::read_to_string(cluster.folder.join("server.log")).unwrap_or_default()
        ))
    }

    fn run(&self, command: &mut Command) -> Output {
        run_as(command, self.as_nobody)
    }
}

/// Runs `command`, as `nobody` when asked (through util-linux's `setpriv`).
fn run_as(command: &mut Command, as_nobody: bool) -> Output {
    let result = if as_nobody {
        let mut wrapped = Command::new("setpriv");
        wrapped
            .arg(format!("--reuid={NOBODY}"))
            .arg(format!("--regid={NOBODY}"))
            .arg("--clear-groups")
            .arg("--")
            .arg(command.get_program())
            .args(command.get_args())
            .env("HOME", std::env::temp_dir())
            .current_dir(std::env::temp_dir());
        wrapped.output()
    } else {
        command.output()
    };
    result.unwrap_or_else(|error| panic!("cannot run {:?}: {error}", command.get_program()))
}

fn check(output: &Output, what: &str) -> Result<(), String> {
    if output.status.success() {
        return Ok(());
    }
    Err(format!(
        "{what} failed ({}): {}{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    ))
}

fn free_port() -> Result<u16, String> {
    let listener =
        TcpListener::bind("127.0.0.1:0").map_err(|error| format!("no free port: {error}"))?;
    listener
        .local_addr()
        .map(|address| address.port())
        .map_err(|error| format!("no free port: {error}"))
}

/// The folder with `initdb`, `pg_ctl` and `createdb`.
fn binaries() -> Result<PathBuf, String> {
    let has_all = |folder: &Path| {
        ["initdb", "pg_ctl", "createdb"]
            .iter()
            .all(|name| folder.join(name).is_file())
    };
    if let Some(folder) = std::env::var_os("EVOLVE_PG_BIN") {
        let folder = PathBuf::from(folder);
        if has_all(&folder) {
            return Ok(folder);
        }
        return Err(format!(
            "EVOLVE_PG_BIN={} lacks initdb, pg_ctl or createdb",
            folder.display()
        ));
    }
    let on_path = std::env::var_os("PATH")
        .map(|path| std::env::split_paths(&path).collect::<Vec<_>>())
        .unwrap_or_default()
        .into_iter()
        .map(|folder| folder.join("pg_ctl"))
        .find(|candidate| candidate.is_file())
        .and_then(|pg_ctl| std::fs::canonicalize(pg_ctl).ok())
        .and_then(|pg_ctl| pg_ctl.parent().map(Path::to_owned));
    if let Some(folder) = on_path.filter(|folder| has_all(folder)) {
        return Ok(folder);
    }
    let mut debian: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .map(|entries| {
            entries
                .filter_map(|entry| entry.ok().map(|entry| entry.path().join("bin")))
                .filter(|folder| has_all(folder))
                .collect()
        })
        .unwrap_or_default();
    debian.sort_by_key(|folder| {
        folder
            .parent()
            .and_then(|version| version.file_name())
            .and_then(|name| name.to_str())
            .and_then(|name| name.parse::<u32>().ok())
            .unwrap_or(0)
    });
    debian.pop().ok_or_else(|| {
        "PostgreSQL's server binaries (initdb, pg_ctl, createdb) are not installed: these tests \
         start a throwaway PostgreSQL cluster. Install them with `apt-get install postgresql` \
         (.ci/run does), or point EVOLVE_PG_BIN at their folder."
            .to_owned()
    })
}

fn register_stop_at_exit() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // SAFETY: `stop_clusters` is an extern "C" fn with no arguments, as atexit wants.
        unsafe {
            libc::atexit(stop_clusters);
        }
    });
}

/// Stops every cluster this process started and removes its folder (at exit).
extern "C" fn stop_clusters() {
    let running = std::mem::take(&mut *RUNNING.lock().unwrap_or_else(|e| e.into_inner()));
    for (bin, folder, as_nobody) in running {
        let _ = std::panic::catch_unwind(|| {
            run_as(
                Command::new(bin.join("pg_ctl"))
                    .arg("--pgdata")
                    .arg(folder.join("data"))
                    .args(["--mode=immediate", "--wait", "stop"]),
                as_nobody,
            )
        });
        let _ = std::fs::remove_dir_all(&folder);
    }
}
