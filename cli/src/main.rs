//! `evolve-cli`: the command line of evolve. This file is glue only: it parses the command line,
//! sets up logging, dispatches to one module per command and turns any error into a one-line
//! message and exit code 1 (clap itself exits with 2 on a usage error).

mod arena;
mod bench;
mod bg;
mod compare;
mod foraging;
mod pipeline;
mod plot;
mod remote;
mod replay;
mod robust;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Evolutionary robotics with a basal ganglia action-selection model: replay evolved genomes,
/// run foraging trials, explore the basal ganglia, and manage runs on an evolve server.
#[derive(Debug, Parser)]
#[command(name = "evolve-cli", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Replay one fitness trial of a genome file; print the report, optionally draw the path.
    Replay(replay::ReplayArgs),
    /// Time fitness trials against a bare rapier2d loop (use a release build).
    Bench(bench::BenchArgs),
    /// Run the basal ganglia model alone on fixed saliences (or `bg sweep` for the selection map).
    Bg(bg::BgArgs),
    /// Run a foraging trial through the basal ganglia loop and write its figures and tables
    /// (or `forage compare` two salience weight sets on held-out seeds).
    Forage(Box<foraging::ForageArgs>),
    /// Fetch the best genome of a behaviour from the server, as a genome file.
    FetchBest(remote::FetchBestArgs),
    /// Show the server's runs, live workers and evaluation rate.
    Status(remote::ConnectionArgs),
    /// Follow every run's progress live until all have finished (or Ctrl-C).
    Watch(remote::ConnectionArgs),
    /// Create or list runs on the server.
    #[command(subcommand)]
    Runs(remote::RunsAction),
    /// Draw figures from the server's data.
    #[command(subcommand)]
    Plot(remote::PlotAction),
    /// Run the whole pipeline on this machine: an embedded coordinator, local workers, every
    /// stage, every figure and table. Started again on the same folder, it continues.
    Pipeline(pipeline::PipelineArgs),
    /// A worker process of the pipeline (started by `pipeline`; stops when its stdin closes).
    #[command(hide = true)]
    LocalWorker(pipeline::LocalWorkerArgs),
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Replay(args) => replay::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Bg(args) => bg::run(args),
        Command::Forage(args) => foraging::run(*args),
        Command::FetchBest(args) => remote::fetch_best_command(args),
        Command::Status(args) => remote::status_command(args),
        Command::Watch(args) => remote::watch_command(args),
        Command::Runs(action) => remote::runs_command(action),
        Command::Plot(action) => remote::plot_command(action),
        Command::Pipeline(args) => pipeline::run(args),
        Command::LocalWorker(args) => pipeline::run_local_worker(args),
    }
}

/// Restores the default SIGPIPE action, so `evolve-cli ... | head` ends quietly like other
/// command-line tools instead of failing on a closed standard output.
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any other thread exists; it only resets the
    // disposition of one signal to its default.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    default_sigpipe();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
