//! Log colours of the real binaries: `evolve-server` and `evolve-worker` colour their log lines
//! when standard error is a terminal (a pseudo-terminal here), and not when `NO_COLOR` is set.
//! (Logs written to files carry no colour codes: `security.rs` and `tests/tests/cli/pipeline.rs`.)

use std::{
    ffi::CStr,
    fs::File,
    io::Read,
    os::fd::{FromRawFd, OwnedFd},
    process::{Command, Stdio},
    sync::mpsc,
    time::{Duration, Instant},
};

use evolve_tests::{binary, free_port};

/// A new pseudo-terminal: its controlling side and the terminal side a child writes to.
fn pseudo_terminal() -> (File, File) {
    // SAFETY: plain calls on a descriptor this function owns; ptsname_r writes at most
    // `name.len()` bytes into `name`, and every return value is checked.
    unsafe {
        let master = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY);
        assert!(
            master >= 0,
            "posix_openpt: {}",
            std::io::Error::last_os_error()
        );
        let master = OwnedFd::from_raw_fd(master);
        let fd = std::os::fd::AsRawFd::as_raw_fd(&master);
        assert_eq!(libc::grantpt(fd), 0, "grantpt");
        assert_eq!(libc::unlockpt(fd), 0, "unlockpt");
        let mut name = [0 as libc::c_char; 128];
        assert_eq!(
            libc::ptsname_r(fd, name.as_mut_ptr(), name.len()),
            0,
            "ptsname_r"
        );
        let path = CStr::from_ptr(name.as_ptr()).to_str().expect("utf-8 name");
        let terminal = File::options()
            .read(true)
            .write(true)
            .open(path)
            .expect("open the terminal side");
        (File::from(master), terminal)
    }
}

/// Runs `command` with its standard error on a pseudo-terminal until it exits, or until what it
/// wrote contains `stop_after` (then it gets SIGTERM); returns what it wrote.
fn stderr_on_a_terminal(mut command: Command, stop_after: &str) -> String {
    let (mut master, terminal) = pseudo_terminal();
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(terminal)
        .spawn()
        .expect("the binary starts");
    // The command holds our copy of the terminal side: drop it, so that reading ends (EIO) once
    // the child has exited.
    drop(command);
    let (chunks, received) = mpsc::channel();
    std::thread::spawn(move || {
        let mut buffer = [0u8; 4096];
        while let Ok(n @ 1..) = master.read(&mut buffer) {
            if chunks.send(buffer[..n].to_vec()).is_err() {
                break;
            }
        }
    });
    let mut written = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut stopped = false;
    loop {
        match received.recv_timeout(Duration::from_millis(50)) {
            Ok(chunk) => written.extend(chunk),
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        if !stopped && String::from_utf8_lossy(&written).contains(stop_after) {
            evolve_tests::signal(&child, libc::SIGTERM);
            stopped = true;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            break;
        }
    }
    let _ = child.wait();
    String::from_utf8_lossy(&written).into_owned()
}

/// `evolve-server start` on a free loopback port with an empty database in `dir`.
fn server(dir: &std::path::Path, no_color: Option<&str>) -> Command {
    let config = dir.join("server.toml");
    std::fs::write(&config, "[experiment]\nskip = true\n").expect("config");
    let mut command = Command::new(binary("evolve-server"));
    command
        .arg("start")
        .arg("--listen")
        .arg(format!("127.0.0.1:{}", free_port()))
        .arg("--db")
        .arg(dir.join("evolve.db"))
        .arg("--config")
        .arg(config)
        .env("RUST_LOG", "info")
        .env_remove("EVOLVE_TOKEN")
        .env_remove("NO_COLOR");
    if let Some(value) = no_color {
        command.env("NO_COLOR", value);
    }
    command
}

/// `evolve-worker` against a port where nothing listens: it warns, then gives up after 1 s.
fn worker(no_color: Option<&str>) -> Command {
    let mut command = Command::new(binary("evolve-worker"));
    command
        .args(["--server", "http://127.0.0.1:1", "--connect-timeout", "1"])
        .env("RUST_LOG", "info")
        .env_remove("EVOLVE_TOKEN")
        .env_remove("EVOLVE_SERVER")
        .env_remove("NO_COLOR");
    if let Some(value) = no_color {
        command.env("NO_COLOR", value);
    }
    command
}

fn coloured(text: &str) -> bool {
    text.contains("\x1b[")
}

#[test]
fn the_server_colours_its_log_on_a_terminal_unless_no_color_is_set() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = stderr_on_a_terminal(server(dir.path(), None), "listening on");
    assert!(log.contains("listening on") && coloured(&log), "{log:?}");
    for no_color in ["1", "true"] {
        let dir = tempfile::tempdir().expect("temp dir");
        let log = stderr_on_a_terminal(server(dir.path(), Some(no_color)), "listening on");
        assert!(log.contains("listening on"), "{log:?}");
        assert!(!log.contains('\x1b'), "NO_COLOR={no_color}: {log:?}");
    }
}

#[test]
fn the_worker_colours_its_log_on_a_terminal_unless_no_color_is_set() {
    let log = stderr_on_a_terminal(worker(None), "did not answer");
    assert!(
        log.contains("waiting for the server") && coloured(&log),
        "{log:?}"
    );
    // An empty NO_COLOR is as good as none (no-color.org).
    let log = stderr_on_a_terminal(worker(Some("")), "did not answer");
    assert!(coloured(&log), "{log:?}");
    let log = stderr_on_a_terminal(worker(Some("1")), "did not answer");
    assert!(log.contains("waiting for the server"), "{log:?}");
    assert!(!log.contains('\x1b'), "{log:?}");
}
