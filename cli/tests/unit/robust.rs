//! Tests of `cli/src/robust.rs`.

use evo::GenomeId;
use evolve_cli::testing::{Candidate, rank_on_held_out_seeds, top_candidates};
use sim::TrialBehaviour;

fn candidate(genome_id: i64, weights: Vec<f64>, stored_fitness: f64) -> Candidate {
    Candidate {
        genome_id: GenomeId(genome_id),
        generation: genome_id as u32,
        weights,
        stored_fitness,
    }
}

#[test]
fn the_top_candidates_are_distinct_evaluated_genomes_by_stored_fitness() {
    let a = vec![0.5; 40];
    let b = vec![-0.5; 40];
    let genomes = vec![
        candidate(1, a.clone(), 10.0),
        candidate(2, b.clone(), 30.0),
        candidate(3, a.clone(), 20.0), // the same weights again (an elite)
        candidate(4, vec![0.1; 40], f64::NAN), // not evaluated
        candidate(5, vec![0.2; 40], 5.0),
    ];
    let top = top_candidates(genomes, 3);
    let ids: Vec<i64> = top.iter().map(|c| c.genome_id.0).collect();
    assert_eq!(ids, vec![2, 3, 5]);
}

#[test]
fn a_lucky_stored_fitness_loses_to_a_robust_genome_on_held_out_seeds() {
    // A hand-written obstacle avoider stored with a poor fitness, and a network of zeros (it
    // does not move) stored with a lucky, high one: on held-out seeds the avoider wins.
    let avoider = forage::reference_controllers::wall_avoider_weights().to_vec();
    let candidates = vec![
        candidate(1, vec![0.0; 40], 5000.0),
        candidate(2, avoider, 10.0),
    ];
    let seeds = [1_000_000, 1_000_001, 1_000_002];
    let ranked = rank_on_held_out_seeds(TrialBehaviour::WallSeek, &candidates, &seeds, 600, 2)
        .expect("trials run");
    assert_eq!(ranked[0].candidate.genome_id, GenomeId(2), "{ranked:?}");
    assert!(ranked[0].held_out_mean > ranked[1].held_out_mean);
    // The same again on one thread: the same means, bit for bit.
    let again = rank_on_held_out_seeds(TrialBehaviour::WallSeek, &candidates, &seeds, 600, 1)
        .expect("trials run");
    for (x, y) in ranked.iter().zip(&again) {
        assert_eq!(x.held_out_mean.to_bits(), y.held_out_mean.to_bits());
    }
}
