//! `evolve-cli watch`: every run's progress, followed live from the server's progress stream
//! until all have finished, the stream closes or Ctrl-C: a bar per run on a terminal, one line
//! per event otherwise.

use std::{collections::BTreeMap, time::Duration};

use anyhow::Context;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use proto::v1 as pb;

use crate::{
    progress::{self, progress_line, run_summary},
    remote::{ConnectionArgs, Progress, ProgressFeed, client_config, runtime},
};

fn update_bar(bar: &ProgressBar, run: &pb::Run) {
    let budget = u64::from(run.parameters.unwrap_or_default().generations.max(1));
    bar.set_length(budget);
    let finished = run.state == pb::RunState::Finished as i32;
    bar.set_position(if finished {
        budget
    } else {
        u64::from(run.generation).min(budget)
    });
    bar.set_message(run_summary(run));
    if finished {
        bar.finish();
    }
}

/// Entry point of `watch`.
pub fn run(args: ConnectionArgs) -> anyhow::Result<()> {
    let config = client_config(&args.client)?;
    runtime()?.block_on(async {
        // Registered before anything else, so an early Ctrl-C is not lost.
        let mut interrupt =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())
                .context("cannot listen for Ctrl-C")?;
        let (runs, mut feed) = ProgressFeed::open(&config).await?;
        // Progress bars on a terminal; one plain line per event otherwise (logs, pipes).
        let plain = progress::as_lines();
        let progress = MultiProgress::new();
        let style = ProgressStyle::with_template(
            "{prefix:<28} [{bar:30.cyan/blue}] gen {pos:>3}/{len:<3} {msg}",
        )?
        .progress_chars("=> ");
        let rate = progress.add(ProgressBar::new_spinner());
        rate.set_message("evaluations/s: waiting for the server");
        let mut bars: BTreeMap<i64, (ProgressBar, bool)> = BTreeMap::new();
        let add = |run: &pb::Run, bars: &mut BTreeMap<i64, (ProgressBar, bool)>| {
            let entry = bars.entry(run.run_id).or_insert_with(|| {
                let bar = progress.add(ProgressBar::new(1).with_style(style.clone()));
                bar.set_prefix(format!("#{} {}", run.run_id, run.name));
                (bar, false)
            });
            update_bar(&entry.0, run);
            entry.1 = run.state == pb::RunState::Finished as i32;
        };
        for run in &runs {
            add(run, &mut bars);
        }
        let all_done = |bars: &BTreeMap<i64, (ProgressBar, bool)>| {
            !bars.is_empty() && bars.values().all(|(_, done)| *done)
        };
        if all_done(&bars) {
            rate.finish_with_message("every run has finished");
            if plain {
                println!("every run has finished");
            }
            return Ok(());
        }
        if bars.is_empty() {
            rate.set_message("no runs yet; waiting for one to be created");
        }
        rate.enable_steady_tick(Duration::from_millis(200));
        loop {
            tokio::select! {
                _ = interrupt.recv() => {
                    rate.finish_with_message("interrupted");
                    if plain {
                        println!("interrupted");
                    }
                    return Ok(());
                }
                progress = feed.next() => {
                    let runs: Vec<(pb::Run, f64)> = match progress? {
                        Progress::Event(event) => {
                            let evaluations_per_second = event.evaluations_per_second;
                            rate.set_message(format!("evaluations/s: {evaluations_per_second:.1}"));
                            event.run.map(|run| (run, evaluations_per_second)).into_iter().collect()
                        }
                        // Opened again after a broken connection: every run as it is now.
                        Progress::Reopened(runs) => runs.into_iter().map(|run| (run, 0.0)).collect(),
                        Progress::Closed => {
                            rate.finish_with_message("the server closed the progress stream");
                            if plain {
                                println!("the server closed the progress stream");
                            }
                            return Ok(());
                        }
                    };
                    for (run, evaluations_per_second) in &runs {
                        if plain {
                            println!("{}", progress_line(run, *evaluations_per_second));
                        }
                        add(run, &mut bars);
                    }
                    if all_done(&bars) {
                        rate.finish_with_message("every run has finished");
                        if plain {
                            println!("every run has finished");
                        }
                        return Ok(());
                    }
                }
            }
        }
    })
}
