-- Results a worker delivered that failed their checks (the lease stayed the
-- worker's), and the last such check's message.
ALTER TABLE jobs ADD COLUMN bad_results INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN bad_result TEXT;

-- Each start of a server on this database; its local workers' lease owners
-- carry the id, so the leases a killed instance held can be told apart.
-- How often a server died while its local worker ran the job: a job that
-- takes the process down fails after as many recoveries as attempts.
ALTER TABLE jobs ADD COLUMN recoveries INTEGER NOT NULL DEFAULT 0;
CREATE TABLE server_instances (
    id         TEXT PRIMARY KEY,
    pid        INTEGER NOT NULL,
    started_at REAL NOT NULL,
    -- Jobs of earlier instances returned to the queue at this start.
    recovered  INTEGER NOT NULL DEFAULT 0
);

-- The spec of a state point once, with seed 0: the jobs of a campaign
-- differ only in their seed, so a job names its template and its seed
-- instead of holding a spec of its own (100 000 jobs: 2 MB, not 80).
-- Jobs of earlier versions keep their own spec and no template.
CREATE TABLE job_templates (
    id   INTEGER PRIMARY KEY,
    -- SHA-256 of `spec`: a short key to find a template by.
    hash TEXT NOT NULL UNIQUE,
    spec TEXT NOT NULL
);
ALTER TABLE jobs ADD COLUMN template_id INTEGER REFERENCES job_templates (id);

-- Every lease token handed out: a late result (its lease expired and moved
-- on) is accepted only with a token once issued for that job.
CREATE TABLE job_leases (
    token    TEXT PRIMARY KEY,
    job_hash TEXT NOT NULL REFERENCES jobs (hash)
);
