//! The `evolve-worker` binary's command line: help, bad flags and bad settings exit as documented,
//! without needing a server.

use std::process::{Command, Output};

fn worker(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_evolve-worker"))
        .args(args)
        .env_remove("EVOLVE_SERVER")
        .env_remove("EVOLVE_TOKEN")
        .output()
        .expect("the worker binary starts")
}

#[test]
fn help_exits_zero_and_lists_the_flags() {
    let output = worker(&["--help"]);
    assert!(output.status.success());
    let text = String::from_utf8_lossy(&output.stdout);
    for flag in [
        "--server",
        "--threads",
        "--token",
        "--token-file",
        "--tls-ca",
        "--batch",
    ] {
        assert!(text.contains(flag), "help lacks {flag}: {text}");
    }
}

#[test]
fn an_unknown_flag_is_a_usage_error() {
    let output = worker(&["--no-such-flag"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("--no-such-flag"));
}

#[test]
fn zero_threads_is_refused() {
    let output = worker(&["--threads", "0"]);
    assert_eq!(output.status.code(), Some(2));
}

#[test]
fn bad_server_settings_fail_at_once_with_a_message() {
    let https_without_ca = worker(&["--server", "https://127.0.0.1:1"]);
    assert_eq!(https_without_ca.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&https_without_ca.stderr).contains("--tls-ca"));
    let missing_token_file = worker(&["--token-file", "/nonexistent/token"]);
    assert_eq!(missing_token_file.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing_token_file.stderr).contains("/nonexistent/token"));
}

#[test]
fn an_unreachable_server_is_an_error_after_the_connect_timeout() {
    // Port 1 on loopback: nothing listens there.
    let output = worker(&["--server", "http://127.0.0.1:1", "--connect-timeout", "1"]);
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("did not answer"), "{stderr}");
    assert!(stderr.contains("waiting for the server"), "{stderr}");
}

#[test]
fn a_negative_number_is_a_bad_value_not_an_unknown_flag() {
    let output = worker(&["--threads", "-2"]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("invalid value '-2' for '--threads"),
        "{stderr}"
    );
}
