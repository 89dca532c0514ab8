//! Each run's activity for the status: its evaluations per second and its live workers.
//!
//! **Definitions** [choice]: a run's *evaluations per second* are the results of its jobs the
//! coordinator accepted over the last minute (the same window as the server-wide rate), divided
//! by that minute (or by the time since the server started, if shorter); its *live workers* are
//! the workers that hold an unexpired lease on one of its jobs now, or that submitted one of its
//! results within the last lease period (a worker between two batches holds nothing for a
//! moment).
//!
//! **Cost**: a submission only appends its worker and job ids to a queue here (no store access
//! on the workers' path). A status request attributes the queued ids to their runs with one
//! primary-key read per few thousand ids ([`crate::store::Store::runs_of_jobs`]) and takes the
//! lease holders from the lease book in one pass over its leases: never the history. Ids older
//! than the window are dropped unread, so the queue holds at most a minute of results.

use std::{
    collections::{BTreeMap, BTreeSet, VecDeque},
    sync::Mutex,
};

use evo::{JobId, RunId};

/// The window of the per-run rate, as the server-wide one's.
pub const WINDOW_MS: i64 = 60_000;

/// One accepted submission, not yet attributed to its runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Submission {
    pub at_ms: i64,
    pub worker_id: String,
    pub job_ids: Vec<JobId>,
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

/// The submissions of the last minute, attributed to their runs when a status asks.
#[derive(Debug)]
pub struct ActivityMeter {
    started_ms: i64,
    queue: Mutex<VecDeque<Submission>>,
    attributed: Mutex<Attributed>,
}

impl ActivityMeter {
    pub fn new(now_ms: i64) -> ActivityMeter {
        ActivityMeter {
            started_ms: now_ms,
            queue: Mutex::new(VecDeque::new()),
            attributed: Mutex::new(Attributed::default()),
        }
    }

    /// Queues an accepted submission (nothing when it carried no result).
    pub fn record(&self, submission: Submission) {
        if submission.job_ids.is_empty() {
            return;
        }
        let cutoff = submission.at_ms - WINDOW_MS;
        let mut queue = self.queue.lock().unwrap_or_else(|e| e.into_inner());
        queue.push_back(submission);
        while queue.front().is_some_and(|s| s.at_ms <= cutoff) {
            queue.pop_front();
        }
    }

    /// The queued submissions of the window, taken out of the queue to be attributed.
    pub fn take_queued(&self, now_ms: i64) -> Vec<Submission> {
        let mut queue = self.queue.lock().unwrap_or_else(|e| e.into_inner());
        let cutoff = now_ms - WINDOW_MS;
        queue.drain(..).filter(|s| s.at_ms > cutoff).collect()
    }

    /// Counts `submissions` for the runs `runs` says their jobs belong to (a job it does not
    /// know is not counted).
    pub fn attribute(&self, submissions: &[Submission], runs: &BTreeMap<JobId, RunId>) {
        let mut attributed = self.attributed.lock().unwrap_or_else(|e| e.into_inner());
        for submission in submissions {
            let second = submission.at_ms.div_euclid(1000);
            let mut per_run: BTreeMap<RunId, u64> = BTreeMap::new();
            for job_id in &submission.job_ids {
                if let Some(&run_id) = runs.get(job_id) {
                    *per_run.entry(run_id).or_insert(0) += 1;
                }
            }
            for (run_id, count) in per_run {
                let seconds = attributed.seconds.entry(run_id).or_default();
                // Submissions are attributed roughly in time order; keep each run's seconds
                // sorted all the same, so pruning from the front stays right.
                match seconds.iter().rposition(|(s, _)| *s <= second) {
                    Some(at) if seconds[at].0 == second => seconds[at].1 += count,
                    Some(at) => seconds.insert(at + 1, (second, count)),
                    None => seconds.push_front((second, count)),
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
