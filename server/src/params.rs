//! Run parameters as the coordinator stores them: the defaults per behaviour (the paper's GA and
//! this project's default experiment), filling a request's unset fields, and validation.

use evo::run::{RunPlan, SelectionPlan};
use evo::{Behaviour, GaParameters};
use serde::Deserialize;

use crate::error::{Error, Result};

/// Most generations a run may evolve (the default experiment evolves 30).
pub const MAX_GENERATIONS: u32 = 100_000;
/// Most jobs one generation may hold: islands × population × trials per genome, and a
/// selection round's candidates × trials or its final's finalists × trials (the default
/// experiment's largest generation holds 3 × 100 × 2 = 600). The submission that completes a
/// generation writes the next one in its transaction, holding the only writer: 100 000 jobs of
/// single-trial genomes take about 3 s here (`generation_boundary` in `server/README.md`),
/// a tenth of the default lease and a third of a worker's call deadline; a million took 13 s,
/// past the deadline, so the worker gave up, the transaction rolled back, and it began again.
pub const MAX_JOBS_PER_GENERATION: u64 = 100_000;
/// Widest initial gene range (genes start uniform in (−range, range); the default experiment
/// uses 4, the paper's GA 1): wider starts saturate every sigmoid of the networks and would only
/// make the model's arithmetic fragile.
pub const MAX_INITIAL_RANGE: f64 = 1000.0;

/// Everything that defines a run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunParams {
    pub behaviour: Behaviour,
    pub population: u32,
    /// Generation budget: generations 0..generations are evaluated at most.
    pub generations: u32,
    pub trials_per_genome: u32,
    pub seed: u64,
    pub mutation_probability: f64,
    pub per_gene_mutation_rate: f64,
    pub crossover_probability: f64,
    pub elites: u32,
    pub tournament_size: u32,
    /// The run finishes as soon as a generation's best fitness reaches this.
    pub target_fitness: Option<f64>,
    pub control_steps: u32,
    pub foraging_duration_seconds: f64,
    pub initial_range: f64,
    /// How many of the run's best distinct genomes the selection round re-evaluates (0: no
    /// selection round; the output is the genome with the highest stored fitness).
    pub selection_candidates: u32,
    /// Held-out trials per candidate in the selection round.
    pub selection_trials: u32,
    /// How many of the selection round's best candidates go on to a final on fresh seeds (0: no
    /// final; the round's best is the output; more than the round's candidates: all of them).
    pub selection_finalists: u32,
    /// Fresh trials per finalist in the final.
    pub selection_final_trials: u32,
    /// Wall-seek and corner-seek runs: the selection round scores its candidates in full
    /// foraging trials (of `foraging_duration_seconds`, through the basal ganglia with the
    /// hand-picked salience weights) instead of fitness trials; the run then depends on a
    /// wall-seek or corner-seek run (the other network) and a cylinder-seek run.
    pub selection_in_foraging: bool,
    /// Independent populations of `population` genomes evolved side by side (`evo::run`).
    pub islands: u32,
}

/// Wall-seek's "maximum fitness" criterion [choice]: the run stops when a generation's best
/// fitness reaches 1000. With genes in (−1, 1) a network that sees nothing drives at most about
/// 0.85 of full speed (sigmoid of at most 2.5), and the default GA's best wall-seek fitness levels
/// off at about 1030 over the 3000 steps (measured: 761 in generation 0, 1012 in generation 7,
/// 1029 in generation 9, 1030 up to generation 29). 1000 is reaching that plateau: a robot that
/// cruises near its top speed and turns away from walls without stopping or spinning.
pub const WALL_SEEK_TARGET_FITNESS: f64 = 1000.0;

impl RunParams {
    /// The defaults of a behaviour: the paper's GA (SPEC §4) with this project's budgets.
    ///
    /// | behaviour | population | generations | trials | other |
    /// |---|---|---|---|---|
    /// | wall-seek | 100 | 30 | 2 | target fitness [`WALL_SEEK_TARGET_FITNESS`] (1000) |
    /// | corner-seek | 100 | 15 | 2 | no target |
    /// | salience | 30 | 8 | 3 | 120 s foraging, initial range 2 |
    /// | cylinder-seek | 1 | 1 | 1 | trained by backpropagation, not evolved |
    ///
    /// Two trials per genome [choice] halve the noise of the random start pose at a cost of 2 ×
    /// 100 × 10 ms per generation, about 1 s on two cores: wall-seek's 30 generations and
    /// corner-seek's 15 take under a minute each. The salience stage (30 × 3 foraging trials of
    /// 120 s for 8 generations, about 720 trials of roughly 100 ms) takes about a minute.
    pub fn defaults(behaviour: Behaviour) -> RunParams {
        let paper = GaParameters::default();
        let base = RunParams {
            behaviour,
            population: paper.population as u32,
            generations: 30,
            trials_per_genome: 2,
            seed: 1,
            mutation_probability: paper.mutation_probability,
            per_gene_mutation_rate: paper.per_gene_mutation_rate,
            crossover_probability: paper.crossover_probability,
            elites: paper.elites as u32,
            tournament_size: paper.tournament_size as u32,
            target_fitness: None,
            control_steps: 3000,
            foraging_duration_seconds: 0.0,
            initial_range: paper.initial_range,
            selection_candidates: 0,
            selection_trials: 0,
            selection_finalists: 0,
            selection_final_trials: 0,
            selection_in_foraging: false,
            islands: 1,
        };
        match behaviour {
            Behaviour::WallSeek => RunParams {
                target_fitness: Some(WALL_SEEK_TARGET_FITNESS),
                ..base
            },
            Behaviour::CornerSeek => RunParams {
                generations: 15,
                seed: 2,
                ..base
            },
            Behaviour::Salience => RunParams {
                population: 30,
                generations: 8,
                trials_per_genome: 3,
                seed: 4,
                control_steps: 0,
                foraging_duration_seconds: 120.0,
                initial_range: 2.0,
                ..base
            },
            Behaviour::CylinderSeek => RunParams {
                population: 1,
                generations: 1,
                trials_per_genome: 1,
                seed: 3,
                elites: 0,
                control_steps: 0,
                ..base
            },
        }
    }

    /// The operators' settings of this run.
    pub fn ga(&self) -> GaParameters {
        GaParameters {
            population: self.population as usize,
            elites: self.elites as usize,
            tournament_size: self.tournament_size as usize,
            crossover_probability: self.crossover_probability,
            mutation_probability: self.mutation_probability,
            per_gene_mutation_rate: self.per_gene_mutation_rate,
            initial_range: self.initial_range,
        }
    }

    /// The run engine's view of this run.
    pub fn plan(&self) -> RunPlan {
        RunPlan {
            seed: self.seed,
            ga: self.ga(),
            genome_length: self.behaviour.genome_length(),
            generations: self.generations,
            trials_per_genome: self.trials_per_genome,
            target_fitness: self.target_fitness,
            selection: SelectionPlan {
                candidates: self.selection_candidates,
                trials: self.selection_trials,
                finalists: self.selection_finalists,
                final_trials: self.selection_final_trials,
            },
            islands: self.islands,
            seeded_start: (self.behaviour == Behaviour::Salience)
                .then(crate::experiment::salience_start),
        }
    }

    /// Checks that the run can be evolved; the message names the field at fault.
    pub fn validate(&self) -> Result<()> {
        let bad = |text: String| {
            Err(Error::InvalidArgument(format!(
                "invalid run parameters: {text}"
            )))
        };
        if self.behaviour == Behaviour::CylinderSeek {
            return Ok(());
        }
        if self.generations == 0 || self.generations > MAX_GENERATIONS {
            return bad(format!(
                "generations must be in 1..={MAX_GENERATIONS}, got {}",
                self.generations
            ));
        }
        if self.trials_per_genome == 0 || self.trials_per_genome > 1000 {
            return bad(format!(
                "trials_per_genome must be in 1..=1000, got {}",
                self.trials_per_genome
            ));
        }
        if self.population == 0 || self.population > 100_000 {
            return bad(format!(
                "population must be in 1..=100000, got {}",
                self.population
            ));
        }
        if self.islands == 0 || u64::from(self.islands) * u64::from(self.population) > 100_000 {
            return bad(format!(
                "islands must be at least 1, with islands × population at most 100000, got {} \
                 islands of {}",
                self.islands, self.population
            ));
        }
        let jobs = u64::from(self.islands)
            * u64::from(self.population)
            * u64::from(self.trials_per_genome);
        if jobs > MAX_JOBS_PER_GENERATION {
            return bad(format!(
                "islands × population × trials_per_genome is limited to \
                 {MAX_JOBS_PER_GENERATION} jobs per generation, got {} × {} × {} = {jobs}",
                self.islands, self.population, self.trials_per_genome
            ));
        }
        if self.behaviour == Behaviour::Salience && self.islands != 1 {
            return bad("a salience run has one island (its first generation is seeded)".into());
        }
        if self.selection_candidates > 1000 || self.selection_trials > 1000 {
            return bad(format!(
                "selection_candidates and selection_trials are limited to 1000, got {} and {}",
                self.selection_candidates, self.selection_trials
            ));
        }
        if (self.selection_candidates == 0) != (self.selection_trials == 0) {
            return bad(format!(
                "selection_candidates and selection_trials are both 0 (no selection round) or \
                 both positive, got {} and {}",
                self.selection_candidates, self.selection_trials
            ));
        }
        if self.selection_finalists > 1000 || self.selection_final_trials > 1000 {
            return bad(format!(
                "selection_finalists and selection_final_trials are limited to 1000, got {} and \
                 {}",
                self.selection_finalists, self.selection_final_trials
            ));
        }
        for (what, candidates, trials) in [
            (
                "selection_candidates × selection_trials",
                self.selection_candidates,
                self.selection_trials,
            ),
            (
                "selection_finalists × selection_final_trials",
                self.selection_finalists,
                self.selection_final_trials,
            ),
        ] {
            let jobs = u64::from(candidates) * u64::from(trials);
            if jobs > MAX_JOBS_PER_GENERATION {
                return bad(format!(
                    "{what} is limited to {MAX_JOBS_PER_GENERATION} jobs, got {candidates} × \
                     {trials} = {jobs}"
                ));
            }
        }
        if (self.selection_finalists == 0) != (self.selection_final_trials == 0) {
            return bad(format!(
                "selection_finalists and selection_final_trials are both 0 (no final) or both \
                 positive, got {} and {}",
                self.selection_finalists, self.selection_final_trials
            ));
        }
        if let Some(target) = self.target_fitness
            && !target.is_finite()
        {
            return bad(format!("target_fitness must be finite, got {target}"));
        }
        if let Some(target) = self.target_fitness
            && target.abs() > evo::run::MAX_FITNESS_MAGNITUDE
        {
            return bad(format!(
                "target_fitness must be at most {:e} in magnitude (no trial can score more), \
                 got {target:e}",
                evo::run::MAX_FITNESS_MAGNITUDE
            ));
        }
        if !(self.initial_range.is_finite()
            && self.initial_range > 0.0
            && self.initial_range <= MAX_INITIAL_RANGE)
        {
            return bad(format!(
                "initial_range must be in (0, {MAX_INITIAL_RANGE}], got {:e}",
                self.initial_range
            ));
        }
        if self.elites > self.population {
            return bad(format!(
                "elites ({}) must not exceed the population ({})",
                self.elites, self.population
            ));
        }
        if self.tournament_size < 2 {
            return bad(format!(
                "tournament_size must be at least 2, got {}",
                self.tournament_size
            ));
        }
        if self.selection_in_foraging
            && (self.behaviour == Behaviour::Salience || self.selection_candidates == 0)
        {
            return bad(
                "selection_in_foraging needs a wall-seek or corner-seek run with a selection \
                 round (selection_candidates > 0)"
                    .into(),
            );
        }
        let foraging = self.behaviour == Behaviour::Salience || self.selection_in_foraging;
        if foraging
            && !(self.foraging_duration_seconds.is_finite()
                && self.foraging_duration_seconds > 0.0
                && self.foraging_duration_seconds <= 3600.0)
        {
            return bad(format!(
                "foraging_duration_seconds must be in (0, 3600], got {}",
                self.foraging_duration_seconds
            ));
        }
        match self.behaviour {
            Behaviour::Salience => {
                if !(self.foraging_duration_seconds.is_finite()
                    && self.foraging_duration_seconds > 0.0
                    && self.foraging_duration_seconds <= 3600.0)
                {
                    return bad(format!(
                        "foraging_duration_seconds must be in (0, 3600], got {}",
                        self.foraging_duration_seconds
                    ));
                }
            }
            _ => {
                if self.control_steps == 0 || self.control_steps > 1_000_000 {
                    return bad(format!(
                        "control_steps must be in 1..=1000000, got {}",
                        self.control_steps
                    ));
                }
            }
        }
        let ga = self.ga();
        ga.validate()
            .map_err(|e| Error::InvalidArgument(format!("invalid run parameters: {e}")))?;
        if ga.tournaments() > 0 && ga.tournament_size > ga.population {
            return bad(format!(
                "tournament_size {} exceeds the population {}",
                ga.tournament_size, ga.population
            ));
        }
        Ok(())
    }
}

/// Partial run parameters, as a config file or a request gives them: unset fields keep the
/// behaviour's defaults.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunOverrides {
    pub population: Option<u32>,
    pub generations: Option<u32>,
    pub trials_per_genome: Option<u32>,
    pub seed: Option<u64>,
    pub mutation_probability: Option<f64>,
    pub per_gene_mutation_rate: Option<f64>,
    pub crossover_probability: Option<f64>,
    pub elites: Option<u32>,
    pub tournament_size: Option<u32>,
    pub target_fitness: Option<f64>,
    /// Set to true to run every generation of the budget even if the default has a target.
    #[serde(default)]
    pub no_target: bool,
    pub control_steps: Option<u32>,
    pub foraging_duration_seconds: Option<f64>,
    pub initial_range: Option<f64>,
    pub selection_candidates: Option<u32>,
    pub selection_trials: Option<u32>,
    pub selection_finalists: Option<u32>,
    pub selection_final_trials: Option<u32>,
    pub selection_in_foraging: Option<bool>,
    pub islands: Option<u32>,
}

/// The default experiment's genes for wall-seek and corner-seek start uniform in (−4, 4)
/// (deviation from the paper's (−1, 1), see [`experiment_defaults`]).
pub const EXPERIMENT_INITIAL_RANGE: f64 = 4.0;
/// The default experiment's per-gene mutation rate for wall-seek, on top of the paper's one-gene
/// mutation of 1 % of the individuals.
pub const EXPERIMENT_PER_GENE_MUTATION_RATE: f64 = 0.03;
/// The default experiment's per-gene mutation rate for corner-seek [choice]: each gene of a child
/// is redrawn with probability 0.2 (about 8 of the 40), on top of the paper's operators. See
/// [`experiment_defaults`] for the measurements behind it.
pub const EXPERIMENT_CORNER_SEEK_PER_GENE_MUTATION_RATE: f64 = 0.2;
/// The default experiment's wall-seek "maximum fitness" criterion: 2000 of eq. 1, what a
/// hand-designed obstacle avoider scores (2074 over five seeds) — a robot that cruises near top
/// speed through the whole trial and turns away from walls in time.
pub const EXPERIMENT_WALL_SEEK_TARGET_FITNESS: f64 = 2000.0;

/// The default experiment's selection round for wall-seek and corner-seek: the run's 10 best
/// distinct genomes, each re-evaluated on 10 held-out trials (`evo::run`).
pub const EXPERIMENT_SELECTION_CANDIDATES: u32 = 10;
/// Held-out trials per candidate of wall-seek's and corner-seek's selection round.
pub const EXPERIMENT_SELECTION_TRIALS: u32 = 10;
/// The default experiment's selection round for corner-seek [choice]: the run's 100 best distinct
/// genomes (of its three islands), each scored in 10 full foraging trials
/// (`selection_in_foraging`). Measured on the tuning sets 1–5 (with a final of 10): 4.00, 3.85,
/// 3.30, 3.65, 3.85 deposited of 4 (mean 3.73, worst 3.30) against 3.70 and 3.10 with the top 30
/// and a final of 5, and every corner-seek output a coherent wall follower (5/5 against 3/5):
/// eq. 2 ranks the followers that forage well below the top 30 in some runs. A foraging trial
/// costs about 0.1 s, so the round adds about 50 s on two cores.
pub const EXPERIMENT_CORNER_SEEK_SELECTION_CANDIDATES: u32 = 100;
/// The default experiment's corner-seek islands: three independent populations of 100.
pub const EXPERIMENT_CORNER_SEEK_ISLANDS: u32 = 3;
/// The default experiment's wall-seek islands [choice]: three independent populations of 100; the
/// run stops when any of them reaches the criterion. In diagnosis set 301 a one-island wall-seek
/// run stayed at eq. 1 fitness 1322 for all 30 generations (its output sought walls in 4 of 10
/// replays and the robot built on it deposited 1.05 of 4); with three islands it reaches the
/// criterion in generation 11 and the robot deposits 4.00. Tuning sets 1–5 with both wider
/// rounds: 4.00, 3.85, 3.50, 3.60, 4.00 (mean 3.79, worst 3.50).
pub const EXPERIMENT_WALL_SEEK_ISLANDS: u32 = 3;
/// Foraging trials per candidate of corner-seek's selection round.
pub const EXPERIMENT_CORNER_SEEK_SELECTION_TRIALS: u32 = 10;
/// The default experiment's foraging trials (corner-seek's selection round, the salience stage):
/// 180 simulated seconds.
pub const EXPERIMENT_FORAGING_SECONDS: f64 = 180.0;
/// The default experiment's selection round for the salience stage: 6 candidates (the
/// hand-picked table always among them).
pub const EXPERIMENT_SALIENCE_SELECTION_CANDIDATES: u32 = 6;
/// Held-out foraging trials per candidate of the salience stage's selection round.
pub const EXPERIMENT_SALIENCE_SELECTION_TRIALS: u32 = 20;
/// The default experiment's corner-seek final [choice]: the selection round's 10 best candidates,
/// each in 30 more foraging trials on fresh seeds (`evo::run`, "the final"). Measured on the
/// tuning sets 1–5 with a round of 30: the round's best on 10 trials scores 3.6–4.0 there and
/// 2.4–3.6 in the final; with a final of 5 the evolved robot deposits 3.70 of 4 on average (worst
/// set 3.10) against 3.51 (worst 2.55) without, and 3.60 (worst 2.55) with all 30 candidates on
/// 30 trials instead. With the round of 100 the final takes its best 10.
pub const EXPERIMENT_CORNER_SEEK_FINALISTS: u32 = 10;
/// Foraging trials per finalist of corner-seek's final.
pub const EXPERIMENT_CORNER_SEEK_FINAL_TRIALS: u32 = 30;
/// The default experiment's salience final [choice]: the round's 3 best candidates (the
/// hand-picked table kept among them), each in 40 more foraging trials. On tuning set 3 the
/// round's choice (3.5 on its 20 trials) deposited 2.55 of 4 on the held-out seeds, below the
/// hand-picked table's 3.10; the final's choice deposited 3.10.
pub const EXPERIMENT_SALIENCE_FINALISTS: u32 = 3;
/// Foraging trials per finalist of the salience stage's final.
pub const EXPERIMENT_SALIENCE_FINAL_TRIALS: u32 = 40;

/// The parameters of a run of the **default experiment** [choice]: [`RunParams::defaults`]
/// (the paper's GA), except that wall-seek and corner-seek start from genes uniform in (−4, 4)
/// with a per-gene mutation rate (0.03 for wall-seek, 0.2 for corner-seek:
/// [`EXPERIMENT_CORNER_SEEK_PER_GENE_MUTATION_RATE`]), wall-seek stops at
/// [`EXPERIMENT_WALL_SEEK_TARGET_FITNESS`] and corner-seek gets 25 generations (100 genomes × 2
/// trials, run seed 2).
///
/// Why wider genes: with the paper's (−1, 1) a network without biases and with binary inputs
/// cannot turn sharply, the GA settles on circling in open floor (wall-seek ≈ 1030) and parking
/// against a wall (corner-seek ≈ 100), and the foraging robot built from them deposits no
/// cylinder; with genes in (−4, 4) wall-seek reaches 2072 in generation 17. `paper_ga = true`
/// in the `[experiment]` table gives the paper's GA unchanged.
///
/// **Corner-seek's per-gene rate** (0.2) was chosen when eq. 2's "close to a wall" still
/// counted the diagonal sensors: a higher per-gene rate made coherent wall followers
/// (`sim::wall_following`) appear in more run seeds than 0.03 did, and more trials, a larger
/// population or larger tournaments did not. It has not been re-tuned for the present trial
/// conditions (a wall beside the robot, starts beside a wall; `sim::trial`).
///
/// **Selection rounds, islands and foraging trials** (`docs/MODEL.md` gives the measurements):
/// wall-seek evolves three islands of 100 and its output is the best of its 10 best distinct
/// genomes on 10 held-out fitness trials; corner-seek evolves three islands of 100, its 100 best
/// distinct genomes are scored in 10 held-out foraging trials of 180 s (with wall-seek's output,
/// the trained cylinder-seek and the hand-picked salience weights: eq. 2 does not tell the
/// followers that forage from those that do not) and the best 10 of them in a final of 30 more;
/// the salience stage forages for 180 s and its output is chosen from 6 candidates (the
/// hand-picked table among them) on 20 held-out foraging trials and a final of its best 3 on 40.
pub fn experiment_defaults(behaviour: Behaviour, paper_ga: bool) -> RunParams {
    let paper = RunParams::defaults(behaviour);
    if paper_ga {
        return paper;
    }
    match behaviour {
        Behaviour::WallSeek => RunParams {
            initial_range: EXPERIMENT_INITIAL_RANGE,
            per_gene_mutation_rate: EXPERIMENT_PER_GENE_MUTATION_RATE,
            target_fitness: Some(EXPERIMENT_WALL_SEEK_TARGET_FITNESS),
            selection_candidates: EXPERIMENT_SELECTION_CANDIDATES,
            selection_trials: EXPERIMENT_SELECTION_TRIALS,
            islands: EXPERIMENT_WALL_SEEK_ISLANDS,
            ..paper
        },
        Behaviour::CornerSeek => RunParams {
            initial_range: EXPERIMENT_INITIAL_RANGE,
            per_gene_mutation_rate: EXPERIMENT_CORNER_SEEK_PER_GENE_MUTATION_RATE,
            generations: 25,
            selection_candidates: EXPERIMENT_CORNER_SEEK_SELECTION_CANDIDATES,
            selection_trials: EXPERIMENT_CORNER_SEEK_SELECTION_TRIALS,
            selection_finalists: EXPERIMENT_CORNER_SEEK_FINALISTS,
            selection_final_trials: EXPERIMENT_CORNER_SEEK_FINAL_TRIALS,
            selection_in_foraging: true,
            foraging_duration_seconds: EXPERIMENT_FORAGING_SECONDS,
            islands: EXPERIMENT_CORNER_SEEK_ISLANDS,
            ..paper
        },
        Behaviour::Salience => RunParams {
            selection_candidates: EXPERIMENT_SALIENCE_SELECTION_CANDIDATES,
            selection_trials: EXPERIMENT_SALIENCE_SELECTION_TRIALS,
            selection_finalists: EXPERIMENT_SALIENCE_FINALISTS,
            selection_final_trials: EXPERIMENT_SALIENCE_FINAL_TRIALS,
            foraging_duration_seconds: EXPERIMENT_FORAGING_SECONDS,
            ..paper
        },
        Behaviour::CylinderSeek => paper,
    }
}

impl RunOverrides {
    /// The behaviour's defaults with these overrides applied.
    pub fn apply(&self, behaviour: Behaviour) -> RunParams {
        self.apply_to(RunParams::defaults(behaviour))
    }

    /// `d` with these overrides applied.
    pub fn apply_to(&self, d: RunParams) -> RunParams {
        let behaviour = d.behaviour;
        RunParams {
            behaviour,
            population: self.population.unwrap_or(d.population),
            generations: self.generations.unwrap_or(d.generations),
            trials_per_genome: self.trials_per_genome.unwrap_or(d.trials_per_genome),
            seed: self.seed.unwrap_or(d.seed),
            mutation_probability: self.mutation_probability.unwrap_or(d.mutation_probability),
            per_gene_mutation_rate: self
                .per_gene_mutation_rate
                .unwrap_or(d.per_gene_mutation_rate),
            crossover_probability: self
                .crossover_probability
                .unwrap_or(d.crossover_probability),
            elites: self.elites.unwrap_or(d.elites),
            tournament_size: self.tournament_size.unwrap_or(d.tournament_size),
            target_fitness: if self.no_target {
                None
            } else {
                self.target_fitness.or(d.target_fitness)
            },
            control_steps: self.control_steps.unwrap_or(d.control_steps),
            foraging_duration_seconds: self
                .foraging_duration_seconds
                .unwrap_or(d.foraging_duration_seconds),
            initial_range: self.initial_range.unwrap_or(d.initial_range),
            selection_candidates: self.selection_candidates.unwrap_or(d.selection_candidates),
            selection_trials: self.selection_trials.unwrap_or(d.selection_trials),
            selection_finalists: self.selection_finalists.unwrap_or(d.selection_finalists),
            selection_final_trials: self
                .selection_final_trials
                .unwrap_or(d.selection_final_trials),
            selection_in_foraging: self
                .selection_in_foraging
                .unwrap_or(d.selection_in_foraging),
            islands: self.islands.unwrap_or(d.islands),
        }
    }
}
