//! `evolve-cli runs create` and `runs list`: a new run on the server (the flags checked here,
//! unset parameters left to the server's defaults), and the table of every run.

use anyhow::bail;
use clap::{Args, Subcommand};
use evo::Behaviour;
use evolve_worker::connect::ClientArgs;
use proto::v1 as pb;

use crate::{
    remote::{ConnectionArgs, client_config, create_run, list_runs, runtime},
    run_table::print_runs,
    wire::{behaviour_name, behaviour_to_proto},
};

/// `runs` sub-actions.
#[derive(Debug, Subcommand)]
pub enum RunsAction {
    /// Create a run; unset parameters take the paper's defaults for the behaviour.
    Create(CreateRunArgs),
    /// List every run.
    List(ConnectionArgs),
}

/// Flags of `runs create`.
#[derive(Debug, Args)]
pub struct CreateRunArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// What the run evolves.
    #[arg(long)]
    pub behaviour: Behaviour,
    /// A name for the run (default: chosen by the server).
    #[arg(long)]
    pub name: Option<String>,
    /// Genomes per generation.
    #[arg(long)]
    pub population: Option<u32>,
    /// Generation budget.
    #[arg(long)]
    pub generations: Option<u32>,
    /// Trials per genome (its fitness is their mean).
    #[arg(long)]
    pub trials: Option<u32>,
    /// The run's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Probability that a new individual is mutated (one random gene gets a new value).
    #[arg(long)]
    pub mutation_rate: Option<f64>,
    /// Probability that each gene of a new individual gets a new value.
    #[arg(long)]
    pub per_gene_rate: Option<f64>,
    /// Crossover probability per pair of parents.
    #[arg(long)]
    pub crossover_rate: Option<f64>,
    /// Control steps per fitness trial (3000 = 20 s).
    #[arg(long)]
    pub steps: Option<u32>,
    /// Seconds per foraging trial (salience runs).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Stop early once the best fitness reaches this value.
    #[arg(long)]
    pub target_fitness: Option<f64>,
}

/// Entry point of `runs`.
pub fn run(action: RunsAction) -> anyhow::Result<()> {
    match action {
        RunsAction::Create(args) => create(args),
        RunsAction::List(args) => list(args),
    }
}

fn create(args: CreateRunArgs) -> anyhow::Result<()> {
    let config = client_config(&args.client)?;
    for (name, value) in [
        ("--mutation-rate", args.mutation_rate),
        ("--per-gene-rate", args.per_gene_rate),
        ("--crossover-rate", args.crossover_rate),
    ] {
        if let Some(v) = value
            && !(0.0..=1.0).contains(&v)
        {
            bail!("{name} must be a probability in [0, 1], got {v}");
        }
    }
    // On the wire a zero means "the server's default", so a zero asked for here is refused
    // rather than silently replaced.
    for (name, value) in [
        ("--population", args.population.map(u64::from)),
        ("--generations", args.generations.map(u64::from)),
        ("--trials", args.trials.map(u64::from)),
        ("--steps", args.steps.map(u64::from)),
        ("--seed", args.seed),
    ] {
        if value == Some(0) {
            bail!("{name} must be at least 1 (0 is how the protocol asks for the default)");
        }
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration must be a positive number of seconds, got {d}");
    }
    let parameters = pb::RunParameters {
        behaviour: behaviour_to_proto(args.behaviour) as i32,
        population: args.population.unwrap_or(0),
        generations: args.generations.unwrap_or(0),
        trials_per_genome: args.trials.unwrap_or(0),
        seed: args.seed.unwrap_or(0),
        mutation_probability: args.mutation_rate.unwrap_or(0.0),
        per_gene_mutation_rate: args.per_gene_rate.unwrap_or(0.0),
        crossover_probability: args.crossover_rate.unwrap_or(0.0),
        target_fitness: args.target_fitness,
        control_steps: args.steps.unwrap_or(0),
        foraging_duration_seconds: args.duration.unwrap_or(0.0),
        ..Default::default()
    };
    let request = pb::CreateRunRequest {
        name: args.name.clone().unwrap_or_default(),
        parameters: Some(parameters),
    };
    let run = runtime()?.block_on(create_run(&config, request))?;
    let p = run.parameters.unwrap_or_default();
    println!(
        "created run {} {:?}: {}, population {}, {} generations, {} trials per genome, seed {}, \
         mutation {} (per gene {}), crossover {}",
        run.run_id,
        run.name,
        behaviour_name(p.behaviour),
        p.population,
        p.generations,
        p.trials_per_genome,
        p.seed,
        p.mutation_probability,
        p.per_gene_mutation_rate,
        p.crossover_probability
    );
    Ok(())
}

fn list(args: ConnectionArgs) -> anyhow::Result<()> {
    let config = client_config(&args.client)?;
    let runs = runtime()?.block_on(list_runs(&config))?;
    print_runs(&runs);
    Ok(())
}
