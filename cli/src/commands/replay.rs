//! `evolve-cli replay`: one fitness trial of a genome file, printed (text or JSON) and optionally
//! drawn (arena, walls, cylinders, the robot's path).
//!
//! The trial is `sim::run_trial`, deterministic for a genome, seed and build, so the same command
//! prints the same report every time.

use std::path::PathBuf;

use anyhow::Context;
use brain::Mlp;
use clap::{Args, ValueEnum};
use evo::Behaviour;
use serde::Serialize;
use sim::{Pose, Termination, TrialBehaviour, TrialOptions, TrialReport};

use crate::trials::{draw_trial, fitness_trial, read_mlp_genome};

/// The behaviours a fitness trial can evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrialBehaviourArg {
    WallSeek,
    CornerSeek,
}

impl TrialBehaviourArg {
    /// The genome kind.
    pub fn behaviour(self) -> Behaviour {
        match self {
            TrialBehaviourArg::WallSeek => Behaviour::WallSeek,
            TrialBehaviourArg::CornerSeek => Behaviour::CornerSeek,
        }
    }
}

/// Flags of `replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Which trial to run (its arena and fitness function).
    #[arg(long, value_enum)]
    pub behaviour: TrialBehaviourArg,
    /// The genome file (40 MLP weights).
    #[arg(long)]
    pub genome: PathBuf,
    /// The trial's seed (start pose, sensor noise).
    #[arg(long)]
    pub seed: u64,
    /// Control steps (3000 = 20 s).
    #[arg(long, default_value_t = sim::trial::DEFAULT_CONTROL_STEPS)]
    pub steps: u32,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Draw the arena and the robot's path to this PNG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// The figure's title (default: what was replayed, its seed, fitness and collisions).
    #[arg(long, requires = "plot")]
    pub title: Option<String>,
}

/// The replay's printed report.
#[derive(Debug, Serialize)]
struct ReplayReport {
    behaviour: TrialBehaviour,
    genome: String,
    seed: u64,
    steps: u32,
    fitness: f64,
    collisions: u32,
    collision_steps: u32,
    termination: Termination,
    /// tgh: the fraction of steps close to a wall.
    tgh: f64,
    wall_seek_fitness: f64,
    start_pose: Pose,
    final_pose: Pose,
}

/// Runs the trial the flags describe.
fn replay_trial(
    trial: TrialBehaviour,
    controller: &Mlp,
    seed: u64,
    steps: u32,
    record_trace: bool,
) -> anyhow::Result<TrialReport> {
    let options = TrialOptions {
        control_steps: steps,
        record_trace,
        ..TrialOptions::default()
    };
    Ok(sim::run_trial(trial, controller, seed, &options)?)
}

fn termination_text(termination: Termination) -> String {
    match termination {
        Termination::Completed => "completed".to_owned(),
        Termination::Diverged { step } => format!("diverged at step {step}"),
    }
}

/// Entry point of `replay`.
pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let behaviour = args.behaviour.behaviour();
    let controller = read_mlp_genome(&args.genome, behaviour)?;
    let trial = fitness_trial(behaviour)
        .with_context(|| format!("{behaviour} genomes have no fitness trial"))?;
    let report = replay_trial(
        trial,
        &controller,
        args.seed,
        args.steps,
        args.plot.is_some(),
    )?;
    if let Some(path) = &args.plot {
        draw(path, &args, &report)?;
    }
    let printed = ReplayReport {
        behaviour: report.behaviour,
        genome: args.genome.display().to_string(),
        seed: args.seed,
        steps: report.steps,
        fitness: report.fitness,
        collisions: report.collisions,
        collision_steps: report.collision_steps,
        termination: report.termination,
        tgh: report.wall_time_fraction,
        wall_seek_fitness: report.wall_seek_fitness,
        start_pose: report.start_pose,
        final_pose: report.final_pose,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&printed)?);
    } else {
        let b = args.behaviour.behaviour();
        println!("{b} trial of {} with seed {}", printed.genome, printed.seed);
        println!("  fitness          {:.6}", printed.fitness);
        println!(
            "  steps            {} ({:.2} s)",
            printed.steps,
            f64::from(printed.steps) / 150.0
        );
        println!(
            "  termination      {}",
            termination_text(printed.termination)
        );
        println!(
            "  collisions       {} (touching for {} steps)",
            printed.collisions, printed.collision_steps
        );
        println!(
            "  tgh              {:.4} (share of steps close to a wall)",
            printed.tgh
        );
        println!("  f1 (wall-seek)   {:.6}", printed.wall_seek_fitness);
        let pose = |p: Pose| {
            format!(
                "x {:.4} m, y {:.4} m, heading {:.3} rad",
                p.x, p.y, p.heading
            )
        };
        println!("  start            {}", pose(printed.start_pose));
        println!("  end              {}", pose(printed.final_pose));
    }
    Ok(())
}

fn draw(path: &std::path::Path, args: &ReplayArgs, report: &TrialReport) -> anyhow::Result<()> {
    let title = args.title.clone().unwrap_or_else(|| {
        format!(
            "{} replay of {} (seed {}): fitness {:.2}, {} collision(s)",
            args.behaviour.behaviour(),
            args.genome
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            args.seed,
            report.fitness,
            report.collisions
        )
    });
    draw_trial(path, title, report)
}
