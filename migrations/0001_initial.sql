-- The evolve coordinator's store (SQLite). Read it with `sqlite3 evolve.db`.
-- Times are Unix milliseconds. Seeds are u64 values stored bit for bit in INTEGER (i64) columns.
-- Weights are BLOBs of little-endian IEEE-754 f64 values (8 bytes per gene), exact to the bit:
-- `SELECT hex(weights) FROM genomes` shows them; the CLI's fetch-best prints them as numbers.

-- A run: one evolution (or one trained network) of one behaviour.
CREATE TABLE runs (
    run_id                    INTEGER PRIMARY KEY,
    name                      TEXT    NOT NULL,
    behaviour                 TEXT    NOT NULL
        CHECK (behaviour IN ('wall-seek', 'corner-seek', 'cylinder-seek', 'salience')),
    state                     TEXT    NOT NULL CHECK (state IN ('waiting', 'running', 'finished')),
    -- The generation being evaluated (the last one once finished).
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
    -- JSON array of the run ids this run waits for (a salience run waits for the behaviours).
    depends_on                TEXT    NOT NULL DEFAULT '[]',
    -- Salience runs: the behaviour genomes every foraging job carries, fixed when the run starts.
    wall_seek_genome_id       INTEGER,
    corner_seek_genome_id     INTEGER,
    cylinder_seek_genome_id   INTEGER,
    jobs_done                 INTEGER NOT NULL DEFAULT 0,
    jobs_total                INTEGER NOT NULL DEFAULT 0,
    created_unix_ms           INTEGER NOT NULL,
    finished_unix_ms          INTEGER
);

-- One generation of a run; the statistics are set when its last job is done.
CREATE TABLE generations (
    run_id            INTEGER NOT NULL REFERENCES runs (run_id),
    generation        INTEGER NOT NULL,
    best_fitness      REAL,
    mean_fitness      REAL,
    worst_fitness     REAL,
    jobs_done         INTEGER NOT NULL DEFAULT 0,
    jobs_total        INTEGER NOT NULL,
    created_unix_ms   INTEGER NOT NULL,
    completed_unix_ms INTEGER,
    PRIMARY KEY (run_id, generation)
);

-- One individual; fitness (the mean of its trials, summed in trial order) is set when its
-- generation completes.
CREATE TABLE genomes (
    genome_id  INTEGER PRIMARY KEY,
    run_id     INTEGER NOT NULL REFERENCES runs (run_id),
    generation INTEGER NOT NULL,
    idx        INTEGER NOT NULL,
    weights    BLOB    NOT NULL,
    fitness    REAL,
    -- Elites have one parent (themselves in the previous generation), bred children two.
    parent_a   INTEGER REFERENCES genomes (genome_id),
    parent_b   INTEGER REFERENCES genomes (genome_id),
    UNIQUE (run_id, generation, idx)
);

-- One evaluation: a genome in one trial.
CREATE TABLE jobs (
    job_id               INTEGER PRIMARY KEY,
    genome_id            INTEGER NOT NULL REFERENCES genomes (genome_id),
    run_id               INTEGER NOT NULL REFERENCES runs (run_id),
    generation           INTEGER NOT NULL,
    trial                INTEGER NOT NULL,
    seed                 INTEGER NOT NULL,
    state                TEXT    NOT NULL CHECK (state IN ('pending', 'leased', 'done')),
    lease_token          TEXT,
    worker_id            TEXT REFERENCES workers (worker_id),
    deadline_unix_ms     INTEGER,
    fitness              REAL,
    steps                INTEGER,
    termination          TEXT,
    cylinders_deposited  INTEGER,
    last_deposit_seconds REAL,
    behaviour_switches   INTEGER,
    none_fraction        REAL,
    done_unix_ms         INTEGER,
    UNIQUE (genome_id, trial)
);

CREATE INDEX jobs_by_state ON jobs (state, job_id);
CREATE INDEX jobs_by_deadline ON jobs (state, deadline_unix_ms);
CREATE INDEX jobs_by_worker ON jobs (worker_id, state);
CREATE INDEX jobs_by_generation ON jobs (run_id, generation, state);

-- A worker process, as it registered.
CREATE TABLE workers (
    worker_id          TEXT    PRIMARY KEY,
    hostname           TEXT    NOT NULL,
    threads            INTEGER NOT NULL,
    version            TEXT    NOT NULL,
    registered_unix_ms INTEGER NOT NULL,
    last_seen_unix_ms  INTEGER NOT NULL,
    jobs_done          INTEGER NOT NULL DEFAULT 0
);
