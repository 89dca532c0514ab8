-- A job row is written three times: inserted pending with its generation, leased, then done.
-- PostgreSQL writes each update as a new row version; with half of each page left free the new
-- version lands on the page of the old one, so a lease or a submission dirties one heap page a
-- job instead of two and needs no free-space lookup.
ALTER TABLE jobs SET (fillfactor = 50);
