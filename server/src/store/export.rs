//! What an export reads beside the paged genome history ([`crate::Store::history`]): the fitnesses of
//! the done trials of one page of genomes. One short read per page, through the `(genome_id,
//! trial)` unique index; never the whole run at once.

use std::collections::{BTreeMap, BTreeSet};

use evo::{GenomeId, RunId};
use sqlx::Row;

use super::Engine;
use crate::error::Result;

impl Engine {
    /// The done trials of each of `genomes` (all of run `run_id`) as `(trial, fitness)` in trial
    /// order; a genome with no done trial is left out.
    pub async fn trial_fitnesses(
        &self,
        run_id: RunId,
        genomes: &[GenomeId],
    ) -> Result<BTreeMap<GenomeId, Vec<(u32, f64)>>> {
        let wanted: BTreeSet<GenomeId> = genomes.iter().copied().collect();
        let (Some(first), Some(last)) = (wanted.first(), wanted.last()) else {
            return Ok(BTreeMap::new());
        };
        // A page's genomes are one stretch of the run's ids; ids of other runs or of the
        // selection round's copies in between are dropped below.
        let rows = sqlx::query(
            "SELECT genome_id, trial, fitness FROM jobs \
             WHERE genome_id >= $1 AND genome_id <= $2 AND run_id = $3 AND state = 'done' \
             AND fitness IS NOT NULL ORDER BY genome_id, trial",
        )
        .bind(first.0)
        .bind(last.0)
        .bind(run_id.0)
        .fetch_all(&self.reader)
        .await?;
        let mut trials: BTreeMap<GenomeId, Vec<(u32, f64)>> = BTreeMap::new();
        for row in rows {
            let genome_id = GenomeId(row.try_get("genome_id")?);
            if !wanted.contains(&genome_id) {
                continue;
            }
            let trial = row.try_get::<i64, _>("trial")? as u32;
            trials
                .entry(genome_id)
                .or_default()
                .push((trial, row.try_get("fitness")?));
        }
        Ok(trials)
    }
}
