//! Bad input to the real binaries, table-driven: each case runs `evolve-server`, `evolve-worker`
//! or `evolve-cli` with one mistake (a bad flag, a broken config file, an unusable or corrupt
//! database path, an open address without a token, an unreachable server, a wrong token, a broken
//! genome file) and checks three things: a non-zero exit code (2 for a usage error caught by the
//! flag parser, 1 for anything found later), one line on stderr that names the problem, and that
//! nothing was created or changed (the database file absent, a corrupt file's bytes unchanged, a
//! running server's row counts unchanged).
//!
//! Every process has a deadline, so a binary that hangs (or, wrongly, starts serving) fails its
//! case instead of the whole test. The gRPC-level bad input (malformed requests) is the server's
//! own table test; this file is about the command lines.

use std::{
    path::{Path, PathBuf},
    process::Stdio,
    time::Duration,
};

use evolve_tests::{ServerOptions, ServerProcess, TEST_TOKEN, binary};
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};

/// Which binary a case runs.
#[derive(Clone, Copy, Debug)]
enum Bin {
    Server,
    Worker,
    Cli,
}

impl Bin {
    fn name(self) -> &'static str {
        match self {
            Bin::Server => "evolve-server",
            Bin::Worker => "evolve-worker",
            Bin::Cli => "evolve-cli",
        }
    }
}

/// The exit code a case expects.
#[derive(Clone, Copy, Debug)]
enum Exit {
    /// Rejected by the flag parser (clap's exit code 2).
    Usage,
    /// Rejected after parsing (exit code 1).
    Failure,
}

impl Exit {
    fn code(self) -> i32 {
        match self {
            Exit::Usage => 2,
            Exit::Failure => 1,
        }
    }
}

/// What must hold on disk after a case.
#[derive(Clone, Debug)]
enum Effect {
    /// This path does not exist.
    Absent(PathBuf),
    /// This file holds exactly these bytes.
    Unchanged(PathBuf, Vec<u8>),
    /// The running server's database has the same row counts as before the case.
    StoreUnchanged,
}

/// One row of the table.
struct Case {
    name: &'static str,
    bin: Bin,
    args: Vec<String>,
    exit: Exit,
    /// Every one of these must appear on one and the same line of stderr.
    stderr: Vec<String>,
    effects: Vec<Effect>,
}

/// A port nothing listens on.
const UNREACHABLE: &str = "http://127.0.0.1:1";

impl Case {
    /// How long the case may take before it counts as hung: a few seconds against an
    /// unreachable server (the CLI's connect timeout is 5 s, the worker is given
    /// `--connect-timeout 2`), 15 s otherwise.
    fn deadline(&self) -> Duration {
        if self.args.iter().any(|arg| arg == UNREACHABLE) {
            Duration::from_secs(8)
        } else {
            Duration::from_secs(15)
        }
    }
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| (*s).to_owned()).collect()
}

fn path_text(path: &Path) -> String {
    path.display().to_string()
}

/// Deterministic bytes that are not an SQLite file (no `SQLite format 3` header).
fn garbage(len: usize) -> Vec<u8> {
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    (0..len)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 24) as u8
        })
        .collect()
}

/// Row counts of the tables a client could change.
async fn row_counts(db: &Path) -> Vec<(&'static str, i64)> {
    let options = SqliteConnectOptions::new().filename(db).read_only(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .expect("open the server's database read-only");
    let mut counts = Vec::new();
    for (table, sql) in [
        ("runs", "SELECT COUNT(*) FROM runs"),
        ("generations", "SELECT COUNT(*) FROM generations"),
        ("genomes", "SELECT COUNT(*) FROM genomes"),
        ("jobs", "SELECT COUNT(*) FROM jobs"),
        ("workers", "SELECT COUNT(*) FROM workers"),
    ] {
        let n: i64 = sqlx::query_scalar(sql)
            .fetch_one(&pool)
            .await
            .expect("count rows");
        counts.push((table, n));
    }
    let done: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE state <> 'pending'")
        .fetch_one(&pool)
        .await
        .expect("count jobs");
    counts.push(("jobs not pending", done));
    pool.close().await;
    counts
}

/// Runs one case in `cwd`; returns what went wrong, if anything.
async fn run_case(case: &Case, cwd: &Path, db: &Path) -> Option<String> {
    let before = if case
        .effects
        .iter()
        .any(|effect| matches!(effect, Effect::StoreUnchanged))
    {
        row_counts(db).await
    } else {
        Vec::new()
    };
    let mut command = tokio::process::Command::new(binary(case.bin.name()));
    command
        .args(&case.args)
        .current_dir(cwd)
        .env_remove("EVOLVE_SERVER")
        .env_remove("EVOLVE_TOKEN")
        .env_remove("RUST_BACKTRACE")
        .env_remove("RUST_LIB_BACKTRACE")
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .kill_on_drop(true);
    let output = match tokio::time::timeout(case.deadline(), command.output()).await {
        Ok(Ok(output)) => output,
        Ok(Err(error)) => return Some(format!("cannot run {}: {error}", case.bin.name())),
        Err(_) => {
            return Some(format!(
                "still running after {} s (killed)",
                case.deadline().as_secs()
            ));
        }
    };
    let stderr = String::from_utf8_lossy(&output.stderr);
    let mut problems = Vec::new();
    if output.status.code() != Some(case.exit.code()) {
        problems.push(format!(
            "exit status {} (expected code {})",
            output.status,
            case.exit.code()
        ));
    }
    let named = stderr.lines().any(|line| {
        case.stderr
            .iter()
            .all(|want| line.to_lowercase().contains(&want.to_lowercase()))
    });
    if !named {
        problems.push(format!("no stderr line contains all of {:?}", case.stderr));
    }
    for effect in &case.effects {
        match effect {
            Effect::Absent(path) => {
                if path.exists() {
                    problems.push(format!("{} was created", path.display()));
                }
            }
            Effect::Unchanged(path, bytes) => match std::fs::read(path) {
                Ok(now) if &now == bytes => {}
                Ok(_) => problems.push(format!("{} was changed", path.display())),
                Err(error) => problems.push(format!("{} is gone: {error}", path.display())),
            },
            Effect::StoreUnchanged => {
                let after = row_counts(db).await;
                if after != before {
                    problems.push(format!(
                        "the database changed: {before:?} before, {after:?} after"
                    ));
                }
            }
        }
    }
    if problems.is_empty() {
        None
    } else {
        Some(format!(
            "{}\n    stderr: {}",
            problems.join("; "),
            stderr.trim_end().replace('\n', "\n            ")
        ))
    }
}

/// The server's cases; each gets its own folder (`dir/<index>`), which is also its working
/// directory, so a default `./evolve.db` would show up there.
fn server_cases(root: &Path) -> Vec<(PathBuf, Case)> {
    let mut cases = Vec::new();
    let add = |cases: &mut Vec<(PathBuf, Case)>, build: &dyn Fn(&Path) -> Case| {
        let dir = root.join(format!("server-{}", cases.len()));
        std::fs::create_dir_all(&dir).expect("case folder");
        let case = build(&dir);
        cases.push((dir, case));
    };
    add(&mut cases, &|dir| Case {
        name: "server: unknown flag",
        bin: Bin::Server,
        args: strings(&["start", "--listen", "127.0.0.1:0", "--bogus-flag"]),
        exit: Exit::Usage,
        stderr: strings(&["--bogus-flag"]),
        effects: vec![Effect::Absent(dir.join("evolve.db"))],
    });
    for (name, text, wants) in [
        (
            "server: config file with a TOML syntax error",
            "listen = \"127.0.0.1:0\nlease_seconds = 3\n",
            vec!["server.toml"],
        ),
        (
            "server: config file with an unknown key",
            "lisen = \"127.0.0.1:0\"\n",
            vec!["server.toml"],
        ),
        (
            "server: config file with a value of the wrong type",
            "lease_seconds = \"five\"\n",
            vec!["server.toml"],
        ),
    ] {
        add(&mut cases, &|dir| {
            let config = dir.join("server.toml");
            std::fs::write(&config, text).expect("write config");
            let mut stderr = strings(&wants);
            stderr.push("not valid".to_owned());
            Case {
                name,
                bin: Bin::Server,
                args: vec![
                    "start".into(),
                    "--listen".into(),
                    "127.0.0.1:0".into(),
                    "--db".into(),
                    path_text(&dir.join("evolve.db")),
                    "--config".into(),
                    path_text(&config),
                ],
                exit: Exit::Failure,
                stderr,
                effects: vec![
                    Effect::Absent(dir.join("evolve.db")),
                    Effect::Unchanged(config.clone(), text.as_bytes().to_vec()),
                ],
            }
        });
    }
    // The unknown key and the wrong type are named too, on the lines after the file's.
    add(&mut cases, &|dir| {
        let config = dir.join("server.toml");
        std::fs::write(&config, "lisen = \"127.0.0.1:0\"\n").expect("write config");
        Case {
            name: "server: the unknown key is named",
            bin: Bin::Server,
            args: vec![
                "start".into(),
                "--db".into(),
                path_text(&dir.join("evolve.db")),
                "--config".into(),
                path_text(&config),
            ],
            exit: Exit::Failure,
            stderr: strings(&["unknown field", "lisen"]),
            effects: vec![Effect::Absent(dir.join("evolve.db"))],
        }
    });
    add(&mut cases, &|dir| {
        let missing = dir.join("no-such-folder").join("evolve.db");
        Case {
            name: "server: --db in a folder that does not exist",
            bin: Bin::Server,
            args: vec![
                "start".into(),
                "--listen".into(),
                "127.0.0.1:0".into(),
                "--db".into(),
                path_text(&missing),
            ],
            exit: Exit::Failure,
            stderr: vec![path_text(&missing)],
            effects: vec![
                Effect::Absent(dir.join("no-such-folder")),
                Effect::Absent(dir.join("evolve.db")),
            ],
        }
    });
    // Tests run as root here, so a mode-0555 folder would still be writable: a path whose
    // parent is a regular file is the unwritable location that holds for every user.
    add(&mut cases, &|dir| {
        let file = dir.join("a-file");
        std::fs::write(&file, b"not a folder").expect("write file");
        let db = file.join("evolve.db");
        Case {
            name: "server: --db under a regular file (not writable)",
            bin: Bin::Server,
            args: vec![
                "start".into(),
                "--listen".into(),
                "127.0.0.1:0".into(),
                "--db".into(),
                path_text(&db),
            ],
            exit: Exit::Failure,
            stderr: vec![path_text(&db)],
            effects: vec![
                Effect::Unchanged(file.clone(), b"not a folder".to_vec()),
                Effect::Absent(dir.join("evolve.db")),
            ],
        }
    });
    add(&mut cases, &|dir| {
        let db = dir.join("corrupt.db");
        let bytes = garbage(16 * 1024);
        std::fs::write(&db, &bytes).expect("write corrupt database");
        Case {
            name: "server: corrupt database file",
            bin: Bin::Server,
            args: vec![
                "start".into(),
                "--listen".into(),
                "127.0.0.1:0".into(),
                "--db".into(),
                path_text(&db),
            ],
            exit: Exit::Failure,
            stderr: vec![path_text(&db), "not a database".into()],
            effects: vec![
                Effect::Unchanged(db.clone(), bytes),
                Effect::Absent(dir.join("corrupt.db-wal")),
                Effect::Absent(dir.join("corrupt.db-journal")),
            ],
        }
    });
    add(&mut cases, &|dir| Case {
        name: "server: non-loopback address without a token or --insecure",
        bin: Bin::Server,
        args: vec![
            "start".into(),
            "--listen".into(),
            "0.0.0.0:0".into(),
            "--db".into(),
            path_text(&dir.join("evolve.db")),
        ],
        exit: Exit::Failure,
        stderr: strings(&["0.0.0.0:0", "token", "--insecure"]),
        effects: vec![Effect::Absent(dir.join("evolve.db"))],
    });
    add(&mut cases, &|dir| {
        let token = dir.join("token");
        std::fs::write(&token, "  \n").expect("write token file");
        Case {
            name: "server: empty token file",
            bin: Bin::Server,
            args: vec![
                "start".into(),
                "--listen".into(),
                "127.0.0.1:0".into(),
                "--db".into(),
                path_text(&dir.join("evolve.db")),
                "--token-file".into(),
                path_text(&token),
            ],
            exit: Exit::Failure,
            stderr: vec![path_text(&token), "empty".into()],
            effects: vec![Effect::Absent(dir.join("evolve.db"))],
        }
    });
    add(&mut cases, &|dir| Case {
        name: "server: missing token file",
        bin: Bin::Server,
        args: vec![
            "start".into(),
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--db".into(),
            path_text(&dir.join("evolve.db")),
            "--token-file".into(),
            path_text(&dir.join("no-token")),
        ],
        exit: Exit::Failure,
        stderr: vec![path_text(&dir.join("no-token"))],
        effects: vec![Effect::Absent(dir.join("evolve.db"))],
    });
    add(&mut cases, &|dir| Case {
        name: "server: --lease-seconds 0",
        bin: Bin::Server,
        args: vec![
            "start".into(),
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--db".into(),
            path_text(&dir.join("evolve.db")),
            "--lease-seconds".into(),
            "0".into(),
        ],
        exit: Exit::Failure,
        stderr: strings(&["lease_seconds", "0"]),
        effects: vec![Effect::Absent(dir.join("evolve.db"))],
    });
    add(&mut cases, &|dir| Case {
        name: "server: missing TLS certificate files",
        bin: Bin::Server,
        args: vec![
            "start".into(),
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--db".into(),
            path_text(&dir.join("evolve.db")),
            "--token".into(),
            "t".into(),
            "--tls-cert".into(),
            path_text(&dir.join("cert.pem")),
            "--tls-key".into(),
            path_text(&dir.join("key.pem")),
        ],
        exit: Exit::Failure,
        stderr: vec![path_text(&dir.join("cert.pem"))],
        effects: vec![Effect::Absent(dir.join("evolve.db"))],
    });
    add(&mut cases, &|dir| Case {
        name: "server: --listen that is not an address",
        bin: Bin::Server,
        args: vec![
            "start".into(),
            "--listen".into(),
            "localhost:port".into(),
            "--db".into(),
            path_text(&dir.join("evolve.db")),
        ],
        exit: Exit::Usage,
        stderr: strings(&["--listen", "localhost:port"]),
        effects: vec![Effect::Absent(dir.join("evolve.db"))],
    });
    cases
}

/// The worker's and the CLI's cases against `server` (running, empty) or an unreachable port.
fn client_cases(dir: &Path, server: &ServerProcess) -> Vec<Case> {
    let url = server.url();
    let unreachable = UNREACHABLE;
    let broken_genome = dir.join("broken.json");
    let broken_text = "{\"behaviour\": \"wall-seek\", \"weights\": [0.5, -0.25";
    std::fs::write(&broken_genome, broken_text).expect("write broken genome");
    let short_genome = dir.join("short.json");
    let short_text = serde_json::json!({
        "format": evo::genome_file::GENOME_FILE_FORMAT,
        "behaviour": "wall-seek",
        "weights": [0.5, -0.25, 1.0],
    })
    .to_string();
    std::fs::write(&short_genome, &short_text).expect("write short genome");
    let out = dir.join("fetched.json");
    let with_server = |args: &[&str], token: &str| {
        let mut all = strings(args);
        all.extend([
            "--server".into(),
            url.clone(),
            "--token".into(),
            token.into(),
        ]);
        all
    };
    vec![
        Case {
            name: "cli: status against an unreachable server",
            bin: Bin::Cli,
            args: strings(&["status", "--server", unreachable]),
            exit: Exit::Failure,
            stderr: strings(&[unreachable]),
            effects: vec![],
        },
        Case {
            name: "cli: fetch-best against an unreachable server",
            bin: Bin::Cli,
            args: vec![
                "fetch-best".into(),
                "--behaviour".into(),
                "wall-seek".into(),
                "--server".into(),
                unreachable.into(),
                "--out".into(),
                path_text(&out),
            ],
            exit: Exit::Failure,
            stderr: strings(&[unreachable]),
            effects: vec![Effect::Absent(out.clone())],
        },
        Case {
            name: "cli: status with a wrong token",
            bin: Bin::Cli,
            args: with_server(&["status"], "wrong-token"),
            exit: Exit::Failure,
            stderr: strings(&["UNAUTHENTICATED"]),
            effects: vec![Effect::StoreUnchanged],
        },
        Case {
            name: "cli: runs create with a wrong token",
            bin: Bin::Cli,
            args: with_server(
                &["runs", "create", "--behaviour", "wall-seek"],
                "wrong-token",
            ),
            exit: Exit::Failure,
            stderr: strings(&["UNAUTHENTICATED"]),
            effects: vec![Effect::StoreUnchanged],
        },
        Case {
            name: "cli: runs create without a token",
            bin: Bin::Cli,
            args: strings(&[
                "runs",
                "create",
                "--behaviour",
                "wall-seek",
                "--server",
                &url,
            ]),
            exit: Exit::Failure,
            stderr: strings(&["UNAUTHENTICATED"]),
            effects: vec![Effect::StoreUnchanged],
        },
        Case {
            name: "cli: fetch-best when there is no genome yet",
            bin: Bin::Cli,
            args: {
                let mut args =
                    with_server(&["fetch-best", "--behaviour", "corner-seek"], TEST_TOKEN);
                args.extend(["--out".into(), path_text(&out)]);
                args
            },
            exit: Exit::Failure,
            stderr: strings(&["no corner-seek genome"]),
            effects: vec![Effect::Absent(out.clone()), Effect::StoreUnchanged],
        },
        Case {
            name: "cli: runs create with an invalid mutation rate",
            bin: Bin::Cli,
            args: with_server(
                &[
                    "runs",
                    "create",
                    "--behaviour",
                    "wall-seek",
                    "--mutation-rate",
                    "1.5",
                ],
                TEST_TOKEN,
            ),
            exit: Exit::Failure,
            stderr: strings(&["--mutation-rate", "1.5"]),
            effects: vec![Effect::StoreUnchanged],
        },
        Case {
            name: "cli: replay of a genome file that is not valid JSON",
            bin: Bin::Cli,
            args: vec![
                "replay".into(),
                "--behaviour".into(),
                "wall-seek".into(),
                "--genome".into(),
                path_text(&broken_genome),
                "--seed".into(),
                "1".into(),
            ],
            exit: Exit::Failure,
            stderr: vec![path_text(&broken_genome), "not valid JSON".into()],
            effects: vec![Effect::Unchanged(
                broken_genome.clone(),
                broken_text.as_bytes().to_vec(),
            )],
        },
        Case {
            name: "cli: replay of a genome with the wrong number of weights",
            bin: Bin::Cli,
            args: vec![
                "replay".into(),
                "--behaviour".into(),
                "wall-seek".into(),
                "--genome".into(),
                path_text(&short_genome),
                "--seed".into(),
                "1".into(),
            ],
            exit: Exit::Failure,
            stderr: vec![path_text(&short_genome), "40 weights".into()],
            effects: vec![],
        },
        Case {
            name: "cli: replay of a missing genome file",
            bin: Bin::Cli,
            args: vec![
                "replay".into(),
                "--behaviour".into(),
                "wall-seek".into(),
                "--genome".into(),
                path_text(&dir.join("missing.json")),
                "--seed".into(),
                "1".into(),
            ],
            exit: Exit::Failure,
            stderr: vec![path_text(&dir.join("missing.json"))],
            effects: vec![],
        },
        Case {
            name: "cli: bg --saliences with values that are not numbers",
            bin: Bin::Cli,
            args: strings(&["bg", "--saliences", "a,b"]),
            exit: Exit::Usage,
            stderr: strings(&["--saliences", "'a'"]),
            effects: vec![],
        },
        Case {
            name: "cli: unknown behaviour",
            bin: Bin::Cli,
            args: strings(&[
                "fetch-best",
                "--behaviour",
                "flying",
                "--server",
                unreachable,
            ]),
            exit: Exit::Usage,
            stderr: strings(&["flying"]),
            effects: vec![],
        },
        Case {
            name: "cli: unknown subcommand",
            bin: Bin::Cli,
            args: strings(&["evolve-everything"]),
            exit: Exit::Usage,
            stderr: strings(&["evolve-everything"]),
            effects: vec![],
        },
        Case {
            name: "worker: unknown flag",
            bin: Bin::Worker,
            args: strings(&["--bogus-flag", "--server", unreachable]),
            exit: Exit::Usage,
            stderr: strings(&["--bogus-flag"]),
            effects: vec![],
        },
        Case {
            name: "worker: --threads 0",
            bin: Bin::Worker,
            args: strings(&["--threads", "0", "--server", unreachable]),
            exit: Exit::Usage,
            stderr: strings(&["--threads", "'0'"]),
            effects: vec![],
        },
        Case {
            name: "worker: a server URL that is not http(s)",
            bin: Bin::Worker,
            args: strings(&["--server", "ftp://127.0.0.1:1", "--connect-timeout", "2"]),
            exit: Exit::Failure,
            stderr: strings(&["ftp://127.0.0.1:1"]),
            effects: vec![],
        },
        Case {
            name: "worker: unreachable server with --connect-timeout 2",
            bin: Bin::Worker,
            args: strings(&[
                "--server",
                unreachable,
                "--connect-timeout",
                "2",
                "--threads",
                "1",
            ]),
            exit: Exit::Failure,
            stderr: strings(&[unreachable, "did not answer"]),
            effects: vec![],
        },
        Case {
            name: "worker: wrong token against a running server",
            bin: Bin::Worker,
            args: with_server(&["--connect-timeout", "5", "--threads", "1"], "wrong-token"),
            exit: Exit::Failure,
            stderr: strings(&["credentials"]),
            effects: vec![Effect::StoreUnchanged],
        },
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_input_to_the_binaries_fails_clearly_and_changes_nothing() {
    let root = tempfile::tempdir().expect("temp dir");
    let live = root.path().join("live");
    std::fs::create_dir_all(&live).expect("server folder");
    let server = ServerProcess::start(&live, ServerOptions::default())
        .await
        .expect("server");
    let clients = root.path().join("clients");
    std::fs::create_dir_all(&clients).expect("client folder");
    let mut cases: Vec<(PathBuf, Case)> = server_cases(root.path());
    cases.extend(
        client_cases(&clients, &server)
            .into_iter()
            .map(|case| (clients.clone(), case)),
    );

    let mut failures = Vec::new();
    for (cwd, case) in &cases {
        if let Some(problem) = run_case(case, cwd, &server.db_path).await {
            failures.push(format!("{}: {problem}", case.name));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
    // The server is still serving after all of it.
    let mut client = server.user_client().await.expect("server still answers");
    client
        .get_status(proto::v1::GetStatusRequest {})
        .await
        .expect("status");
}

/// `runs create` with a zero population, generation budget or trial count must be refused: on
/// the wire a zero means "the default", so a CLI that passes the 0 on silently creates a run of
/// the paper's size instead.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn runs_create_refuses_zero_sizes_and_creates_nothing() {
    let root = tempfile::tempdir().expect("temp dir");
    let server = ServerProcess::start(root.path(), ServerOptions::default())
        .await
        .expect("server");
    let url = server.url();
    let mut failures = Vec::new();
    for (name, flag) in [
        ("cli: runs create --population 0", "--population"),
        ("cli: runs create --generations 0", "--generations"),
        ("cli: runs create --trials 0", "--trials"),
    ] {
        let case = Case {
            name,
            bin: Bin::Cli,
            args: strings(&[
                "runs",
                "create",
                "--behaviour",
                "wall-seek",
                flag,
                "0",
                "--server",
                &url,
                "--token",
                TEST_TOKEN,
            ]),
            exit: Exit::Failure,
            stderr: vec![flag.trim_start_matches('-').to_owned()],
            effects: vec![Effect::StoreUnchanged],
        };
        if let Some(problem) = run_case(&case, root.path(), &server.db_path).await {
            failures.push(format!("{}: {problem}", case.name));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
