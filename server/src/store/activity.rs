//! What the per-run activity of the status reads: which run each of a few accepted jobs belongs
//! to, and which workers hold a lease of which run now. Both read only open or named rows (the
//! leased jobs are in a small partial index, jobs are found by primary key): never the history.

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

    /// The workers holding an unexpired lease (deadline at or after `now`) on a job of each run.
    pub async fn lease_holders(&self, now: i64) -> Result<Vec<(RunId, String)>> {
        let rows = sqlx::query(
            "SELECT DISTINCT run_id, worker_id FROM jobs \
             WHERE state = 'leased' AND deadline_unix_ms >= $1 AND worker_id IS NOT NULL \
             ORDER BY run_id, worker_id",
        )
        .bind(now)
        .fetch_all(&self.reader)
        .await?;
        rows.iter()
            .map(|row| Ok((RunId(row.try_get(0)?), row.try_get(1)?)))
            .collect()
    }
}
