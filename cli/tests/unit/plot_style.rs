//! Tests of `cli/src/plot/style.rs`.

use evolve_cli::testing::{CHANNEL_COLOURS, channel_colour, channel_name, padded_range};

#[test]
fn ranges_are_padded_and_never_empty() {
    assert_eq!(padded_range([], 0.1), (0.0, 1.0));
    let (low, high) = padded_range([2.0, 2.0], 0.1);
    assert!(low < 2.0 && high > 2.0);
    let (low, high) = padded_range([0.0, 10.0, f64::NAN], 0.1);
    assert!((low + 1.0).abs() < 1e-12 && (high - 11.0).abs() < 1e-12);
}

#[test]
fn channel_names_and_colours_cover_none() {
    assert_eq!(channel_name(None), "None");
    assert_eq!(channel_name(Some(2)), "wall-seek");
    assert_eq!(channel_colour(Some(9)), CHANNEL_COLOURS[5]);
}
