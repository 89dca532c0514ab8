//! Retiring registrations nobody uses: a worker unseen for [`WORKER_RETENTION_MS`] that holds no
//! lease loses its secret (its id can no longer call; the worker, if it comes back, is told it is
//! unknown and registers again), and its row goes too unless a job names it as the worker that
//! evaluated it (that provenance is kept).

use super::{Engine, in_json_texts};
use crate::error::Result;
use crate::store::{RetiredWorkers, WORKER_RETENTION_MS};

impl Engine {
    /// Retires the registrations unseen since `now - WORKER_RETENTION_MS` that hold no lease.
    pub async fn retire_idle_workers(&self, now: i64) -> Result<RetiredWorkers> {
        let since = now.saturating_sub(WORKER_RETENTION_MS);
        let mut tx = self.writer.begin().await?;
        let idle = format!(
            "last_seen_unix_ms < $1 AND NOT (worker_id {})",
            in_json_texts("$2")
        );
        let holders = self.holders_json();
        // A job names its worker only once done (then the worker's `jobs_done` counts it).
        let deleted = sqlx::query(sqlx::AssertSqlSafe(format!(
            "DELETE FROM workers WHERE {idle} AND jobs_done = 0"
        )))
        .bind(since)
        .bind(&holders)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let revoked = sqlx::query(sqlx::AssertSqlSafe(format!(
            "UPDATE workers SET secret_sha256 = NULL WHERE secret_sha256 IS NOT NULL AND {idle}"
        )))
        .bind(since)
        .bind(&holders)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok(RetiredWorkers { deleted, revoked })
    }
}
