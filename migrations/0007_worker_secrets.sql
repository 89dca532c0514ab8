-- Each registration's secret, which every worker call after Register carries with the worker id:
-- the id alone (listed by GetStatus) does not let anyone act as the worker. Only the secret's
-- SHA-256 (lowercase hex) is kept, so the database file does not hand it out either. Workers
-- registered before this column existed have none and must register again.
ALTER TABLE workers ADD COLUMN secret_sha256 TEXT;
