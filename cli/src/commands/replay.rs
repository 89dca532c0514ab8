//! `evolve-cli replay`: one fitness trial of a genome file, printed (text or JSON) and optionally
//! drawn (arena, walls, cylinders, the robot's path).
//!
//! The trial is `sim::run_trial`, deterministic for a genome, seed and build, so the same command
//! prints the same report every time.

use std::path::PathBuf;

use anyhow::Context;
use brain::Mlp;
use clap::{Args, ValueEnum};
use evo::{Behaviour, GenomeFile};
use serde::Serialize;
use sim::{Pose, Termination, TrialBehaviour, TrialOptions, TrialReport};

use crate::{
    arena,
    plot::{self, TrajectoryData},
};

/// The behaviours a fitness trial can evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrialBehaviourArg {
    WallSeek,
    CornerSeek,
}

impl TrialBehaviourArg {
    /// The simulator's behaviour.
    pub fn trial(self) -> TrialBehaviour {
        match self {
            TrialBehaviourArg::WallSeek => TrialBehaviour::WallSeek,
            TrialBehaviourArg::CornerSeek => TrialBehaviour::CornerSeek,
        }
    }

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

/// Reads an MLP genome file; a genome of another MLP behaviour is accepted with a note on
/// standard error (e.g. replaying a wall-seek genome in the corner-seek arena).
pub fn read_mlp_genome(path: &std::path::Path, expected: Behaviour) -> anyhow::Result<Mlp> {
    let file = GenomeFile::read(path)?;
    if file.behaviour == Behaviour::Salience {
        anyhow::bail!(
            "genome file {} holds salience weights, not a {expected} network",
            path.display()
        );
    }
    if file.behaviour != expected {
        eprintln!(
            "note: {} holds a {} genome; running it as {expected}",
            path.display(),
            file.behaviour
        );
    }
    Mlp::from_weights(&file.weights)
        .with_context(|| format!("genome file {} is not a 6-5-2 network", path.display()))
}

/// Runs the trial the flags describe.
pub fn replay_trial(
    behaviour: TrialBehaviourArg,
    controller: &Mlp,
    seed: u64,
    steps: u32,
    record_trace: bool,
) -> anyhow::Result<TrialReport> {
    let options = TrialOptions {
        control_steps: steps,
        record_trace,
        scenario: None,
    };
    Ok(sim::run_trial(
        behaviour.trial(),
        controller,
        seed,
        &options,
    )?)
}

fn termination_text(termination: Termination) -> String {
    match termination {
        Termination::Completed => "completed".to_owned(),
        Termination::Diverged { step } => format!("diverged at step {step}"),
    }
}

/// Entry point of `replay`.
pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let controller = read_mlp_genome(&args.genome, args.behaviour.behaviour())?;
    let report = replay_trial(
        args.behaviour,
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

/// Draws a traced trial's arena and the robot's path (the paper's Figure 9 style).
pub fn draw_trial(
    path: &std::path::Path,
    title: String,
    report: &TrialReport,
) -> anyhow::Result<()> {
    let scenario = sim::scenario_for(report.behaviour);
    let mut points: Vec<(f64, f64)> = report
        .trace
        .iter()
        .flatten()
        .map(|step| (step.pose.x, step.pose.y))
        .collect();
    points.push((report.final_pose.x, report.final_pose.y));
    let data = TrajectoryData {
        title,
        arena: arena::scenario_shapes(&scenario),
        path: points,
        labels: Vec::new(),
        robot_radius: sim::robot::ROBOT_RADIUS,
    };
    plot::draw_trajectory(path, &data)
}
