-- The final after the selection round (evo::run): the round's best few candidates are each
-- scored on more fresh seeds, and the run's output is the best of them there.

-- How many of the round's candidates go on to the final, and on how many trials each (0 and 0:
-- no final). The final is the generation after the round, also of kind 'selection': copies of
-- the finalists' originals (parent_a: the original; idx: the order of the round's held-out
-- means) whose fitness is their mean over the final's trials.
ALTER TABLE runs ADD COLUMN selection_finalists INTEGER NOT NULL DEFAULT 0;
ALTER TABLE runs ADD COLUMN selection_final_trials INTEGER NOT NULL DEFAULT 0;
