-- A job that continues another (a longer run of the same seed, queued by
-- a campaign's auto_extend) names it: its checkpoints are where the
-- longer run starts.
ALTER TABLE jobs ADD COLUMN extends TEXT;
