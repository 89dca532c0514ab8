//! Fitness trials as several commands use them: which trial scores a behaviour's genomes
//! (`evolve_worker::fitness_trial`, the workspace's one mapping from `evo::Behaviour` to
//! `sim::TrialBehaviour`, re-exported), a genome file read as a network, and a traced trial
//! drawn as its arena and the robot's path. Runs no trial itself.

use anyhow::Context;
use brain::Mlp;
use evo::{Behaviour, GenomeFile};
use sim::TrialReport;

use crate::{
    arena,
    plot::{self, TrajectoryData},
};

pub use evolve_worker::fitness_trial;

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
