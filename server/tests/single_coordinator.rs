//! One coordinator per database: a second `evolve-server start` on the same file is refused with
//! a message naming the lock file and the holder's pid, and a coordinator killed with `kill -9`
//! does not block its restart (real processes).

use std::{
    io::{BufRead, BufReader},
    path::Path,
    process::{Child, Command, Stdio},
    sync::mpsc,
    time::Duration,
};

/// Starts `evolve-server start` on `db` and waits until it listens.
fn start(db: &Path, config: &Path) -> Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_evolve-server"))
        .args(["start", "--listen", "127.0.0.1:0", "--db"])
        .arg(db)
        .arg("--config")
        .arg(config)
        .env_remove("EVOLVE_TOKEN")
        .env("NO_COLOR", "1")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (lines, received) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = lines.send(line);
        }
    });
    while let Ok(line) = received.recv_timeout(Duration::from_secs(60)) {
        if line.contains("listening on") {
            return child;
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("the server never said it was listening");
}

#[test]
fn a_second_server_on_one_database_is_refused_and_a_killed_one_restarts() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("evolve.db");
    let config = dir.path().join("evolve.toml");
    std::fs::write(&config, "[experiment]\nskip = true\n").unwrap();
    let mut first = start(&db, &config);

    let second = Command::new(env!("CARGO_BIN_EXE_evolve-server"))
        .args(["start", "--listen", "127.0.0.1:0", "--db"])
        .arg(&db)
        .arg("--config")
        .arg(&config)
        .env_remove("EVOLVE_TOKEN")
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let message = String::from_utf8_lossy(&second.stderr);
    assert_ne!(second.status.code(), Some(0), "{message}");
    assert!(message.contains("evolve.db.lock"), "{message}");
    assert!(
        message.contains(&format!("pid {}", first.id())),
        "{message}"
    );

    // kill -9: the kernel releases the lock, so the database can be served again at once.
    first.kill().unwrap();
    first.wait().unwrap();
    let mut third = start(&db, &config);
    third.kill().unwrap();
    third.wait().unwrap();
}
