-- Results a worker delivered that failed their checks (the lease stayed the
-- worker's), and the last such check's message.
ALTER TABLE jobs ADD COLUMN bad_results INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN bad_result TEXT;

-- Each start of a server on this database; its local workers' lease owners
-- carry the id, so the leases a killed instance held can be told apart.
CREATE TABLE server_instances (
    id         TEXT PRIMARY KEY,
    pid        INTEGER NOT NULL,
    started_at REAL NOT NULL,
    -- Jobs of earlier instances returned to the queue at this start.
    recovered  INTEGER NOT NULL DEFAULT 0
);
