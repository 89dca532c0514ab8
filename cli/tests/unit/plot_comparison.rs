//! Tests of `cli/src/plot/comparison.rs`.

use evolve_cli::testing::mean_and_deviation;

#[test]
fn mean_and_sample_deviation() {
    let (mean, deviation) = mean_and_deviation(&[1.0, 2.0, 3.0]);
    assert!((mean - 2.0).abs() < 1e-12 && (deviation - 1.0).abs() < 1e-12);
    assert_eq!(mean_and_deviation(&[]), (0.0, 0.0));
}
