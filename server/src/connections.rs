//! The coordinator's accept loop and the limits on its connections: at most
//! [`ConnectionLimits::max_connections`] open at once (past it, new connections wait in the
//! kernel's backlog until one closes), a connection that sends nothing for
//! [`ConnectionLimits::idle_timeout`] is closed, and an accept that fails for want of file
//! descriptors or memory (`EMFILE`, `ENFILE`, `ENOBUFS`, `ENOMEM`) is retried after a pause that
//! doubles from 5 ms to 1 s instead of at once, which would spin a core while the process is out
//! of descriptors. Not the HTTP/2 settings (keepalive pings, streams per connection): those are
//! tonic's, set from the same [`ConnectionLimits`] in `lib.rs`.
//!
//! [choice] "Idle" is silence in the receive direction: no byte read for the idle timeout. A
//! live HTTP/2 peer is never silent that long, since the server pings it every
//! [`ConnectionLimits::keepalive_interval`] of silence and its answer is a read, so a worker's
//! long-polled `LeaseJobs`, a `WatchProgress` stream open for hours, or a channel between calls
//! stay open; a peer that never finishes its TLS or HTTP/2 handshake, or stops answering, is
//! closed. The same rule covers both without knowing what the bytes are.

use std::{
    future::Future,
    io,
    pin::Pin,
    sync::Arc,
    task::{Context, Poll},
    time::Duration,
};

use tokio::{
    io::{AsyncRead, AsyncWrite, ReadBuf},
    net::{TcpListener, TcpStream},
    sync::{OwnedSemaphorePermit, Semaphore, mpsc},
    time::{Instant, Sleep},
};
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::server::{Connected, TcpConnectInfo};

/// Default of [`ConnectionLimits::max_connections`].
pub const DEFAULT_MAX_CONNECTIONS: usize = 1024;
/// Default of [`ConnectionLimits::idle_timeout`], in seconds.
pub const DEFAULT_IDLE_TIMEOUT_SECONDS: f64 = 60.0;
/// Default of [`ConnectionLimits::keepalive_interval`], in seconds.
pub const DEFAULT_KEEPALIVE_INTERVAL_SECONDS: f64 = 20.0;
/// Default of [`ConnectionLimits::keepalive_timeout`], in seconds.
pub const DEFAULT_KEEPALIVE_TIMEOUT_SECONDS: f64 = 20.0;
/// Default of [`ConnectionLimits::max_streams_per_connection`] (the HTTP/2 specification's
/// recommended minimum).
pub const DEFAULT_MAX_STREAMS_PER_CONNECTION: u32 = 100;
/// Default of [`ConnectionLimits::max_health_watches`].
pub const DEFAULT_MAX_HEALTH_WATCHES: usize = 64;

/// The first pause after an accept failed for want of resources.
const FIRST_ACCEPT_PAUSE: Duration = Duration::from_millis(5);
/// The longest pause between two accepts that failed for want of resources.
pub const LONGEST_ACCEPT_PAUSE: Duration = Duration::from_secs(1);

/// How many connections the coordinator keeps, for how long, and what each may carry.
#[derive(Clone, Debug, PartialEq)]
pub struct ConnectionLimits {
    /// Connections open at once; past it, new ones wait until one closes.
    pub max_connections: usize,
    /// A connection from which nothing was read for this long is closed (this bounds the TLS
    /// handshake too).
    pub idle_timeout: Duration,
    /// The server pings a connection (HTTP/2 PING) after this long without a read.
    pub keepalive_interval: Duration,
    /// A ping not answered within this long closes the connection.
    pub keepalive_timeout: Duration,
    /// Concurrent HTTP/2 streams (calls) one connection may have open (its
    /// `SETTINGS_MAX_CONCURRENT_STREAMS`).
    pub max_streams_per_connection: u32,
    /// `grpc.health.v1.Health/Watch` streams open at once over all connections (health needs no
    /// token); one more is answered `RESOURCE_EXHAUSTED`.
    pub max_health_watches: usize,
}

impl Default for ConnectionLimits {
    fn default() -> Self {
        ConnectionLimits {
            max_connections: DEFAULT_MAX_CONNECTIONS,
            idle_timeout: Duration::from_secs_f64(DEFAULT_IDLE_TIMEOUT_SECONDS),
            keepalive_interval: Duration::from_secs_f64(DEFAULT_KEEPALIVE_INTERVAL_SECONDS),
            keepalive_timeout: Duration::from_secs_f64(DEFAULT_KEEPALIVE_TIMEOUT_SECONDS),
            max_streams_per_connection: DEFAULT_MAX_STREAMS_PER_CONNECTION,
            max_health_watches: DEFAULT_MAX_HEALTH_WATCHES,
        }
    }
}

/// Why a [`ConnectionLimits`] cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LimitError {
    #[error("{what} must be in {range}, got {value}")]
    OutOfRange {
        what: &'static str,
        range: &'static str,
        value: String,
    },
    #[error(
        "the idle timeout ({idle:?}) must be longer than the keepalive interval ({keepalive:?}), \
         or a live but quiet connection would be closed before it is pinged"
    )]
    IdleBeforePing { idle: Duration, keepalive: Duration },
}

impl ConnectionLimits {
    /// Checks every limit against its range, and that a quiet connection is pinged before it
    /// counts as idle.
    pub fn validate(&self) -> Result<(), LimitError> {
        let out_of_range =
            |what, range, value: String| Err(LimitError::OutOfRange { what, range, value });
        if !(1..=1_000_000).contains(&self.max_connections) {
            return out_of_range(
                "max_connections",
                "1..=1000000",
                self.max_connections.to_string(),
            );
        }
        if !(1..=1_000_000).contains(&self.max_streams_per_connection) {
            return out_of_range(
                "max_streams_per_connection",
                "1..=1000000",
                self.max_streams_per_connection.to_string(),
            );
        }
        if !(1..=1_000_000).contains(&self.max_health_watches) {
            return out_of_range(
                "max_health_watches",
                "1..=1000000",
                self.max_health_watches.to_string(),
            );
        }
        for (what, duration) in [
            ("idle_timeout_seconds", self.idle_timeout),
            ("keepalive_interval_seconds", self.keepalive_interval),
            ("keepalive_timeout_seconds", self.keepalive_timeout),
        ] {
            if duration < Duration::from_millis(10) || duration > Duration::from_secs(86_400) {
                return out_of_range(what, "0.01..=86400", duration.as_secs_f64().to_string());
            }
        }
        if self.idle_timeout <= self.keepalive_interval {
            return Err(LimitError::IdleBeforePing {
                idle: self.idle_timeout,
                keepalive: self.keepalive_interval,
            });
        }
        Ok(())
    }
}

/// A number of seconds from a flag or the config file as a [`Duration`]; `what` names the
/// setting in the error.
pub fn seconds(what: &'static str, value: f64) -> Result<Duration, LimitError> {
    Duration::try_from_secs_f64(value).map_err(|_| LimitError::OutOfRange {
        what,
        range: "0.01..=86400",
        value: value.to_string(),
    })
}

/// Accepts connections from `listener` within `limits` until the returned stream is dropped
/// (tonic drops it at shutdown, which closes the listening socket). The stream never yields an
/// error: the loop handles each itself.
pub fn incoming(
    listener: TcpListener,
    limits: &ConnectionLimits,
) -> ReceiverStream<io::Result<Connection>> {
    let (sender, receiver) = mpsc::channel(1);
    tokio::spawn(accept_loop(
        listener,
        Arc::new(Semaphore::new(limits.max_connections)),
        limits.max_connections,
        limits.idle_timeout,
        sender,
    ));
    ReceiverStream::new(receiver)
}

/// What to do after a failed accept.
#[derive(Debug, PartialEq)]
#[doc(hidden)]
pub enum AcceptFailure {
    /// The peer gave up before the accept (or a signal interrupted it): accept the next one.
    Peer,
    /// Out of descriptors, buffers or memory, or anything else: pause before trying again.
    Resources,
}

/// Whether a failed accept was the peer's doing or the want of a resource.
#[doc(hidden)]
pub fn classify(error: &io::Error) -> AcceptFailure {
    match error.kind() {
        io::ErrorKind::ConnectionAborted
        | io::ErrorKind::ConnectionReset
        | io::ErrorKind::ConnectionRefused
        | io::ErrorKind::Interrupted
        | io::ErrorKind::WouldBlock => AcceptFailure::Peer,
        _ => AcceptFailure::Resources,
    }
}

/// The pause after the `failures`-th failed accept in a row for want of resources: 5 ms,
/// doubling, at most 1 s.
#[doc(hidden)]
pub fn accept_pause(failures: u32) -> Duration {
    FIRST_ACCEPT_PAUSE
        .saturating_mul(1 << failures.saturating_sub(1).min(16))
        .min(LONGEST_ACCEPT_PAUSE)
}

async fn accept_loop(
    listener: TcpListener,
    permits: Arc<Semaphore>,
    max_connections: usize,
    idle_timeout: Duration,
    sender: mpsc::Sender<io::Result<Connection>>,
) {
    let mut failures = 0u32;
    loop {
        let permit = match permits.clone().try_acquire_owned() {
            Ok(permit) => permit,
            Err(_) => {
                tracing::warn!(
                    "{max_connections} connections open, the most this server keeps \
                     (--max-connections); new connections wait until one closes"
                );
                tokio::select! {
                    permit = permits.clone().acquire_owned() => match permit {
                        Ok(permit) => permit,
                        Err(_) => return,
                    },
                    _ = sender.closed() => return,
                }
            }
        };
        let accepted = tokio::select! {
            accepted = listener.accept() => accepted,
            _ = sender.closed() => return,
        };
        match accepted {
            Ok((stream, _peer)) => {
                if failures > 0 {
                    tracing::info!("accepting connections again after {failures} failed accepts");
                    failures = 0;
                }
                // Small RPCs back to back: without TCP_NODELAY each waits ~40 ms on Nagle's timer.
                if let Err(error) = stream.set_nodelay(true) {
                    tracing::debug!("TCP_NODELAY: {error}");
                }
                let connection = Connection::new(stream, idle_timeout, permit);
                if sender.send(Ok(connection)).await.is_err() {
                    return;
                }
            }
            Err(error) => match classify(&error) {
                AcceptFailure::Peer => tracing::debug!("accept: {error}"),
                AcceptFailure::Resources => {
                    failures = failures.saturating_add(1);
                    let pause = accept_pause(failures);
                    if failures == 1 {
                        tracing::warn!(
                            "cannot accept a connection: {error}; retrying after pauses from \
                             {FIRST_ACCEPT_PAUSE:?} up to {LONGEST_ACCEPT_PAUSE:?}"
                        );
                    } else {
                        tracing::debug!("accept failed again ({failures}): {error}");
                    }
                    tokio::select! {
                        _ = tokio::time::sleep(pause) => {}
                        _ = sender.closed() => return,
                    }
                }
            },
        }
    }
}

/// An accepted TCP connection that counts against [`ConnectionLimits::max_connections`] while
/// it lives, and fails its reads with `TimedOut` once nothing was read for the idle timeout
/// (hyper then closes it).
pub struct Connection {
    stream: TcpStream,
    idle_timeout: Duration,
    last_read: Instant,
    /// Fires at or before `last_read + idle_timeout`; moved on lazily when it fires early.
    silence: Pin<Box<Sleep>>,
    _permit: OwnedSemaphorePermit,
}

impl Connection {
    fn new(stream: TcpStream, idle_timeout: Duration, permit: OwnedSemaphorePermit) -> Connection {
        let now = Instant::now();
        Connection {
            stream,
            idle_timeout,
            last_read: now,
            silence: Box::pin(tokio::time::sleep_until(now + idle_timeout)),
            _permit: permit,
        }
    }

    /// Whether the idle timeout has passed since the last read; arms the timer to wake the task
    /// when it will have.
    fn poll_idle(&mut self, cx: &mut Context<'_>) -> bool {
        loop {
            if self.silence.as_mut().poll(cx).is_pending() {
                return false;
            }
            let deadline = self.last_read + self.idle_timeout;
            if Instant::now() >= deadline {
                return true;
            }
            self.silence.as_mut().reset(deadline);
        }
    }
}

impl Connected for Connection {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> TcpConnectInfo {
        self.stream.connect_info()
    }
}

impl AsyncRead for Connection {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        match Pin::new(&mut this.stream).poll_read(cx, buf) {
            Poll::Ready(Ok(())) => {
                if buf.filled().len() > before {
                    this.last_read = Instant::now();
                }
                Poll::Ready(Ok(()))
            }
            Poll::Ready(Err(error)) => Poll::Ready(Err(error)),
            Poll::Pending if this.poll_idle(cx) => Poll::Ready(Err(io::Error::new(
                io::ErrorKind::TimedOut,
                format!(
                    "nothing received for {:?}; closing the connection",
                    this.idle_timeout
                ),
            ))),
            Poll::Pending => Poll::Pending,
        }
    }
}

impl AsyncWrite for Connection {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_shutdown(cx)
    }
}
