//! The automatic controller, as the pipeline grew it (a fixture copied from a pipeline run's
//! `results/genomes/`: evolved wall-seek and corner-seek, backprop-trained cylinder-seek, tuned
//! salience weights; no hand-designed part), foraging through the basal ganglia on held-out
//! seeds; and the criteria that judge the evolved stages, checked on the hand-designed networks
//! they were calibrated against.

use std::path::{Path, PathBuf};

use brain::{Mlp, SalienceWeights};
use evo::{Behaviour, GenomeFile};
use forage::trial::{CORNER_SEEK, CYLINDER_DEPOSIT, CYLINDER_PICKUP, CYLINDER_SEEK, WALL_SEEK};
use forage::{ForagingConfig, ForagingEvent, run_foraging};

fn fixture(behaviour: Behaviour) -> GenomeFile {
    let path: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/automatic")
        .join(format!("{behaviour}.json"));
    GenomeFile::read_expecting(&path, behaviour).expect("the fixture genome")
}

fn network(behaviour: Behaviour) -> Mlp {
    Mlp::from_weights(&fixture(behaviour).weights).expect("a 6-5-2 network")
}

/// The automatic controller's foraging configuration on one seed (180 s, the final stage's
/// duration).
fn automatic(seed: u64) -> ForagingConfig {
    let (wall, corner, cylinder) = (
        network(Behaviour::WallSeek),
        network(Behaviour::CornerSeek),
        network(Behaviour::CylinderSeek),
    );
    let weights = SalienceWeights::from_genome(&fixture(Behaviour::Salience).weights)
        .expect("25 salience weights");
    ForagingConfig::salience_trial([&wall, &corner, &cylinder], weights, seed, 180.0)
}

/// Held-out seeds (the pipeline's comparison seeds start at 1 000 000; these are others).
const SEEDS: [u64; 6] = [
    3_000_000, 3_000_001, 3_000_002, 3_000_003, 3_000_004, 3_000_005,
];

#[test]
fn the_automatic_controller_forages_on_held_out_seeds() {
    let deposited: Vec<u32> = SEEDS
        .iter()
        .map(|&seed| run_foraging(&automatic(seed)).cylinders_deposited)
        .collect();
    let mean = f64::from(deposited.iter().sum::<u32>()) / deposited.len() as f64;
    println!("deposited {deposited:?}, mean {mean:.2}");
    // Measured: 4 of 4 on every one of these seeds (the pipeline's own comparison: 3.80 over
    // its 20 seeds, at least 3 in each).
    assert!(mean >= 3.5, "deposited {deposited:?}");
    assert!(deposited.iter().all(|&d| d >= 3), "deposited {deposited:?}");
}

#[test]
fn the_automatic_controller_forages_in_the_papers_order_and_deterministically() {
    let config = automatic(SEEDS[0]);
    let report = run_foraging(&config);
    assert_eq!(
        run_foraging(&config),
        report,
        "same genomes and seed, same run"
    );
    let first_deposit = report
        .events
        .iter()
        .find(|e| matches!(e.event, ForagingEvent::Deposit { .. }))
        .expect("a deposit");
    // The behaviours selected up to the first deposit, repeats merged: the paper's bout ends
    // cylinder-seek → cylinder-pickup → wall-seek → corner-seek → cylinder-deposit.
    let mut sequence: Vec<usize> = Vec::new();
    for selected in report.selections[..=first_deposit.step].iter().flatten() {
        if sequence.last() != Some(selected) {
            sequence.push(*selected);
        }
    }
    let tail = &sequence[sequence.len() - 5..];
    assert_eq!(
        tail,
        [
            CYLINDER_SEEK,
            CYLINDER_PICKUP,
            WALL_SEEK,
            CORNER_SEEK,
            CYLINDER_DEPOSIT
        ],
        "{sequence:?}"
    );
}

#[test]
fn the_fixtures_evolved_networks_reach_walls_and_follow_them() {
    // Wall-seek reaches a wall within 5 s and keeps moving in every held-out replay (measured:
    // 9 of 10 replays pass the whole criterion, `sim::wall_seeking`).
    let wall = sim::wall_seeking::assess(&network(Behaviour::WallSeek)).unwrap();
    for replay in &wall.replays {
        assert!(
            replay
                .seconds_to_wall
                .is_some_and(|s| s <= sim::wall_seeking::MAX_SECONDS_TO_WALL),
            "{replay:?}"
        );
        assert!(replay.moving_fraction >= 0.9, "{replay:?}");
    }
    println!("wall-seek: {} of 10 replays seek walls", wall.passed());
    assert!(wall.robust(), "{:?}", wall.replays);
    // Corner-seek's output was chosen in foraging trials, not by this criterion: measured, 6 of
    // 10 held-out replays follow walls, and it keeps moving in every replay (no parker).
    let corner = sim::wall_following::assess(&network(Behaviour::CornerSeek)).unwrap();
    let moving: Vec<f64> = corner
        .replays
        .iter()
        .map(|r| r.metrics.moving_fraction)
        .collect();
    println!(
        "corner-seek: {} of 10 replays follow walls, moving {moving:.2?}",
        corner.passed()
    );
    assert!(
        corner.passed() >= 5,
        "{} replays follow walls",
        corner.passed()
    );
    assert!(moving.iter().all(|&m| m >= 0.9), "moving {moving:?}");
}

#[test]
fn the_hand_designed_avoider_seeks_walls_and_a_parked_robot_does_not() {
    let avoider =
        sim::wall_seeking::assess(&forage::reference_controllers::wall_avoider()).unwrap();
    assert!(avoider.robust(), "{:?}", avoider.replays);
    assert_eq!(avoider.passed(), 10);
    let parked = Mlp::from_weights(&[0.0; brain::mlp::WEIGHT_COUNT]).unwrap();
    assert_eq!(sim::wall_seeking::assess(&parked).unwrap().passed(), 0);
}
