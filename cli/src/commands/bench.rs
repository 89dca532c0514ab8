//! `evolve-cli bench`: the cost of a 20-second fitness trial with the world's fast stepping
//! (rapier's pipeline skipped while nothing can touch the robot), with its full stepping (the
//! pipeline every control step), in a batch of trials stepped together (`--batch`, the full
//! stepping's results bit for bit), and of a bare rapier2d loop with the same bodies and rays
//! (`sim::bench::bare_rapier_loop`), measured side by side in one run, and rapier's floor under
//! them: robots sliding along a wall with nothing else to do (`sim::bench::contact_floor`).
//!
//! Meant for `cargo run --release -p evolve-cli -- bench`. The trials drive forage's hand-made
//! reference controllers (an obstacle avoider for wall-seek, a wall follower for corner-seek), so
//! the robot meets walls as an evolved genome would; a foraging run of the same length (forage's
//! reference controller) is timed with both steppings too. The kinds of run are interleaved, one
//! of each per round, so a busy machine slows them alike and the ratios stay fair. Both the elapsed
//! time and the thread's CPU time are measured; the ratios, the microseconds per step and the
//! real-time factor use the CPU time, which a loaded machine (other processes on the same cores)
//! does not inflate.

use std::{hint::black_box, time::Instant};

use anyhow::bail;
use clap::Args;
use sim::{Scenario, Stepping, TrialBehaviour, TrialOptions};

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
    /// Trials stepped side by side in one world for the batched rows (`sim::run_trials_batched`).
    #[arg(long, default_value_t = 8)]
    pub batch: u32,
}

/// Seconds per run of each kind, indexed by arena (0 = wall-seek, 1 = corner-seek; foraging has
/// no bare loop).
#[derive(Debug, Default, Clone, Copy)]
struct Timings {
    fast: [f64; 2],
    full: [f64; 2],
    /// Per trial: a batch's time over its size.
    batched: [f64; 2],
    bare: [f64; 2],
    foraging: [f64; 2],
    /// Per robot-step of `sim::bench::contact_floor`: one robot alone (0), a batch's worth (1).
    floor: [f64; 2],
}

/// Elapsed and on-CPU time of one piece of work.
#[derive(Debug, Default, Clone, Copy)]
struct Measured {
    elapsed: f64,
    cpu: f64,
}

impl Measured {
    /// The share of one of `count` pieces of work measured together.
    fn each_of(self, count: u32) -> Measured {
        Measured {
            elapsed: self.elapsed / f64::from(count),
            cpu: self.cpu / f64::from(count),
        }
    }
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
    if args.trials == 0 || args.steps == 0 || args.batch == 0 {
        bail!("--trials, --steps and --batch must be positive");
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
    let options = |stepping| TrialOptions {
        control_steps: args.steps,
        stepping,
        ..TrialOptions::default()
    };
    let (fast_options, full_options) = (options(Stepping::Fast), options(Stepping::Full));
    let simulated_seconds = f64::from(args.steps) / 150.0;
    let arenas = [
        (TrialBehaviour::WallSeek, &wall_seek, Scenario::wall_seek()),
        (
            TrialBehaviour::CornerSeek,
            &corner_seek,
            Scenario::corner_seek(),
        ),
    ];
    // Warm-up (caches, allocator), a check that the trials run at all, and the share of steps
    // the fast stepping hands to rapier's pipeline.
    let mut engine_share = [0.0; 2];
    for (slot, (behaviour, controller, arena)) in arenas.iter().enumerate() {
        sim::run_trial(*behaviour, controller, 0, &full_options)?;
        black_box(sim::bench::bare_rapier_loop(arena, args.steps, 0));
        let report = sim::run_trial(*behaviour, controller, 0, &fast_options)?;
        engine_share[slot] = report.engine_steps as f64 / f64::from(report.steps.max(1));
    }

    let mut elapsed = Timings::default();
    let mut cpu = Timings::default();
    let mut add = |slot: fn(&mut Timings) -> &mut [f64; 2], arena: usize, measured: Measured| {
        slot(&mut elapsed)[arena] += measured.elapsed;
        slot(&mut cpu)[arena] += measured.cpu;
    };
    // A foraging run of the same length with the reference controller (its cylinder-seek
    // network is trained once, here, outside the timing).
    let foraging_reference = forage::ForagingConfig {
        duration_seconds: simulated_seconds,
        ..forage::ForagingConfig::reference()
    };
    let mut collisions = [0u64; 2];
    let mut contact_steps = [0u64; 2];
    for round in 0..args.trials {
        let seed = evo::derive_seed(2007, &[u64::from(round)]);
        for (slot, robots) in [1, args.batch].into_iter().enumerate() {
            let measured = time(|| sim::bench::contact_floor(robots, args.steps));
            add(|t| &mut t.floor, slot, measured.each_of(robots));
        }
        for (slot, stepping) in [Stepping::Fast, Stepping::Full].into_iter().enumerate() {
            let config = forage::ForagingConfig {
                seed,
                stepping,
                ..foraging_reference.clone()
            };
            add(
                |t| &mut t.foraging,
                slot,
                time(|| forage::run_foraging(&config)),
            );
        }
        for (slot, (behaviour, controller, arena)) in arenas.iter().enumerate() {
            let mut report = None;
            add(
                |t| &mut t.fast,
                slot,
                time(|| report = Some(sim::run_trial(*behaviour, controller, seed, &fast_options))),
            );
            if let Some(Ok(report)) = report {
                collisions[slot] += u64::from(report.collisions);
                contact_steps[slot] += u64::from(report.collision_steps);
            }
            add(
                |t| &mut t.full,
                slot,
                time(|| sim::run_trial(*behaviour, controller, seed, &full_options)),
            );
            add(
                |t| &mut t.bare,
                slot,
                time(|| sim::bench::bare_rapier_loop(arena, args.steps, seed)),
            );
            let seeds: Vec<u64> = (0..args.batch)
                .map(|k| evo::derive_seed(seed, &[u64::from(k)]))
                .collect();
            let trials: Vec<(&brain::mlp::Mlp, u64)> =
                seeds.iter().map(|&seed| (*controller, seed)).collect();
            let measured = time(|| sim::run_trials_batched(*behaviour, &trials, &full_options));
            add(|t| &mut t.batched, slot, measured.each_of(args.batch));
        }
    }
    let n = f64::from(args.trials);
    let simulated = simulated_seconds;
    let ms = |seconds: f64| seconds / n * 1e3;
    let us_per_step = |seconds: f64| seconds / n / f64::from(args.steps) * 1e6;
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
        "{:<31} {:>10} {:>10} {:>10} {:>11} {:>16}",
        "", "ms elapsed", "ms on CPU", "us/step", "x bare loop", "x real time/core"
    );
    type Pick = fn(&Timings) -> [f64; 2];
    let batched_kind = format!("trials, batched by {}", args.batch);
    let kinds: [(&str, Pick); 4] = [
        ("trial, fast stepping", |t: &Timings| t.fast),
        ("trial, full stepping", |t: &Timings| t.full),
        (&batched_kind, |t: &Timings| t.batched),
        ("bare rapier loop", |t: &Timings| t.bare),
    ];
    for (slot, name) in ["wall-seek", "corner-seek"].iter().enumerate() {
        for (kind, of) in kinds {
            let seconds = of(&cpu)[slot];
            println!(
                "{:<31} {:>10.3} {:>10.3} {:>10.3} {:>11.2} {:>16.0}",
                format!("{name} {kind}"),
                ms(of(&elapsed)[slot]),
                ms(seconds),
                us_per_step(seconds),
                seconds / cpu.bare[slot],
                simulated / (seconds / n)
            );
        }
    }
    for (slot, kind) in ["fast", "full"].iter().enumerate() {
        let seconds = cpu.foraging[slot];
        println!(
            "{:<31} {:>10.3} {:>10.3} {:>10.3} {:>11} {:>16.0}",
            format!("foraging run, {kind} stepping"),
            ms(elapsed.foraging[slot]),
            ms(seconds),
            us_per_step(seconds),
            "-",
            simulated / (seconds / n)
        );
    }
    // The targets, on CPU time, for the fast stepping and for the batch (whose results are the
    // full stepping's, bit for bit).
    for (path, of) in [
        ("fast stepping", cpu.fast),
        ("batched, = full stepping", cpu.batched),
    ] {
        let worst_ratio = (0..2)
            .map(|slot| of[slot] / cpu.bare[slot])
            .fold(0.0, f64::max);
        let slowest = of.iter().copied().fold(0.0, f64::max) / n;
        println!(
            "targets ({path}): <= 0.5x the bare loop: {} (worst {:.2}x); <= 1 ms per 20-s \
             trial: {} (slowest {:.3} ms per {:.1} s)",
            if worst_ratio <= 0.5 { "met" } else { "NOT met" },
            worst_ratio,
            if slowest * 20.0 / simulated <= 1e-3 {
                "met"
            } else {
                "NOT met"
            },
            slowest * 1e3,
            simulated
        );
    }
    // The floor: what rapier's pipeline costs per robot-step while a robot touches a wall, so
    // what the steps in contact cost at the least while rapier resolves every contact. A world
    // of `batch` robots shares its fixed work; what each robot adds beyond it (the marginal
    // cost) bounds a trial from below at any batch size.
    let corner_contact_steps = contact_steps[1] as f64 / n;
    let floor_alone = cpu.floor[0] / n / f64::from(args.steps);
    let floor_batched = cpu.floor[1] / n / f64::from(args.steps);
    let batch = f64::from(args.batch);
    let marginal = if args.batch > 1 {
        (floor_batched * batch - floor_alone) / (batch - 1.0)
    } else {
        floor_alone
    };
    println!(
        "rapier's floor, robots sliding along a wall (sim::bench::contact_floor): {:.3} us per \
         step alone, {:.3} us per robot-step {} in one world, {:.3} us per step each robot adds",
        floor_alone * 1e6,
        floor_batched * 1e6,
        args.batch,
        marginal * 1e6,
    );
    println!(
        "so corner-seek's {:.0} steps in contact per trial cost at least {:.3} ms alone, {:.3} ms \
         batched by {}, {:.3} ms at any batch size",
        corner_contact_steps,
        floor_alone * corner_contact_steps * 1e3,
        floor_batched * corner_contact_steps * 1e3,
        args.batch,
        marginal * corner_contact_steps * 1e3,
    );
    println!(
        "steps the fast stepping hands to rapier's pipeline: wall-seek {:.1} %, corner-seek {:.1} %",
        engine_share[0] * 100.0,
        engine_share[1] * 100.0
    );
    // The pipeline must step while the robot touches a wall: a collision that lasts (a robot
    // sliding along a wall) keeps it stepping, so the steps in contact explain the share above.
    println!(
        "collisions begun per trial: wall-seek {:.1}, corner-seek {:.1}; steps in contact per \
         trial: wall-seek {:.0}, corner-seek {:.0} of {}",
        collisions[0] as f64 / n,
        collisions[1] as f64 / n,
        contact_steps[0] as f64 / n,
        contact_steps[1] as f64 / n,
        args.steps
    );
    Ok(())
}
