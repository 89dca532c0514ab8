-- Every job row changes state twice (leased, done); each index on jobs costs a write then.
-- jobs_by_state (state, job_id) already finds the few leased jobs the reaper looks at, and the
-- generation counters replaced counting jobs per generation.
DROP INDEX jobs_by_deadline;
DROP INDEX jobs_by_generation;
