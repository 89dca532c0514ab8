//! Unit tests of `evolve_server::clock`.

use evolve_server::clock::*;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

#[test]
fn the_system_clock_moves_with_the_monotonic_clock_not_the_wall_clock() {
    // Anchored at 1000 ms a moment ago: whatever the wall clock says now (about 1.8e12, or
    // anything it was set to since), the clock says 1000 plus the time elapsed.
    let anchor = Instant::now();
    let clock = SystemClock::anchored(1000, anchor);
    std::thread::sleep(std::time::Duration::from_millis(20));
    let now = clock.now_ms();
    let elapsed = anchor.elapsed().as_millis() as i64;
    assert!((1020..=1000 + elapsed).contains(&now), "{now}");
    let later = clock.now_ms();
    assert!(later >= now);
    // Made now, it starts at the wall clock's time.
    let wall = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_millis() as i64;
    assert!((SystemClock::new().now_ms() - wall).abs() < 1000);
}
