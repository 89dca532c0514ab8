//! A run's progress as text: the one-line description `watch` shows beside a run's bar, and the
//! log line that `watch` (per event) and `pipeline` (per generation) print instead of bars when
//! standard error is not a terminal (a file, a pipe, a CI log). Nothing here talks to a server;
//! the callers decide where the lines go.

use std::{collections::BTreeMap, io::IsTerminal};

use proto::v1 as pb;

use crate::{
    run_table::fitness_text,
    wire::{behaviour_name, run_state_name},
};

/// Whether progress is printed as lines rather than drawn as bars: standard error (where bars
/// are drawn) is not a terminal.
pub fn as_lines() -> bool {
    !std::io::stderr().is_terminal()
}

/// A run's state, behaviour, best and mean fitness and jobs done in its generation, as shown
/// beside its bar.
pub fn run_summary(run: &pb::Run) -> String {
    format!(
        "{} [{}] best {} mean {} | jobs {}/{}",
        run_state_name(run.state),
        behaviour_name(run.parameters.unwrap_or_default().behaviour),
        fitness_text(run.best_fitness),
        fitness_text(run.mean_fitness),
        run.generation_jobs_done,
        run.generation_jobs_total,
    )
}

/// One log line for a run: its id, name, generation of its budget (or its selection round),
/// [`run_summary`] and the server's evaluation rate.
pub fn progress_line(run: &pb::Run, evaluations_per_second: f64) -> String {
    let stage = if run.selection_round {
        format!("selection round (generation {})", run.generation)
    } else {
        format!(
            "generation {}/{}",
            run.generation,
            run.parameters.unwrap_or_default().generations
        )
    };
    format!(
        "run {} {:?}: {stage} {} ({:.1} evaluations/s)",
        run.run_id,
        run.name,
        run_summary(run),
        evaluations_per_second
    )
}

/// What a run's log line is printed again for: a new state, generation or selection round.
type Milestone = (i32, u32, bool);

/// The log lines of runs seen again and again (polled), one per run and generation: a line when
/// a run first appears and whenever its state, generation or selection round changes.
#[derive(Debug, Default)]
pub struct GenerationLines {
    printed: BTreeMap<i64, Milestone>,
}

impl GenerationLines {
    /// The line to print for `run` now, if it reached a new milestone since the last one.
    pub fn line(&mut self, run: &pb::Run, evaluations_per_second: f64) -> Option<String> {
        let milestone = (run.state, run.generation, run.selection_round);
        let previous = self.printed.insert(run.run_id, milestone);
        (previous != Some(milestone)).then(|| progress_line(run, evaluations_per_second))
    }
}
