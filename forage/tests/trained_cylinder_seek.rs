//! Foraging with the backprop-trained cylinder-seek network (`brain::cylinder_seek`) in place
//! of the hand-designed one: with the reference wall-seek and corner-seek networks
//! (`forage::reference_controllers`) and the hand-picked salience weights, it deposits about as
//! many cylinders as the reference configuration.

use forage::{ForagingConfig, summary_over_seeds};

/// Seeds of the check: the 20 of the reference figures, run two at a time (a few seconds).
const SEEDS: std::ops::Range<u64> = 0..20;

/// Measured: 3.70 of 4 deposited on average over seeds 0..20 with the trained network (1015
/// training iterations), against 3.60 with the hand-designed network over the same seeds
/// (`cargo run -p forage --example summary`); over seeds 20..40, 3.90 (hand: 3.70), over seeds
/// 40..100, 3.92 (hand: 3.65). The floor is the hand network's figure less 0.3, the margin the
/// trained network is meant to stay within.
const MEAN_DEPOSITED_FLOOR: f64 = 3.3;

fn trained_config() -> ForagingConfig {
    let mut config = ForagingConfig::reference();
    config.cylinder_seek = brain::cylinder_seek::train_default().mlp;
    config
}

#[test]
fn the_trained_cylinder_seek_network_forages_about_as_well_as_the_hand_designed_one() {
    let seeds: Vec<u64> = SEEDS.collect();
    let summary = summary_over_seeds(&trained_config(), &seeds, 2);
    let per_seed: Vec<u32> = summary
        .per_seed
        .iter()
        .map(|r| r.cylinders_deposited)
        .collect();
    println!(
        "trained cylinder-seek: {:.2} deposited on average over seeds {SEEDS:?}: {per_seed:?}",
        summary.mean_deposited
    );
    assert!(
        summary.mean_deposited >= MEAN_DEPOSITED_FLOOR,
        "mean deposited {:.2} over seeds {SEEDS:?} ({per_seed:?}), floor {MEAN_DEPOSITED_FLOOR}",
        summary.mean_deposited
    );
}

#[test]
fn the_trained_network_turns_the_wheels_the_way_the_hand_designed_one_does_on_all_64_inputs() {
    let trained = brain::cylinder_seek::train_default().mlp;
    let hand = forage::reference_controllers::hand_cylinder_seeker();
    for index in 0..64usize {
        let inputs: [f64; 6] = std::array::from_fn(|k| ((index >> (5 - k)) & 1) as f64);
        let (t, h) = (trained.motor_command(&inputs), hand.motor_command(&inputs));
        let signs = |c: brain::MotorCommand| (c.left > 0.0, c.right > 0.0, c.left > c.right);
        assert_eq!(signs(t), signs(h), "{inputs:?}: trained {t:?}, hand {h:?}");
    }
}
