-- The selection round (evo::run): once a run's evolution ends, its best distinct genomes are
-- re-evaluated on held-out seeds, and the run's output is the best of them there.

-- How many candidates the round re-evaluates, and on how many trials each (0 and 0: no round).
ALTER TABLE runs ADD COLUMN selection_candidates INTEGER NOT NULL DEFAULT 0;
ALTER TABLE runs ADD COLUMN selection_trials INTEGER NOT NULL DEFAULT 0;
-- 1: the round scores its candidates in foraging trials (through the basal ganglia, with the
-- hand-picked salience weights and the other behaviour genomes below, taken from the run's
-- dependencies when it starts) instead of fitness trials.
ALTER TABLE runs ADD COLUMN selection_in_foraging INTEGER NOT NULL DEFAULT 0;
-- The run's output, set when its selection round completes (NULL: the genome with the highest
-- stored fitness, as for runs without a round).
ALTER TABLE runs ADD COLUMN output_genome_id INTEGER REFERENCES genomes (genome_id);

-- 'selection': the generation after the last evolved one holds the round's candidates, copies
-- of evolved genomes (parent_a: the original; idx: the rank by stored fitness) whose fitness is
-- their mean over the held-out trials.
ALTER TABLE generations ADD COLUMN kind TEXT NOT NULL DEFAULT 'evolution'
    CHECK (kind IN ('evolution', 'selection'));

-- Independent populations of `population` genomes evolved side by side in one run (evo::run):
-- a generation holds island 0's genomes, then island 1's, and so on.
ALTER TABLE runs ADD COLUMN islands INTEGER NOT NULL DEFAULT 1;
