//! The genetic algorithm of SPEC §4: a random initial population, elitism, tournaments of four
//! whose best two breed, one-point crossover and mutation. Pure and seeded: the same parameters,
//! scores and seed always give the same next generation. This module knows nothing of fitness
//! functions, jobs or storage; the coordinator scores genomes and hands them in.
//!
//! One generation of `n` individuals is made of
//! 1. the `elites` best individuals, copied unchanged (ties broken by the lower index);
//! 2. `ceil((n − elites) / 2)` tournaments (49 for the paper's n = 100 and 2 elites): each draws
//!    `tournament_size` distinct individuals at random, and its best two become a pair of parents
//!    that yields two children;
//! 3. each pair is crossed at one random cut point with probability `crossover_probability`
//!    (otherwise the children copy their parents);
//! 4. each child is mutated with probability `mutation_probability` (one random gene gets a new
//!    uniform value in `(−initial_range, initial_range)`), and then every gene of it gets a new value
//!    with probability `per_gene_mutation_rate` (0 = off, the paper's setting).
//!
//! **Odd populations** [choice]: when `n − elites` is odd the last tournament's second child is
//! dropped, so a generation always has exactly `n` individuals.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// The operators' settings. [`Default`] gives the paper's values (SPEC §4).
#[derive(Clone, Debug, PartialEq)]
pub struct GaParameters {
    /// Individuals per generation (n).
    pub population: usize,
    /// Best individuals copied unchanged into the next generation.
    pub elites: usize,
    /// Individuals drawn (without replacement) for each tournament.
    pub tournament_size: usize,
    /// Probability that a pair of parents is crossed over at one random cut point.
    pub crossover_probability: f64,
    /// Probability that a child has one random gene replaced by a new random value.
    pub mutation_probability: f64,
    /// Probability that each gene of a child is replaced by a new random value (0 = off).
    pub per_gene_mutation_rate: f64,
    /// Initial and mutated genes are uniform in `(−initial_range, initial_range)`.
    pub initial_range: f64,
}

impl Default for GaParameters {
    fn default() -> GaParameters {
        GaParameters {
            population: 100,
            elites: 2,
            tournament_size: 4,
            crossover_probability: 0.5,
            mutation_probability: 0.01,
            per_gene_mutation_rate: 0.0,
            initial_range: 1.0,
        }
    }
}

/// Why the operators cannot run.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum GaError {
    #[error("the population must hold at least one individual")]
    EmptyPopulation,
    #[error("{elites} elites do not fit in a population of {population}")]
    TooManyElites { elites: usize, population: usize },
    #[error("a tournament needs at least 2 individuals, got {0}")]
    TournamentTooSmall(usize),
    #[error("{name} must be a probability in [0, 1], got {value}")]
    BadProbability { name: &'static str, value: f64 },
    #[error("the initial range must be finite and positive, got {0}")]
    BadInitialRange(f64),
    #[error("a genome needs at least one gene")]
    EmptyGenome,
    #[error("{needed} scored individuals are needed (elites and tournament size), got {found}")]
    TooFewScored { needed: usize, found: usize },
    #[error("individual {index} has {found} genes, individual 0 has {expected}")]
    MixedGenomeLengths {
        index: usize,
        expected: usize,
        found: usize,
    },
    #[error("individual {index} has a fitness that is not a finite number ({fitness})")]
    NonFiniteFitness { index: usize, fitness: f64 },
}

impl GaParameters {
    /// Checks every setting; the coordinator calls this before a run is created.
    pub fn validate(&self) -> Result<(), GaError> {
        if self.population == 0 {
            return Err(GaError::EmptyPopulation);
        }
        if self.elites > self.population {
            return Err(GaError::TooManyElites {
                elites: self.elites,
                population: self.population,
            });
        }
        if self.tournament_size < 2 {
            return Err(GaError::TournamentTooSmall(self.tournament_size));
        }
        for (name, value) in [
            ("crossover_probability", self.crossover_probability),
            ("mutation_probability", self.mutation_probability),
            ("per_gene_mutation_rate", self.per_gene_mutation_rate),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(GaError::BadProbability { name, value });
            }
        }
        if !(self.initial_range.is_finite() && self.initial_range > 0.0) {
            return Err(GaError::BadInitialRange(self.initial_range));
        }
        Ok(())
    }

    /// Number of tournaments per generation: `ceil((population − elites) / 2)`.
    pub fn tournaments(&self) -> usize {
        (self.population.saturating_sub(self.elites)).div_ceil(2)
    }

    /// How many scored individuals [`next_generation`] needs at least.
    pub fn scored_needed(&self) -> usize {
        let tournament = if self.tournaments() > 0 {
            self.tournament_size
        } else {
            0
        };
        self.elites.max(tournament).max(1)
    }
}

/// Where an individual of the next generation comes from; indices point into the scored slice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Parentage {
    /// Copied unchanged from this individual.
    Elite(usize),
    /// Bred by this pair; the first parent gave the genes before the cut point (or all of them,
    /// without crossover).
    Bred(usize, usize),
}

/// One individual of the next generation.
#[derive(Clone, Debug, PartialEq)]
pub struct Offspring {
    pub genes: Vec<f64>,
    pub parents: Parentage,
}

/// A first generation: `population` genomes of `genome_length` genes, each uniform in
/// `(−initial_range, initial_range)`.
pub fn initial_population(
    params: &GaParameters,
    genome_length: usize,
    seed: u64,
) -> Result<Vec<Vec<f64>>, GaError> {
    params.validate()?;
    if genome_length == 0 {
        return Err(GaError::EmptyGenome);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Ok((0..params.population)
        .map(|_| {
            (0..genome_length)
                .map(|_| random_gene(&mut rng, params.initial_range))
                .collect()
        })
        .collect())
}

/// The next generation of `params.population` individuals bred from `scored` (genes, fitness;
/// higher fitness is better). Elites come first, in rank order, then the children in tournament
/// order.
pub fn next_generation(
    params: &GaParameters,
    scored: &[(Vec<f64>, f64)],
    seed: u64,
) -> Result<Vec<Offspring>, GaError> {
    params.validate()?;
    let needed = params.scored_needed();
    if scored.len() < needed {
        return Err(GaError::TooFewScored {
            needed,
            found: scored.len(),
        });
    }
    let genome_length = scored[0].0.len();
    if genome_length == 0 {
        return Err(GaError::EmptyGenome);
    }
    for (index, (genes, fitness)) in scored.iter().enumerate() {
        if genes.len() != genome_length {
            return Err(GaError::MixedGenomeLengths {
                index,
                expected: genome_length,
                found: genes.len(),
            });
        }
        if !fitness.is_finite() {
            return Err(GaError::NonFiniteFitness {
                index,
                fitness: *fitness,
            });
        }
    }

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut next = Vec::with_capacity(params.population);
    for &index in rank(scored, (0..scored.len()).collect())
        .iter()
        .take(params.elites)
    {
        next.push(Offspring {
            genes: scored[index].0.clone(),
            parents: Parentage::Elite(index),
        });
    }
    while next.len() < params.population {
        let (a, b) = tournament(&mut rng, scored, params.tournament_size);
        let (mut first, mut second) = (scored[a].0.clone(), scored[b].0.clone());
        if rng.random_bool(params.crossover_probability) {
            one_point_crossover(&mut rng, &mut first, &mut second);
        }
        for (child, parents) in [
            (first, Parentage::Bred(a, b)),
            (second, Parentage::Bred(b, a)),
        ] {
            if next.len() == params.population {
                break;
            }
            let genes = mutate(&mut rng, params, child);
            next.push(Offspring { genes, parents });
        }
    }
    Ok(next)
}

/// Indices sorted best first; equal fitness goes to the lower index, so ranking is deterministic.
fn rank(scored: &[(Vec<f64>, f64)], mut indices: Vec<usize>) -> Vec<usize> {
    indices.sort_by(|&x, &y| scored[y].1.total_cmp(&scored[x].1).then(x.cmp(&y)));
    indices
}

/// Draws `size` distinct individuals and returns the best two (best first).
fn tournament(rng: &mut ChaCha8Rng, scored: &[(Vec<f64>, f64)], size: usize) -> (usize, usize) {
    let drawn = draw_distinct(rng, scored.len(), size);
    let ranked = rank(scored, drawn);
    (ranked[0], ranked[1])
}

/// `count` distinct indices below `len` (a partial Fisher–Yates shuffle), in draw order.
///
/// The shuffled pool `0..len` is kept sparse — only the positions a swap has touched are stored,
/// latest last — so a draw costs O(count²), not O(len): a generation's tournaments cost O(len),
/// not O(len²), and the draws are the dense shuffle's, one for one.
fn draw_distinct(rng: &mut ChaCha8Rng, len: usize, count: usize) -> Vec<usize> {
    let mut moved: Vec<(usize, usize)> = Vec::with_capacity(2 * count);
    let value_at = |moved: &[(usize, usize)], position: usize| {
        moved
            .iter()
            .rev()
            .find(|&&(at, _)| at == position)
            .map_or(position, |&(_, value)| value)
    };
    let mut drawn = Vec::with_capacity(count);
    for i in 0..count {
        let j = rng.random_range(i..len);
        let (at_i, at_j) = (value_at(&moved, i), value_at(&moved, j));
        // Swap positions i and j; later swaps only touch positions above i, so `at_j` is final.
        moved.push((j, at_i));
        moved.push((i, at_j));
        drawn.push(at_j);
    }
    drawn
}

/// Swaps the tails of two genomes after a cut point in `1..len`, so each child takes at least one
/// gene from each parent. A one-gene genome has no cut point and is left as it is.
fn one_point_crossover(rng: &mut ChaCha8Rng, first: &mut [f64], second: &mut [f64]) {
    if first.len() < 2 {
        return;
    }
    let cut = rng.random_range(1..first.len());
    first[cut..].swap_with_slice(&mut second[cut..]);
}

fn mutate(rng: &mut ChaCha8Rng, params: &GaParameters, mut genes: Vec<f64>) -> Vec<f64> {
    if rng.random_bool(params.mutation_probability) {
        let gene = rng.random_range(0..genes.len());
        genes[gene] = random_gene(rng, params.initial_range);
    }
    if params.per_gene_mutation_rate > 0.0 {
        for gene in genes.iter_mut() {
            if rng.random_bool(params.per_gene_mutation_rate) {
                *gene = random_gene(rng, params.initial_range);
            }
        }
    }
    genes
}

fn random_gene(rng: &mut ChaCha8Rng, range: f64) -> f64 {
    rng.random_range(-range..range)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Genomes whose genes are all distinct (gene g of individual i is `i * 1000 + g`), with
    /// fitness `fitness(i)`.
    fn distinct_population(
        n: usize,
        len: usize,
        fitness: impl Fn(usize) -> f64,
    ) -> Vec<(Vec<f64>, f64)> {
        (0..n)
            .map(|i| {
                (
                    (0..len).map(|g| (i * 1000 + g) as f64).collect(),
                    fitness(i),
                )
            })
            .collect()
    }

    #[test]
    fn defaults_are_the_papers() {
        let params = GaParameters::default();
        assert_eq!(params.population, 100);
        assert_eq!(params.elites, 2);
        assert_eq!(params.tournaments(), 49);
        assert_eq!(params.validate(), Ok(()));
    }

    #[test]
    fn initial_genes_are_in_range_and_seeded() {
        let params = GaParameters {
            initial_range: 2.0,
            ..GaParameters::default()
        };
        let population = initial_population(&params, 25, 9).unwrap();
        assert_eq!(population.len(), 100);
        assert!(population.iter().all(|g| g.len() == 25));
        let genes: Vec<f64> = population.iter().flatten().copied().collect();
        assert!(genes.iter().all(|g| (-2.0..2.0).contains(g)));
        // Spread over the range, not bunched at zero.
        assert!(genes.iter().any(|&g| g < -1.8) && genes.iter().any(|&g| g > 1.8));
        let mean = genes.iter().sum::<f64>() / genes.len() as f64;
        assert!(mean.abs() < 0.1, "mean {mean}");
        assert_eq!(population, initial_population(&params, 25, 9).unwrap());
        assert_ne!(population, initial_population(&params, 25, 10).unwrap());
    }

    #[test]
    fn elites_survive_unchanged_and_come_first() {
        let params = GaParameters {
            mutation_probability: 1.0,
            per_gene_mutation_rate: 1.0,
            ..GaParameters::default()
        };
        // Best at 37, second best at 81 (and a tie with 5 for third place).
        let scored = distinct_population(100, 40, |i| match i {
            37 => 100.0,
            81 => 99.0,
            5 | 6 => 50.0,
            _ => i as f64 / 10.0,
        });
        let next = next_generation(&params, &scored, 3).unwrap();
        assert_eq!(next.len(), 100);
        assert_eq!(next[0].parents, Parentage::Elite(37));
        assert_eq!(next[0].genes, scored[37].0);
        assert_eq!(next[1].parents, Parentage::Elite(81));
        assert_eq!(next[1].genes, scored[81].0);
        // Everyone else was mutated in every gene, so no other child equals a parent.
        for child in &next[2..] {
            assert!(matches!(child.parents, Parentage::Bred(..)));
            assert!(scored.iter().all(|(genes, _)| genes != &child.genes));
        }
    }

    #[test]
    fn ties_between_elites_go_to_the_lower_index() {
        let params = GaParameters {
            population: 4,
            elites: 3,
            ..GaParameters::default()
        };
        let scored = distinct_population(4, 3, |i| if i == 0 { 0.0 } else { 1.0 });
        let next = next_generation(&params, &scored, 1).unwrap();
        let elites: Vec<Parentage> = next.iter().take(3).map(|o| o.parents).collect();
        assert_eq!(
            elites,
            [
                Parentage::Elite(1),
                Parentage::Elite(2),
                Parentage::Elite(3)
            ]
        );
    }

    #[test]
    fn a_tournaments_winners_are_its_two_best() {
        let scored = distinct_population(50, 5, |i| ((i * 37) % 50) as f64);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..2000 {
            let mut replay = rng.clone();
            let (a, b) = tournament(&mut rng, &scored, 4);
            let drawn = draw_distinct(&mut replay, scored.len(), 4);
            let mut fitnesses: Vec<f64> = drawn.iter().map(|&i| scored[i].1).collect();
            fitnesses.sort_by(|x, y| y.total_cmp(x));
            assert!(drawn.contains(&a) && drawn.contains(&b) && a != b);
            assert_eq!((scored[a].1, scored[b].1), (fitnesses[0], fitnesses[1]));
        }
    }

    #[test]
    fn sparse_draws_are_the_dense_shuffles() {
        fn dense(rng: &mut ChaCha8Rng, len: usize, count: usize) -> Vec<usize> {
            let mut pool: Vec<usize> = (0..len).collect();
            for i in 0..count {
                let j = rng.random_range(i..len);
                pool.swap(i, j);
            }
            pool.truncate(count);
            pool
        }
        for seed in 0..200u64 {
            let len = 1 + (seed as usize * 7919) % 60;
            for count in [0, 1, 2, len / 2, len].into_iter().filter(|&c| c <= len) {
                let mut a = ChaCha8Rng::seed_from_u64(seed);
                let mut b = ChaCha8Rng::seed_from_u64(seed);
                assert_eq!(
                    draw_distinct(&mut a, len, count),
                    dense(&mut b, len, count),
                    "len {len}, count {count}, seed {seed}"
                );
                assert_eq!(a.random::<u64>(), b.random::<u64>());
            }
        }
    }

    #[test]
    fn tournament_draws_are_distinct_and_cover_the_population() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut seen = [0usize; 10];
        for _ in 0..5000 {
            let drawn = draw_distinct(&mut rng, 10, 4);
            let mut sorted = drawn.clone();
            sorted.sort_unstable();
            sorted.dedup();
            assert_eq!(sorted.len(), 4);
            for i in drawn {
                seen[i] += 1;
            }
        }
        // Each index is drawn with probability 0.4: 2000 expected, sd ≈ 35.
        assert!(
            seen.iter().all(|&count| (1800..2200).contains(&count)),
            "{seen:?}"
        );
    }

    #[test]
    fn selection_favours_the_fit() {
        let params = GaParameters {
            crossover_probability: 0.0,
            mutation_probability: 0.0,
            ..GaParameters::default()
        };
        let scored = distinct_population(100, 4, |i| i as f64);
        let next = next_generation(&params, &scored, 8).unwrap();
        let mean_parent: f64 = next[2..]
            .iter()
            .map(|o| match o.parents {
                Parentage::Bred(a, _) => a as f64,
                Parentage::Elite(_) => unreachable!(),
            })
            .sum::<f64>()
            / 98.0;
        // Uniform choice would give 49.5; the best two of four average about 70.
        assert!(mean_parent > 60.0, "mean parent rank {mean_parent}");
    }

    /// Counts children that differ from the parent they are said to come from.
    fn count_changed(next: &[Offspring], scored: &[(Vec<f64>, f64)]) -> (usize, usize) {
        let mut changed = 0;
        let mut bred = 0;
        for child in next {
            if let Parentage::Bred(a, _) = child.parents {
                bred += 1;
                if child.genes != scored[a].0 {
                    changed += 1;
                }
            }
        }
        (changed, bred)
    }

    #[test]
    fn crossover_happens_at_its_rate_and_keeps_genes_in_place() {
        let params = GaParameters {
            mutation_probability: 0.0,
            ..GaParameters::default()
        };
        let scored = distinct_population(100, 40, |i| (i % 17) as f64);
        let (mut crossed_pairs, mut pairs) = (0, 0);
        for seed in 0..100 {
            let next = next_generation(&params, &scored, seed).unwrap();
            for pair in next[2..].chunks(2) {
                let Parentage::Bred(a, b) = pair[0].parents else {
                    panic!()
                };
                assert_eq!(pair[1].parents, Parentage::Bred(b, a));
                pairs += 1;
                if pair[0].genes != scored[a].0 {
                    crossed_pairs += 1;
                    // A one-point cut: a head of a, then a tail of b, gene positions kept.
                    let cut = (0..40)
                        .find(|&g| pair[0].genes[g] != scored[a].0[g])
                        .unwrap();
                    assert!(cut >= 1);
                    assert_eq!(pair[0].genes[..cut], scored[a].0[..cut]);
                    assert_eq!(pair[0].genes[cut..], scored[b].0[cut..]);
                    assert_eq!(pair[1].genes[..cut], scored[b].0[..cut]);
                    assert_eq!(pair[1].genes[cut..], scored[a].0[cut..]);
                } else {
                    assert_eq!(pair[1].genes, scored[b].0);
                }
            }
        }
        // 4900 pairs at p = 0.5: sd ≈ 35.
        let rate = crossed_pairs as f64 / pairs as f64;
        assert!((rate - 0.5).abs() < 0.03, "crossover rate {rate}");
    }

    #[test]
    fn one_gene_mutation_happens_at_its_rate() {
        let params = GaParameters {
            crossover_probability: 0.0,
            mutation_probability: 0.1,
            ..GaParameters::default()
        };
        let scored = distinct_population(100, 40, |i| i as f64);
        let (mut changed, mut bred) = (0, 0);
        for seed in 0..100 {
            let next = next_generation(&params, &scored, seed).unwrap();
            for child in &next[2..] {
                let Parentage::Bred(a, _) = child.parents else {
                    panic!()
                };
                let diffs: Vec<usize> = (0..40)
                    .filter(|&g| child.genes[g] != scored[a].0[g])
                    .collect();
                assert!(diffs.len() <= 1);
                if let [g] = diffs[..] {
                    assert!((-1.0..1.0).contains(&child.genes[g]));
                }
            }
            let (c, b) = count_changed(&next, &scored);
            changed += c;
            bred += b;
        }
        // 9800 children at p = 0.1: sd ≈ 0.003.
        let rate = changed as f64 / bred as f64;
        assert!((rate - 0.1).abs() < 0.015, "mutation rate {rate}");
    }

    #[test]
    fn the_papers_mutation_rate_is_one_in_a_hundred() {
        let params = GaParameters {
            crossover_probability: 0.0,
            ..GaParameters::default()
        };
        let scored = distinct_population(100, 40, |i| i as f64);
        let (mut changed, mut bred) = (0, 0);
        for seed in 0..300 {
            let (c, b) = count_changed(&next_generation(&params, &scored, seed).unwrap(), &scored);
            changed += c;
            bred += b;
        }
        // 29400 children at p = 0.01: 294 expected, sd ≈ 17.
        assert!((220..370).contains(&changed), "{changed} of {bred} mutated");
    }

    #[test]
    fn per_gene_mutation_happens_at_its_rate() {
        let params = GaParameters {
            crossover_probability: 0.0,
            mutation_probability: 0.0,
            per_gene_mutation_rate: 0.05,
            ..GaParameters::default()
        };
        let scored = distinct_population(100, 40, |i| i as f64);
        let (mut genes_changed, mut genes) = (0, 0);
        for seed in 0..50 {
            for child in &next_generation(&params, &scored, seed).unwrap()[2..] {
                let Parentage::Bred(a, _) = child.parents else {
                    panic!()
                };
                genes += 40;
                genes_changed += (0..40)
                    .filter(|&g| child.genes[g] != scored[a].0[g])
                    .count();
            }
        }
        // 196000 genes at p = 0.05: sd ≈ 0.0005.
        let rate = genes_changed as f64 / genes as f64;
        assert!((rate - 0.05).abs() < 0.003, "per-gene rate {rate}");
    }

    #[test]
    fn generations_are_deterministic_per_seed() {
        let params = GaParameters::default();
        let scored = distinct_population(100, 40, |i| (i * 7 % 13) as f64);
        let a = next_generation(&params, &scored, 42).unwrap();
        assert_eq!(a, next_generation(&params, &scored, 42).unwrap());
        assert_ne!(a, next_generation(&params, &scored, 43).unwrap());
    }

    #[test]
    fn odd_and_small_populations_have_the_right_size() {
        for (population, elites) in [(1, 1), (2, 2), (5, 2), (7, 0), (31, 2), (4, 1)] {
            let params = GaParameters {
                population,
                elites,
                tournament_size: 2,
                ..GaParameters::default()
            };
            let scored = distinct_population(population.max(2), 3, |i| i as f64);
            let next = next_generation(&params, &scored, 1).unwrap();
            assert_eq!(
                next.len(),
                population,
                "population {population}, elites {elites}"
            );
            let elite_count = next
                .iter()
                .filter(|o| matches!(o.parents, Parentage::Elite(_)))
                .count();
            assert_eq!(elite_count, elites);
        }
    }

    #[test]
    fn bad_parameters_and_scores_are_rejected() {
        let ok = GaParameters::default();
        let cases = [
            GaParameters {
                population: 0,
                ..ok.clone()
            },
            GaParameters {
                elites: 101,
                ..ok.clone()
            },
            GaParameters {
                tournament_size: 1,
                ..ok.clone()
            },
            GaParameters {
                crossover_probability: 1.5,
                ..ok.clone()
            },
            GaParameters {
                mutation_probability: -0.1,
                ..ok.clone()
            },
            GaParameters {
                per_gene_mutation_rate: f64::NAN,
                ..ok.clone()
            },
            GaParameters {
                initial_range: 0.0,
                ..ok.clone()
            },
            GaParameters {
                initial_range: f64::INFINITY,
                ..ok.clone()
            },
        ];
        for params in cases {
            assert!(params.validate().is_err(), "{params:?}");
            assert!(initial_population(&params, 4, 0).is_err());
        }
        assert_eq!(initial_population(&ok, 0, 0), Err(GaError::EmptyGenome));
        let few = distinct_population(3, 2, |i| i as f64);
        assert!(matches!(
            next_generation(&ok, &few, 0),
            Err(GaError::TooFewScored { .. })
        ));
        let mut nan = distinct_population(100, 2, |i| i as f64);
        nan[7].1 = f64::NAN;
        assert!(matches!(
            next_generation(&ok, &nan, 0),
            Err(GaError::NonFiniteFitness { index: 7, .. })
        ));
        let mut mixed = distinct_population(100, 2, |i| i as f64);
        mixed[9].0.push(1.0);
        assert!(matches!(
            next_generation(&ok, &mixed, 0),
            Err(GaError::MixedGenomeLengths { index: 9, .. })
        ));
    }
}
