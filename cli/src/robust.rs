//! The most robust of a run's best genomes: each candidate replayed on held-out seeds, ranked by
//! its mean fitness there. A stored fitness is the mean of a few noisy trials, so the genome
//! with the highest one is often a lucky one; re-evaluating the top few on seeds the run never
//! used favours the genome that does well wherever it starts.

use std::collections::BTreeSet;

use anyhow::Context;
use brain::mlp::Mlp;
use evo::GenomeId;
use sim::{TrialBehaviour, TrialOptions};

/// A genome to re-evaluate, with what the run stored for it.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub genome_id: GenomeId,
    pub generation: u32,
    pub weights: Vec<f64>,
    pub stored_fitness: f64,
}

/// A candidate's mean fitness over the held-out seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct Reevaluated {
    pub candidate: Candidate,
    pub held_out_mean: f64,
}

/// The `count` genomes of highest stored fitness, each weight vector once (an elite is the same
/// genome in many generations: its first appearance stands for all), best first. Genomes
/// without a fitness (not evaluated yet) are left out.
pub fn top_candidates(mut genomes: Vec<Candidate>, count: usize) -> Vec<Candidate> {
    genomes.retain(|g| g.stored_fitness.is_finite());
    genomes.sort_by(|a, b| {
        b.stored_fitness
            .total_cmp(&a.stored_fitness)
            .then(a.generation.cmp(&b.generation))
            .then(a.genome_id.cmp(&b.genome_id))
    });
    let mut seen = BTreeSet::new();
    genomes
        .into_iter()
        .filter(|g| seen.insert(g.weights.iter().map(|w| w.to_bits()).collect::<Vec<_>>()))
        .take(count)
        .collect()
}

/// Replays every candidate on every seed (`control_steps` each, on up to `threads` threads)
/// and returns them ranked by mean held-out fitness, best first (ties: the higher stored
/// fitness). Deterministic: the same candidates and seeds give the same ranking bit for bit.
pub fn rank_on_held_out_seeds(
    behaviour: TrialBehaviour,
    candidates: &[Candidate],
    seeds: &[u64],
    control_steps: u32,
    threads: usize,
) -> anyhow::Result<Vec<Reevaluated>> {
    anyhow::ensure!(!seeds.is_empty(), "re-evaluation needs at least one seed");
    let networks = candidates
        .iter()
        .map(|c| {
            Mlp::from_weights(&c.weights)
                .with_context(|| format!("genome {} is not a 6-5-2 network", c.genome_id))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let options = TrialOptions {
        control_steps,
        ..TrialOptions::default()
    };
    // One task per (candidate, seed), dealt to the threads in turn; each fitness lands in its
    // own slot, so the sums below add in seed order whatever the threads' timing.
    let tasks: Vec<(usize, usize)> = (0..candidates.len())
        .flat_map(|c| (0..seeds.len()).map(move |s| (c, s)))
        .collect();
    let threads = threads.clamp(1, tasks.len().max(1));
    let mut fitness = vec![0.0; tasks.len()];
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let chunk = tasks.len().div_ceil(threads);
        let handles: Vec<_> = tasks
            .chunks(chunk)
            .zip(fitness.chunks_mut(chunk))
            .map(|(tasks, slots)| {
                let (networks, options) = (&networks, &options);
                scope.spawn(move || -> anyhow::Result<()> {
                    // Stepped side by side, a batch at a time: the lone trials' bits.
                    let batch = sim::trial::TRIALS_PER_BATCH;
                    for (tasks, slots) in tasks.chunks(batch).zip(slots.chunks_mut(batch)) {
                        let trials: Vec<(&Mlp, u64)> = tasks
                            .iter()
                            .map(|&(c, s)| (&networks[c], seeds[s]))
                            .collect();
                        let reports = sim::run_trials_batched(behaviour, &trials, options)?;
                        for (report, slot) in reports.iter().zip(slots) {
                            *slot = report.fitness;
                        }
                    }
                    Ok(())
                })
            })
            .collect();
        for handle in handles {
            handle
                .join()
                .map_err(|_| anyhow::anyhow!("a re-evaluation thread panicked"))??;
        }
        Ok(())
    })?;
    let mut ranked: Vec<Reevaluated> = candidates
        .iter()
        .enumerate()
        .map(|(c, candidate)| {
            let sum: f64 = fitness[c * seeds.len()..(c + 1) * seeds.len()].iter().sum();
            Reevaluated {
                candidate: candidate.clone(),
                held_out_mean: sum / seeds.len() as f64,
            }
        })
        .collect();
    ranked.sort_by(|a, b| {
        b.held_out_mean.total_cmp(&a.held_out_mean).then(
            b.candidate
                .stored_fitness
                .total_cmp(&a.candidate.stored_fitness),
        )
    });
    Ok(ranked)
}
