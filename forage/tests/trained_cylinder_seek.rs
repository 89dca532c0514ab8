//! Foraging with the backprop-trained cylinder-seek network (`brain::cylinder_seek`) in place
//! of the hand-designed one: with the reference wall-seek and corner-seek networks
//! (`forage::reference_controllers`) and the hand-picked salience weights, it deposits about as
//! many cylinders as the reference configuration.

use forage::{ForagingConfig, summary_over_seeds};

/// Seeds of the check: the 20 of the reference figures, run two at a time (a few seconds).
const SEEDS: std::ops::Range<u64> = 0..20;

/// Measured: 4.00 of 4 deposited on average over seeds 0..20 with the trained network (997
/// training iterations; every run deposits at least 3), against 3.60 with the hand-designed
/// network over the same seeds (`cargo run -p forage --example summary`); over seeds 20..60,
/// 3.92. The floor is the hand network's figure less 0.3, the margin the trained network is
/// meant to stay within.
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

/// Sensor 1 alone or with sensor 2: where the trained network turns left (towards a cylinder
/// seen front-left) and the hand-built one spins right.
fn front_left(inputs: &[f64; 6]) -> bool {
    inputs[1] > 0.0 && inputs[0] + inputs[3] + inputs[4] + inputs[5] == 0.0
}

#[test]
fn the_trained_network_turns_the_wheels_the_way_the_hand_designed_one_does_except_front_left() {
    let trained = brain::cylinder_seek::train_default().mlp;
    let hand = forage::reference_controllers::hand_cylinder_seeker();
    for index in 0..64usize {
        let inputs: [f64; 6] = std::array::from_fn(|k| ((index >> (5 - k)) & 1) as f64);
        let (t, h) = (trained.motor_command(&inputs), hand.motor_command(&inputs));
        if front_left(&inputs) {
            // Turns left where the hand network spins right.
            assert!(
                t.right > t.left + 10.0 && h.left > h.right + 10.0,
                "{inputs:?}: {t:?}"
            );
        } else if inputs[1] > 0.0 {
            // Sensor 1 with other off-axis readings: both turn right (the left wheel faster).
            assert!(
                t.left > t.right && h.left > h.right,
                "{inputs:?}: {t:?}, {h:?}"
            );
        } else {
            // Everything else: the same sign of each wheel and the same turn (straight counts
            // as either when the wheels differ by less than a unit, as on the creep).
            assert_eq!(
                (t.left > 0.0, t.right > 0.0),
                (h.left > 0.0, h.right > 0.0),
                "{inputs:?}: trained {t:?}, hand {h:?}"
            );
            let turn = |c: brain::MotorCommand| {
                if (c.left - c.right).abs() < 1.0 {
                    0
                } else if c.left > c.right {
                    1
                } else {
                    -1
                }
            };
            let (a, b) = (turn(t), turn(h));
            assert!(
                a == b || a == 0 || b == 0,
                "{inputs:?}: trained {t:?}, hand {h:?}"
            );
        }
    }
}
