//! What the Prometheus endpoint reads beyond the status: each run's open jobs (pending and
//! leased) counted in one statement. Only open rows are read (the pending and leased jobs are
//! in small partial indexes), never the history; a run's done jobs are its summary's counter.

use std::collections::BTreeMap;

use evo::RunId;
use sqlx::Row;

use super::{Engine, JobCounts};
use crate::error::Result;

impl Engine {
    /// The pending and leased jobs of every run that has any (`done` is left 0: a run's done
    /// jobs are [`crate::store::RunSummary::jobs_done`]).
    pub async fn open_job_counts_by_run(&self) -> Result<BTreeMap<RunId, JobCounts>> {
        let rows = sqlx::query(
            "SELECT run_id, 'pending' AS state, COUNT(*) AS n FROM jobs \
             WHERE state = 'pending' GROUP BY run_id \
             UNION ALL \
             SELECT run_id, 'leased' AS state, COUNT(*) AS n FROM jobs \
             WHERE state = 'leased' GROUP BY run_id",
        )
        .fetch_all(&self.reader)
        .await?;
        let mut counts: BTreeMap<RunId, JobCounts> = BTreeMap::new();
        for row in rows {
            let run_id = RunId(row.try_get("run_id")?);
            let state: String = row.try_get("state")?;
            let n = row.try_get::<i64, _>("n")? as u64;
            let run = counts.entry(run_id).or_default();
            match state.as_str() {
                "pending" => run.pending = n,
                _ => run.leased = n,
            }
        }
        Ok(counts)
    }
}
