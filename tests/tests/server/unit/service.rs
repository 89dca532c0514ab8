//! Unit tests of `evolve_server::service`.

use evolve_server::service::*;

#[test]
fn the_rate_meter_counts_the_last_minute() {
    let meter = RateMeter::new(0);
    meter.record(500, 100);
    meter.record(1_500, 100);
    // Two seconds in: 200 evaluations over 2 s.
    assert_eq!(meter.per_second(2_000), 100.0);
    // At 60.5 s the first second has left the window, the second not yet.
    assert_eq!(meter.per_second(60_500), 100.0 / 60.0);
    meter.record(61_000, 600);
    // At 61.5 s both early seconds have left it.
    assert_eq!(meter.per_second(61_500), 600.0 / 60.0);
    assert_eq!(meter.per_second(200_000), 0.0);
}
