-- The generations still being evaluated, for the lease's fair share (the jobs not yet done in
-- them): one row per running run, found without scanning every generation.
CREATE INDEX generations_open ON generations (run_id) WHERE completed_unix_ms IS NULL;
