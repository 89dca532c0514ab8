//! The life cycle of one evolutionary run as pure functions: a run's plan and seed → its first
//! generation and its jobs; a generation's trial results → its statistics and what comes next
//! (the next generation, the selection round, or the end); the selection round's results → the
//! run's output genome. Synchronous, no I/O, no clock: the coordinator's store persists what
//! these functions return, and the in-process benchmarks and tests call the same functions, so a
//! run has one history whoever drives it.
//!
//! Not the GA's operators ([`crate::ga`]) and not a fitness function: jobs are scored by whoever
//! runs them and handed back in.
//!
//! # Seeds
//! Every random stream is derived from the run's seed ([`crate::derive_seed`]):
//! - the first generation's genomes: `[u64::MAX]` ([`initial_population_seed`]);
//! - generation g's trial t of genome i: `[g, i, t]` ([`job_seed`]);
//! - breeding generation g + 1 from g: `[g, u64::MAX]` ([`breeding_seed`]);
//! - island k > 0 of a run with several ([`RunPlan::islands`]): its first generation and its
//!   breeding from the seeds above further derived with `[k]` ([`island_seed`]); island 0 uses
//!   them as they are, so a one-island run is the plain GA;
//! - the selection round's trial t of candidate r: `[SELECTION_PATH, r, t]`
//!   ([`selection_job_seed`]): start poses that no training trial of the run used; the final's
//!   trial t of the finalist that was candidate r goes on from there: `[SELECTION_PATH, r,
//!   trials + t]` ([`final_jobs`]), seeds none of the first round used.
//!
//! # \[choice\] the selection round: a stage's output is chosen on held-out seeds
//! A genome's stored fitness is the mean of a few noisy trials, so the genome with the highest
//! one is often a lucky one. When a run has a [`SelectionPlan`] with candidates, its evolution
//! ends with a selection round: the `candidates` best distinct genomes of the whole run (by
//! stored fitness) are each scored on `trials` fresh seeds, and the run's output is the
//! candidate with the best mean there ([`choose_output`]). The round's jobs are ordinary trials
//! of the run's own kind, evaluated by the same workers.
//!
//! # \[choice\] the final: the round's best few on many more seeds
//! The best of many candidates on a few trials is again partly luck (the winner's curse). A
//! plan with `finalists` and `final_trials` follows the round with a final: the round's
//! `finalists` best candidates (by their held-out mean) are each scored on `final_trials` more
//! fresh seeds, and the output is the finalist with the best mean over the final's trials alone
//! ([`choose_final`]), which no earlier choice has biased. A final is also kind
//! [`Round::Selection`]: the same trials, on other seeds.
//!
//! # \[choice\] bounded fitness
//! A trial's fitness must be finite and at most [`MAX_FITNESS_MAGNITUDE`] (10¹²) in magnitude;
//! the coordinator refuses any other result at submission. With at most 2000 trials per genome
//! and 100 000 genomes per generation every sum these functions form (a genome's mean, a
//! generation's mean, a candidate's held-out mean) stays below 10¹⁸, far from overflow, so no
//! accepted result can make a mean infinite and a generation impossible to complete.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use crate::derive_seed;
use crate::ga::{GaError, GaParameters, Offspring, Parentage, initial_population, next_generation};

/// Where a run is in its life cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunState {
    /// Waiting for the runs it depends on.
    Waiting,
    /// Evolving, or in its selection round.
    Running,
    /// Done; its output is chosen.
    Finished,
}

/// Where a job is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JobState {
    /// Not handed out, or handed back.
    Pending,
    /// Held by a worker until its lease's deadline.
    Leased,
    /// Its result is stored.
    Done,
}

/// A state text that names no state.
#[derive(Clone, Debug, Error, PartialEq, Eq)]
#[error("unknown {kind} state {text:?}")]
pub struct UnknownState {
    pub kind: &'static str,
    pub text: String,
}

impl RunState {
    /// The state's name as the store writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            RunState::Waiting => "waiting",
            RunState::Running => "running",
            RunState::Finished => "finished",
        }
    }

    /// The state a name stands for; any other text is an error.
    pub fn parse(text: &str) -> Result<RunState, UnknownState> {
        match text {
            "waiting" => Ok(RunState::Waiting),
            "running" => Ok(RunState::Running),
            "finished" => Ok(RunState::Finished),
            _ => Err(UnknownState {
                kind: "run",
                text: text.to_owned(),
            }),
        }
    }
}

impl JobState {
    /// The state's name as the store writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Pending => "pending",
            JobState::Leased => "leased",
            JobState::Done => "done",
        }
    }

    /// The state a name stands for; any other text is an error.
    pub fn parse(text: &str) -> Result<JobState, UnknownState> {
        match text {
            "pending" => Ok(JobState::Pending),
            "leased" => Ok(JobState::Leased),
            "done" => Ok(JobState::Done),
            _ => Err(UnknownState {
                kind: "job",
                text: text.to_owned(),
            }),
        }
    }
}

/// The first element of a selection-round job's seed path (no generation number reaches it).
pub const SELECTION_PATH: u64 = u64::MAX - 1;

/// How a run's output is chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SelectionPlan {
    /// How many of the run's best distinct genomes are re-evaluated (0: no selection round, the
    /// output is the genome with the highest stored fitness).
    pub candidates: u32,
    /// Held-out trials per candidate.
    pub trials: u32,
    /// How many of the round's best candidates go on to the final (0: no final, the round's
    /// best is the output).
    pub finalists: u32,
    /// Fresh trials per finalist in the final.
    pub final_trials: u32,
}

impl SelectionPlan {
    /// True when the run ends with a selection round.
    pub fn is_active(&self) -> bool {
        self.candidates > 0 && self.trials > 0
    }

    /// True when the selection round is followed by a final.
    pub fn has_final(&self) -> bool {
        self.is_active() && self.finalists > 0 && self.final_trials > 0
    }
}

/// Everything the engine needs to know of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunPlan {
    /// The run's seed.
    pub seed: u64,
    /// The operators' settings.
    pub ga: GaParameters,
    /// Genes per genome.
    pub genome_length: usize,
    /// Generation budget: generations `0..generations` are evaluated at most.
    pub generations: u32,
    /// Trials per genome and generation.
    pub trials_per_genome: u32,
    /// Evolution ends as soon as a generation's best fitness reaches this.
    pub target_fitness: Option<f64>,
    /// How the output is chosen once evolution ends.
    pub selection: SelectionPlan,
    /// Independent populations of `ga.population` genomes evolved side by side (1: one
    /// population, the paper's GA). A generation holds island 0's genomes, then island 1's, and
    /// so on; each island breeds only from itself with its own seeds (no migration), and the
    /// selection round draws its candidates from all of them.
    pub islands: u32,
    /// A first generation seeded around a known genome instead of drawn at random (the
    /// salience stage starts from the hand-picked table); None: the GA's random population.
    pub seeded_start: Option<SeededStart>,
}

/// A first generation around a known genome ([`first_generation`]): genome 0 is `centre`
/// itself, genomes 1 to n/3 are `centre` plus uniform noise in `(−noise, noise)` per gene, the
/// rest are uniform in `(−initial_range, initial_range)`.
#[derive(Clone, Debug, PartialEq)]
pub struct SeededStart {
    pub centre: Vec<f64>,
    pub noise: f64,
}

/// Why the engine cannot go on.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum RunError {
    #[error(transparent)]
    Ga(#[from] GaError),
    #[error("genome {genome} has {found} trial results, expected {expected}")]
    WrongTrialCount {
        genome: usize,
        expected: usize,
        found: usize,
    },
    #[error("genome {genome}, trial {trial}: fitness {fitness} is not finite")]
    NonFiniteFitness {
        genome: usize,
        trial: usize,
        fitness: f64,
    },
    #[error("a generation needs at least one genome")]
    EmptyGeneration,
    #[error("{islands} islands of {population} need {} genomes, found {found}", islands * population)]
    WrongIslandSize {
        islands: usize,
        population: usize,
        found: usize,
    },
}

/// The seed of the GA's operators for the first generation of a run.
pub fn initial_population_seed(run_seed: u64) -> u64 {
    derive_seed(run_seed, &[u64::MAX])
}

/// The seed of the GA's operators that breed generation `generation + 1` from `generation`.
pub fn breeding_seed(run_seed: u64, generation: u32) -> u64 {
    derive_seed(run_seed, &[u64::from(generation), u64::MAX])
}

/// Island `island`'s version of a first-generation or breeding seed (island 0 keeps it).
pub fn island_seed(seed: u64, island: u32) -> u64 {
    if island == 0 {
        seed
    } else {
        derive_seed(seed, &[u64::from(island)])
    }
}

/// The seed of one trial of one genome.
pub fn job_seed(run_seed: u64, generation: u32, genome_index: u32, trial: u32) -> u64 {
    derive_seed(
        run_seed,
        &[
            u64::from(generation),
            u64::from(genome_index),
            u64::from(trial),
        ],
    )
}

/// The seed of one held-out trial of the selection round's candidate of rank `candidate`.
pub fn selection_job_seed(run_seed: u64, candidate: u32, trial: u32) -> u64 {
    derive_seed(
        run_seed,
        &[SELECTION_PATH, u64::from(candidate), u64::from(trial)],
    )
}

/// One trial to run: genome `genome_index` of its generation (or candidate rank, in the
/// selection round), trial number `trial`, with this seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrialJob {
    pub genome_index: u32,
    pub trial: u32,
    pub seed: u64,
}

/// The jobs of generation `generation` of `genomes` genomes: genome-major, trial-minor.
pub fn generation_jobs(plan: &RunPlan, generation: u32, genomes: usize) -> Vec<TrialJob> {
    (0..genomes as u32)
        .flat_map(|genome_index| {
            (0..plan.trials_per_genome).map(move |trial| TrialJob {
                genome_index,
                trial,
                seed: job_seed(plan.seed, generation, genome_index, trial),
            })
        })
        .collect()
}

/// The jobs of the selection round of `candidates` candidates.
pub fn selection_jobs(plan: &RunPlan, candidates: usize) -> Vec<TrialJob> {
    (0..candidates as u32)
        .flat_map(|genome_index| {
            (0..plan.selection.trials).map(move |trial| TrialJob {
                genome_index,
                trial,
                seed: selection_job_seed(plan.seed, genome_index, trial),
            })
        })
        .collect()
}

/// The jobs of the final: finalist `f` (genome index `f` of the final) was the selection
/// round's candidate of rank `finalists[f]`, and its trials go on from that candidate's
/// held-out seeds ([`selection_job_seed`] with trials `trials..trials + final_trials`).
pub fn final_jobs(plan: &RunPlan, finalists: &[usize]) -> Vec<TrialJob> {
    let first = plan.selection.trials;
    finalists
        .iter()
        .enumerate()
        .flat_map(|(genome_index, &rank)| {
            (0..plan.selection.final_trials).map(move |trial| TrialJob {
                genome_index: genome_index as u32,
                trial,
                seed: selection_job_seed(plan.seed, rank as u32, first + trial),
            })
        })
        .collect()
}

/// The first generation of a run: each island's random population in turn, or the population
/// seeded around a known genome ([`RunPlan::seeded_start`]).
pub fn first_generation(plan: &RunPlan) -> Result<Vec<Vec<f64>>, RunError> {
    if let Some(start) = &plan.seeded_start {
        return Ok(seeded_population(
            start,
            plan.ga.population,
            plan.ga.initial_range,
            initial_population_seed(plan.seed),
        ));
    }
    let mut genomes = Vec::new();
    for island in 0..plan.islands.max(1) {
        genomes.extend(initial_population(
            &plan.ga,
            plan.genome_length,
            island_seed(initial_population_seed(plan.seed), island),
        )?);
    }
    Ok(genomes)
}

fn seeded_population(
    start: &SeededStart,
    population: usize,
    initial_range: f64,
    seed: u64,
) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let seeded = population / 3;
    (0..population)
        .map(|index| {
            if index == 0 {
                start.centre.clone()
            } else if index <= seeded {
                start
                    .centre
                    .iter()
                    .map(|w| w + rng.random_range(-start.noise..start.noise))
                    .collect()
            } else {
                (0..start.centre.len())
                    .map(|_| rng.random_range(-initial_range..initial_range))
                    .collect()
            }
        })
        .collect()
}

/// The largest fitness magnitude a trial may report (see the module doc, "bounded fitness"):
/// eq. 1 and eq. 2 add at most 1 per control step (a run has at most 10⁶) and a foraging trial scores
/// its deposits plus less than 1, so the bound refuses only values no trial computes, and keeps
/// every sum of accepted values finite.
pub const MAX_FITNESS_MAGNITUDE: f64 = 1e12;

/// A genome's fitness: the sum of its trials in trial order, divided by their number (so the
/// bits do not depend on the order in which the results arrived).
pub fn genome_fitness(trials: &[f64]) -> f64 {
    let mut sum = 0.0;
    for fitness in trials {
        sum += fitness;
    }
    sum / trials.len().max(1) as f64
}

/// The fitness of every genome from its trials (`trials[genome][trial]`), checked.
pub fn genome_fitnesses(plan: &RunPlan, trials: &[Vec<f64>]) -> Result<Vec<f64>, RunError> {
    fitness_means(trials, plan.trials_per_genome as usize)
}

fn fitness_means(trials: &[Vec<f64>], expected: usize) -> Result<Vec<f64>, RunError> {
    if trials.is_empty() {
        return Err(RunError::EmptyGeneration);
    }
    trials
        .iter()
        .enumerate()
        .map(|(genome, results)| {
            if results.len() != expected {
                return Err(RunError::WrongTrialCount {
                    genome,
                    expected,
                    found: results.len(),
                });
            }
            if let Some((trial, &fitness)) =
                results.iter().enumerate().find(|(_, f)| !f.is_finite())
            {
                return Err(RunError::NonFiniteFitness {
                    genome,
                    trial,
                    fitness,
                });
            }
            Ok(genome_fitness(results))
        })
        .collect()
}

/// A generation's statistics over its genomes' fitnesses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GenerationStats {
    pub best: f64,
    pub mean: f64,
    pub worst: f64,
    /// The index of the best genome (the lowest index on ties).
    pub best_index: usize,
}

/// The statistics of a non-empty list of fitnesses.
pub fn statistics(fitness: &[f64]) -> GenerationStats {
    let mut best_index = 0;
    for (index, &f) in fitness.iter().enumerate() {
        if f > fitness[best_index] {
            best_index = index;
        }
    }
    GenerationStats {
        best: fitness.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        mean: fitness.iter().sum::<f64>() / fitness.len().max(1) as f64,
        worst: fitness.iter().copied().fold(f64::INFINITY, f64::min),
        best_index,
    }
}

/// A completed generation: its statistics and what follows it.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerationOutcome {
    pub stats: GenerationStats,
    pub after: AfterGeneration,
}

/// What follows a completed generation.
#[derive(Clone, Debug, PartialEq)]
pub enum AfterGeneration {
    /// Evolution goes on with these individuals (parents index the completed generation).
    Next(Vec<Offspring>),
    /// Evolution is over (budget or target); the selection round comes next.
    Select,
    /// Evolution is over and the run is finished; its output is the best stored genome.
    Finished,
}

/// Why evolution stopped, if it did.
pub fn evolution_over(plan: &RunPlan, generation: u32, stats: &GenerationStats) -> bool {
    let target_reached = plan
        .target_fitness
        .is_some_and(|target| stats.best >= target);
    target_reached || generation + 1 >= plan.generations
}

/// Completes generation `generation`: `scored` holds each genome's genes and fitness in index
/// order. Returns the statistics and what follows.
pub fn complete_generation(
    plan: &RunPlan,
    generation: u32,
    scored: &[(Vec<f64>, f64)],
) -> Result<GenerationOutcome, RunError> {
    if scored.is_empty() {
        return Err(RunError::EmptyGeneration);
    }
    let fitness: Vec<f64> = scored.iter().map(|s| s.1).collect();
    let stats = statistics(&fitness);
    if evolution_over(plan, generation, &stats) {
        let after = if plan.selection.is_active() {
            AfterGeneration::Select
        } else {
            AfterGeneration::Finished
        };
        return Ok(GenerationOutcome { stats, after });
    }
    let islands = plan.islands.max(1) as usize;
    if islands == 1 {
        let offspring = next_generation(&plan.ga, scored, breeding_seed(plan.seed, generation))?;
        return Ok(GenerationOutcome {
            stats,
            after: AfterGeneration::Next(offspring),
        });
    }
    if scored.len() != islands * plan.ga.population {
        return Err(RunError::WrongIslandSize {
            islands,
            population: plan.ga.population,
            found: scored.len(),
        });
    }
    let mut offspring = Vec::with_capacity(scored.len());
    for (island, members) in scored.chunks(plan.ga.population).enumerate() {
        let seed = island_seed(breeding_seed(plan.seed, generation), island as u32);
        let offset = island * plan.ga.population;
        offspring.extend(
            next_generation(&plan.ga, members, seed)?
                .into_iter()
                .map(|child| Offspring {
                    genes: child.genes,
                    parents: match child.parents {
                        Parentage::Elite(a) => Parentage::Elite(a + offset),
                        Parentage::Bred(a, b) => Parentage::Bred(a + offset, b + offset),
                    },
                }),
        );
    }
    Ok(GenerationOutcome {
        stats,
        after: AfterGeneration::Next(offspring),
    })
}

/// A genome of the run's history, as the selection round sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scored<'a> {
    pub genes: &'a [f64],
    pub fitness: f64,
}

/// The selection round's candidates: indices into `history` (every evaluated genome of the run,
/// in the order generation, index) of the `plan.selection.candidates` best distinct genomes by
/// stored fitness, best first; ties keep history order, and a genome whose genes equal a better
/// one's (an elite's copy) is skipped. A run seeded around a known genome
/// ([`RunPlan::seeded_start`]) always has that genome (`history[0]`) among its candidates, in
/// the last place if it did not rank: the output is then never worse on the held-out trials
/// than where the run started.
pub fn selection_candidates(plan: &RunPlan, history: &[Scored<'_>]) -> Vec<usize> {
    let wanted = plan.selection.candidates as usize;
    let mut order: Vec<usize> = (0..history.len()).collect();
    order.sort_by(|&a, &b| history[b].fitness.total_cmp(&history[a].fitness));
    let mut chosen: Vec<usize> = Vec::new();
    for index in order {
        if chosen.len() >= wanted {
            break;
        }
        let genes = history[index].genes;
        if chosen.iter().all(|&c| history[c].genes != genes) {
            chosen.push(index);
        }
    }
    if plan.seeded_start.is_some()
        && !history.is_empty()
        && chosen.iter().all(|&c| history[c].genes != history[0].genes)
    {
        if chosen.len() >= wanted {
            chosen.pop();
        }
        chosen.push(0);
    }
    chosen
}

/// The selection round's outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct SelectionOutcome {
    /// Each candidate's mean over its held-out trials, in rank order.
    pub held_out_fitness: Vec<f64>,
    /// The rank of the chosen candidate (the best held-out mean; the better stored rank on ties).
    pub chosen: usize,
}

/// Chooses the run's output from the candidates' held-out trials (`trials[rank][trial]`).
pub fn choose_output(plan: &RunPlan, trials: &[Vec<f64>]) -> Result<SelectionOutcome, RunError> {
    best_mean(trials, plan.selection.trials as usize)
}

/// Each genome's mean over `expected` trials, and the best of them (the earlier on ties).
fn best_mean(trials: &[Vec<f64>], expected: usize) -> Result<SelectionOutcome, RunError> {
    let held_out_fitness = fitness_means(trials, expected)?;
    let chosen = statistics(&held_out_fitness).best_index;
    Ok(SelectionOutcome {
        held_out_fitness,
        chosen,
    })
}

/// What follows a completed selection round.
#[derive(Clone, Debug, PartialEq)]
pub enum AfterSelection {
    /// The run's output is the candidate of this rank.
    Output(usize),
    /// The final comes next, with the candidates of these ranks (best held-out mean first).
    Final(Vec<usize>),
}

/// What follows the selection round whose outcome is `outcome` (`candidates[rank]`: the
/// genes of the round's candidates): its best candidate is the output, or, with a final in the
/// plan, its `finalists` best candidates (by held-out mean, the better stored rank on ties) go
/// on to the final. A run seeded around a known genome keeps that genome among the finalists,
/// in the last place if it did not rank, as it is kept among the round's candidates.
pub fn after_selection(
    plan: &RunPlan,
    outcome: &SelectionOutcome,
    candidates: &[&[f64]],
) -> AfterSelection {
    if !plan.selection.has_final() {
        return AfterSelection::Output(outcome.chosen);
    }
    let fitness = &outcome.held_out_fitness;
    let mut ranks: Vec<usize> = (0..fitness.len()).collect();
    ranks.sort_by(|&a, &b| fitness[b].total_cmp(&fitness[a]).then(a.cmp(&b)));
    let wanted = plan.selection.finalists as usize;
    let start = plan.seeded_start.as_ref().and_then(|start| {
        ranks
            .iter()
            .position(|&rank| candidates.get(rank).is_some_and(|g| *g == start.centre))
    });
    match start {
        Some(position) if position >= wanted && wanted > 0 => {
            let kept = ranks[position];
            ranks.truncate(wanted - 1);
            ranks.push(kept);
        }
        _ => ranks.truncate(wanted),
    }
    AfterSelection::Final(ranks)
}

/// Chooses the run's output from the finalists' trials in the final (`trials[finalist][trial]`,
/// finalists in the order [`after_selection`] gave): the best mean, the earlier finalist on ties.
pub fn choose_final(plan: &RunPlan, trials: &[Vec<f64>]) -> Result<SelectionOutcome, RunError> {
    best_mean(trials, plan.selection.final_trials as usize)
}

/// The final of a driven run.
#[derive(Clone, Debug, PartialEq)]
pub struct FinalRecord {
    /// The selection round's ranks of the finalists, in the final's order.
    pub finalists: Vec<usize>,
    /// The final's outcome (`chosen` indexes `finalists`).
    pub outcome: SelectionOutcome,
}

/// A whole run driven in-process: every generation's jobs scored by `evaluate` (given the
/// round, the genomes and the jobs, it returns each job's fitness in job order), then the
/// selection round and the final.
/// The coordinator persists the same steps one by one; this drives them in a loop.
#[derive(Clone, Debug, PartialEq)]
pub struct RunRecord {
    /// Each generation's genomes and their fitness.
    pub generations: Vec<Vec<(Vec<f64>, f64)>>,
    /// Each generation's statistics.
    pub stats: Vec<GenerationStats>,
    /// `(generation, index)` of each selection candidate, best stored fitness first.
    pub candidates: Vec<(usize, usize)>,
    /// The selection round's outcome, when the run has one.
    pub selection: Option<SelectionOutcome>,
    /// The final, when the run has one.
    pub final_round: Option<FinalRecord>,
    /// `(generation, index)` of the run's output genome.
    pub output: (usize, usize),
}

impl RunRecord {
    /// The output genome's genes.
    pub fn output_genes(&self) -> &[f64] {
        &self.generations[self.output.0][self.output.1].0
    }
}

/// Which round a batch of jobs belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Round {
    /// An evolved generation.
    Evolution(u32),
    /// The selection round, or its final.
    Selection,
}

/// Runs `plan` from `first` (the first generation's genomes) to its output.
pub fn drive(
    plan: &RunPlan,
    first: Vec<Vec<f64>>,
    mut evaluate: impl FnMut(Round, &[Vec<f64>], &[TrialJob]) -> Vec<f64>,
) -> Result<RunRecord, RunError> {
    let mut genomes = first;
    let mut generations: Vec<Vec<(Vec<f64>, f64)>> = Vec::new();
    let mut stats = Vec::new();
    let mut generation = 0u32;
    let trials = plan.trials_per_genome as usize;
    loop {
        let jobs = generation_jobs(plan, generation, genomes.len());
        let results = evaluate(Round::Evolution(generation), &genomes, &jobs);
        let per_genome: Vec<Vec<f64>> =
            results.chunks(trials.max(1)).map(<[f64]>::to_vec).collect();
        let fitness = genome_fitnesses(plan, &per_genome)?;
        let scored: Vec<(Vec<f64>, f64)> = genomes.into_iter().zip(fitness).collect();
        let GenerationOutcome {
            stats: generation_stats,
            after,
        } = complete_generation(plan, generation, &scored)?;
        stats.push(generation_stats);
        generations.push(scored);
        match after {
            AfterGeneration::Next(offspring) => {
                genomes = offspring.into_iter().map(|child| child.genes).collect();
                generation += 1;
            }
            AfterGeneration::Finished | AfterGeneration::Select => break,
        }
    }
    let positions: Vec<(usize, usize)> = generations
        .iter()
        .enumerate()
        .flat_map(|(g, genomes)| (0..genomes.len()).map(move |i| (g, i)))
        .collect();
    let history: Vec<Scored<'_>> = positions
        .iter()
        .map(|&(g, i)| Scored {
            genes: &generations[g][i].0,
            fitness: generations[g][i].1,
        })
        .collect();
    // Without a round, the output is the genome with the highest stored fitness (the first
    // in history order on ties): the one candidate ranked first.
    let candidate_indices = if plan.selection.is_active() {
        selection_candidates(plan, &history)
    } else {
        let fitness: Vec<f64> = history.iter().map(|h| h.fitness).collect();
        vec![statistics(&fitness).best_index]
    };
    let candidates: Vec<(usize, usize)> = candidate_indices.iter().map(|&k| positions[k]).collect();
    if !plan.selection.is_active() {
        return Ok(RunRecord {
            output: candidates[0],
            generations,
            stats,
            candidates,
            selection: None,
            final_round: None,
        });
    }
    let genes_of = |ranks: &mut dyn Iterator<Item = usize>| -> Vec<Vec<f64>> {
        ranks
            .map(|rank| {
                let (g, i) = candidates[rank];
                generations[g][i].0.clone()
            })
            .collect()
    };
    let per_genome = |results: Vec<f64>, trials: u32| -> Vec<Vec<f64>> {
        results
            .chunks(trials.max(1) as usize)
            .map(<[f64]>::to_vec)
            .collect()
    };
    let candidate_genomes = genes_of(&mut (0..candidates.len()));
    let jobs = selection_jobs(plan, candidate_genomes.len());
    let results = evaluate(Round::Selection, &candidate_genomes, &jobs);
    let outcome = choose_output(plan, &per_genome(results, plan.selection.trials))?;
    let candidate_genes: Vec<&[f64]> = candidate_genomes.iter().map(Vec::as_slice).collect();
    let (output_rank, final_round) = match after_selection(plan, &outcome, &candidate_genes) {
        AfterSelection::Output(rank) => (rank, None),
        AfterSelection::Final(finalists) => {
            let finalist_genomes = genes_of(&mut finalists.iter().copied());
            let jobs = final_jobs(plan, &finalists);
            let results = evaluate(Round::Selection, &finalist_genomes, &jobs);
            let final_outcome =
                choose_final(plan, &per_genome(results, plan.selection.final_trials))?;
            (
                finalists[final_outcome.chosen],
                Some(FinalRecord {
                    finalists,
                    outcome: final_outcome,
                }),
            )
        }
    };
    Ok(RunRecord {
        output: candidates[output_rank],
        generations,
        stats,
        candidates,
        selection: Some(outcome),
        final_round,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(selection: SelectionPlan) -> RunPlan {
        RunPlan {
            seed: 9,
            ga: GaParameters {
                population: 10,
                ..GaParameters::default()
            },
            genome_length: 3,
            generations: 4,
            trials_per_genome: 2,
            target_fitness: None,
            selection,
            islands: 1,
            seeded_start: None,
        }
    }

    #[test]
    fn states_round_trip_and_unknown_text_is_refused() {
        for state in [RunState::Waiting, RunState::Running, RunState::Finished] {
            assert_eq!(RunState::parse(state.as_str()), Ok(state));
        }
        for state in [JobState::Pending, JobState::Leased, JobState::Done] {
            assert_eq!(JobState::parse(state.as_str()), Ok(state));
        }
        assert_eq!(
            RunState::parse("runing").unwrap_err().to_string(),
            "unknown run state \"runing\""
        );
        assert!(JobState::parse("").is_err());
        assert!(RunState::parse("Running").is_err(), "names are exact");
    }

    #[test]
    fn jobs_are_genome_major_and_seeded_by_their_coordinates() {
        let plan = plan(SelectionPlan::default());
        let jobs = generation_jobs(&plan, 3, 2);
        assert_eq!(jobs.len(), 4);
        assert_eq!((jobs[1].genome_index, jobs[1].trial), (0, 1));
        assert_eq!((jobs[2].genome_index, jobs[2].trial), (1, 0));
        assert_eq!(jobs[2].seed, derive_seed(9, &[3, 1, 0]));
        let held_out = selection_jobs(
            &RunPlan {
                selection: SelectionPlan {
                    candidates: 2,
                    trials: 3,
                    ..SelectionPlan::default()
                },
                ..plan.clone()
            },
            2,
        );
        assert_eq!(held_out.len(), 6);
        assert_eq!(held_out[4].seed, derive_seed(9, &[SELECTION_PATH, 1, 1]));
        assert!(
            held_out
                .iter()
                .all(|h| jobs.iter().all(|j| j.seed != h.seed))
        );
    }

    #[test]
    fn a_genomes_fitness_is_the_mean_of_its_trials_and_bad_results_are_refused() {
        let plan = plan(SelectionPlan::default());
        assert_eq!(
            genome_fitnesses(&plan, &[vec![1.0, 3.0], vec![0.5, 0.5]]).unwrap(),
            vec![2.0, 0.5]
        );
        assert_eq!(
            genome_fitnesses(&plan, &[vec![1.0]]),
            Err(RunError::WrongTrialCount {
                genome: 0,
                expected: 2,
                found: 1
            })
        );
        assert!(matches!(
            genome_fitnesses(&plan, &[vec![1.0, f64::NAN]]),
            Err(RunError::NonFiniteFitness { trial: 1, .. })
        ));
        assert_eq!(genome_fitnesses(&plan, &[]), Err(RunError::EmptyGeneration));
    }

    #[test]
    fn evolution_stops_at_the_budget_or_the_target_and_then_selects_if_asked() {
        let scored: Vec<(Vec<f64>, f64)> =
            (0..10).map(|i| (vec![i as f64; 3], f64::from(i))).collect();
        let plain = plan(SelectionPlan::default());
        let GenerationOutcome { stats, after } = complete_generation(&plain, 0, &scored).unwrap();
        assert_eq!((stats.best, stats.worst, stats.best_index), (9.0, 0.0, 9));
        assert!(matches!(after, AfterGeneration::Next(ref next) if next.len() == 10));
        let after = complete_generation(&plain, 3, &scored).unwrap().after;
        assert_eq!(after, AfterGeneration::Finished);
        let targeted = RunPlan {
            target_fitness: Some(9.0),
            ..plain.clone()
        };
        assert_eq!(
            complete_generation(&targeted, 0, &scored).unwrap().after,
            AfterGeneration::Finished
        );
        let selecting = RunPlan {
            selection: SelectionPlan {
                candidates: 3,
                trials: 2,
                ..SelectionPlan::default()
            },
            ..plain
        };
        assert_eq!(
            complete_generation(&selecting, 3, &scored).unwrap().after,
            AfterGeneration::Select
        );
    }

    #[test]
    fn candidates_are_the_best_distinct_genomes_and_the_held_out_best_wins() {
        let plan = plan(SelectionPlan {
            candidates: 3,
            trials: 2,
            ..SelectionPlan::default()
        });
        let a = [1.0, 0.0, 0.0];
        let b = [2.0, 0.0, 0.0];
        let c = [3.0, 0.0, 0.0];
        let d = [4.0, 0.0, 0.0];
        let history = [
            Scored {
                genes: &a,
                fitness: 5.0,
            },
            Scored {
                genes: &b,
                fitness: 9.0,
            },
            Scored {
                genes: &b,
                fitness: 8.0,
            }, // an elite's copy, re-scored
            Scored {
                genes: &c,
                fitness: 7.0,
            },
            Scored {
                genes: &d,
                fitness: 1.0,
            },
        ];
        assert_eq!(selection_candidates(&plan, &history), vec![1, 3, 0]);
        // A seeded run keeps its starting genome among the candidates.
        let seeded = RunPlan {
            seeded_start: Some(SeededStart {
                centre: d.to_vec(),
                noise: 0.1,
            }),
            ..plan.clone()
        };
        let from_d = [
            Scored {
                genes: &d,
                fitness: 1.0,
            },
            Scored {
                genes: &b,
                fitness: 9.0,
            },
            Scored {
                genes: &c,
                fitness: 7.0,
            },
            Scored {
                genes: &a,
                fitness: 5.0,
            },
        ];
        assert_eq!(selection_candidates(&seeded, &from_d), vec![1, 2, 0]);
        // The luckiest stored genome (rank 0) loses to rank 2 on the held-out seeds.
        let outcome =
            choose_output(&plan, &[vec![1.0, 2.0], vec![3.0, 3.0], vec![4.0, 3.0]]).unwrap();
        assert_eq!(outcome.chosen, 2);
        assert_eq!(outcome.held_out_fitness, vec![1.5, 3.0, 3.5]);
        assert!(matches!(
            choose_output(&plan, &[vec![1.0, 2.0], vec![3.0]]),
            Err(RunError::WrongTrialCount { genome: 1, .. })
        ));
    }

    #[test]
    fn a_seeded_start_keeps_its_centre_and_a_third_near_it() {
        let centre = vec![1.0, -1.0, 0.5];
        let seeded = RunPlan {
            seeded_start: Some(SeededStart {
                centre: centre.clone(),
                noise: 0.3,
            }),
            ..plan(SelectionPlan::default())
        };
        let first = first_generation(&seeded).unwrap();
        assert_eq!(first.len(), 10);
        assert_eq!(first[0], centre);
        for genome in &first[1..=3] {
            assert_ne!(genome, &centre);
            assert!(genome.iter().zip(&centre).all(|(g, c)| (g - c).abs() < 0.3));
        }
        assert!(first[4..].iter().flatten().all(|g| (-1.0..1.0).contains(g)));
        assert_eq!(first, first_generation(&seeded).unwrap());
    }

    #[test]
    fn islands_breed_apart_and_island_zero_is_the_plain_ga() {
        let single = plan(SelectionPlan::default());
        let three = RunPlan {
            islands: 3,
            ..single.clone()
        };
        let first = first_generation(&three).unwrap();
        assert_eq!(first.len(), 30);
        assert_eq!(first[..10], first_generation(&single).unwrap()[..]);
        assert_ne!(first[10..20], first[..10]);
        let scored: Vec<(Vec<f64>, f64)> = first
            .iter()
            .enumerate()
            .map(|(i, g)| (g.clone(), (i % 10) as f64))
            .collect();
        let AfterGeneration::Next(next) = complete_generation(&three, 0, &scored).unwrap().after
        else {
            panic!("the run goes on");
        };
        assert_eq!(next.len(), 30);
        let AfterGeneration::Next(plain) = complete_generation(&single, 0, &scored[..10])
            .unwrap()
            .after
        else {
            panic!("the run goes on");
        };
        assert_eq!(next[..10], plain[..]);
        // Every child of island k has its parents in island k.
        for (index, child) in next.iter().enumerate() {
            let island = index / 10;
            let parents = match child.parents {
                Parentage::Elite(a) => vec![a],
                Parentage::Bred(a, b) => vec![a, b],
            };
            assert!(parents.iter().all(|p| p / 10 == island), "child {index}");
        }
        assert!(matches!(
            complete_generation(&three, 0, &scored[..20]),
            Err(RunError::WrongIslandSize { .. })
        ));
    }

    #[test]
    fn a_driven_run_is_reproducible_and_chooses_on_held_out_trials() {
        // Fitness: the first gene, plus noise from the seed (so stored bests are partly luck).
        let score = |_: Round, genes: &[Vec<f64>], jobs: &[TrialJob]| -> Vec<f64> {
            jobs.iter()
                .map(|job| genes[job.genome_index as usize][0] + (job.seed % 1000) as f64 / 500.0)
                .collect()
        };
        let plan = plan(SelectionPlan {
            candidates: 4,
            trials: 5,
            ..SelectionPlan::default()
        });
        let first = first_generation(&plan).unwrap();
        let one = drive(&plan, first.clone(), score).unwrap();
        let two = drive(&plan, first, score).unwrap();
        assert_eq!(one, two);
        assert_eq!(one.generations.len(), 4);
        let selection = one.selection.as_ref().unwrap();
        assert_eq!(selection.held_out_fitness.len(), 4);
        assert_eq!(one.output, one.candidates[selection.chosen]);
        let best_held_out = selection
            .held_out_fitness
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(selection.held_out_fitness[selection.chosen], best_held_out);
    }

    #[test]
    fn a_final_rescores_the_best_candidates_on_fresh_seeds() {
        let plan = plan(SelectionPlan {
            candidates: 4,
            trials: 2,
            finalists: 2,
            final_trials: 3,
        });
        // Rank 3 was lucky in the round; rank 1 is better on the final's seeds.
        let round = choose_output(
            &plan,
            &[
                vec![1.0, 1.0],
                vec![3.0, 3.0],
                vec![0.0, 0.0],
                vec![4.0, 4.0],
            ],
        )
        .unwrap();
        assert_eq!(round.chosen, 3);
        assert_eq!(
            after_selection(&plan, &round, &[]),
            AfterSelection::Final(vec![3, 1])
        );
        let jobs = final_jobs(&plan, &[3, 1]);
        assert_eq!(jobs.len(), 6);
        assert_eq!((jobs[0].genome_index, jobs[0].trial), (0, 0));
        assert_eq!(jobs[0].seed, selection_job_seed(plan.seed, 3, 2));
        assert_eq!(jobs[5].seed, selection_job_seed(plan.seed, 1, 4));
        let round_seeds: Vec<u64> = selection_jobs(&plan, 4).iter().map(|j| j.seed).collect();
        assert!(jobs.iter().all(|j| !round_seeds.contains(&j.seed)));
        let last = choose_final(&plan, &[vec![2.0, 2.0, 2.0], vec![3.0, 3.0, 3.0]]).unwrap();
        assert_eq!(last.chosen, 1);
        assert!(matches!(
            choose_final(&plan, &[vec![2.0, 2.0], vec![3.0, 3.0, 3.0]]),
            Err(RunError::WrongTrialCount { genome: 0, .. })
        ));
        // Without a final the round's best is the output.
        let no_final = RunPlan {
            selection: SelectionPlan {
                finalists: 0,
                ..plan.selection
            },
            ..plan.clone()
        };
        assert_eq!(
            after_selection(&no_final, &round, &[]),
            AfterSelection::Output(3)
        );
        // A seeded run keeps its starting genome (here rank 2, the round's worst) as a finalist.
        let start = [7.0, 7.0];
        let seeded = RunPlan {
            seeded_start: Some(SeededStart {
                centre: start.to_vec(),
                noise: 0.1,
            }),
            ..plan.clone()
        };
        let genes: [&[f64]; 4] = [&[1.0, 0.0], &[2.0, 0.0], &start, &[3.0, 0.0]];
        assert_eq!(
            after_selection(&seeded, &round, &genes),
            AfterSelection::Final(vec![3, 2])
        );
    }

    #[test]
    fn a_driven_run_with_a_final_outputs_the_finals_best() {
        let score = |_: Round, genes: &[Vec<f64>], jobs: &[TrialJob]| -> Vec<f64> {
            jobs.iter()
                .map(|job| genes[job.genome_index as usize][0] + (job.seed % 1000) as f64 / 500.0)
                .collect()
        };
        let plan = plan(SelectionPlan {
            candidates: 5,
            trials: 2,
            finalists: 3,
            final_trials: 4,
        });
        let first = first_generation(&plan).unwrap();
        let record = drive(&plan, first.clone(), score).unwrap();
        assert_eq!(record, drive(&plan, first, score).unwrap());
        let last = record.final_round.as_ref().unwrap();
        assert_eq!(last.finalists.len(), 3);
        assert_eq!(last.outcome.held_out_fitness.len(), 3);
        assert_eq!(
            record.output,
            record.candidates[last.finalists[last.outcome.chosen]]
        );
    }
}
