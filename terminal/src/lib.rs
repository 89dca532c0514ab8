//! What the server, worker and CLI binaries do alike with their command line and standard
//! error: every flag that takes a value takes a negative number too, `RUST_LOG` sets the log
//! levels as `Targets`, and log lines are coloured only on a terminal, never when `NO_COLOR` is
//! set. Nothing here parses a flag of its own or writes.

use std::io::IsTerminal;

/// `command` with every flag that takes a value, in it and in all its subcommands, taking
/// negative numbers (`--first-seed -1`; without this clap reads `-1` as an unknown flag). A list
/// flag whose value can start with a minus sign (`--saliences -0.3,0.5`) is not a number to clap
/// and also needs `allow_hyphen_values`.
pub fn accept_negative_numbers(command: clap::Command) -> clap::Command {
    command
        .allow_negative_numbers(true)
        .mut_subcommands(accept_negative_numbers)
}

/// Parses the command line of `Cli` with [`accept_negative_numbers`]; exits as clap does on a
/// usage error (code 2), on `--help` and on `--version`.
pub fn parse_command_line<Cli: clap::Parser>() -> Cli {
    let matches = accept_negative_numbers(Cli::command()).get_matches();
    Cli::from_arg_matches(&matches).unwrap_or_else(|error| error.exit())
}

/// The log levels `RUST_LOG` sets: a default level and `target=level` directives, as in
/// `info` or `warn,evolve_worker=debug`; `default` for every target when it is unset or
/// malformed.
pub fn log_levels(default: tracing::Level) -> tracing_subscriber::filter::Targets {
    std::env::var("RUST_LOG")
        .ok()
        .and_then(|levels| levels.parse().ok())
        .unwrap_or_else(|| tracing_subscriber::filter::Targets::new().with_default(default))
}

/// Whether log lines on standard error get ANSI colours: only when it is a terminal, and not
/// when `NO_COLOR` is set to anything but the empty string (no-color.org).
pub fn colour_logs() -> bool {
    colour(
        std::io::stderr().is_terminal(),
        std::env::var_os("NO_COLOR").as_deref(),
    )
}

/// The rule of [`colour_logs`] for a stream that is or is not a terminal.
fn colour(terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    terminal && no_color.is_none_or(|value| value.is_empty())
}

#[cfg(test)]
mod tests {
    use std::ffi::OsStr;

    use clap::{CommandFactory, FromArgMatches, Parser};

    use super::*;

    #[test]
    fn colour_only_on_a_terminal_without_no_color() {
        assert!(colour(true, None));
        assert!(colour(true, Some(OsStr::new(""))));
        assert!(!colour(true, Some(OsStr::new("1"))));
        assert!(!colour(false, None));
    }

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(subcommand)]
        command: Sub,
    }

    #[derive(Debug, clap::Subcommand)]
    enum Sub {
        Go {
            #[arg(long)]
            offset: f64,
            #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
            values: Vec<f64>,
        },
    }

    #[test]
    fn subcommands_take_negative_numbers() {
        let args = ["x", "go", "--offset", "-1.5", "--values", "-0.3,0.5"];
        assert!(
            Cli::try_parse_from(args).is_err(),
            "plain clap refuses -1.5"
        );
        let matches = accept_negative_numbers(Cli::command())
            .try_get_matches_from(args)
            .expect("negative values parse");
        let Sub::Go { offset, values } = Cli::from_arg_matches(&matches).expect("matches").command;
        assert_eq!(offset, -1.5);
        assert_eq!(values, [-0.3, 0.5]);
    }
}
