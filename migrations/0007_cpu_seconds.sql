-- The CPU time of the thread that ran a job: its cost in core-seconds,
-- which the machine's load does not inflate as it does the wall time.
-- NULL for jobs done before it was measured (their cost is their wall time).
ALTER TABLE jobs ADD COLUMN cpu_seconds REAL;
