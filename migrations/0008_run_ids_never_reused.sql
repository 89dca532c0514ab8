-- no-transaction
-- Run ids are unique forever: `runs.run_id` becomes INTEGER PRIMARY KEY AUTOINCREMENT, so an id
-- once handed out is never handed out again, even if its row is gone. SQLite cannot add
-- AUTOINCREMENT to a table, so the table is rebuilt by SQLite's documented procedure, in one
-- transaction of its own: foreign keys off, a new table, the rows copied, the old table dropped
-- and the new one renamed to it (the foreign keys of generations, genomes and jobs name `runs`
-- and so refer to the new table), foreign keys on again.
PRAGMA foreign_keys = OFF;
BEGIN;
CREATE TABLE runs_autoincrement (
    run_id                    INTEGER PRIMARY KEY AUTOINCREMENT,
    name                      TEXT    NOT NULL,
    behaviour                 TEXT    NOT NULL
        CHECK (behaviour IN ('wall-seek', 'corner-seek', 'cylinder-seek', 'salience')),
    state                     TEXT    NOT NULL CHECK (state IN ('waiting', 'running', 'finished')),
    generation                INTEGER NOT NULL DEFAULT 0,
    population                INTEGER NOT NULL,
    generations               INTEGER NOT NULL,
    trials_per_genome         INTEGER NOT NULL,
    seed                      INTEGER NOT NULL,
    mutation_probability      REAL    NOT NULL,
    per_gene_mutation_rate    REAL    NOT NULL,
    crossover_probability     REAL    NOT NULL,
    elites                    INTEGER NOT NULL,
    tournament_size           INTEGER NOT NULL,
    target_fitness            REAL,
    control_steps             INTEGER NOT NULL,
    foraging_duration_seconds REAL    NOT NULL,
    initial_range             REAL    NOT NULL,
    depends_on                TEXT    NOT NULL DEFAULT '[]',
    wall_seek_genome_id       INTEGER,
    corner_seek_genome_id     INTEGER,
    cylinder_seek_genome_id   INTEGER,
    jobs_done                 INTEGER NOT NULL DEFAULT 0,
    jobs_total                INTEGER NOT NULL DEFAULT 0,
    created_unix_ms           INTEGER NOT NULL,
    finished_unix_ms          INTEGER,
    selection_candidates      INTEGER NOT NULL DEFAULT 0,
    selection_trials          INTEGER NOT NULL DEFAULT 0,
    selection_in_foraging     INTEGER NOT NULL DEFAULT 0,
    output_genome_id          INTEGER REFERENCES genomes (genome_id),
    islands                   INTEGER NOT NULL DEFAULT 1,
    selection_finalists       INTEGER NOT NULL DEFAULT 0,
    selection_final_trials    INTEGER NOT NULL DEFAULT 0
);
INSERT INTO runs_autoincrement (
    run_id, name, behaviour, state, generation, population, generations, trials_per_genome, seed,
    mutation_probability, per_gene_mutation_rate, crossover_probability, elites, tournament_size,
    target_fitness, control_steps, foraging_duration_seconds, initial_range, depends_on,
    wall_seek_genome_id, corner_seek_genome_id, cylinder_seek_genome_id, jobs_done, jobs_total,
    created_unix_ms, finished_unix_ms, selection_candidates, selection_trials,
    selection_in_foraging, output_genome_id, islands, selection_finalists, selection_final_trials
)
SELECT
    run_id, name, behaviour, state, generation, population, generations, trials_per_genome, seed,
    mutation_probability, per_gene_mutation_rate, crossover_probability, elites, tournament_size,
    target_fitness, control_steps, foraging_duration_seconds, initial_range, depends_on,
    wall_seek_genome_id, corner_seek_genome_id, cylinder_seek_genome_id, jobs_done, jobs_total,
    created_unix_ms, finished_unix_ms, selection_candidates, selection_trials,
    selection_in_foraging, output_genome_id, islands, selection_finalists, selection_final_trials
FROM runs;
DROP TABLE runs;
ALTER TABLE runs_autoincrement RENAME TO runs;
COMMIT;
PRAGMA foreign_keys = ON;
