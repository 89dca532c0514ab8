//! What the foraging commands and the pipeline share: where a foraging run's controllers come
//! from (genome files, the server's best genomes, or the defaults: forage's hand-designed
//! wall-seek and corner-seek networks, as `forage::ForagingConfig::reference` uses, and
//! cylinder-seek trained by backpropagation here), salience weights files, the run's
//! configuration, and the figures and tables a traced run writes. It runs no foraging trial
//! itself.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow, bail};
use brain::{Mlp, SalienceWeights};
use clap::Args;
use evo::{Behaviour, GenomeFile};
use evolve_worker::connect::{AccessArgs, ClientConfig};
use forage::{ForagingConfig, ForagingEvent, ForagingReport};

use crate::{
    arena,
    plot::{self, CircleShape, EthogramData, SalienceGpiData, TrajectoryData},
    remote,
};

/// The number of threads to use when none is given: the number of cores.
pub fn default_threads(threads: Option<usize>) -> usize {
    threads.unwrap_or_else(evolve_worker::cores)
}

/// Where the controllers of a foraging run come from.
#[derive(Debug, Args, Clone, Default)]
pub struct ControllerArgs {
    /// Wall-seek genome file (default: forage's hand-designed obstacle avoider).
    #[arg(long, value_name = "FILE")]
    pub wall_seek: Option<PathBuf>,
    /// Corner-seek genome file (default: forage's hand-designed wall follower).
    #[arg(long, value_name = "FILE")]
    pub corner_seek: Option<PathBuf>,
    /// Cylinder-seek genome file (default: the network trained by backpropagation here, as
    /// `plot training --genome-out FILE` writes it).
    #[arg(long, value_name = "FILE")]
    pub cylinder_seek: Option<PathBuf>,
    /// Fetch the best wall-seek, corner-seek and cylinder-seek genomes from this server (files
    /// given above take precedence).
    #[arg(long, value_name = "URL")]
    pub server: Option<String>,
    /// Token and TLS settings for --server.
    #[command(flatten)]
    pub access: AccessArgs,
    /// Simulated seconds per run.
    #[arg(long, default_value_t = forage::DEFAULT_DURATION_SECONDS)]
    pub duration: f64,
}

/// The controllers chosen for a run, with where each came from.
#[derive(Debug, Clone)]
pub struct Controllers {
    /// The wall-seek network.
    pub wall_seek: Mlp,
    /// The corner-seek network.
    pub corner_seek: Mlp,
    /// The cylinder-seek network.
    pub cylinder_seek: Mlp,
    /// One line per controller: its name and source.
    pub sources: Vec<String>,
}

fn client_config(args: &ControllerArgs, server: &str) -> anyhow::Result<ClientConfig> {
    Ok(args.access.to_config(server)?)
}

fn describe(file: &GenomeFile) -> String {
    let mut parts = Vec::new();
    if let Some(run) = file.run_id {
        parts.push(format!("run {run}"));
    }
    if let Some(generation) = file.generation {
        parts.push(format!("generation {generation}"));
    }
    if let Some(fitness) = file.fitness {
        parts.push(format!("fitness {fitness:.3}"));
    }
    parts.join(", ")
}

/// Resolves the controllers: files first, then the server (if given), then the defaults.
pub fn load_controllers(args: &ControllerArgs) -> anyhow::Result<Controllers> {
    let config = args
        .server
        .as_deref()
        .map(|s| client_config(args, s))
        .transpose()?;
    let runtime = match config {
        Some(_) => Some(remote::runtime()?),
        None => None,
    };
    let mut sources = Vec::new();
    let mut pick = |behaviour: Behaviour,
                    file: &Option<PathBuf>,
                    default: &dyn Fn() -> (Mlp, String)|
     -> anyhow::Result<Mlp> {
        if let Some(path) = file {
            let genome = GenomeFile::read_expecting(path, behaviour)?;
            sources.push(format!("{behaviour}: {}", path.display()));
            return Mlp::from_weights(&genome.weights)
                .with_context(|| format!("{} is not a 6-5-2 network", path.display()));
        }
        if let (Some(config), Some(runtime)) = (&config, &runtime) {
            match runtime.block_on(remote::fetch_best(config, behaviour, None))? {
                Some(genome) => {
                    sources.push(format!(
                        "{behaviour}: best genome on {} ({})",
                        config.server,
                        describe(&genome)
                    ));
                    return Mlp::from_weights(&genome.weights).with_context(|| {
                        format!(
                            "the {behaviour} genome from {} is not a network",
                            config.server
                        )
                    });
                }
                None => eprintln!(
                    "note: {} has no {behaviour} genome yet; using the default",
                    config.server
                ),
            }
        }
        let (mlp, source) = default();
        sources.push(format!("{behaviour}: {source}"));
        Ok(mlp)
    };
    let wall_seek = pick(Behaviour::WallSeek, &args.wall_seek, &|| {
        (
            forage::reference_controllers::wall_avoider(),
            "hand-designed obstacle avoider".into(),
        )
    })?;
    let corner_seek = pick(Behaviour::CornerSeek, &args.corner_seek, &|| {
        (
            forage::reference_controllers::wall_follower(),
            "hand-designed wall follower".into(),
        )
    })?;
    let cylinder_seek = pick(Behaviour::CylinderSeek, &args.cylinder_seek, &|| {
        (
            brain::cylinder_seek::train_default().mlp,
            "trained by backpropagation (brain::cylinder_seek)".into(),
        )
    })?;
    Ok(Controllers {
        wall_seek,
        corner_seek,
        cylinder_seek,
        sources,
    })
}

/// Reads salience weights from a genome file of behaviour salience or from brain's salience
/// weights JSON.
pub fn read_salience_weights(path: &Path) -> anyhow::Result<SalienceWeights> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read salience weights {}", path.display()))?;
    let origin = path.display().to_string();
    match GenomeFile::from_json(&text, &origin) {
        Ok(file) if file.behaviour == Behaviour::Salience => {
            Ok(SalienceWeights::from_genome(&file.weights)
                .with_context(|| format!("salience weights {origin}"))?)
        }
        Ok(file) => bail!(
            "{origin} holds a {} genome, not salience weights",
            file.behaviour
        ),
        Err(genome_error) => SalienceWeights::from_json(&text).map_err(|weights_error| {
            anyhow!(
                "{origin} is neither a salience genome file ({genome_error}) nor salience \
                 weights JSON ({weights_error})"
            )
        }),
    }
}

/// Checks a duration flag.
pub fn check_duration(duration: f64) -> anyhow::Result<()> {
    if !(duration.is_finite() && duration > 0.0) {
        bail!("--duration must be a positive number of seconds, got {duration}");
    }
    Ok(())
}

/// A foraging configuration with the given controllers, weights, seed and duration.
pub fn config_for(
    controllers: &Controllers,
    weights: SalienceWeights,
    seed: u64,
    duration: f64,
) -> ForagingConfig {
    let mut config = ForagingConfig::new(
        controllers.wall_seek.clone(),
        controllers.corner_seek.clone(),
        controllers.cylinder_seek.clone(),
    );
    config.salience = weights;
    config.seed = seed;
    config.duration_seconds = duration;
    config
}

/// Where the gripper last put each cylinder down (deposit or release), for the cylinders that
/// are not held at the end. Pushed cylinders are not tracked by the report, so a cylinder never
/// put down is drawn only at its start.
fn placed_cylinders(config: &ForagingConfig, report: &ForagingReport) -> Vec<CircleShape> {
    config
        .scenario
        .cylinders
        .iter()
        .enumerate()
        .filter_map(|(index, cylinder)| {
            let last = report
                .events
                .iter()
                .rev()
                .find(|e| e.event.cylinder() == index)?;
            match last.event {
                ForagingEvent::Pickup { .. } => None,
                ForagingEvent::Deposit { position, .. }
                | ForagingEvent::ReleaseElsewhere { position, .. } => Some(CircleShape {
                    center: (position[0], position[1]),
                    radius: cylinder.radius,
                }),
            }
        })
        .collect()
}

/// The names of the files [`write_outputs`] writes.
pub const OUTPUT_FILES: [&str; 6] = [
    "ethogram.png",
    "salience.png",
    "trajectory.png",
    "table1.md",
    "table1.csv",
    "trace.csv",
];

/// Writes every output of a traced run into `dir`: the three figures, Table 1 (Markdown and
/// CSV) and the trace CSV. `label` heads the figure titles (e.g. "hand-picked weights").
pub fn write_outputs(
    dir: &Path,
    label: &str,
    config: &ForagingConfig,
    report: &ForagingReport,
) -> anyhow::Result<()> {
    let trace = report
        .trace
        .as_ref()
        .ok_or_else(|| anyhow!("the foraging run was not traced"))?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let times: Vec<f64> = trace.iter().map(|s| s.time).collect();
    let heading = format!(
        "{label}, seed {}: {} of 4 cylinders deposited in {:.0} s",
        report.seed, report.cylinders_deposited, report.duration_seconds
    );
    plot::draw_ethogram(
        &dir.join("ethogram.png"),
        &EthogramData {
            title: format!("Ethogram: {heading}"),
            times: times.clone(),
            selected: trace.iter().map(|s| s.selected).collect(),
            fear: trace.iter().map(|s| s.fear).collect(),
            hunger: trace.iter().map(|s| s.hunger).collect(),
        },
    )?;
    plot::draw_salience_gpi(
        &dir.join("salience.png"),
        &SalienceGpiData {
            title: format!("Salience and GPi output per channel: {heading}"),
            times,
            saliences: trace.iter().map(|s| s.saliences.to_vec()).collect(),
            gpi: trace.iter().map(|s| s.gpi.to_vec()).collect(),
            threshold: Some(config.selection.on),
        },
    )?;
    let mut shapes = arena::scenario_shapes(&config.scenario);
    shapes.placed_cylinders = placed_cylinders(config, report);
    plot::draw_trajectory(
        &dir.join("trajectory.png"),
        &TrajectoryData {
            title: format!("Trajectory by behaviour: {heading}"),
            arena: shapes,
            path: trace.iter().map(|s| (s.x, s.y)).collect(),
            labels: trace.iter().map(|s| s.selected).collect(),
            robot_radius: sim::robot::ROBOT_RADIUS,
        },
    )?;
    let write = |name: &str, text: String| crate::output::write_file(&dir.join(name), text);
    write("table1.md", report.table1.to_markdown())?;
    write("table1.csv", report.table1.to_csv())?;
    write("trace.csv", forage::trace_to_csv(trace))?;
    Ok(())
}
