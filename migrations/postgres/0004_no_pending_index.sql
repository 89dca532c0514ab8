-- No index of the pending jobs, as in SQLite's `0009_no_pending_index.sql`: the lease book holds
-- them in memory, and the coordinator reads them once as it starts through the open generations.
DROP INDEX jobs_pending;
