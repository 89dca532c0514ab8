//! `evolve-cli forage`: one foraging run through the basal ganglia loop, with the paper's
//! figures (ethogram with fear and hunger, salience and GPi per channel, the labelled
//! trajectory), Table 1 as Markdown and CSV, and the raw trace as CSV; `forage seeds`, the same
//! statistics over many seeds; and `forage compare`, two salience weight sets on held-out seeds.
//!
//! The runs are forage's (`try_run_foraging`, `summary_over_seeds`); the controllers, the
//! salience weights files and the files a traced run writes are `crate::foraging`'s, the
//! comparison `crate::comparison`'s. This module parses the flags, calls them and prints Table 1
//! and the summaries.

use std::path::PathBuf;

use anyhow::{Context, anyhow, bail};
use brain::SalienceWeights;
use clap::{Args, Subcommand};
use forage::{ForagingReport, ForagingTermination};

use crate::{
    comparison::compare_weights,
    foraging::{
        ControllerArgs, OUTPUT_FILES, check_duration, config_for, default_threads,
        load_controllers, read_salience_weights, write_outputs,
    },
};

/// Flags of `forage`.
#[derive(Debug, Args)]
#[command(subcommand_negates_reqs = true, args_conflicts_with_subcommands = true)]
pub struct ForageArgs {
    #[command(subcommand)]
    pub action: Option<ForageAction>,
    #[command(flatten)]
    pub run: ForageRunArgs,
}

/// `forage` sub-actions.
#[derive(Debug, Subcommand)]
pub enum ForageAction {
    /// Hand-picked against tuned salience weights on held-out seeds.
    Compare(CompareArgs),
    /// Statistics over many seeds: mean deposits, Table 1 averages, clean-selection share.
    Seeds(SeedsArgs),
}

/// Flags of `forage seeds`.
#[derive(Debug, Args)]
pub struct SeedsArgs {
    #[command(flatten)]
    pub controllers: ControllerArgs,
    /// Salience weights file (default: the hand-picked weights).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Number of seeds.
    #[arg(long, default_value_t = 20)]
    pub seeds: u32,
    /// The first seed; the seeds are consecutive from it.
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    /// Threads to run the trials on (default: the number of cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also write the summary as `summary.md` and `summary.json` into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn run_seeds(args: SeedsArgs) -> anyhow::Result<()> {
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    check_duration(args.controllers.duration)?;
    let weights = match &args.weights {
        Some(path) => read_salience_weights(path)?,
        None => SalienceWeights::hand_picked(),
    };
    let controllers = load_controllers(&args.controllers)?;
    let config = config_for(&controllers, weights, 0, args.controllers.duration);
    let seeds: Vec<u64> = (0..u64::from(args.seeds))
        .map(|k| args.first_seed + k)
        .collect();
    let summary = forage::summary_over_seeds(&config, &seeds, default_threads(args.threads));
    println!("controllers:");
    for source in &controllers.sources {
        println!("  {source}");
    }
    println!();
    let markdown = summary.to_markdown();
    print!("{markdown}");
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let write = |name: &str, text: String| crate::output::write_file(&dir.join(name), text);
        write("summary.md", markdown)?;
        write(
            "summary.json",
            serde_json::to_string_pretty(&summary)? + "\n",
        )?;
        println!();
        println!("wrote summary.md and summary.json into {}", dir.display());
    }
    Ok(())
}

/// Flags of `forage` without a sub-action.
#[derive(Debug, Args)]
pub struct ForageRunArgs {
    #[command(flatten)]
    pub controllers: ControllerArgs,
    /// Salience weights: a salience genome file (as `fetch-best --behaviour salience` writes) or
    /// brain's salience weights JSON (default: the paper's hand-picked weights).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// The run's seed (start pose, sensor noise).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// What heads the figures' titles (default: "hand-picked weights" or "weights FILE").
    #[arg(long)]
    pub label: Option<String>,
    /// The folder to write the figures, tables and trace into (created if missing).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
}

/// Default first held-out seed: far from the seeds a tuning run derives (which are hashes of
/// its run seed), and from the small seeds used by hand.
pub const DEFAULT_FIRST_SEED: u64 = 10_000;

/// Flags of `forage compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The tuned salience weights (a salience genome file or brain's salience weights JSON).
    #[arg(long, value_name = "FILE")]
    pub tuned: PathBuf,
    /// The weights to compare against (default: the hand-picked ones).
    #[arg(long, value_name = "FILE")]
    pub baseline: Option<PathBuf>,
    /// Number of held-out seeds.
    #[arg(long, default_value_t = 20)]
    pub seeds: u32,
    /// The first held-out seed; the seeds are consecutive from it.
    #[arg(long, default_value_t = DEFAULT_FIRST_SEED)]
    pub first_seed: u64,
    /// Threads to run the trials on (default: the number of cores).
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub controllers: ControllerArgs,
    /// The folder to write comparison.png, comparison.md and comparison.json into.
    #[arg(long)]
    pub out: PathBuf,
}

/// The printed summary of a run.
fn summary_text(report: &ForagingReport) -> String {
    let termination = match report.termination {
        ForagingTermination::Completed => "completed",
        ForagingTermination::Diverged => "diverged",
    };
    let mut text = format!(
        "seed {}: {} steps ({:.1} s), {termination}\n\
         cylinders deposited in corners: {} of 4 (deposit events {}, pickups {}, released \
         elsewhere {})\n\
         time of the last deposit: {:.1} s\n\
         behaviour switches: {}; share of steps with no action: {:.1} %; clean selection: \
         {:.1} %\n\
         salience-tuning fitness: {:.4}\n",
        report.seed,
        report.steps,
        report.duration_seconds,
        report.cylinders_deposited,
        report.deposit_events,
        report.pickups,
        report.releases_elsewhere,
        report.last_deposit_seconds,
        report.behaviour_switches,
        report.none_fraction * 100.0,
        report.clean_selection_fraction * 100.0,
        report.fitness,
    );
    if !report.events.is_empty() {
        let events: Vec<String> = report
            .events
            .iter()
            .map(|e| format!("{:.1} s {} {}", e.time, e.event.name(), e.event.cylinder()))
            .collect();
        text += &format!("events: {}\n", events.join("; "));
    }
    text
}

fn run_once(args: ForageRunArgs) -> anyhow::Result<()> {
    let out = args
        .out
        .clone()
        .ok_or_else(|| anyhow!("--out is required"))?;
    check_duration(args.controllers.duration)?;
    let weights = match &args.weights {
        Some(path) => read_salience_weights(path)?,
        None => SalienceWeights::hand_picked(),
    };
    let controllers = load_controllers(&args.controllers)?;
    let mut config = config_for(&controllers, weights, args.seed, args.controllers.duration);
    config.record_trace = true;
    let report = forage::try_run_foraging(&config)?;
    let label = match (&args.label, &args.weights) {
        (Some(label), _) => label.clone(),
        (None, Some(path)) => format!(
            "weights {}",
            path.file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
        ),
        (None, None) => "hand-picked weights".to_owned(),
    };
    write_outputs(&out, &label, &config, &report)?;
    println!("controllers:");
    for source in &controllers.sources {
        println!("  {source}");
    }
    println!(
        "  salience: {}",
        args.weights.as_ref().map_or_else(
            || "hand-picked (SPEC §8)".to_owned(),
            |p| p.display().to_string()
        )
    );
    println!();
    println!("Table 1 ({label}, seed {}):", report.seed);
    println!();
    print!("{}", report.table1.to_markdown());
    println!();
    print!("{}", summary_text(&report));
    println!();
    println!("wrote {} into {}", OUTPUT_FILES.join(", "), out.display());
    Ok(())
}

fn run_compare(args: CompareArgs) -> anyhow::Result<()> {
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    check_duration(args.controllers.duration)?;
    let tuned = read_salience_weights(&args.tuned)?;
    let baseline = match &args.baseline {
        Some(path) => read_salience_weights(path)?,
        None => SalienceWeights::hand_picked(),
    };
    let controllers = load_controllers(&args.controllers)?;
    let base = config_for(&controllers, baseline, 0, args.controllers.duration);
    let seeds: Vec<u64> = (0..u64::from(args.seeds))
        .map(|k| args.first_seed + k)
        .collect();
    let threads = default_threads(args.threads);
    let mut comparison = compare_weights(&base, baseline, tuned, &seeds, threads);
    if let Some(path) = &args.baseline {
        comparison.baseline_name = path.file_stem().map_or_else(
            || "baseline".to_owned(),
            |n| n.to_string_lossy().into_owned(),
        );
    }
    comparison.write(&args.out)?;
    println!("controllers:");
    for source in &controllers.sources {
        println!("  {source}");
    }
    println!();
    print!("{}", comparison.to_markdown());
    println!();
    println!(
        "wrote comparison.png, comparison.md and comparison.json into {}",
        args.out.display()
    );
    Ok(())
}

/// Entry point of `forage`.
pub fn run(args: ForageArgs) -> anyhow::Result<()> {
    match args.action {
        Some(ForageAction::Compare(compare)) => run_compare(compare),
        Some(ForageAction::Seeds(seeds)) => run_seeds(seeds),
        None => run_once(args.run),
    }
}
