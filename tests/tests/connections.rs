//! The coordinator under connection floods, with the real `evolve-server` binary: out of file
//! descriptors it waits for one to be freed instead of spinning a core, and serves again once
//! they are; a thousand idle TCP connections are closed after the idle timeout while a worker,
//! the CLI and a progress stream that was quiet for longer than that timeout all carry on; health
//! Watch streams are bounded and each connection's concurrent streams are limited.

use std::time::{Duration, Instant};

use evolve_tests::{
    ServerOptions, ServerProcess, WorkerProcess, cli, cpu_seconds, create_run, small_run,
    wait_finished, wait_for,
};
use proto::v1::{Behaviour, GetStatusRequest, WatchProgressRequest};
use tokio::{
    io::{AsyncReadExt, AsyncWriteExt},
    net::TcpStream,
};
use tonic::Code;
use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};

/// The file descriptors process `pid` has open.
fn open_files(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|entries| entries.count())
        .unwrap_or(0)
}

/// Sets process `pid`'s RLIMIT_NOFILE (soft and hard) to `limit`.
fn limit_open_files(pid: u32, limit: usize) {
    let rlimit = libc::rlimit {
        rlim_cur: limit as libc::rlim_t,
        rlim_max: limit as libc::rlim_t,
    };
    let pid = libc::pid_t::try_from(pid).expect("pid fits");
    // SAFETY: prlimit(2) reads the rlimit we pass and writes nothing (the old limit is null).
    let result = unsafe { libc::prlimit(pid, libc::RLIMIT_NOFILE, &rlimit, std::ptr::null_mut()) };
    assert_eq!(result, 0, "prlimit: {}", std::io::Error::last_os_error());
}

/// `n` TCP connections to the server that send nothing.
async fn silent_connections(server: &ServerProcess, n: usize) -> Vec<TcpStream> {
    let mut connections = Vec::with_capacity(n);
    for _ in 0..n {
        connections.push(
            TcpStream::connect(("127.0.0.1", server.port))
                .await
                .expect("connect"),
        );
    }
    connections
}

fn server_with(extra_args: &[&str]) -> ServerOptions {
    ServerOptions {
        extra_args: extra_args.iter().map(|arg| (*arg).to_owned()).collect(),
        ..ServerOptions::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn out_of_file_descriptors_the_server_waits_and_then_serves_again() {
    let dir = tempfile::tempdir().expect("temp dir");
    // A connection cap far above the descriptor limit: the limit is what stops the accepts.
    let server = ServerProcess::start(dir.path(), server_with(&["--max-connections", "100000"]))
        .await
        .expect("server starts");
    let pid = server.pid().expect("server runs");
    let limit = open_files(pid) + 32;
    limit_open_files(pid, limit);
    let connections = silent_connections(&server, limit + 64).await;
    wait_for(
        "the server to use all its file descriptors",
        Duration::from_secs(10),
        || async { (open_files(pid) >= limit).then_some(()) },
    )
    .await
    .unwrap_or_else(|e| panic!("{e}; open: {}\nlog:\n{}", open_files(pid), server.log()));

    // Connections are still waiting in the backlog and every accept fails: the server must
    // pause between them. A loop that retries at once uses a whole core (about 3 s here).
    let before = cpu_seconds(pid).expect("cpu time");
    let measured = Instant::now();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let cpu = cpu_seconds(pid).expect("cpu time") - before;
    let share = cpu / measured.elapsed().as_secs_f64();
    assert!(
        share < 0.1,
        "out of file descriptors the server used {cpu:.2} s of CPU in {:.1} s ({:.0} % of a core)",
        measured.elapsed().as_secs_f64(),
        share * 100.0
    );
    let log = server.log();
    assert!(
        log.contains("cannot accept a connection") && log.contains("Too many open files"),
        "the failed accepts are reported once:\n{log}"
    );

    drop(connections);
    let config = server.client_config();
    wait_for(
        "the server to answer again",
        Duration::from_secs(10),
        || async {
            let mut client = config.user_client().await.ok()?;
            client.get_status(GetStatusRequest {}).await.ok()
        },
    )
    .await
    .unwrap_or_else(|e| panic!("{e}\nlog:\n{}", server.log()));
    let status = cli(Some(&server), &["status"])
        .await
        .expect("evolve-cli runs");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    assert!(
        server.log().contains("accepting connections again"),
        "{}",
        server.log()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_connections_are_closed_while_live_clients_carry_on() {
    const IDLE: usize = 1000;
    // Long enough that the thousand connections are all open at once even on a loaded machine,
    // where accepting them can take a few seconds.
    let idle_timeout = Duration::from_secs(5);
    let dir = tempfile::tempdir().expect("temp dir");
    let server = ServerProcess::start(
        dir.path(),
        server_with(&[
            "--idle-timeout-seconds",
            "5",
            "--keepalive-interval-seconds",
            "0.5",
            "--keepalive-timeout-seconds",
            "1",
        ]),
    )
    .await
    .expect("server starts");
    let pid = server.pid().expect("server runs");

    // A client that stays connected through it all: a run and its progress stream.
    let mut user = server.user_client().await.expect("client");
    let parameters = small_run(Behaviour::WallSeek, 8, 1, 1, 200, 7);
    let first = create_run(&mut user, "before the flood", parameters)
        .await
        .expect("create run");
    let mut progress = user
        .watch_progress(WatchProgressRequest {})
        .await
        .expect("watch progress")
        .into_inner();
    tokio::time::timeout(Duration::from_secs(5), progress.message())
        .await
        .expect("a first progress event")
        .expect("progress stream")
        .expect("an event");
    let quiet_since = Instant::now();
    let before = open_files(pid);

    let connections = silent_connections(&server, IDLE).await;
    wait_for(
        "the server to accept the idle connections",
        Duration::from_secs(10),
        // The server's own files are a few dozen: a thousand open means the idle ones are held.
        || async { (open_files(pid) >= IDLE).then_some(()) },
    )
    .await
    .unwrap_or_else(|e| panic!("{e}; open: {}\nlog:\n{}", open_files(pid), server.log()));
    let status = cli(Some(&server), &["status"])
        .await
        .expect("evolve-cli runs");
    assert!(
        status.status.success(),
        "the CLI among {IDLE} idle connections: {}",
        String::from_utf8_lossy(&status.stderr)
    );

    wait_for(
        "the idle connections to be closed",
        Duration::from_secs(10),
        || async { (open_files(pid) <= before + 5).then_some(()) },
    )
    .await
    .unwrap_or_else(|e| {
        panic!(
            "{e}: {} files open, {before} before the idle connections",
            open_files(pid)
        )
    });
    // The server's first bytes (its HTTP/2 settings) and then the end of the stream.
    for mut connection in connections.into_iter().step_by(100) {
        let mut received = Vec::new();
        tokio::time::timeout(
            Duration::from_secs(2),
            connection.read_to_end(&mut received),
        )
        .await
        .expect("the server closed the idle connection")
        .ok();
    }

    // The progress stream and its channel were quiet for longer than the idle timeout; they
    // answered the server's pings, so both are still open.
    assert!(quiet_since.elapsed() > idle_timeout);
    let second = create_run(&mut user, "after the flood", parameters)
        .await
        .expect("create run on the channel that was quiet");
    let relayed = tokio::time::timeout(Duration::from_secs(5), async {
        while let Some(event) = progress
            .message()
            .await
            .expect("progress stream stays open")
        {
            if event.run.is_some_and(|run| run.run_id == second.run_id) {
                return true;
            }
        }
        false
    })
    .await
    .expect("the new run on the progress stream");
    assert!(relayed, "the progress stream ended");

    let mut worker =
        WorkerProcess::start(&server, 1, dir.path().join("worker.log")).expect("worker");
    for run in [first.run_id, second.run_id] {
        wait_finished(&server.client_config(), run, Duration::from_secs(60))
            .await
            .unwrap_or_else(|e| panic!("{e}\nworker log:\n{}", worker.log()));
    }
    worker.stop_cleanly().await;
}

/// The server's HTTP/2 settings (identifier, value) as it sends them on a new connection.
async fn server_settings(port: u16) -> Vec<(u16, u32)> {
    let mut stream = TcpStream::connect(("127.0.0.1", port))
        .await
        .expect("connect");
    // The client preface and an empty SETTINGS frame (RFC 9113 §3.4).
    stream
        .write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\0\0\0\x04\0\0\0\0\0")
        .await
        .expect("send the preface");
    loop {
        let mut header = [0u8; 9];
        stream
            .read_exact(&mut header)
            .await
            .expect("a frame header");
        let length = u32::from_be_bytes([0, header[0], header[1], header[2]]) as usize;
        let mut payload = vec![0u8; length];
        stream.read_exact(&mut payload).await.expect("a frame");
        let (kind, ack) = (header[3], header[4] & 1 == 1);
        if kind == 4 && !ack {
            return payload
                .chunks_exact(6)
                .map(|entry| {
                    (
                        u16::from_be_bytes([entry[0], entry[1]]),
                        u32::from_be_bytes([entry[2], entry[3], entry[4], entry[5]]),
                    )
                })
                .collect();
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_watches_are_bounded_and_so_are_streams_per_connection() {
    const WATCHES: usize = 3;
    let dir = tempfile::tempdir().expect("temp dir");
    let server = ServerProcess::start(
        dir.path(),
        server_with(&[
            "--max-health-watches",
            "3",
            "--max-streams-per-connection",
            "16",
        ]),
    )
    .await
    .expect("server starts");
    let settings = tokio::time::timeout(Duration::from_secs(5), server_settings(server.port))
        .await
        .expect("the server's settings");
    const MAX_CONCURRENT_STREAMS: u16 = 3;
    assert!(
        settings.contains(&(MAX_CONCURRENT_STREAMS, 16)),
        "{settings:?}"
    );

    let channel = server.client_config().channel().await.expect("connect");
    let mut health = HealthClient::new(channel);
    let request = || HealthCheckRequest {
        service: "evolve.v1.WorkerService".to_owned(),
    };
    let mut watches = Vec::new();
    for _ in 0..WATCHES {
        let mut watch = health.watch(request()).await.expect("watch").into_inner();
        let first = watch
            .message()
            .await
            .expect("watch stream")
            .expect("a status");
        assert_eq!(first.status, 1, "SERVING");
        watches.push(watch);
    }
    let refused = health
        .watch(request())
        .await
        .expect_err("one watch too many");
    assert_eq!(refused.code(), Code::ResourceExhausted, "{refused:?}");
    assert!(refused.message().contains("health Watch"), "{refused:?}");
    // Check is not a stream: it is not counted.
    let check = health.check(request()).await.expect("check").into_inner();
    assert_eq!(check.status, 1);

    // A cancelled watch frees its place.
    drop(watches.pop());
    wait_for(
        "a watch after one was cancelled",
        Duration::from_secs(5),
        || {
            let mut health = health.clone();
            async move { health.watch(request()).await.ok().map(drop) }
        },
    )
    .await
    .expect("a place under the bound");
}
