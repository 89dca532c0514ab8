//! The clock the coordinator reads "now" from, injected so lease logic is testable without
//! sleeping: [`SystemClock`] in production, [`ManualClock`] in tests.

use std::{
    fmt,
    sync::atomic::{AtomicI64, Ordering},
    time::{Instant, SystemTime, UNIX_EPOCH},
};

/// A source of the current time in Unix milliseconds.
pub trait Clock: fmt::Debug + Send + Sync {
    /// Milliseconds since the Unix epoch.
    fn now_ms(&self) -> i64;
}

/// The wall clock read once, when the clock is made, and advanced from then on by the monotonic
/// clock: a lease's deadline is a span of real time, so setting the wall clock (by hand or by a
/// time daemon's step) neither expires every lease at once nor keeps dead ones. Leases do not
/// outlive the process (a restart re-queues them all), so nothing compares a deadline with
/// another process's clock; the times the store shows people stay the wall clock's at start
/// plus the time elapsed since.
#[derive(Clone, Copy, Debug)]
pub struct SystemClock {
    anchor_unix_ms: i64,
    anchor: Instant,
}

impl SystemClock {
    /// The clock anchored at the wall clock's time now.
    pub fn new() -> SystemClock {
        let unix_ms = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX));
        SystemClock::anchored(unix_ms, Instant::now())
    }

    /// The clock that reads `unix_ms` at `instant` and moves with the monotonic clock.
    pub fn anchored(unix_ms: i64, instant: Instant) -> SystemClock {
        SystemClock {
            anchor_unix_ms: unix_ms,
            anchor: instant,
        }
    }
}

impl Default for SystemClock {
    fn default() -> SystemClock {
        SystemClock::new()
    }
}

impl Clock for SystemClock {
    fn now_ms(&self) -> i64 {
        let elapsed = i64::try_from(self.anchor.elapsed().as_millis()).unwrap_or(i64::MAX);
        self.anchor_unix_ms.saturating_add(elapsed)
    }
}

/// A clock that only moves when told to.
#[derive(Debug, Default)]
pub struct ManualClock {
    now_ms: AtomicI64,
}

impl ManualClock {
    /// A clock standing at `now_ms`.
    pub fn new(now_ms: i64) -> ManualClock {
        ManualClock {
            now_ms: AtomicI64::new(now_ms),
        }
    }

    /// Moves the clock forward by `ms` milliseconds.
    pub fn advance_ms(&self, ms: i64) {
        self.now_ms.fetch_add(ms, Ordering::SeqCst);
    }

    /// Sets the clock.
    pub fn set_ms(&self, now_ms: i64) {
        self.now_ms.store(now_ms, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_ms(&self) -> i64 {
        self.now_ms.load(Ordering::SeqCst)
    }
}
