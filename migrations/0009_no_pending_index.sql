-- No index of the pending jobs. The lease book holds them in memory while the coordinator runs,
-- and reads them once as it starts through the open generations (`generations_open`, then the
-- genomes and the jobs of each by their unique keys), so the index served only that one read,
-- while every job paid for it twice: an entry when it was written pending and its removal when
-- its result was stored.
DROP INDEX jobs_pending;
