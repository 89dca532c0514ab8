//! `evolve-cli plot fitness` and `plot training`: best and mean fitness per generation of a run,
//! fetched from the server (Figures 3 and 4), and cylinder-seek trained by backpropagation here
//! with its error curve (Figure 5), optionally written as a genome file.

use std::path::PathBuf;

use anyhow::{anyhow, bail};
use clap::{Args, Subcommand};
use evo::{Behaviour, GenomeFile, RunId};
use evolve_worker::connect::ClientArgs;

use crate::{
    plot::{self, GenerationPoint},
    remote::{client_config, fitness_history, list_runs, runtime},
    wire::{self, behaviour_name, behaviour_to_proto},
};

/// `plot` sub-actions.
#[derive(Debug, Subcommand)]
pub enum PlotAction {
    /// Best and mean fitness per generation of a run (the paper's Figures 3 and 4).
    Fitness(PlotFitnessArgs),
    /// Train cylinder-seek by backpropagation here and draw the error curve (Figure 5).
    Training(PlotTrainingArgs),
}

/// Flags of `plot training`.
#[derive(Debug, Args)]
pub struct PlotTrainingArgs {
    /// The PNG file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the trained network as a cylinder-seek genome file.
    #[arg(long, value_name = "FILE")]
    pub genome_out: Option<PathBuf>,
}

/// Flags of `plot fitness`.
#[derive(Debug, Args)]
pub struct PlotFitnessArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// Plot the newest run of this behaviour (unless --run is given).
    #[arg(long, required_unless_present = "run")]
    pub behaviour: Option<Behaviour>,
    /// Plot this run.
    #[arg(long)]
    pub run: Option<i64>,
    /// The PNG file to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// Entry point of `plot`.
pub fn run(action: PlotAction) -> anyhow::Result<()> {
    match action {
        PlotAction::Fitness(args) => fitness(args),
        PlotAction::Training(args) => training(args),
    }
}

fn fitness(args: PlotFitnessArgs) -> anyhow::Result<()> {
    let config = client_config(&args.client)?;
    let runtime = runtime()?;
    let run_id = match (args.run, args.behaviour) {
        (Some(run), _) => RunId(run),
        (None, Some(behaviour)) => {
            let runs = runtime.block_on(list_runs(&config))?;
            runs.iter()
                .filter(|r| {
                    r.parameters.unwrap_or_default().behaviour
                        == behaviour_to_proto(behaviour) as i32
                })
                .map(wire::run_id)
                .max()
                .ok_or_else(|| anyhow!("no {behaviour} run on {} yet", config.server))?
        }
        (None, None) => bail!("give --behaviour or --run"),
    };
    let (run, points) = runtime.block_on(fitness_history(&config, run_id))?;
    if points.is_empty() {
        bail!(
            "run {run_id} on {} has no completed generation yet",
            config.server
        );
    }
    let behaviour = behaviour_name(run.parameters.unwrap_or_default().behaviour);
    let title = format!(
        "{behaviour}: fitness per generation (run {run_id} {:?})",
        run.name
    );
    plot::draw_fitness_curve(&args.out, &title, &points)?;
    let last = points.last().copied().unwrap_or(GenerationPoint {
        generation: 0,
        best: 0.0,
        mean: 0.0,
    });
    println!(
        "run {run_id} ({behaviour}): {} generations, last best {:.3}, mean {:.3}; wrote {}",
        points.len(),
        last.best,
        last.mean,
        args.out.display()
    );
    Ok(())
}

/// Trains cylinder-seek by backpropagation (brain's deterministic default training, the same
/// network the server trains) and draws its error curve (Figure 5) to `path`.
fn training_figure(path: &std::path::Path) -> anyhow::Result<brain::TrainingReport> {
    let report = brain::cylinder_seek::train_default();
    let title = format!(
        "cylinder-seek backpropagation on {} patterns: error {:.4} after {} iterations",
        brain::cylinder_seek::PATTERN_COUNT,
        report.final_error(),
        report.iterations
    );
    plot::draw_error_curve(
        path,
        &title,
        &report.errors,
        Some(brain::cylinder_seek::TARGET_ERROR),
    )?;
    Ok(report)
}

fn training(args: PlotTrainingArgs) -> anyhow::Result<()> {
    let report = training_figure(&args.out)?;
    let target = brain::cylinder_seek::TARGET_ERROR;
    println!(
        "cylinder-seek: {} iterations, total error {:.5} ({}), wrote {}",
        report.iterations,
        report.final_error(),
        if report.converged {
            format!("below {target}")
        } else {
            "not converged".to_owned()
        },
        args.out.display()
    );
    if let Some(path) = &args.genome_out {
        let mut file = GenomeFile::new(Behaviour::CylinderSeek, report.mlp.weights().to_vec());
        file.fitness = None;
        file.note = Some(format!(
            "trained by backpropagation: {} iterations, total error {:.5}",
            report.iterations,
            report.final_error()
        ));
        crate::output::write_file(path, file.to_json() + "\n")?;
        println!("wrote the trained network to {}", path.display());
    }
    Ok(())
}
