//! `evolve-cli`: the command line of evolve. This file is glue only: it parses the command line,
//! sets up logging, calls the library's `run` (one module per command) and turns any error into
//! a one-line message and exit code 1 (clap itself exits with 2 on a usage error).

use std::process::ExitCode;

use clap::Parser;
use evolve_cli::Command;
use terminal::{colour_logs, log_levels, parse_command_line};
use tracing_subscriber::{layer::SubscriberExt as _, util::SubscriberInitExt as _};

/// Evolutionary robotics with a basal ganglia action-selection model: replay evolved genomes,
/// run foraging trials, explore the basal ganglia, and manage runs on an evolve server.
#[derive(Debug, Parser)]
#[command(name = "evolve-cli", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Ends the process quietly on SIGPIPE when standard output or standard error is a pipe whose
/// reader has gone, so `evolve-cli ... | head` stops like other command-line tools instead of
/// failing on a closed standard output. A SIGPIPE from a network socket the server closed is
/// ignored instead: the write fails with EPIPE and the connection code reports what happened.
fn quiet_on_closed_pipe() {
    #[cfg(unix)]
    {
        extern "C" fn on_sigpipe(_: libc::c_int) {
            let mut streams = [1, 2].map(|fd| libc::pollfd {
                fd,
                events: 0,
                revents: 0,
            });
            // SAFETY: poll, signal and raise are async-signal-safe, and `streams` lives on this
            // stack for the call. On Linux a pipe's write end polls POLLERR once its reader has
            // closed it.
            unsafe {
                if libc::poll(streams.as_mut_ptr(), 2, 0) > 0
                    && streams.iter().any(|s| s.revents & libc::POLLERR != 0)
                {
                    libc::signal(libc::SIGPIPE, libc::SIG_DFL);
                    libc::raise(libc::SIGPIPE);
                }
            }
        }
        // SAFETY: called first thing in main, before any other thread exists; the handler only
        // makes async-signal-safe calls.
        unsafe {
            libc::signal(
                libc::SIGPIPE,
                on_sigpipe as extern "C" fn(libc::c_int) as libc::sighandler_t,
            );
        }
    }
}

fn main() -> ExitCode {
    quiet_on_closed_pipe();
    tracing_subscriber::registry()
        .with(log_levels(tracing::Level::WARN))
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(colour_logs()),
        )
        .init();
    // Every flag that takes a value takes a negative number (`--first-seed -1`).
    let cli: Cli = parse_command_line();
    match evolve_cli::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
