//! What the per-run activity of the status reads: which run each of a few accepted jobs belongs
//! to (jobs found by primary key, never the history), and which workers hold a lease of which
//! run now (the lease book's).

use std::collections::BTreeMap;

use evo::{JobId, RunId};
use sqlx::Row;

use super::{Engine, in_json_ids};
use crate::error::Result;

/// At most this many job ids per statement (SQLite's JSON functions take any length, but one
/// statement per bounded chunk keeps each read short).
const IDS_PER_QUERY: usize = 5000;

impl Engine {
    /// The run of each of `job_ids` (unknown ids are left out).
    pub async fn runs_of_jobs(&self, job_ids: &[JobId]) -> Result<BTreeMap<JobId, RunId>> {
        let mut runs = BTreeMap::new();
        for chunk in job_ids.chunks(IDS_PER_QUERY) {
            let ids: Vec<String> = chunk.iter().map(|id| id.0.to_string()).collect();
            let rows = sqlx::query(sqlx::AssertSqlSafe(format!(
                "SELECT job_id, run_id FROM jobs WHERE job_id {}",
                in_json_ids("$1")
            )))
            .bind(format!("[{}]", ids.join(",")))
            .fetch_all(&self.reader)
            .await?;
            for row in rows {
                runs.insert(JobId(row.try_get(0)?), RunId(row.try_get(1)?));
            }
        }
        Ok(runs)
    }

    /// The workers holding an unexpired lease (deadline at or after `now`) on a job of each run,
    /// from the lease book.
    pub async fn lease_holders(&self, now: i64) -> Result<Vec<(RunId, String)>> {
        Ok(self.book.lock().lease_holders(now))
    }
}
