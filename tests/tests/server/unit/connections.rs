//! Unit tests of `evolve_server::connections`.

use std::{io, time::Duration};

use evolve_server::connections::*;
use tokio::io::AsyncReadExt;
use tokio::net::{TcpListener, TcpStream};
use tokio_stream::StreamExt;

#[test]
fn the_accept_pause_doubles_from_5_ms_to_1_s() {
    let pauses: Vec<u64> = (1..=10)
        .map(|n| accept_pause(n).as_millis() as u64)
        .collect();
    assert_eq!(pauses, [5, 10, 20, 40, 80, 160, 320, 640, 1000, 1000]);
    assert_eq!(accept_pause(u32::MAX), LONGEST_ACCEPT_PAUSE);
}

#[test]
fn running_out_of_descriptors_pauses_and_a_peer_that_left_does_not() {
    let emfile = io::Error::from_raw_os_error(libc::EMFILE);
    let enfile = io::Error::from_raw_os_error(libc::ENFILE);
    let aborted = io::Error::from_raw_os_error(libc::ECONNABORTED);
    assert_eq!(classify(&emfile), AcceptFailure::Resources);
    assert_eq!(classify(&enfile), AcceptFailure::Resources);
    assert_eq!(classify(&aborted), AcceptFailure::Peer);
}

#[test]
fn limits_out_of_range_and_an_idle_timeout_before_the_first_ping_are_refused() {
    assert_eq!(ConnectionLimits::default().validate(), Ok(()));
    let zero = ConnectionLimits {
        max_connections: 0,
        ..ConnectionLimits::default()
    };
    assert!(matches!(
        zero.validate(),
        Err(LimitError::OutOfRange {
            what: "max_connections",
            ..
        })
    ));
    let early = ConnectionLimits {
        idle_timeout: Duration::from_secs(5),
        keepalive_interval: Duration::from_secs(5),
        ..ConnectionLimits::default()
    };
    assert!(matches!(
        early.validate(),
        Err(LimitError::IdleBeforePing { .. })
    ));
    for bad in [f64::NAN, -1.0, f64::INFINITY] {
        assert!(seconds("idle_timeout_seconds", bad).is_err(), "{bad}");
    }
    let tiny = ConnectionLimits {
        keepalive_timeout: seconds("keepalive_timeout_seconds", 0.001).unwrap(),
        ..ConnectionLimits::default()
    };
    assert!(tiny.validate().is_err());
}

#[tokio::test]
async fn a_silent_connection_is_closed_and_the_cap_makes_the_next_one_wait() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let address = listener.local_addr().unwrap();
    let limits = ConnectionLimits {
        max_connections: 1,
        idle_timeout: Duration::from_millis(300),
        keepalive_interval: Duration::from_millis(100),
        ..ConnectionLimits::default()
    };
    let mut accepted = incoming(listener, &limits);
    let connected = std::time::Instant::now();
    let _first_client = TcpStream::connect(address).await.unwrap();
    let _second_client = TcpStream::connect(address).await.unwrap();
    let mut first = accepted.next().await.unwrap().unwrap();
    // One connection is the cap: the second waits while the first is open.
    let waiting = tokio::time::timeout(Duration::from_millis(200), accepted.next()).await;
    assert!(waiting.is_err(), "a second connection past the cap");
    let mut byte = [0u8; 1];
    let error = first.read(&mut byte).await.unwrap_err();
    assert_eq!(error.kind(), io::ErrorKind::TimedOut);
    assert!(connected.elapsed() >= Duration::from_millis(300));
    drop(first);
    let second = tokio::time::timeout(Duration::from_secs(2), accepted.next()).await;
    assert!(
        matches!(second, Ok(Some(Ok(_)))),
        "the second after the first closed"
    );
}
