-- Only open jobs are ever looked up by state: pending ones to lease (oldest first), leased ones
-- to heartbeat, reap or count per worker. Partial indexes hold just those rows, so the done jobs
-- (nearly all of them) are in no state index, and a job's last write (leased → done) only
-- removes it from the small leased index.
DROP INDEX jobs_by_state;
DROP INDEX jobs_by_worker;
CREATE INDEX jobs_pending ON jobs (job_id) WHERE state = 'pending';
CREATE INDEX jobs_leased ON jobs (worker_id, deadline_unix_ms) WHERE state = 'leased';
