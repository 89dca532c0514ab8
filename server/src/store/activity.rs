//! What the per-run activity of the status reads: which workers hold a lease of which run now
//! (the lease book's, never the database).

use evo::RunId;

use super::Engine;
use crate::error::Result;

impl Engine {
    /// The workers holding an unexpired lease (deadline at or after `now`) on a job of each run,
    /// from the lease book.
    pub async fn lease_holders(&self, now: i64) -> Result<Vec<(RunId, String)>> {
        Ok(self.book.lock().lease_holders(now))
    }
}
