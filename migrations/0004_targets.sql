-- Seeds a campaign's precision targets added, one row per state point and
-- decision, written in the transaction that queues the jobs: what the
-- service decided, and why, stays visible.
CREATE TABLE target_decisions (
    id          INTEGER PRIMARY KEY,
    campaign_id INTEGER NOT NULL REFERENCES campaigns (id),
    at          REAL NOT NULL,
    p0          REAL NOT NULL,
    v0          REAL NOT NULL,
    n           INTEGER NOT NULL,
    seeds_added INTEGER NOT NULL,
    reason      TEXT NOT NULL
);

CREATE INDEX target_decisions_by_campaign ON target_decisions (campaign_id);
