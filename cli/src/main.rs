//! `evolve-cli`: the command line of evolve. This file is glue only: it parses the command line,
//! sets up logging, calls the library's `run` (one module per command) and turns any error into
//! a one-line message and exit code 1 (clap itself exits with 2 on a usage error).

use std::process::ExitCode;

use clap::Parser;
use evolve_cli::Command;

/// Evolutionary robotics with a basal ganglia action-selection model: replay evolved genomes,
/// run foraging trials, explore the basal ganglia, and manage runs on an evolve server.
#[derive(Debug, Parser)]
#[command(name = "evolve-cli", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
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
    match evolve_cli::run(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
