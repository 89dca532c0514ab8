//! `evolve-cli bench`: the cost of a 20-second fitness trial against a bare rapier2d loop with the
//! same bodies and rays (`sim::bench::bare_rapier_loop`), measured side by side in one run.
//!
//! Meant for `cargo run --release -p evolve-cli -- bench`. The trials drive forage's hand-made
//! reference controllers (an obstacle avoider for wall-seek, a wall follower for corner-seek), so
//! the robot meets walls as an evolved genome would. The four kinds of run are interleaved, one of
//! each per round, so a busy machine slows them alike and the ratios stay fair. Both the elapsed
//! time and the thread's CPU time are measured; the ratios and the real-time factor use the CPU
//! time, which a loaded machine (other processes on the same cores) does not inflate.

use std::{hint::black_box, time::Instant};

use anyhow::bail;
use brain::Mlp;
use clap::Args;
use sim::{Scenario, TrialBehaviour, TrialOptions};

use crate::trials::read_mlp_genome;

/// Flags of `bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Trials of each kind to time (after one warm-up run of each).
    #[arg(long, default_value_t = 50)]
    pub trials: u32,
    /// Control steps per trial (3000 = 20 s).
    #[arg(long, default_value_t = sim::trial::DEFAULT_CONTROL_STEPS)]
    pub steps: u32,
    /// A wall-seek genome file to time instead of the reference obstacle avoider.
    #[arg(long)]
    pub wall_seek: Option<std::path::PathBuf>,
    /// A corner-seek genome file to time instead of the reference wall follower.
    #[arg(long)]
    pub corner_seek: Option<std::path::PathBuf>,
}

/// Seconds per run of each kind.
#[derive(Debug, Default, Clone, Copy)]
struct Timings {
    wall_seek: f64,
    corner_seek: f64,
    bare_wall_seek: f64,
    bare_corner_seek: f64,
}

/// Elapsed and on-CPU time of one piece of work.
#[derive(Debug, Default, Clone, Copy)]
struct Measured {
    elapsed: f64,
    cpu: f64,
}

/// CPU time this thread has used, seconds (the figure that holds on a loaded machine, where
/// elapsed time also counts the time other processes had the core).
fn thread_cpu_seconds() -> f64 {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `now` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is always available
    // on Linux.
    let status = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut now) };
    if status != 0 {
        return f64::NAN;
    }
    now.tv_sec as f64 + now.tv_nsec as f64 * 1e-9
}

fn time<T>(work: impl FnOnce() -> T) -> Measured {
    let cpu = thread_cpu_seconds();
    let start = Instant::now();
    black_box(work());
    Measured {
        elapsed: start.elapsed().as_secs_f64(),
        cpu: thread_cpu_seconds() - cpu,
    }
}

/// Entry point of `bench`.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if args.trials == 0 || args.steps == 0 {
        bail!("--trials and --steps must be positive");
    }
    let wall_seek = match &args.wall_seek {
        Some(path) => read_mlp_genome(path, evo::Behaviour::WallSeek)?,
        None => forage::reference_controllers::wall_avoider(),
    };
    let corner_seek = match &args.corner_seek {
        Some(path) => read_mlp_genome(path, evo::Behaviour::CornerSeek)?,
        None => forage::reference_controllers::wall_follower(),
    };
    if cfg!(debug_assertions) {
        eprintln!(
            "note: this is a debug build; run `cargo run --release -p evolve-cli -- bench` for \
             meaningful figures"
        );
    }
    let options = TrialOptions {
        control_steps: args.steps,
        ..TrialOptions::default()
    };
    let wall_arena = Scenario::wall_seek();
    let corner_arena = Scenario::corner_seek();
    let trial = |behaviour: TrialBehaviour, controller: &Mlp, seed: u64| {
        sim::run_trial(behaviour, controller, seed, &options)
    };
    // Warm-up (caches, allocator) and a check that the trials run at all.
    trial(TrialBehaviour::WallSeek, &wall_seek, 0)?;
    trial(TrialBehaviour::CornerSeek, &corner_seek, 0)?;
    black_box(sim::bench::bare_rapier_loop(&wall_arena, args.steps, 0));

    let mut elapsed = Timings::default();
    let mut cpu = Timings::default();
    let mut add = |slot: fn(&mut Timings) -> &mut f64, measured: Measured| {
        *slot(&mut elapsed) += measured.elapsed;
        *slot(&mut cpu) += measured.cpu;
    };
    let mut collisions = [0u64; 2];
    for round in 0..args.trials {
        let seed = evo::derive_seed(2007, &[u64::from(round)]);
        let mut report = None;
        add(
            |t| &mut t.wall_seek,
            time(|| report = Some(trial(TrialBehaviour::WallSeek, &wall_seek, seed))),
        );
        collisions[0] += report
            .and_then(Result::ok)
            .map_or(0, |r| u64::from(r.collisions));
        let mut report = None;
        add(
            |t| &mut t.corner_seek,
            time(|| report = Some(trial(TrialBehaviour::CornerSeek, &corner_seek, seed))),
        );
        collisions[1] += report
            .and_then(Result::ok)
            .map_or(0, |r| u64::from(r.collisions));
        add(
            |t| &mut t.bare_wall_seek,
            time(|| sim::bench::bare_rapier_loop(&wall_arena, args.steps, seed)),
        );
        add(
            |t| &mut t.bare_corner_seek,
            time(|| sim::bench::bare_rapier_loop(&corner_arena, args.steps, seed)),
        );
    }
    let n = f64::from(args.trials);
    let simulated = f64::from(args.steps) / 150.0;
    let ms = |seconds: f64| seconds / n * 1e3;
    println!(
        "{} runs of each, {} control steps = {:.1} simulated s per run ({} build)",
        args.trials,
        args.steps,
        simulated,
        if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        }
    );
    println!(
        "{:<29} {:>11} {:>11} {:>12} {:>17}",
        "", "ms elapsed", "ms on CPU", "x bare loop", "x real time/core"
    );
    type Pick = fn(&Timings) -> f64;
    let rows: [(&str, Pick, Option<Pick>); 4] = [
        (
            "wall-seek trial",
            |t: &Timings| t.wall_seek,
            Some(|t: &Timings| t.bare_wall_seek),
        ),
        (
            "corner-seek trial",
            |t: &Timings| t.corner_seek,
            Some(|t: &Timings| t.bare_corner_seek),
        ),
        (
            "bare rapier loop (wall-seek)",
            |t: &Timings| t.bare_wall_seek,
            None,
        ),
        (
            "bare rapier loop (corner)",
            |t: &Timings| t.bare_corner_seek,
            None,
        ),
    ];
    for (name, of, bare) in rows {
        let ratio = bare.map_or_else(|| "-".to_owned(), |b| format!("{:.2}", of(&cpu) / b(&cpu)));
        println!(
            "{name:<29} {:>11.3} {:>11.3} {ratio:>12} {:>17.0}",
            ms(of(&elapsed)),
            ms(of(&cpu)),
            simulated / (of(&cpu) / n)
        );
    }
    let worst_ratio =
        (cpu.wall_seek / cpu.bare_wall_seek).max(cpu.corner_seek / cpu.bare_corner_seek);
    let slowest = cpu.wall_seek.max(cpu.corner_seek) / n;
    println!(
        "targets (on CPU time): <= 1.3x the bare loop: {} (worst {:.2}x); >= 2000x real time per \
         core: {} (slowest {:.0}x)",
        if worst_ratio <= 1.3 { "met" } else { "NOT met" },
        worst_ratio,
        if simulated / slowest >= 2000.0 {
            "met"
        } else {
            "NOT met"
        },
        simulated / slowest
    );
    println!(
        "collisions per trial: wall-seek {:.1}, corner-seek {:.1}",
        collisions[0] as f64 / n,
        collisions[1] as f64 / n
    );
    Ok(())
}
