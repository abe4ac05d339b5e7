-- When a job's current lease began and when its last heartbeat came, and how
-- long its longest run had lasted when a server died under it: a run that
-- outlives that point was not what killed the server, so its count of
-- recoveries starts again.
ALTER TABLE jobs ADD COLUMN leased_at REAL;
ALTER TABLE jobs ADD COLUMN beat_at REAL;
ALTER TABLE jobs ADD COLUMN survived_secs REAL;
