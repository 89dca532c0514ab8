//! `evolve-cli fetch-best`: the best genome of a behaviour (the newest run of it, or `--run`) as
//! a genome file, on standard output or in `--out`. With `--reevaluate` it replays the run's best
//! distinct genomes on held-out seeds here (`crate::robust`) and takes the best mean there.

use std::path::PathBuf;

use anyhow::anyhow;
use clap::Args;
use evo::{Behaviour, GenomeFile, RunId};
use evolve_worker::connect::{ClientArgs, ClientConfig};

use crate::{
    remote::{client_config, fetch_best, run_history, runtime},
    robust,
    trials::fitness_trial,
    wire,
};

/// Flags of `fetch-best`.
#[derive(Debug, Args)]
pub struct FetchBestArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// Which behaviour's best genome (the newest run of it, unless --run is given).
    #[arg(long)]
    pub behaviour: Behaviour,
    /// Take the best genome of this run instead of the newest run of the behaviour.
    #[arg(long)]
    pub run: Option<i64>,
    /// Write the genome file here (default: print it to standard output).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replay the run's best genomes (see --candidates) on this many held-out seeds here and take
    /// the one with the best mean fitness there, not the best stored (and so partly lucky)
    /// fitness. Wall-seek and corner-seek.
    #[arg(long, value_name = "SEEDS", value_parser = clap::value_parser!(u32).range(1..))]
    pub reevaluate: Option<u32>,
    /// How many distinct genomes of highest stored fitness --reevaluate compares.
    #[arg(long, default_value_t = 10, requires = "reevaluate", value_parser = clap::value_parser!(u32).range(1..))]
    pub candidates: u32,
    /// The first held-out seed of --reevaluate (the seeds are consecutive from here).
    #[arg(long, default_value_t = 1_000_000, requires = "reevaluate")]
    pub first_seed: u64,
}

/// Entry point of `fetch-best`.
pub fn run(args: FetchBestArgs) -> anyhow::Result<()> {
    let config = client_config(&args.client)?;
    let file = runtime()?
        .block_on(fetch_best(&config, args.behaviour, args.run.map(RunId)))?
        .ok_or_else(|| match args.run {
            Some(run) => anyhow!(
                "no {} genome in run {run} on {} yet (NOT_FOUND)",
                args.behaviour,
                config.server
            ),
            None => anyhow!(
                "no {} genome on {} yet (NOT_FOUND): no run of it has evaluated a generation",
                args.behaviour,
                config.server
            ),
        })?;
    let file = match args.reevaluate {
        Some(seeds) => runtime()?.block_on(most_robust(&config, &args, &file, seeds))?,
        None => file,
    };
    match &args.out {
        Some(path) => {
            crate::output::write_file(path, file.to_json() + "\n")?;
            eprintln!(
                "wrote {} genome {} (run {}, generation {}, fitness {}) to {}",
                file.behaviour,
                file.genome_id.unwrap_or_default(),
                file.run_id.unwrap_or_default(),
                file.generation.unwrap_or_default(),
                file.fitness
                    .map_or("unknown".to_owned(), |f| format!("{f:.4}")),
                path.display()
            );
        }
        None => println!("{}", file.to_json()),
    }
    Ok(())
}

/// `fetch-best --reevaluate`: the best `--candidates` distinct genomes of `best`'s run by
/// stored fitness, replayed on `seeds` held-out seeds; the one with the best mean there, its
/// genome file noting how it was chosen. Prints the ranking on standard error.
async fn most_robust(
    config: &ClientConfig,
    args: &FetchBestArgs,
    best: &GenomeFile,
    seeds: u32,
) -> anyhow::Result<GenomeFile> {
    let trial = fitness_trial(args.behaviour).ok_or_else(|| {
        anyhow!(
            "--reevaluate replays fitness trials: it works for wall-seek and corner-seek, not {}",
            args.behaviour
        )
    })?;
    let run_id = RunId(best.run_id.unwrap_or_default());
    let history = run_history(config, run_id, true).await?;
    let control_steps = history
        .run
        .and_then(|run| run.parameters)
        .map(|p| p.control_steps)
        .filter(|&steps| steps > 0)
        .unwrap_or(sim::trial::DEFAULT_CONTROL_STEPS);
    let genomes = history.genomes.into_iter().map(wire::candidate).collect();
    let candidates = robust::top_candidates(genomes, args.candidates as usize);
    let compared = candidates.len();
    let held_out: Vec<u64> = (0..u64::from(seeds)).map(|i| args.first_seed + i).collect();
    let threads = evolve_worker::cores();
    eprintln!(
        "replaying the {} best genomes of run {run_id} on seeds {}..={} ({control_steps} steps \
         each, {threads} threads)",
        candidates.len(),
        held_out[0],
        held_out[held_out.len() - 1],
    );
    let ranked = tokio::task::spawn_blocking(move || {
        robust::rank_on_held_out_seeds(trial, &candidates, &held_out, control_steps, threads)
    })
    .await??;
    eprintln!("  genome  generation  stored fitness  held-out mean");
    for entry in &ranked {
        eprintln!(
            "  {:>6}  {:>10}  {:>14.4}  {:>13.4}",
            entry.candidate.genome_id,
            entry.candidate.generation,
            entry.candidate.stored_fitness,
            entry.held_out_mean
        );
    }
    let chosen = ranked
        .into_iter()
        .next()
        .ok_or_else(|| anyhow!("run {run_id} has no evaluated genome to re-evaluate"))?;
    let file = GenomeFile {
        fitness: Some(chosen.candidate.stored_fitness),
        run_id: Some(run_id.0),
        generation: Some(chosen.candidate.generation),
        genome_id: Some(chosen.candidate.genome_id.0),
        note: Some(format!(
            "the best of run {run_id}'s {compared} best genomes on {seeds} held-out seeds from \
             {}: mean fitness {:.4} there (stored fitness {:.4}); fetched from {}",
            args.first_seed, chosen.held_out_mean, chosen.candidate.stored_fitness, config.server
        )),
        ..GenomeFile::new(args.behaviour, chosen.candidate.weights)
    };
    file.validate(&format!("the genome from {}", config.server))?;
    Ok(file)
}
