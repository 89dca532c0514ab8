//! Tests of `cli/src/commands/bg.rs`.

use brain::basal_ganglia::GprParameters;
use evolve_cli::testing::{plot::SelectionOutcome, run_fixed, selection_map};

#[test]
fn the_spec_check_values_come_out() {
    let (outputs, _) = run_fixed(
        &[0.4, 0.6, 0.0, 0.0, 0.0],
        GprParameters::default(),
        600,
        1.0 / 150.0,
        false,
    );
    let expected = [0.2335, 0.0415, 0.4775, 0.4775, 0.4775];
    for (got, want) in outputs.gpi.iter().zip(expected) {
        assert!((got - want).abs() < 5e-4, "GPi {got} vs {want}");
    }
}

#[test]
fn the_map_selects_a_strong_lone_channel_and_nothing_at_zero() {
    let (values, outcomes) = selection_map(5, 3, GprParameters::default(), 600, 1.0 / 150.0, 0.05);
    assert_eq!(values, vec![0.0, 0.5, 1.0]);
    assert_eq!(outcomes[0][0], SelectionOutcome::Neither);
    assert_eq!(outcomes[2][0], SelectionOutcome::First);
    assert_eq!(outcomes[0][2], SelectionOutcome::Second);
}
