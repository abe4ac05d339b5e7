//! The job queue: claims under a lease, heartbeats, results, failures, and
//! the reaper that returns lost jobs.
//!
//! A lease is (owner, token, expiry). Every call that changes a running job
//! names its token and only acts if the token is still the job's: a worker
//! whose lease expired and was handed to another cannot write anything, and
//! a result is accepted once (the `results` row and the `done` state are
//! written in one transaction, guarded by `state = 'running'`).

use sqlx::Row;

use crate::job::identity::spec_from_template;

use super::{JobState, Store, StoreError};

/// A job handed to a worker.
#[derive(Clone, Debug)]
pub struct Claimed {
    pub hash: String,
    /// The job spec, JSON.
    pub spec: String,
    pub token: String,
    /// Attempts including this one.
    pub attempts: i64,
    /// The job this one continues (a longer run of it), if any.
    pub extends: Option<String>,
    /// A campaign of the job extends its runs: it keeps the checkpoints a
    /// longer run continues from.
    pub keep_checkpoints: bool,
}

/// What a finished job cost: its wall seconds, and its CPU seconds where
/// its result measured them (`None` for a result of a release or pilot
/// before they were: its cost is then its wall time).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JobCost {
    pub wall_seconds: f64,
    pub cpu_seconds: Option<f64>,
}

impl JobCost {
    /// The cost a result reports.
    pub fn of(result: &crate::job::JobResult) -> JobCost {
        JobCost {
            wall_seconds: result.wall_seconds,
            cpu_seconds: (result.cpu_seconds > 0.0).then_some(result.cpu_seconds),
        }
    }
}

/// A job whose result was just accepted, for the live views.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FinishedJob {
    pub hash: String,
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: i64,
    pub campaigns: Vec<i64>,
    /// The job it continued, whose checkpoints are now spent.
    #[serde(skip)]
    pub extends: Option<String>,
}

/// A worker that holds a lease now.
#[derive(Clone, Debug, serde::Serialize, sqlx::FromRow, utoipa::ToSchema)]
pub struct ActiveWorker {
    pub owner: String,
    pub running: i64,
    /// Seconds until its earliest lease runs out.
    pub lease_left_seconds: f64,
}

impl Store {
    /// Lease owners with running jobs.
    pub async fn active_workers(&self) -> Result<Vec<ActiveWorker>, StoreError> {
        Ok(sqlx::query_as::<_, ActiveWorker>(
            "SELECT COALESCE(lease_owner, '') AS owner, COUNT(*) AS running,
                    COALESCE(MIN(lease_expires) - ?, 0.0) AS lease_left_seconds
             FROM jobs WHERE state = 'running' GROUP BY lease_owner ORDER BY lease_owner",
        )
        .bind(self.now())
        .fetch_all(&self.reader)
        .await?)
    }

    /// Claims the oldest queued job of an active campaign for `owner`.
    pub async fn claim(&self, owner: &str, lease_secs: f64) -> Result<Option<Claimed>, StoreError> {
        let token = uuid::Uuid::new_v4().to_string();
        let mut tx = self.write().await?;
        let row = sqlx::query(
            "UPDATE jobs SET state = 'running', attempts = attempts + 1,
                 lease_owner = ?, lease_token = ?, lease_expires = ?, leased_at = ?, beat_at = NULL
             WHERE hash = (
                 SELECT j.hash FROM jobs j
                 WHERE j.state = 'queued' AND EXISTS (
                     SELECT 1 FROM campaign_jobs cj JOIN campaigns c ON c.id = cj.campaign_id
                     WHERE cj.job_hash = j.hash AND c.cancelled = 0)
                 ORDER BY j.rowid LIMIT 1)
             RETURNING hash, spec, template_id, seed, attempts, extends,
                 EXISTS (SELECT 1 FROM campaign_jobs cj JOIN campaigns c ON c.id = cj.campaign_id
                         WHERE cj.job_hash = jobs.hash
                           AND json_extract(c.spec, '$.target.auto_extend') = 1) AS keep",
        )
        .bind(owner)
        .bind(&token)
        .bind(self.now() + lease_secs)
        .bind(self.now())
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        let hash: String = row.get("hash");
        let extends: Option<String> = row.get("extends");
        let keep_checkpoints = row.get::<i64, _>("keep") != 0;
        sqlx::query("INSERT INTO job_leases (token, job_hash) VALUES (?, ?)")
            .bind(&token)
            .bind(&hash)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        let spec = match row.get::<Option<i64>, _>("template_id") {
            // Jobs stored before templates hold their own spec.
            None => row.get("spec"),
            Some(template) => {
                let text: String = sqlx::query("SELECT spec FROM job_templates WHERE id = ?")
                    .bind(template)
                    .fetch_one(&self.reader)
                    .await?
                    .get("spec");
                let seed = row.get::<i64, _>("seed") as u64;
                let spec = spec_from_template(&text, seed)
                    .map_err(|e| StoreError::Corrupt(format!("the template of job {hash}: {e}")))?;
                serde_json::to_string(&spec).expect("specs serialise")
            }
        };
        Ok(Some(Claimed {
            hash,
            spec,
            token,
            attempts: row.get("attempts"),
            extends,
            keep_checkpoints,
        }))
    }

    /// Extends a lease; false if the lease is no longer this token's.
    pub async fn heartbeat(
        &self,
        hash: &str,
        token: &str,
        lease_secs: f64,
    ) -> Result<bool, StoreError> {
        // A run that has lasted longer than the one a server died under
        // got past that point: the deaths were not its doing.
        let now = self.now();
        let done = sqlx::query(
            "UPDATE jobs SET lease_expires = ?, beat_at = ?,
                 recoveries = CASE WHEN ? - leased_at > COALESCE(survived_secs, 0) THEN 0
                                   ELSE recoveries END
             WHERE hash = ? AND lease_token = ? AND state = 'running'",
        )
        .bind(now + lease_secs)
        .bind(now)
        .bind(now)
        .bind(hash)
        .bind(token)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Stores the result of a job that is not done yet and returns the job
    /// (for the live views); `None` when it is done already or the token was
    /// never issued for it, which changes nothing. The token need not hold
    /// the lease any more: a job's result is deterministic, so a late copy
    /// (a pilot that was cut off for longer than its lease) is as good as
    /// the one a second worker would deliver, and whichever arrives first
    /// counts, once. The caller has checked that the result is of this job.
    pub async fn complete(
        &self,
        hash: &str,
        token: &str,
        delivered_by: &str,
        result_json: &str,
        cost: JobCost,
    ) -> Result<Option<FinishedJob>, StoreError> {
        let mut tx = self.write().await?;
        let row = sqlx::query(
            "UPDATE jobs SET state = 'done',
                 done_by = CASE WHEN lease_token = ? THEN lease_owner ELSE ? END,
                 lease_owner = NULL, lease_token = NULL, lease_expires = NULL,
                 error = NULL, wall_seconds = ?, cpu_seconds = ?, finished_at = ?
             WHERE hash = ? AND state != 'done' AND (lease_token = ? OR EXISTS (
                 SELECT 1 FROM job_leases l WHERE l.token = ? AND l.job_hash = jobs.hash))
             RETURNING p0, v0, n, extends",
        )
        .bind(token)
        .bind(format!("{delivered_by} (late)"))
        .bind(cost.wall_seconds)
        .bind(cost.cpu_seconds)
        .bind(self.now())
        .bind(hash)
        .bind(token)
        .bind(token)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        sqlx::query("INSERT INTO results (job_hash, result, accepted_at) VALUES (?, ?, ?)")
            .bind(hash)
            .bind(result_json)
            .bind(self.now())
            .execute(&mut *tx)
            .await?;
        let campaigns = sqlx::query("SELECT campaign_id FROM campaign_jobs WHERE job_hash = ?")
            .bind(hash)
            .fetch_all(&mut *tx)
            .await?
            .iter()
            .map(|r| r.get("campaign_id"))
            .collect();
        tx.commit().await?;
        Ok(Some(FinishedJob {
            hash: hash.to_string(),
            p0: row.get("p0"),
            v0: row.get("v0"),
            n: row.get("n"),
            campaigns,
            extends: row.get("extends"),
        }))
    }

    /// The job's state, if it exists.
    pub async fn job_state(&self, hash: &str) -> Result<Option<JobState>, StoreError> {
        Ok(sqlx::query("SELECT state FROM jobs WHERE hash = ?")
            .bind(hash)
            .fetch_optional(&self.reader)
            .await?
            .map(|r| r.get("state")))
    }

    /// Counts a delivered result that failed its checks, with the reason.
    /// The lease is left as it is: the worker may still deliver a good one.
    /// False when no such job exists.
    pub async fn record_bad_result(&self, hash: &str, reason: &str) -> Result<bool, StoreError> {
        let done = sqlx::query(
            "UPDATE jobs SET bad_results = bad_results + 1, bad_result = ? WHERE hash = ?",
        )
        .bind(reason)
        .bind(hash)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Registers a new server instance and returns to the queue every job
    /// leased by the local workers of earlier instances (their owners start
    /// with `local-`), without counting the attempt; a job that was running
    /// at `max_attempts` such deaths of the server is `failed` instead (it
    /// may be what kills it). Call only while holding the database's serve
    /// lock: no other instance's local workers are alive then. Remote
    /// pilots' leases keep their expiry. How long the job had run (to its
    /// last heartbeat) is kept: a later run of it that lasts longer starts
    /// its count of recoveries again, so a long job that outlives unrelated
    /// deaths of the server is not blamed for them. A lease taken before
    /// these times were kept never starts the count again.
    pub async fn start_instance(
        &self,
        instance: &str,
        max_attempts: i64,
    ) -> Result<u64, StoreError> {
        let mut tx = self.write().await?;
        let recovered = sqlx::query(
            "UPDATE jobs SET recoveries = recoveries + 1,
                 state = CASE WHEN recoveries + 1 >= ? THEN 'failed' ELSE 'queued' END,
                 error = CASE WHEN recoveries + 1 >= ?
                     THEN 'the server died while running this job ' || (recoveries + 1) || ' times; it may be what kills it'
                     ELSE error END,
                 finished_at = CASE WHEN recoveries + 1 >= ? THEN ? ELSE finished_at END,
                 attempts = MAX(attempts - 1, 0),
                 survived_secs = MAX(COALESCE(survived_secs, 0),
                     CASE WHEN leased_at IS NULL THEN 1e300
                          ELSE COALESCE(beat_at, leased_at) - leased_at END),
                 lease_owner = NULL, lease_token = NULL, lease_expires = NULL
             WHERE state = 'running' AND lease_owner LIKE 'local-%'",
        )
        .bind(max_attempts)
        .bind(max_attempts)
        .bind(max_attempts)
        .bind(self.now())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        sqlx::query(
            "INSERT INTO server_instances (id, pid, started_at, recovered) VALUES (?, ?, ?, ?)",
        )
        .bind(instance)
        .bind(std::process::id() as i64)
        .bind(self.now())
        .bind(recovered as i64)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(recovered)
    }

    /// Records a failed attempt: back to the queue, or `failed` with the
    /// error kept once `max_attempts` are used. False for a stale token.
    pub async fn fail(
        &self,
        hash: &str,
        token: &str,
        error: &str,
        max_attempts: i64,
    ) -> Result<bool, StoreError> {
        let done = sqlx::query(
            "UPDATE jobs SET state = CASE WHEN attempts >= ? THEN 'failed' ELSE 'queued' END,
                 error = ?, lease_owner = NULL, lease_token = NULL, lease_expires = NULL,
                 finished_at = CASE WHEN attempts >= ? THEN ? ELSE NULL END
             WHERE hash = ? AND lease_token = ? AND state = 'running'",
        )
        .bind(max_attempts)
        .bind(error)
        .bind(max_attempts)
        .bind(self.now())
        .bind(hash)
        .bind(token)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Gives a job back unfinished (a worker shutting down): it is queued
    /// again and the attempt is not counted.
    pub async fn release(&self, hash: &str, token: &str) -> Result<bool, StoreError> {
        let done = sqlx::query(
            "UPDATE jobs SET state = 'queued', attempts = attempts - 1,
                 lease_owner = NULL, lease_token = NULL, lease_expires = NULL
             WHERE hash = ? AND lease_token = ? AND state = 'running'",
        )
        .bind(hash)
        .bind(token)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Returns jobs whose lease expired to the queue (or fails them once
    /// `max_attempts` are used); returns how many it touched.
    pub async fn reap(&self, max_attempts: i64) -> Result<u64, StoreError> {
        let t = self.now();
        let done = sqlx::query(
            "UPDATE jobs SET state = CASE WHEN attempts >= ? THEN 'failed' ELSE 'queued' END,
                 error = CASE WHEN attempts >= ? THEN 'lease expired: the worker was lost on the last attempt' ELSE error END,
                 finished_at = CASE WHEN attempts >= ? THEN ? ELSE NULL END,
                 lease_owner = NULL, lease_token = NULL, lease_expires = NULL
             WHERE state = 'running' AND lease_expires < ?",
        )
        .bind(max_attempts)
        .bind(max_attempts)
        .bind(max_attempts)
        .bind(t)
        .bind(t)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected())
    }
}
