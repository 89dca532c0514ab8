//! The `evolve-server` binary refuses bad set-ups with a clear message and a non-zero exit:
//! a broken config file, an open address without a token, an unusable or corrupt database, a bad
//! flag.

use std::process::Command;

fn server(args: &[&str]) -> (i32, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_evolve-server"))
        .args(args)
        .env_remove("EVOLVE_TOKEN")
        .output()
        .unwrap();
    (
        output.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn bad_set_ups_exit_non_zero_with_a_precise_message() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("e.db");
    let db = db.to_str().unwrap();
    let broken = dir.path().join("broken.toml");
    std::fs::write(&broken, "listen = [\n").unwrap();
    let unknown = dir.path().join("unknown.toml");
    std::fs::write(&unknown, "lease_secnds = 3\n").unwrap();
    let corrupt = dir.path().join("corrupt.db");
    std::fs::write(&corrupt, vec![0x42u8; 8192]).unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["start", "--db", db, "--config", broken.to_str().unwrap()],
            "broken.toml",
        ),
        (
            vec!["start", "--db", db, "--config", unknown.to_str().unwrap()],
            "lease_secnds",
        ),
        (
            vec!["start", "--db", db, "--config", "/nonexistent/evolve.toml"],
            "cannot read config file",
        ),
        (
            vec!["start", "--db", db, "--listen", "0.0.0.0:0"],
            "refusing to listen",
        ),
        (
            vec![
                "start",
                "--db",
                "/nonexistent/dir/e.db",
                "--listen",
                "127.0.0.1:0",
            ],
            "/nonexistent/dir/e.db",
        ),
        (
            vec![
                "start",
                "--db",
                corrupt.to_str().unwrap(),
                "--listen",
                "127.0.0.1:0",
            ],
            "corrupt.db",
        ),
        (
            vec!["start", "--db", db, "--token-file", "/nonexistent/token"],
            "token file",
        ),
        (
            vec!["start", "--db", db, "--lease-seconds", "0"],
            "lease_seconds",
        ),
        (
            vec![
                "start",
                "--db",
                db,
                "--tls-cert",
                "/nonexistent/c.pem",
                "--tls-key",
                "/nonexistent/k.pem",
            ],
            "TLS certificate",
        ),
        (vec!["start", "--listn", "x"], "--listn"),
    ];
    for (args, words) in cases {
        let (code, stderr) = server(&args);
        assert_ne!(code, 0, "{args:?} should fail");
        assert!(
            stderr.contains(words),
            "{args:?}: {stderr:?} should mention {words:?}"
        );
    }
}
