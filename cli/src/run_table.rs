//! The run table that `status` and `runs list` print, and the fitness text it and `watch` show.

use proto::v1 as pb;

use crate::wire::{behaviour_name, run_state_name};

/// A fitness with three decimals, or a dash when there is none yet.
pub fn fitness_text(value: Option<f64>) -> String {
    value.map_or_else(|| "-".to_owned(), |v| format!("{v:.3}"))
}

/// Prints the run table: id, name, behaviour, state, generation of budget, best and mean
/// fitness; "(no runs)" when there are none.
pub fn print_runs(runs: &[pb::Run]) {
    println!(
        "{:>4}  {:<22} {:<16} {:<9} {:>11} {:>12} {:>12}",
        "id", "name", "behaviour", "state", "generation", "best", "mean"
    );
    for run in runs {
        let parameters = run.parameters.unwrap_or_default();
        println!(
            "{:>4}  {:<22} {:<16} {:<9} {:>11} {:>12} {:>12}",
            run.run_id,
            printable(&run.name),
            behaviour_name(parameters.behaviour),
            run_state_name(run.state),
            if run.selection_round {
                "selection".to_owned()
            } else {
                format!("{}/{}", run.generation, parameters.generations)
            },
            fitness_text(run.best_fitness),
            fitness_text(run.mean_fitness),
        );
    }
    if runs.is_empty() {
        println!("(no runs)");
    }
}

/// A server-supplied text (a run's name, a worker's host) as it may be printed on a terminal:
/// control characters (escape sequences among them) are shown escaped (`\u{1b}`), not sent.
pub fn printable(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_unicode().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}
