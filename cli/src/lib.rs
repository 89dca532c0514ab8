//! The evolve command line as a library: [`Command`], one variant per command, and [`run`],
//! which hands it to that command's module. `main.rs` only parses the command line, sets up
//! logging and turns the outcome into an exit code.
//!
//! - `commands`: one module per command, its flags and its `run`; no command uses another.
//! - `remote`: one function per gRPC call to an evolve server, with the translation of its
//!   answer; `wire`: behaviours and run states to and from their wire values.
//! - `trials`: the fitness trial of a behaviour, genome files as networks, a trial's figure;
//!   `robust`: a run's best genomes replayed on held-out seeds (`fetch-best --reevaluate`).
//! - `foraging`: a foraging run's controllers, configuration and output files; `comparison`:
//!   two salience weight sets on the same seeds (`forage compare` and `pipeline`).
//! - `plot`: figures as PNG files from plain data; `arena`: an arena as the figures' shapes;
//!   `run_table`: the run table of `status` and `runs list`; `progress`: a run's progress as
//!   a line of text (`watch` and `pipeline` off a terminal).

mod arena;
mod commands;
mod comparison;
mod foraging;
mod output;
mod plot;
mod progress;
mod remote;
mod robust;
mod run_table;
mod trials;
mod wire;

/// What the library's tests (`cli/tests/unit/`) reach that the library does not export: the
/// library has no unit-test harness of its own.
#[doc(hidden)]
pub mod testing {
    pub use crate::{
        arena::{scenario_shapes, wall_polygon},
        commands::bg::{run_fixed, selection_map},
        output::write_file,
        plot::{
            comparison::mean_and_deviation,
            style::{CHANNEL_COLOURS, channel_colour, channel_name, padded_range},
            trajectory::runs as trajectory_runs,
        },
        progress::GenerationLines,
        remote::status_error,
        robust::{Candidate, rank_on_held_out_seeds, top_candidates},
        run_table::printable,
    };
    /// The figures.
    pub mod plot {
        pub use crate::plot::*;
    }
}

use clap::Subcommand;

/// The commands of `evolve-cli`.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Replay one fitness trial of a genome file; print the report, optionally draw the path.
    Replay(commands::replay::ReplayArgs),
    /// Time fitness trials against a bare rapier2d loop (use a release build).
    Bench(commands::bench::BenchArgs),
    /// Run the basal ganglia model alone on fixed saliences (or `bg sweep` for the selection map).
    Bg(commands::bg::BgArgs),
    /// Run a foraging trial through the basal ganglia loop and write its figures and tables
    /// (or `forage compare` two salience weight sets on held-out seeds).
    Forage(Box<commands::forage::ForageArgs>),
    /// Fetch the best genome of a behaviour from the server, as a genome file.
    FetchBest(commands::fetch_best::FetchBestArgs),
    /// Show the server's runs, live workers and evaluation rate.
    Status(remote::ConnectionArgs),
    /// Follow every run's progress live until all have finished (or Ctrl-C).
    Watch(remote::ConnectionArgs),
    /// Create or list runs on the server.
    #[command(subcommand)]
    Runs(commands::runs::RunsAction),
    /// Write every individual of every generation of a run (fitness, its trials' fitnesses and,
    /// with --genomes, its weights) as CSV or JSON lines, streamed from the server.
    Export(commands::export::ExportArgs),
    /// Draw figures from the server's data.
    #[command(subcommand)]
    Plot(commands::plot::PlotAction),
    /// Run the whole pipeline on this machine: an embedded coordinator, local workers, every
    /// stage, every figure and table. Started again on the same folder, it continues.
    Pipeline(commands::pipeline::PipelineArgs),
    /// A worker process of the pipeline (started by `pipeline`; stops when its stdin closes).
    #[command(hide = true)]
    LocalWorker(commands::local_worker::LocalWorkerArgs),
}

/// Runs one command to its end.
pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Replay(args) => commands::replay::run(args),
        Command::Bench(args) => commands::bench::run(args),
        Command::Bg(args) => commands::bg::run(args),
        Command::Forage(args) => commands::forage::run(*args),
        Command::FetchBest(args) => commands::fetch_best::run(args),
        Command::Status(args) => commands::status::run(args),
        Command::Watch(args) => commands::watch::run(args),
        Command::Runs(action) => commands::runs::run(action),
        Command::Export(args) => commands::export::run(args),
        Command::Plot(action) => commands::plot::run(action),
        Command::Pipeline(args) => commands::pipeline::run(args),
        Command::LocalWorker(args) => commands::local_worker::run(args),
    }
}
