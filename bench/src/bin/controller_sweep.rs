//! Controller sweep benchmark (not a test): grows the whole foraging controller in-process for
//! many run-seed sets, exactly as the coordinator would (the same run engine, `evo::run`, the
//! same run parameters, `evolve_server::params`, and the same trials the workers run), then
//! forages with it on held-out seeds and prints, per seed set and over all of them, how many of
//! the 4 cylinders it deposits, with each evolved stage's held-out criterion.
//!
//! ```text
//! cargo build --release -p evolve-bench --bin controller_sweep
//! target/release/controller_sweep [--sets 401-412 | --sets 1,4] [--threads 2]
//!     [--config FILE.toml] [--foraging-seeds 20] [--first-foraging-seed 4000000]
//!     [--out DIR] [--quiet]
//! ```
//!
//! A seed set k runs the default experiment (with `--config`'s `[experiment]` table applied)
//! with wall-seek seed `k`, corner-seek seed `1000 + k` and salience seed `2000 + k`
//! (docs/MODEL.md, "Tuning and evaluation seeds": sets 1–5 are for tuning, 401–412 for
//! reporting). Each set: wall-seek and corner-seek evolved and their outputs chosen by their
//! selection rounds, cylinder-seek trained, the salience stage evolved with them and its output
//! chosen the same way; then foraging runs of the salience stage's duration on the held-out
//! seeds with the tuned weights. Also printed per set: the wall-seek output's held-out
//! wall-seeking replays (`sim::wall_seeking`, of 10), the corner-seek output's held-out
//! wall-following replays (`sim::wall_following`, of 10) and coherence, and the hand-picked
//! weights with the same evolved networks, for reference. `--out DIR` writes each set's four
//! output genomes to `DIR/set-K/`.

use std::{
    path::PathBuf,
    sync::atomic::{AtomicUsize, Ordering},
    time::Instant,
};

use anyhow::{Context, Result, bail};
use brain::{Mlp, SalienceWeights};
use evo::run::{self, Round, RunRecord, TrialJob};
use evo::{Behaviour, GenomeFile};
use evolve_server::experiment::ExperimentConfig;
use evolve_server::params::RunParams;
use forage::ForagingConfig;
use sim::TrialOptions;

struct Settings {
    sets: Vec<u64>,
    threads: usize,
    config: Option<PathBuf>,
    foraging_seeds: u64,
    first_foraging_seed: u64,
    out: Option<PathBuf>,
    quiet: bool,
}

fn parse_args() -> Result<Settings> {
    let mut settings = Settings {
        sets: (401..=412).collect(),
        threads: evolve_worker::cores(),
        config: None,
        foraging_seeds: 20,
        first_foraging_seed: 4_000_000,
        out: None,
        quiet: false,
    };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        if flag == "--quiet" {
            settings.quiet = true;
            continue;
        }
        let value = args
            .next()
            .with_context(|| format!("{flag} needs a value"))?;
        let whole = || -> Result<u64> {
            value
                .parse::<u64>()
                .with_context(|| format!("{flag} needs a whole number, got {value:?}"))
        };
        match flag.as_str() {
            "--sets" => settings.sets = evolve_tests::parse_seed_list("--sets", &value)?,
            "--threads" => settings.threads = whole()?.max(1) as usize,
            "--config" => settings.config = Some(PathBuf::from(&value)),
            "--foraging-seeds" => settings.foraging_seeds = whole()?.max(1),
            "--first-foraging-seed" => settings.first_foraging_seed = whole()?,
            "--out" => settings.out = Some(PathBuf::from(&value)),
            other => bail!("unknown flag {other}"),
        }
    }
    Ok(settings)
}

/// Runs `count` independent jobs on `threads` threads; `f(i)` computes job i.
fn parallel<T: Send + Default + Clone>(
    count: usize,
    threads: usize,
    f: impl Fn(usize) -> T + Sync,
) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let mut results = vec![T::default(); count];
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads.min(count).max(1))
            .map(|_| {
                let next = &next;
                let f = &f;
                scope.spawn(move || {
                    let mut done = Vec::new();
                    loop {
                        let job = next.fetch_add(1, Ordering::Relaxed);
                        if job >= count {
                            break;
                        }
                        done.push((job, f(job)));
                    }
                    done
                })
            })
            .collect();
        for handle in handles {
            for (job, value) in handle.join().expect("a job thread panicked") {
                results[job] = value;
            }
        }
    });
    results
}

fn mlp(genes: &[f64]) -> Mlp {
    Mlp::from_weights(genes).expect("a 40-weight genome")
}

/// Evolves a wall-seek or corner-seek run as the coordinator does. `inputs` are the other
/// behaviours' networks for a selection round in foraging trials (wall-seek's output and
/// cylinder-seek for a corner-seek run).
fn evolve_network(
    params: &RunParams,
    inputs: Option<(&Mlp, &Mlp)>,
    threads: usize,
) -> Result<RunRecord> {
    let Some(behaviour) = evolve_worker::fitness_trial(params.behaviour) else {
        bail!("{} has no fitness trial", params.behaviour);
    };
    let plan = params.plan();
    let options = TrialOptions {
        control_steps: params.control_steps,
        ..TrialOptions::default()
    };
    if params.selection_in_foraging && inputs.is_none() {
        bail!("a selection round in foraging trials needs the other networks");
    }
    let first = run::first_generation(&plan)?;
    Ok(run::drive(
        &plan,
        first,
        |round, genomes, jobs: &[TrialJob]| {
            parallel(jobs.len(), threads, |j| {
                let job = jobs[j];
                let network = mlp(&genomes[job.genome_index as usize]);
                match (round, inputs) {
                    (Round::Selection, Some((other, cylinder_seek)))
                        if params.selection_in_foraging =>
                    {
                        let networks = match params.behaviour {
                            Behaviour::WallSeek => [&network, other, cylinder_seek],
                            _ => [other, &network, cylinder_seek],
                        };
                        let config = ForagingConfig::salience_trial(
                            networks,
                            SalienceWeights::hand_picked(),
                            job.seed,
                            params.foraging_duration_seconds,
                        );
                        forage::try_run_foraging(&config)
                            .expect("a foraging trial runs")
                            .fitness
                    }
                    _ => {
                        sim::run_trial(behaviour, &network, job.seed, &options)
                            .expect("a fitness trial runs")
                            .fitness
                    }
                }
            })
        },
    )?)
}

/// Evolves the salience weights with the given networks, as the coordinator does.
fn evolve_salience(params: &RunParams, networks: [&Mlp; 3], threads: usize) -> Result<RunRecord> {
    let plan = params.plan();
    let first = run::first_generation(&plan)?;
    Ok(run::drive(
        &plan,
        first,
        |_, genomes, jobs: &[TrialJob]| {
            parallel(jobs.len(), threads, |j| {
                let job = jobs[j];
                let weights = SalienceWeights::from_genome(&genomes[job.genome_index as usize])
                    .expect("25 weights");
                let config = ForagingConfig::salience_trial(
                    networks,
                    weights,
                    job.seed,
                    params.foraging_duration_seconds,
                );
                forage::try_run_foraging(&config)
                    .expect("a foraging trial runs")
                    .fitness
            })
        },
    )?)
}

#[derive(Clone, Debug, Default)]
struct Foraged {
    deposited: Vec<u32>,
    none_fraction: f64,
    switches: f64,
}

impl Foraged {
    fn mean(&self) -> f64 {
        self.deposited.iter().map(|&d| f64::from(d)).sum::<f64>() / self.deposited.len() as f64
    }
    fn at_least_three(&self) -> usize {
        self.deposited.iter().filter(|&&d| d >= 3).count()
    }
}

fn forage_on(
    networks: [&Mlp; 3],
    weights: SalienceWeights,
    seeds: &[u64],
    duration: f64,
    threads: usize,
) -> Foraged {
    let reports = parallel(seeds.len(), threads, |i| {
        let config = ForagingConfig::salience_trial(networks, weights, seeds[i], duration);
        let report = forage::run_foraging(&config);
        (
            report.cylinders_deposited,
            report.none_fraction,
            report.behaviour_switches,
        )
    });
    let n = reports.len() as f64;
    Foraged {
        deposited: reports.iter().map(|r| r.0).collect(),
        none_fraction: reports.iter().map(|r| r.1).sum::<f64>() / n,
        switches: reports.iter().map(|r| f64::from(r.2)).sum::<f64>() / n,
    }
}

struct SetResult {
    set: u64,
    wall_generations: usize,
    wall_seeking_passed: usize,
    corner_following_passed: usize,
    corner_coherent: bool,
    tuned: Foraged,
    hand_picked: Foraged,
    seconds: f64,
}

fn run_set(set: u64, base: &ExperimentConfig, settings: &Settings) -> Result<SetResult> {
    let started = Instant::now();
    let mut experiment = base.clone();
    experiment.wall_seek.seed = Some(set);
    experiment.corner_seek.seed = Some(1000 + set);
    experiment.salience.seed = Some(2000 + set);
    let [wall_params, corner_params, _, salience_params] = experiment.runs();
    let threads = settings.threads;

    let cylinder = brain::cylinder_seek::train_default();
    if !cylinder.converged {
        bail!("cylinder-seek training did not converge");
    }
    let cylinder_seek = cylinder.mlp.clone();
    let wall = evolve_network(&wall_params, None, threads)?;
    let wall_seek = mlp(wall.output_genes());
    let corner = evolve_network(&corner_params, Some((&wall_seek, &cylinder_seek)), threads)?;
    let corner_seek = mlp(corner.output_genes());
    let networks = [&wall_seek, &corner_seek, &cylinder_seek];
    let salience = evolve_salience(&salience_params, networks, threads)?;
    let tuned = SalienceWeights::from_genome(salience.output_genes())?;

    let seeds: Vec<u64> = (0..settings.foraging_seeds)
        .map(|i| settings.first_foraging_seed + i)
        .collect();
    let duration = salience_params.foraging_duration_seconds;
    let tuned_foraging = forage_on(networks, tuned, &seeds, duration, threads);
    let hand_foraging = forage_on(
        networks,
        SalienceWeights::hand_picked(),
        &seeds,
        duration,
        threads,
    );
    let wall_assessment = sim::wall_seeking::assess(&wall_seek)?;
    let corner_assessment = sim::wall_following::assess(&corner_seek)?;

    if let Some(out) = &settings.out {
        let dir = out.join(format!("set-{set}"));
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        for (behaviour, record) in [
            (Behaviour::WallSeek, &wall),
            (Behaviour::CornerSeek, &corner),
            (Behaviour::Salience, &salience),
        ] {
            let mut file = GenomeFile::new(behaviour, record.output_genes().to_vec());
            file.generation = Some(record.output.0 as u32);
            file.fitness = Some(record.generations[record.output.0][record.output.1].1);
            file.write(&dir.join(format!("{behaviour}.json")))?;
        }
        GenomeFile::new(Behaviour::CylinderSeek, cylinder.mlp.weights().to_vec())
            .write(&dir.join("cylinder-seek.json"))?;
    }
    if !settings.quiet {
        let show = |name: &str, record: &RunRecord| {
            let selection = record
                .selection
                .as_ref()
                .map(|s| {
                    format!(
                        " chosen rank {} of {} (held out {:.1})",
                        s.chosen,
                        s.held_out_fitness.len(),
                        s.held_out_fitness[s.chosen]
                    )
                })
                .unwrap_or_default();
            let final_round = record
                .final_round
                .as_ref()
                .map(|f| {
                    let scores: Vec<String> = f
                        .finalists
                        .iter()
                        .zip(&f.outcome.held_out_fitness)
                        .map(|(rank, score)| format!("{rank}:{score:.2}"))
                        .collect();
                    format!(
                        "; final rank:score {} -> rank {}",
                        scores.join(" "),
                        f.finalists[f.outcome.chosen]
                    )
                })
                .unwrap_or_default();
            eprintln!(
                "  set {set} {name}: {} generations, best {:.2}, output gen {}{}{}",
                record.generations.len(),
                record.stats.last().map_or(0.0, |s| s.best),
                record.output.0,
                selection,
                final_round
            );
        };
        show("wall-seek", &wall);
        show("corner-seek", &corner);
        show("salience", &salience);
    }
    Ok(SetResult {
        set,
        wall_generations: wall.generations.len(),
        wall_seeking_passed: wall_assessment.passed(),
        corner_following_passed: corner_assessment.passed(),
        corner_coherent: corner_assessment.coherent(),
        tuned: tuned_foraging,
        hand_picked: hand_foraging,
        seconds: started.elapsed().as_secs_f64(),
    })
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

fn main() -> Result<()> {
    let settings = parse_args()?;
    let experiment = match &settings.config {
        Some(path) => evolve_server::FileConfig::load(path)?.experiment,
        None => ExperimentConfig::default(),
    };
    let started = Instant::now();
    println!(
        "| set | wall-seek generations | wall-seeking replays | wall-following replays | \
         deposited (tuned) | worst | runs ≥ 3 | none % | switches | deposited (hand-picked) | s |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut results = Vec::new();
    for &set in &settings.sets {
        let result = run_set(set, &experiment, &settings)?;
        println!(
            "| {} | {} | {}/10 | {}/10{} | {:.2} | {} | {}/{} | {:.1} | {:.1} | {:.2} | {:.0} |",
            result.set,
            result.wall_generations,
            result.wall_seeking_passed,
            result.corner_following_passed,
            if result.corner_coherent {
                " coherent"
            } else {
                ""
            },
            result.tuned.mean(),
            result.tuned.deposited.iter().min().copied().unwrap_or(0),
            result.tuned.at_least_three(),
            result.tuned.deposited.len(),
            100.0 * result.tuned.none_fraction,
            result.tuned.switches,
            result.hand_picked.mean(),
            result.seconds
        );
        results.push(result);
    }
    let mut means: Vec<f64> = results.iter().map(|r| r.tuned.mean()).collect();
    let worst = means.iter().copied().fold(f64::INFINITY, f64::min);
    let best = means.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let overall = means.iter().sum::<f64>() / means.len().max(1) as f64;
    let distribution = {
        let mut sorted = means.clone();
        sorted.sort_by(f64::total_cmp);
        sorted
            .iter()
            .map(|m| format!("{m:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let median_value = median(&mut means);
    let coherent = results.iter().filter(|r| r.corner_coherent).count();
    let wall_robust = results
        .iter()
        .filter(|r| r.wall_seeking_passed >= sim::wall_seeking::MIN_REPLAYS_PASSED)
        .count();
    println!();
    println!(
        "deposited of 4 over {} seed sets ({} held-out foraging seeds each): mean {overall:.2}, \
         median {median_value:.2}, worst {worst:.2}, best {best:.2}; per set sorted: {distribution}",
        results.len(),
        settings.foraging_seeds
    );
    println!(
        "wall-seek outputs seeking walls (≥ 8/10 replays): {wall_robust}/{}; corner-seek outputs \
         following walls coherently: {coherent}/{}; {:.0} s in all",
        results.len(),
        results.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
