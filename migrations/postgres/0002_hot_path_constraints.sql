-- The references written on every lease and every generation are kept by the store's one writer,
-- not checked by the database. PostgreSQL checks a foreign key with a trigger and a lookup per
-- row written: about 100 000 a generation at a population of 20 000 (a genome's run and two
-- parents, a job's genome and run) and one per leased job (its worker), a third of the time of
-- the coordinator's busiest statements. Every such row is written by the store's own
-- statements, from ids it has just read or written in the same transaction; what the database
-- no longer checks, `Engine::integrity_check` does (`postgres::REFERENCE_CHECK`), and the
-- integration tests run it after every PostgreSQL run. The rarely written references (a
-- generation's run, a run's output genome) stay declared.
ALTER TABLE genomes DROP CONSTRAINT genomes_parent_a_fkey;
ALTER TABLE genomes DROP CONSTRAINT genomes_parent_b_fkey;
ALTER TABLE genomes DROP CONSTRAINT genomes_run_id_fkey;
ALTER TABLE jobs DROP CONSTRAINT jobs_genome_id_fkey;
ALTER TABLE jobs DROP CONSTRAINT jobs_run_id_fkey;
ALTER TABLE jobs DROP CONSTRAINT jobs_worker_id_fkey;

-- A genome row is written twice: inserted with its generation, then given its fitness when the
-- generation completes. Half of each page left free lets that second write be a heap-only
-- update (no new index entries).
ALTER TABLE genomes SET (fillfactor = 50);
