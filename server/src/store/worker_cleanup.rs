//! Retiring registrations nobody uses: a worker unseen for [`WORKER_RETENTION_MS`] that holds no
//! lease loses its secret (its id can no longer call; the worker, if it comes back, is told it is
//! unknown and registers again), and its row goes too unless a job names it as the worker that
//! evaluated it (that provenance is kept).

use super::Engine;
use crate::error::Result;
use crate::store::{RetiredWorkers, WORKER_RETENTION_MS};

impl Engine {
    /// Retires the registrations unseen since `now - WORKER_RETENTION_MS` that hold no lease.
    pub async fn retire_idle_workers(&self, now: i64) -> Result<RetiredWorkers> {
        let since = now.saturating_sub(WORKER_RETENTION_MS);
        let mut tx = self.writer.begin().await?;
        let idle = "last_seen_unix_ms < $1 AND NOT EXISTS (SELECT 1 FROM jobs j \
                    WHERE j.worker_id = workers.worker_id AND j.state = 'leased')";
        // A job names its worker only while leased (then `idle` excludes it) or once done (then
        // the worker's `jobs_done` counts it).
        let deleted = sqlx::query(sqlx::AssertSqlSafe(format!(
            "DELETE FROM workers WHERE {idle} AND jobs_done = 0"
        )))
        .bind(since)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let revoked = sqlx::query(sqlx::AssertSqlSafe(format!(
            "UPDATE workers SET secret_sha256 = NULL WHERE secret_sha256 IS NOT NULL AND {idle}"
        )))
        .bind(since)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok(RetiredWorkers { deleted, revoked })
    }
}
