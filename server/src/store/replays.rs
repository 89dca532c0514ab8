//! What a replay of a stored trial needs: the trial's job as a lease would hand it out (its
//! task, with the genome in its slot, and its seed), read without changing anything. The
//! dashboard queues it for a worker (`crate::dashboard::replays`); no lease, no state change.

use evo::{GenomeId, JobId, RunId};
use sqlx::Row;

use super::{Engine, weights_from_blob};
use crate::{error::Result, store::LeasedJob};

impl Engine {
    /// The job of trial `trial` of genome `genome_id`, with an empty lease token; `None` when
    /// the genome has no such trial.
    pub async fn trial_job(&self, genome_id: GenomeId, trial: u32) -> Result<Option<LeasedJob>> {
        let row = sqlx::query(
            "SELECT j.job_id, j.seed, j.run_id, g.weights, n.kind FROM jobs j \
             JOIN genomes g ON g.genome_id = j.genome_id \
             LEFT JOIN generations n ON n.run_id = j.run_id AND n.generation = j.generation \
             WHERE j.genome_id = $1 AND j.trial = $2",
        )
        .bind(genome_id.0)
        .bind(i64::from(trial))
        .fetch_optional(&self.reader)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        let job_id = JobId(row.try_get(0)?);
        let seed = row.try_get::<i64, _>(1)? as u64;
        let run_id = RunId(row.try_get(2)?);
        let genes = weights_from_blob(&row.try_get::<Vec<u8>, _>(3)?)?;
        let selection_round = row.try_get::<Option<String>, _>(4)?.as_deref() == Some("selection");
        let mut conn = self.reader.acquire().await?;
        let template = self
            .task_template(&mut conn, run_id, selection_round)
            .await?;
        Ok(Some(LeasedJob {
            job_id,
            lease_token: String::new(),
            seed,
            task: template.with_genome(genes),
        }))
    }
}
