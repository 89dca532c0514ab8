//! Cylinder-seek search benchmark (not a test): how fast the trained cylinder-seek network alone
//! finds a cylinder in the foraging arena, for the default "nothing near" target and variants of
//! it — the one target of `brain::cylinder_seek`'s patterns that its rules leave as a number
//! (rule 1: sweep the arena on an arc when nothing is near). No foraging run, no basal ganglia
//! and no other behaviour: only the network, the physics and forage's perception.
//!
//! ```text
//! cargo run --release -p evolve-bench --bin cylinder_seek_search [-- --starts 60 --seconds 60]
//! ```
//!
//! For each variant the 15 patterns are trained with the default options (pattern 1's targets
//! replaced), then the network drives from `--starts` start poses (half drawn as a foraging
//! trial draws its start, seeds from 9 000 000; half in a corner facing out, where the robot is
//! after a deposit) in the foraging arena, until cylinder-detect fires with a cylinder in the
//! gripper's reach (the moment the foraging loop hands over to cylinder-pickup) or `--seconds`
//! pass. Printed per variant: the share of starts that found a cylinder, the median and mean
//! time to it (a start that found none counts the whole duration), and the trained network's
//! wheel speeds with nothing near.

use anyhow::{Context, Result, bail};
use brain::backprop::train;
use brain::body::binary_inputs;
use brain::{GripperCommand, Mlp, cylinder_seek};
use forage::perception::Perception;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::robot::{GRIPPER_REACH, GRIPPER_TOLERANCE};
use sim::{Pose, Scenario, World};

/// "Nothing near" targets (left, right): straight ahead, the default arc, and arcs either side.
const VARIANTS: [[f64; 2]; 11] = [
    [0.84, 0.84],
    [0.84, 0.80],
    [0.84, 0.78],
    [0.84, 0.76],
    [0.84, 0.75],
    [0.84, 0.74],
    [0.84, 0.73],
    [0.84, 0.72],
    [0.84, 0.70],
    [0.84, 0.68],
    [0.84, 0.62],
];

fn a_cylinder_in_reach(world: &World) -> bool {
    let pose = world.pose();
    let (sin, cos) = pose.heading.sin_cos();
    world.cylinders().iter().any(|cylinder| {
        let dx = cylinder.position[0] - pose.x;
        let dy = cylinder.position[1] - pose.y;
        let local = [cos * dx + sin * dy, -sin * dx + cos * dy];
        (local[0] - GRIPPER_REACH).hypot(local[1]) <= GRIPPER_TOLERANCE
    })
}

/// Seconds until the network, from `start`, holds a cylinder where the pickup takes over; None
/// if it does not within `seconds`.
fn time_to_cylinder(mlp: &Mlp, start: Pose, seed: u64, seconds: f64) -> Option<f64> {
    let perception = Perception::default();
    let mut world = World::with_start_pose(&Scenario::foraging(), start, seed);
    while world.time() < seconds {
        let readings = world.ir_readings();
        if perception.cylinder_pattern(&readings) && a_cylinder_in_reach(&world) {
            return Some(world.time());
        }
        world.step(
            mlp.motor_command(&binary_inputs(&readings)),
            GripperCommand::default(),
        );
    }
    None
}

/// Half the starts as a foraging trial draws them, half in a corner facing out of it.
fn starts(count: usize) -> Result<Vec<(Pose, u64)>> {
    let scenario = Scenario::foraging();
    let mut poses = Vec::with_capacity(count);
    for i in 0..count {
        let seed = 9_000_000 + i as u64;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pose = if i % 2 == 0 {
            scenario.draw_start_pose(&mut rng)?
        } else {
            let [x, y] = scenario.corners()[(i / 2) % 4];
            let inward = (0.5 - y).atan2(0.5 - x);
            let (cx, cy) = (x + 0.06 * inward.cos(), y + 0.06 * inward.sin());
            Pose::new(cx, cy, inward + rng.random_range(-0.8..0.8))
        };
        poses.push((pose, seed));
    }
    Ok(poses)
}

fn main() -> Result<()> {
    let mut count = 60usize;
    let mut seconds = 60.0f64;
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let value = args
            .next()
            .with_context(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--starts" => count = value.parse().context("--starts needs a whole number")?,
            "--seconds" => seconds = value.parse().context("--seconds needs a number")?,
            other => bail!("unknown flag {other}"),
        }
    }
    let starts = starts(count)?;
    println!("| nothing-near targets | speeds (units) | found | median s | mean s |");
    println!("|---|---|---:|---:|---:|");
    for targets in VARIANTS {
        let mut patterns = cylinder_seek::patterns();
        patterns[0].targets = targets;
        let report = train(&patterns, &cylinder_seek::default_options())?;
        if !report.converged {
            println!("| {targets:?} | did not train | | | |");
            continue;
        }
        let blind = report.mlp.motor_command(&[0.0; 6]);
        let mut times: Vec<f64> = starts
            .iter()
            .map(|&(pose, seed)| {
                time_to_cylinder(&report.mlp, pose, seed, seconds).unwrap_or(seconds)
            })
            .collect();
        let found = times.iter().filter(|&&t| t < seconds).count();
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        let marker = if targets == cylinder_seek::patterns()[0].targets {
            " (default)"
        } else {
            ""
        };
        println!(
            "| {:.2}, {:.2}{marker} | {:.1}, {:.1} | {found}/{} | {median:.1} | {mean:.1} |",
            targets[0],
            targets[1],
            blind.left,
            blind.right,
            starts.len()
        );
    }
    Ok(())
}
