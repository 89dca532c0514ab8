//! Corner-seek convergence benchmark (not a test): runs the default experiment's corner-seek
//! evolution in-process exactly as the coordinator would (same initial population, job seeds,
//! fitness means and breeding seeds as `evolve-server`'s store), over several run seeds, and
//! prints per generation the best fitness and whether the best genome shows coherent wall
//! following (`sim::wall_following`: replays on held-out seeds), then the first generation that
//! does per seed.
//!
//! ```text
//! cargo build --release -p evolve-bench --bin corner_seek_convergence
//! target/release/corner_seek_convergence [--seeds 1-5 | --seeds 1,4,9] [--threads 2]
//!     [--generations N] [--stop-when-met] [--paper-ga] [--verbose] [--top K]
//!     [--population P] [--trials T] [--initial-range R] [--per-gene-rate X]
//!     [--mutation-probability X] [--crossover X] [--elites E] [--tournament K]
//! target/release/corner_seek_convergence --compare-db OUT/evolve.db [--threads 2]
//! ```
//!
//! The parameters are the default experiment's corner-seek run
//! (`evolve_server::params::experiment_defaults`) with the flags' overrides and each run seed.
//! "Coherent" is `sim::wall_following::GenomeAssessment::coherent` for the generation's best
//! genome (the highest mean fitness, the lowest index on ties); the summary counts the seeds
//! whose first coherent generation is 0–8 (within 9 generations). `--verbose` prints every
//! replay's measures, `--top K` the held-out result of the K fittest genomes of each generation,
//! `--stop-when-met` ends a run at its first coherent generation, `--paper-ga` starts from the
//! paper's GA instead of the default experiment.
//!
//! `--compare-db` reads the corner-seek run of a coordinator's database (e.g. the pipeline's),
//! reproduces it in-process with the parameters stored there and checks that every generation's
//! best and mean fitness equal the stored ones bit for bit (exit status 1 if not).
//!
//! The first generation, the jobs and their seeds, each genome's fitness and the breeding come
//! from the run engine (`evo::run`), which the coordinator's store also calls; the run's
//! selection round is not part of this benchmark.

use std::{
    path::PathBuf,
    sync::atomic::{AtomicUsize, Ordering},
    time::Instant,
};

use anyhow::{Context, Result, bail};
use brain::mlp::Mlp;
use evo::Behaviour;
use evo::run::{self, AfterGeneration};
use evolve_server::params::{RunOverrides, RunParams, experiment_defaults};
use sim::{TrialBehaviour, TrialOptions, wall_following};
use sqlx::{Row, sqlite::SqliteConnectOptions};

struct Settings {
    seeds: Vec<u64>,
    threads: usize,
    generations: Option<u32>,
    stop_when_met: bool,
    paper_ga: bool,
    verbose: bool,
    top: usize,
    overrides: RunOverrides,
    compare_db: Option<PathBuf>,
}

fn parse_args() -> Result<Settings> {
    let mut settings = Settings {
        seeds: (1..=5).collect(),
        threads: 2,
        generations: None,
        stop_when_met: false,
        paper_ga: false,
        verbose: false,
        top: 0,
        overrides: RunOverrides::default(),
        compare_db: None,
    };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        match flag.as_str() {
            "--stop-when-met" => {
                settings.stop_when_met = true;
                continue;
            }
            "--paper-ga" => {
                settings.paper_ga = true;
                continue;
            }
            "--verbose" => {
                settings.verbose = true;
                continue;
            }
            _ => {}
        }
        let value = args
            .next()
            .with_context(|| format!("{flag} needs a value"))?;
        let number = || -> Result<f64> {
            value
                .parse::<f64>()
                .with_context(|| format!("{flag} needs a number, got {value:?}"))
        };
        let whole = || -> Result<u32> {
            value
                .parse::<u32>()
                .with_context(|| format!("{flag} needs a whole number, got {value:?}"))
        };
        let o = &mut settings.overrides;
        match flag.as_str() {
            "--seeds" => settings.seeds = evolve_tests::parse_seed_list("--seeds", &value)?,
            "--threads" => settings.threads = whole()?.max(1) as usize,
            "--generations" => settings.generations = Some(whole()?),
            "--top" => settings.top = whole()? as usize,
            "--compare-db" => settings.compare_db = Some(PathBuf::from(&value)),
            "--population" => o.population = Some(whole()?),
            "--trials" => o.trials_per_genome = Some(whole()?),
            "--initial-range" => o.initial_range = Some(number()?),
            "--per-gene-rate" => o.per_gene_mutation_rate = Some(number()?),
            "--mutation-probability" => o.mutation_probability = Some(number()?),
            "--crossover" => o.crossover_probability = Some(number()?),
            "--elites" => o.elites = Some(whole()?),
            "--tournament" => o.tournament_size = Some(whole()?),
            other => bail!("unknown flag {other}"),
        }
    }
    Ok(settings)
}

/// One generation's outcome.
struct GenerationOutcome {
    best: f64,
    mean: f64,
    best_index: usize,
    coherent: bool,
    passed: usize,
    replay_tgh: f64,
}

/// Evaluates `genomes` (every trial a job of the run engine, with the coordinator's seed) on
/// `threads` threads; returns each genome's fitness as the engine computes it.
fn evaluate(params: &RunParams, generation: u32, genomes: &[Vec<f64>], threads: usize) -> Vec<f64> {
    let plan = params.plan();
    let jobs = run::generation_jobs(&plan, generation, genomes.len());
    let next = AtomicUsize::new(0);
    let options = TrialOptions {
        control_steps: params.control_steps,
        ..TrialOptions::default()
    };
    let mut results = vec![0.0; jobs.len()];
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                let next = &next;
                let options = &options;
                let jobs = &jobs;
                scope.spawn(move || {
                    let mut done = Vec::new();
                    loop {
                        let index = next.fetch_add(1, Ordering::Relaxed);
                        let Some(job) = jobs.get(index) else {
                            break;
                        };
                        let controller = Mlp::from_weights(&genomes[job.genome_index as usize])
                            .expect("40 weights");
                        let report = sim::run_trial(
                            TrialBehaviour::CornerSeek,
                            &controller,
                            job.seed,
                            options,
                        )
                        .expect("a corner-seek trial runs");
                        done.push((index, report.fitness));
                    }
                    done
                })
            })
            .collect();
        for handle in handles {
            for (index, fitness) in handle.join().expect("trial thread") {
                results[index] = fitness;
            }
        }
    });
    let trials = params.trials_per_genome as usize;
    let per_genome: Vec<Vec<f64>> = results.chunks(trials).map(<[f64]>::to_vec).collect();
    run::genome_fitnesses(&plan, &per_genome).expect("finite trial results")
}

/// Runs one corner-seek evolution; `on_generation` sees each generation's outcome and returns
/// false to stop.
fn evolve(
    params: &RunParams,
    generations: u32,
    threads: usize,
    verbose: bool,
    top: usize,
    mut on_generation: impl FnMut(u32, &GenerationOutcome) -> bool,
) -> Result<()> {
    let plan = RunParams {
        generations,
        ..params.clone()
    }
    .plan();
    let mut genomes = run::first_generation(&plan)?;
    for generation in 0..generations {
        let fitness = evaluate(params, generation, &genomes, threads);
        let mut best_index = 0;
        for (index, &f) in fitness.iter().enumerate() {
            if f > fitness[best_index] {
                best_index = index;
            }
        }
        let best = fitness.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mean = fitness.iter().sum::<f64>() / fitness.len().max(1) as f64;
        let controller = Mlp::from_weights(&genomes[best_index])?;
        let assessment = wall_following::assess(&controller)?;
        let outcome = GenerationOutcome {
            best,
            mean,
            best_index,
            coherent: assessment.coherent(),
            passed: assessment.passed(),
            replay_tgh: assessment.mean_wall_time_fraction(),
        };
        let go_on = on_generation(generation, &outcome);
        if top > 0 {
            let mut order: Vec<usize> = (0..fitness.len()).collect();
            order.sort_by(|&a, &b| fitness[b].total_cmp(&fitness[a]));
            let ranks: Vec<String> = order
                .iter()
                .take(top)
                .map(|&index| {
                    let controller = Mlp::from_weights(&genomes[index]).expect("40 weights");
                    let a = wall_following::assess(&controller).expect("replays run");
                    format!("{:.0}:{}", fitness[index], a.passed())
                })
                .collect();
            println!(
                "      top {top} (fitness:replays following walls): {}",
                ranks.join(" ")
            );
        }
        if verbose {
            for replay in &assessment.replays {
                let m = &replay.metrics;
                println!(
                    "      replay seed {}: f2 {:7.1} tgh {:.2} near {:.2} walls {} {:.2?} along {:.2} m \
                     bout {:.2} moving {:.2} path {:.2} m {}",
                    replay.seed,
                    replay.fitness,
                    replay.wall_time_fraction,
                    m.near_wall_fraction,
                    m.walls_followed,
                    m.wall_stretches,
                    m.wall_path_length,
                    m.longest_bout_fraction,
                    m.moving_fraction,
                    m.path_length,
                    if m.follows_walls() {
                        "follows".to_owned()
                    } else {
                        m.failures().join(", ")
                    }
                );
            }
        }
        if !go_on {
            break;
        }
        let scored: Vec<(Vec<f64>, f64)> = genomes.into_iter().zip(fitness).collect();
        match run::complete_generation(&plan, generation, &scored)?.after {
            AfterGeneration::Next(offspring) => {
                genomes = offspring.into_iter().map(|child| child.genes).collect();
            }
            AfterGeneration::Select | AfterGeneration::Finished => break,
        }
    }
    Ok(())
}

fn print_outcome(generation: u32, o: &GenerationOutcome) {
    println!(
        "  gen {generation:2}: best {:8.3} (genome {:3}) mean {:8.3} | held-out replays following \
         walls {:2}/{} tgh {:.2} {}",
        o.best,
        o.best_index,
        o.mean,
        o.passed,
        wall_following::HELD_OUT_REPLAYS,
        o.replay_tgh,
        if o.coherent { "COHERENT" } else { "" }
    );
}

/// The corner-seek run stored in a coordinator's database: its parameters and per generation
/// (best, mean) fitness.
async fn stored_run(path: &PathBuf) -> Result<(RunParams, Vec<(f64, f64)>)> {
    let options = SqliteConnectOptions::new().filename(path).read_only(true);
    let pool = sqlx::SqlitePool::connect_with(options)
        .await
        .with_context(|| format!("open {}", path.display()))?;
    let row = sqlx::query(
        "SELECT run_id, population, generations, trials_per_genome, seed, mutation_probability, \
         per_gene_mutation_rate, crossover_probability, elites, tournament_size, target_fitness, \
         control_steps, initial_range FROM runs WHERE behaviour = 'corner-seek' ORDER BY run_id",
    )
    .fetch_optional(&pool)
    .await?
    .context("the database holds no corner-seek run")?;
    let run_id: i64 = row.get(0);
    let params = RunParams {
        population: row.get::<i64, _>(1) as u32,
        generations: row.get::<i64, _>(2) as u32,
        trials_per_genome: row.get::<i64, _>(3) as u32,
        seed: row.get::<i64, _>(4) as u64,
        mutation_probability: row.get(5),
        per_gene_mutation_rate: row.get(6),
        crossover_probability: row.get(7),
        elites: row.get::<i64, _>(8) as u32,
        tournament_size: row.get::<i64, _>(9) as u32,
        target_fitness: row.get(10),
        control_steps: row.get::<i64, _>(11) as u32,
        initial_range: row.get(12),
        ..RunParams::defaults(Behaviour::CornerSeek)
    };
    let rows = sqlx::query(
        "SELECT best_fitness, mean_fitness FROM generations WHERE run_id = ? \
         AND best_fitness IS NOT NULL ORDER BY generation",
    )
    .bind(run_id)
    .fetch_all(&pool)
    .await?;
    pool.close().await;
    Ok((params, rows.iter().map(|r| (r.get(0), r.get(1))).collect()))
}

fn compare(path: &PathBuf, threads: usize) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (params, stored) = runtime.block_on(stored_run(path))?;
    println!("stored corner-seek run: {params:?}");
    println!("{} completed generations stored", stored.len());
    let mut mismatches = 0;
    let mut compared = 0;
    evolve(
        &params,
        stored.len() as u32,
        threads,
        false,
        0,
        |generation, outcome| {
            let (best, mean) = stored[generation as usize];
            let same = best.to_bits() == outcome.best.to_bits()
                && mean.to_bits() == outcome.mean.to_bits();
            compared += 1;
            if !same {
                mismatches += 1;
            }
            print_outcome(generation, outcome);
            println!(
                "          stored best {best:8.3} mean {mean:8.3} {}",
                if same { "identical" } else { "DIFFERENT" }
            );
            true
        },
    )?;
    println!("{compared} generations compared, {mismatches} differ");
    if mismatches > 0 || compared != stored.len() {
        std::process::exit(1);
    }
    Ok(())
}

fn main() -> Result<()> {
    let settings = parse_args()?;
    if let Some(path) = &settings.compare_db {
        return compare(path, settings.threads);
    }
    for (name, controller) in [
        (
            "forage's reference wall follower",
            forage::reference_controllers::wall_follower(),
        ),
        (
            "forage's reference wall avoider",
            forage::reference_controllers::wall_avoider(),
        ),
    ] {
        let assessment = wall_following::assess(&controller)?;
        println!(
            "{name}: held-out replays following walls {}/{} tgh {:.2} -> {}",
            assessment.passed(),
            wall_following::HELD_OUT_REPLAYS,
            assessment.mean_wall_time_fraction(),
            if assessment.coherent() {
                "coherent"
            } else {
                "not coherent"
            }
        );
    }
    let base = experiment_defaults(Behaviour::CornerSeek, settings.paper_ga);
    let mut firsts = Vec::new();
    let started = Instant::now();
    for &seed in &settings.seeds {
        let mut overrides = settings.overrides.clone();
        overrides.seed = Some(seed);
        let params = overrides.apply_to(base.clone());
        params
            .validate()
            .map_err(|e| anyhow::anyhow!("invalid settings: {e}"))?;
        let generations = settings.generations.unwrap_or(params.generations);
        println!(
            "run seed {seed}: population {} trials {} generations {} initial range {} per-gene \
             rate {} mutation {} crossover {} elites {} tournament {}",
            params.population,
            params.trials_per_genome,
            generations,
            params.initial_range,
            params.per_gene_mutation_rate,
            params.mutation_probability,
            params.crossover_probability,
            params.elites,
            params.tournament_size
        );
        let run_started = Instant::now();
        let mut first = None;
        evolve(
            &params,
            generations,
            settings.threads,
            settings.verbose,
            settings.top,
            |generation, outcome| {
                print_outcome(generation, outcome);
                if outcome.coherent && first.is_none() {
                    first = Some(generation);
                }
                !(settings.stop_when_met && first.is_some())
            },
        )?;
        println!(
            "run seed {seed}: first coherent generation {} ({:.1} s)",
            first.map_or_else(|| "none".to_owned(), |g| g.to_string()),
            run_started.elapsed().as_secs_f64()
        );
        firsts.push((seed, first));
    }
    let within = firsts
        .iter()
        .filter(|(_, first)| first.is_some_and(|g| g <= 8))
        .count();
    println!(
        "summary: first coherent generation per seed: {}; within 9 generations (0-8): {within}/{} \
         ({:.0} s)",
        firsts
            .iter()
            .map(|(seed, first)| format!(
                "{seed}: {}",
                first.map_or_else(|| "none".to_owned(), |g| g.to_string())
            ))
            .collect::<Vec<_>>()
            .join(", "),
        firsts.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
