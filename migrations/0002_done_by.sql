-- Which worker delivered each result (local pool, pilot on a cluster node).
ALTER TABLE jobs ADD COLUMN done_by TEXT;
