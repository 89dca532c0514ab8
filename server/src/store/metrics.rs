//! What the Prometheus endpoint reads beyond the status: each run's open jobs (pending and
//! leased), counted in the lease book, never in the history; a run's done jobs are its summary's
//! counter.

use std::collections::BTreeMap;

use evo::RunId;

use super::{Engine, JobCounts};
use crate::error::Result;

impl Engine {
    /// The pending and leased jobs of every run that has any (`done` is left 0: a run's done
    /// jobs are [`crate::store::RunSummary::jobs_done`]).
    pub async fn open_job_counts_by_run(&self) -> Result<BTreeMap<RunId, JobCounts>> {
        Ok(self
            .book
            .lock()
            .counts_by_run()
            .into_iter()
            .map(|(run_id, (pending, leased))| {
                (
                    run_id,
                    JobCounts {
                        pending,
                        leased,
                        done: 0,
                    },
                )
            })
            .collect())
    }
}
