//! The `evolve-server` binary refuses bad set-ups with a clear message and a non-zero exit:
//! a broken config file, an open address without a token, an unusable or corrupt database, a bad
//! flag (a negative number is a bad value, not an unknown flag). `tls init` writes its three
//! files, the key owner-only, and replaces them only with `--force`.

use std::{os::unix::fs::PermissionsExt, process::Command};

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
        (
            vec!["start", "--lease-seconds", "-5"],
            "invalid value '-5' for '--lease-seconds",
        ),
        (
            vec!["tls", "init", "--out", db, "--names", "a b"],
            "\"a b\" is not a host name or an IP address",
        ),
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

#[test]
fn tls_init_writes_the_files_once_and_again_only_when_forced() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tls");
    let out = out.to_str().unwrap();
    let init = |more: &[&str]| {
        let mut args = vec![
            "tls",
            "init",
            "--names",
            "coordinator.example,10.0.0.5",
            "--out",
            out,
        ];
        args.extend_from_slice(more);
        Command::new(env!("CARGO_BIN_EXE_evolve-server"))
            .args(&args)
            .output()
            .unwrap()
    };
    let first = init(&[]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let said = String::from_utf8_lossy(&first.stdout);
    assert!(
        said.contains("coordinator.example, 10.0.0.5, localhost, 127.0.0.1, ::1"),
        "{said}"
    );
    let key = dir.path().join("tls/server.key");
    assert_eq!(
        std::fs::metadata(&key).unwrap().permissions().mode() & 0o777,
        0o600
    );
    let ca = std::fs::read(dir.path().join("tls/ca.pem")).unwrap();

    let again = init(&[]);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    assert_eq!(std::fs::read(dir.path().join("tls/ca.pem")).unwrap(), ca);

    let forced = init(&["--force"]);
    assert!(forced.status.success());
    assert_ne!(std::fs::read(dir.path().join("tls/ca.pem")).unwrap(), ca);
}
