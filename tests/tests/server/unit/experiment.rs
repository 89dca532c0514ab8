//! Unit tests of `evolve_server::experiment`.

use evolve_server::experiment::*;

#[test]
fn the_salience_population_starts_from_the_hand_picked_weights() {
    let params = ExperimentConfig::default().runs()[3].clone();
    let plan = evo::run::RunPlan {
        seed: 7,
        ..params.plan()
    };
    let population = evo::run::first_generation(&plan).unwrap();
    assert_eq!(population.len(), 30);
    let hand_picked = hand_picked_salience();
    assert_eq!(population[0], hand_picked);
    assert_eq!(hand_picked[3 * 5], 1.9, "corner-seek's persistence weight");
    for genome in &population[1..=10] {
        assert_ne!(genome[..], hand_picked[..]);
        assert!(
            genome
                .iter()
                .zip(hand_picked)
                .all(|(w, h)| (w - h).abs() < 0.3)
        );
    }
    assert!(
        population[11..]
            .iter()
            .flatten()
            .all(|w| (-2.0..2.0).contains(w))
    );
}
