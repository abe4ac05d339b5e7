-- Campaigns, jobs (shared between campaigns by their hash), and results.

CREATE TABLE campaigns (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL UNIQUE,
    -- Canonical JSON of the campaign spec as it stands (after extensions).
    spec        TEXT NOT NULL,
    spec_hash   TEXT NOT NULL,
    cancelled   INTEGER NOT NULL DEFAULT 0,
    created_at  REAL NOT NULL
);

CREATE TABLE jobs (
    hash          TEXT PRIMARY KEY,
    spec          TEXT NOT NULL,
    p0            REAL NOT NULL,
    v0            REAL NOT NULL,
    n             INTEGER NOT NULL,
    seed          INTEGER NOT NULL,
    state         TEXT NOT NULL DEFAULT 'queued'
                  CHECK (state IN ('queued', 'running', 'done', 'failed')),
    attempts      INTEGER NOT NULL DEFAULT 0,
    lease_owner   TEXT,
    lease_token   TEXT,
    lease_expires REAL,
    error         TEXT,
    wall_seconds  REAL,
    created_at    REAL NOT NULL,
    finished_at   REAL
);

CREATE INDEX jobs_by_state ON jobs (state);

CREATE TABLE campaign_jobs (
    campaign_id INTEGER NOT NULL REFERENCES campaigns (id),
    job_hash    TEXT NOT NULL REFERENCES jobs (hash),
    PRIMARY KEY (campaign_id, job_hash)
);

CREATE INDEX campaign_jobs_by_job ON campaign_jobs (job_hash);

-- One row per job, written in the same transaction that marks it done: a
-- job's result is accepted exactly once.
CREATE TABLE results (
    job_hash    TEXT PRIMARY KEY REFERENCES jobs (hash),
    result      TEXT NOT NULL,
    accepted_at REAL NOT NULL
);
