//! Each run's activity for the status: its evaluations per second and its live workers.
//!
//! **Definitions** [choice]: a run's *evaluations per second* are the results of its jobs the
//! coordinator accepted over the last minute (the same window as the server-wide rate), divided
//! by that minute (or by the time since the server started, if shorter); its *live workers* are
//! the workers that hold an unexpired lease on one of its jobs now, or that submitted one of its
//! results within the last lease period (a worker between two batches holds nothing for a
//! moment).
//!
//! **Cost**: none on the store. A submission adds its results to its runs' counts here, per
//! second, from the runs the store saw its jobs belong to
//! ([`crate::store::SubmitOutcome::accepted_per_run`]); a run keeps at most a minute of seconds.
//! A status request takes the lease holders from the lease book in one pass over its leases.

use std::{
    collections::{BTreeMap, BTreeSet, VecDeque},
    sync::Mutex,
};

use evo::RunId;

/// The window of the per-run rate, as the server-wide one's.
pub const WINDOW_MS: i64 = 60_000;

/// One accepted submission: when, by whom, and how many of its results each run got.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Submission {
    pub at_ms: i64,
    pub worker_id: String,
    pub per_run: Vec<(RunId, u64)>,
}

/// A run's activity now.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunActivity {
    pub evaluations_per_second: f64,
    pub live_workers: u32,
}

/// Accepted results per run and second, and who submitted them.
#[derive(Debug, Default)]
struct Attributed {
    /// Per run: (second, results accepted in it), oldest first.
    seconds: BTreeMap<RunId, VecDeque<(i64, u64)>>,
    /// Per run: each worker that submitted one of its results, and when it last did.
    submitters: BTreeMap<RunId, BTreeMap<String, i64>>,
}

/// The submissions of the last minute, counted for their runs.
#[derive(Debug)]
pub struct ActivityMeter {
    started_ms: i64,
    attributed: Mutex<Attributed>,
}

impl ActivityMeter {
    pub fn new(now_ms: i64) -> ActivityMeter {
        ActivityMeter {
            started_ms: now_ms,
            attributed: Mutex::new(Attributed::default()),
        }
    }

    /// Counts an accepted submission for its runs (nothing for a run it gave no result).
    pub fn record(&self, submission: Submission) {
        let second = submission.at_ms.div_euclid(1000);
        let first_second = second - WINDOW_MS / 1000;
        let mut attributed = self.attributed.lock().unwrap_or_else(|e| e.into_inner());
        for &(run_id, count) in &submission.per_run {
            if count == 0 {
                continue;
            }
            let seconds = attributed.seconds.entry(run_id).or_default();
            // Submissions arrive roughly in time order; keep each run's seconds sorted all the
            // same, so pruning from the front stays right.
            match seconds.iter().rposition(|(s, _)| *s <= second) {
                Some(at) if seconds[at].0 == second => seconds[at].1 += count,
                Some(at) => seconds.insert(at + 1, (second, count)),
                None => seconds.push_front((second, count)),
            }
            while seconds.front().is_some_and(|(s, _)| *s <= first_second) {
                seconds.pop_front();
            }
            let last = attributed
                .submitters
                .entry(run_id)
                .or_default()
                .entry(submission.worker_id.clone())
                .or_insert(submission.at_ms);
            *last = (*last).max(submission.at_ms);
        }
    }

    /// Every run with any activity now: its rate over the window, and its live workers (those
    /// in `lease_holders`, or that submitted for it within `lease_ms`).
    pub fn report(
        &self,
        now_ms: i64,
        lease_ms: i64,
        lease_holders: &[(RunId, String)],
    ) -> BTreeMap<RunId, RunActivity> {
        let mut attributed = self.attributed.lock().unwrap_or_else(|e| e.into_inner());
        let second = now_ms.div_euclid(1000);
        let first_second = second - WINDOW_MS / 1000;
        attributed.seconds.retain(|_, seconds| {
            while seconds.front().is_some_and(|(s, _)| *s <= first_second) {
                seconds.pop_front();
            }
            !seconds.is_empty()
        });
        let seen_since = now_ms - lease_ms;
        attributed.submitters.retain(|_, workers| {
            workers.retain(|_, last| *last >= seen_since);
            !workers.is_empty()
        });
        let window_ms = (now_ms - self.started_ms).clamp(1000, WINDOW_MS);
        let mut workers: BTreeMap<RunId, BTreeSet<&str>> = BTreeMap::new();
        for (run_id, submitters) in &attributed.submitters {
            workers
                .entry(*run_id)
                .or_default()
                .extend(submitters.keys().map(String::as_str));
        }
        for (run_id, worker_id) in lease_holders {
            workers
                .entry(*run_id)
                .or_default()
                .insert(worker_id.as_str());
        }
        let mut report: BTreeMap<RunId, RunActivity> = workers
            .into_iter()
            .map(|(run_id, workers)| {
                let activity = RunActivity {
                    evaluations_per_second: 0.0,
                    live_workers: workers.len() as u32,
                };
                (run_id, activity)
            })
            .collect();
        for (run_id, seconds) in &attributed.seconds {
            let total: u64 = seconds.iter().map(|(_, n)| n).sum();
            report.entry(*run_id).or_default().evaluations_per_second =
                total as f64 * 1000.0 / window_ms as f64;
        }
        report
    }
}
