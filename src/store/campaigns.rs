//! Campaigns and the jobs they hold.

use std::collections::{HashMap, HashSet};

use sqlx::{FromRow, QueryBuilder, Row, Sqlite};

use crate::campaign::{CampaignSpec, ExpandedJob};
use crate::job::identity::{canonical_hash, hash_text};
use crate::plan::StatePointCost;
use crate::targets::{SeedJob, SeedState, TargetDecision};

use super::{JobState, Store};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{0}")]
    Conflict(String),
    #[error("no campaign with id {0}")]
    NotFound(i64),
    /// The store holds something it cannot read back (a spec or template
    /// written by another version, or damaged): a server-side fault.
    #[error("unreadable stored data: {0}")]
    Corrupt(String),
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
}

/// Jobs of a campaign by state.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, sqlx::FromRow, utoipa::ToSchema,
)]
pub struct JobCounts {
    pub queued: i64,
    pub running: i64,
    pub done: i64,
    pub failed: i64,
    /// Queued in a cancelled campaign and in no active one: they will not
    /// run (a job an active campaign shares stays `queued`).
    pub cancelled: i64,
}

impl JobCounts {
    pub fn total(&self) -> i64 {
        self.queued + self.running + self.done + self.failed + self.cancelled
    }
}

#[derive(Clone, Debug)]
pub struct CampaignRow {
    pub id: i64,
    pub name: String,
    pub spec: CampaignSpec,
    pub cancelled: bool,
    pub created_at: f64,
    pub jobs: JobCounts,
    /// Mean wall time of the campaign's finished jobs.
    pub mean_job_seconds: Option<f64>,
    /// Distinct lease owners running the campaign's jobs now.
    pub active_workers: i64,
    /// Delivered results refused by their checks, over all its jobs.
    pub bad_results: i64,
}

/// A job's state as one campaign sees it: the stored state, or
/// `cancelled` for a queued job that only cancelled campaigns hold (it will
/// not run; the same job in an active campaign stays `queued`).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    sqlx::Type,
    utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
pub enum CampaignJobState {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
}

impl CampaignJobState {
    pub const ALL: [CampaignJobState; 5] = [
        Self::Queued,
        Self::Running,
        Self::Done,
        Self::Failed,
        Self::Cancelled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Done => "done",
            Self::Failed => "failed",
            Self::Cancelled => "cancelled",
        }
    }
}

impl std::str::FromStr for CampaignJobState {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|state| state.as_str() == s)
            .ok_or_else(|| {
                format!("unknown state '{s}'; use queued, running, done, failed or cancelled")
            })
    }
}

#[derive(Clone, Debug, serde::Serialize, sqlx::FromRow, utoipa::ToSchema)]
pub struct JobRow {
    pub hash: String,
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: i64,
    pub seed: i64,
    pub state: CampaignJobState,
    pub attempts: i64,
    pub error: Option<String>,
    pub wall_seconds: Option<f64>,
    /// CPU seconds of the thread that ran it (its cost in core-seconds;
    /// none for a result that did not measure them).
    pub cpu_seconds: Option<f64>,
    /// The worker that delivered the result.
    pub done_by: Option<String>,
    /// Delivered results that failed their checks, and the last reason.
    pub bad_results: i64,
    pub bad_result: Option<String>,
    /// Its run length (an extended run is longer than the grid's).
    pub t_run: Option<f64>,
    /// The job whose shorter run this one continues, if any.
    pub extends: Option<String>,
}

/// A job that failed for good: its state point, seed and error.
#[derive(Clone, Debug, PartialEq)]
pub struct FailedJob {
    pub p0: f64,
    pub v0: f64,
    pub n: usize,
    pub seed: u64,
    pub error: String,
}

/// A stored result and its position in the order of acceptance.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct StoredResult {
    pub position: i64,
    #[sqlx(rename = "job_hash")]
    pub hash: String,
    #[sqlx(rename = "result")]
    pub json: String,
}

/// The salt of campaign spec hashes (they need no simulator version).
const CAMPAIGN_SALT: &str = "campaign";

/// The salt of job template hashes (a key in the store, not an identity).
const TEMPLATE_SALT: &str = "template";

impl Store {
    /// Creates the campaign and queues its jobs, reusing any job already
    /// known by its hash. The same spec under the same name returns the
    /// existing campaign (`created = false`); another spec under a taken name
    /// is a conflict.
    pub async fn create_campaign(
        &self,
        spec: &CampaignSpec,
        jobs: &[ExpandedJob],
    ) -> Result<(i64, bool), StoreError> {
        let hash = canonical_hash(CAMPAIGN_SALT, spec);
        let mut tx = self.write().await?;
        if let Some(row) = sqlx::query("SELECT id, spec_hash FROM campaigns WHERE name = ?")
            .bind(&spec.name)
            .fetch_optional(&mut *tx)
            .await?
        {
            let id: i64 = row.get("id");
            let existing: String = row.get("spec_hash");
            return if existing == hash {
                Ok((id, false))
            } else {
                Err(StoreError::Conflict(format!(
                    "a campaign named '{}' exists (id {id}) with a different spec; choose another name, or POST /api/campaigns/{id}/extend",
                    spec.name
                )))
            };
        }
        let id: i64 = sqlx::query("INSERT INTO campaigns (name, spec, spec_hash, created_at) VALUES (?, ?, ?, ?) RETURNING id")
            .bind(&spec.name)
            .bind(serde_json::to_string(spec).expect("spec serialises"))
            .bind(&hash)
            .bind(self.now())
            .fetch_one(&mut *tx)
            .await?
            .get("id");
        insert_jobs(&mut tx, id, jobs, self.now()).await?;
        tx.commit().await?;
        Ok((id, true))
    }

    /// Replaces the campaign's spec by a larger one and queues the jobs it
    /// adds; returns how many jobs were new to the campaign.
    pub async fn extend_campaign(
        &self,
        id: i64,
        spec: &CampaignSpec,
        jobs: &[ExpandedJob],
    ) -> Result<u64, StoreError> {
        let mut tx = self.write().await?;
        let updated = sqlx::query("UPDATE campaigns SET spec = ?, spec_hash = ? WHERE id = ?")
            .bind(serde_json::to_string(spec).expect("spec serialises"))
            .bind(canonical_hash(CAMPAIGN_SALT, spec))
            .bind(id)
            .execute(&mut *tx)
            .await?;
        if updated.rows_affected() == 0 {
            return Err(StoreError::NotFound(id));
        }
        let added = insert_jobs(&mut tx, id, jobs, self.now()).await?;
        tx.commit().await?;
        Ok(added)
    }

    /// Stops the campaign's queued jobs (those no active campaign shares).
    pub async fn cancel_campaign(&self, id: i64) -> Result<(), StoreError> {
        let done = sqlx::query("UPDATE campaigns SET cancelled = 1 WHERE id = ?")
            .bind(id)
            .execute(&self.writer)
            .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound(id));
        }
        Ok(())
    }

    pub async fn campaign_ids(&self) -> Result<Vec<i64>, StoreError> {
        Ok(sqlx::query("SELECT id FROM campaigns ORDER BY id")
            .fetch_all(&self.reader)
            .await?
            .iter()
            .map(|r| r.get("id"))
            .collect())
    }

    /// `NotFound` unless the campaign exists.
    pub async fn campaign_exists(&self, id: i64) -> Result<(), StoreError> {
        sqlx::query("SELECT 1 FROM campaigns WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.reader)
            .await?
            .map(|_| ())
            .ok_or(StoreError::NotFound(id))
    }

    /// The campaign of this name, if there is one.
    pub async fn campaign_by_name(&self, name: &str) -> Result<Option<CampaignRow>, StoreError> {
        Ok(self.campaign_rows(None, Some(name)).await?.pop())
    }

    /// Every campaign with its progress, oldest first.
    pub async fn campaigns(&self) -> Result<Vec<CampaignRow>, StoreError> {
        self.campaign_rows(None, None).await
    }

    pub async fn campaign(&self, id: i64) -> Result<CampaignRow, StoreError> {
        self.campaign_rows(Some(id), None)
            .await?
            .pop()
            .ok_or(StoreError::NotFound(id))
    }

    /// Campaigns (all, or the one of this id or name) with their job
    /// counts: one aggregate query, however many campaigns there are.
    async fn campaign_rows(
        &self,
        id: Option<i64>,
        name: Option<&str>,
    ) -> Result<Vec<CampaignRow>, StoreError> {
        let rows = sqlx::query(
            "SELECT c.id, c.name, c.spec, c.cancelled, c.created_at,
                COALESCE(SUM(j.state = 'queued'), 0) AS queued,
                -- Queued for no active campaign: they will not run (taken
                -- out of `queued` below).
                COALESCE(SUM(j.state = 'queued' AND c.cancelled = 1 AND NOT EXISTS (
                    SELECT 1 FROM campaign_jobs o JOIN campaigns oc ON oc.id = o.campaign_id
                    WHERE o.job_hash = j.hash AND oc.cancelled = 0)), 0) AS cancelled,
                COALESCE(SUM(j.state = 'running'), 0) AS running,
                COALESCE(SUM(j.state = 'done'), 0) AS done,
                COALESCE(SUM(j.state = 'failed'), 0) AS failed,
                AVG(j.wall_seconds) AS mean_seconds,
                COUNT(DISTINCT CASE WHEN j.state = 'running' THEN j.lease_owner END) AS workers,
                COALESCE(SUM(j.bad_results), 0) AS bad_results
             FROM campaigns c
             LEFT JOIN campaign_jobs cj ON cj.campaign_id = c.id
             LEFT JOIN jobs j ON j.hash = cj.job_hash
             WHERE (?1 IS NULL OR c.id = ?1) AND (?2 IS NULL OR c.name = ?2)
             GROUP BY c.id ORDER BY c.id",
        )
        .bind(id)
        .bind(name)
        .fetch_all(&self.reader)
        .await?;
        rows.iter()
            .map(|row| {
                let id: i64 = row.get("id");
                let spec: String = row.get("spec");
                Ok(CampaignRow {
                    id,
                    name: row.get("name"),
                    spec: serde_json::from_str(&spec).map_err(|e| {
                        StoreError::Corrupt(format!("the spec of campaign {id}: {e}"))
                    })?,
                    cancelled: row.get::<i64, _>("cancelled") != 0,
                    created_at: row.get("created_at"),
                    jobs: {
                        let mut jobs = JobCounts::from_row(row)?;
                        jobs.queued -= jobs.cancelled;
                        jobs
                    },
                    mean_job_seconds: row.get("mean_seconds"),
                    active_workers: row.get("workers"),
                    bad_results: row.get("bad_results"),
                })
            })
            .collect()
    }

    /// The campaign's jobs, optionally only those in one state.
    pub async fn campaign_jobs(
        &self,
        id: i64,
        state: Option<CampaignJobState>,
    ) -> Result<Vec<JobRow>, StoreError> {
        self.campaign_jobs_page(id, state, None, None).await
    }

    /// A page of [`Store::campaign_jobs`]: at most `limit` rows, those
    /// after the job `after` (a hash) in the table's order (p0, v0, N,
    /// seed), so the pages stay whole while jobs change state.
    pub async fn campaign_jobs_page(
        &self,
        id: i64,
        state: Option<CampaignJobState>,
        after: Option<&str>,
        limit: Option<i64>,
    ) -> Result<Vec<JobRow>, StoreError> {
        self.campaign_exists(id).await?;
        // The campaign's view of a job's state: queued in this cancelled
        // campaign and in no active one is cancelled (as the counts say).
        Ok(sqlx::query_as::<_, JobRow>(
            "SELECT * FROM (
               SELECT j.hash, j.p0, j.v0, j.n, j.seed, j.attempts, j.error, j.wall_seconds, j.cpu_seconds, j.done_by,
                    j.bad_results, j.bad_result, j.extends,
                    json_extract(COALESCE(t.spec, j.spec), '$.t_run') AS t_run,
                    CASE WHEN j.state = 'queued' AND c.cancelled = 1 AND NOT EXISTS (
                        SELECT 1 FROM campaign_jobs o JOIN campaigns oc ON oc.id = o.campaign_id
                        WHERE o.job_hash = j.hash AND oc.cancelled = 0)
                      THEN 'cancelled' ELSE j.state END AS state
               FROM campaign_jobs cj JOIN jobs j ON j.hash = cj.job_hash
               JOIN campaigns c ON c.id = cj.campaign_id
               LEFT JOIN job_templates t ON t.id = j.template_id
               WHERE cj.campaign_id = ?1
                 AND (?3 IS NULL OR (j.p0, j.v0, j.n, j.seed, j.hash) >
                     (SELECT a.p0, a.v0, a.n, a.seed, a.hash FROM jobs a WHERE a.hash = ?3)))
             WHERE ?2 IS NULL OR state = ?2
             ORDER BY p0, v0, n, seed, hash
             LIMIT COALESCE(?4, -1)",
        )
        .bind(id)
        .bind(state.map(CampaignJobState::as_str))
        .bind(after)
        .bind(limit)
        .fetch_all(&self.reader)
        .await?)
    }

    /// Per state point of the campaign (a spec template, or a job of an
    /// older version without one), what its cost is made of.
    pub async fn campaign_costs(&self, id: i64) -> Result<Vec<StatePointCost>, StoreError> {
        self.campaign_exists(id).await?;
        Ok(self
            .costs_of(Some(id))
            .await?
            .into_iter()
            .map(|(_, cost)| cost)
            .collect())
    }

    /// [`Store::campaign_costs`] of every campaign, by campaign id, in one
    /// query.
    pub async fn all_campaign_costs(
        &self,
    ) -> Result<std::collections::HashMap<i64, Vec<StatePointCost>>, StoreError> {
        let mut by_campaign = std::collections::HashMap::<i64, Vec<StatePointCost>>::new();
        for (id, cost) in self.costs_of(None).await? {
            by_campaign.entry(id).or_default().push(cost);
        }
        Ok(by_campaign)
    }

    async fn costs_of(&self, id: Option<i64>) -> Result<Vec<(i64, StatePointCost)>, StoreError> {
        let rows = sqlx::query(
            "SELECT cj.campaign_id AS id, COALESCE(t.spec, j.spec) AS spec, COUNT(*) AS jobs,
                    SUM(j.state = 'done') AS done, SUM(j.state = 'failed') AS failed,
                    TOTAL(CASE WHEN j.state = 'done' THEN COALESCE(j.cpu_seconds, j.wall_seconds) END) AS core,
                    TOTAL(CASE WHEN j.state = 'done' THEN j.wall_seconds END) AS wall,
                    MAX(j.seed) AS max_seed, MAX(j.template_id) AS template_id
             FROM campaign_jobs cj JOIN jobs j ON j.hash = cj.job_hash
             LEFT JOIN job_templates t ON t.id = j.template_id
             WHERE ?1 IS NULL OR cj.campaign_id = ?1
             GROUP BY cj.campaign_id, COALESCE(CAST(j.template_id AS TEXT), j.hash)",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        rows.iter()
            .map(|r| {
                let id: i64 = r.get("id");
                let text: String = r.get("spec");
                let spec = serde_json::from_str(&text).map_err(|e| {
                    StoreError::Corrupt(format!("a stored job spec of campaign {id}: {e}"))
                })?;
                let cost = StatePointCost {
                    spec,
                    template: text,
                    template_id: r.get("template_id"),
                    jobs: r.get::<i64, _>("jobs") as usize,
                    done: r.get::<i64, _>("done") as usize,
                    failed: r.get::<i64, _>("failed") as usize,
                    core_seconds: r.get("core"),
                    wall_seconds: r.get("wall"),
                    // Seeds are stored bit-cast to i64.
                    max_seed: r.get::<i64, _>("max_seed") as u64,
                };
                Ok((id, cost))
            })
            .collect()
    }

    /// Queues the jobs a campaign's targets decided on and records the
    /// decisions, in one transaction; returns the jobs new to the campaign.
    /// `extends` names, for each longer run among `jobs`, the job it
    /// continues.
    pub async fn add_target_jobs(
        &self,
        id: i64,
        jobs: &[ExpandedJob],
        extends: &[(String, String)],
        decisions: &[TargetDecision],
    ) -> Result<u64, StoreError> {
        let mut tx = self.write().await?;
        let added = insert_jobs(&mut tx, id, jobs, self.now()).await?;
        for (job, parent) in extends {
            sqlx::query("UPDATE jobs SET extends = ? WHERE hash = ? AND extends IS NULL")
                .bind(parent)
                .bind(job)
                .execute(&mut *tx)
                .await?;
        }
        for d in decisions {
            sqlx::query(
                "INSERT INTO target_decisions (campaign_id, at, p0, v0, n, seeds_added, reason)
                 VALUES (?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(id)
            .bind(d.at)
            .bind(d.p0)
            .bind(d.v0)
            .bind(d.n as i64)
            .bind(d.jobs_added)
            .bind(&d.reason)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(added)
    }

    /// The jobs of the campaign's runs of these templates, by template
    /// number, each run's by seed: what the targets' round reads, in one
    /// query (none without templates).
    pub async fn seed_jobs(
        &self,
        id: i64,
        templates: &[i64],
    ) -> Result<HashMap<i64, Vec<SeedJob>>, StoreError> {
        if templates.is_empty() {
            return Ok(HashMap::new());
        }
        let listed = serde_json::to_string(templates).expect("numbers serialise");
        let rows = sqlx::query(
            "SELECT j.template_id, j.hash, j.seed, j.state FROM campaign_jobs cj
             JOIN jobs j ON j.hash = cj.job_hash
             WHERE cj.campaign_id = ? AND j.template_id IN (SELECT value FROM json_each(?))
             ORDER BY j.template_id, j.seed",
        )
        .bind(id)
        .bind(listed)
        .fetch_all(&self.reader)
        .await?;
        let mut by_template = HashMap::<i64, Vec<SeedJob>>::new();
        for r in &rows {
            let state = match r.get::<JobState, _>("state") {
                JobState::Done => SeedState::Done,
                JobState::Failed => SeedState::Failed,
                JobState::Queued | JobState::Running => SeedState::Pending,
            };
            by_template
                .entry(r.get("template_id"))
                .or_default()
                .push(SeedJob {
                    hash: r.get("hash"),
                    // Seeds are stored bit-cast to i64.
                    seed: r.get::<i64, _>("seed") as u64,
                    state,
                });
        }
        Ok(by_template)
    }

    /// The decisions of the campaign's targets, oldest first.
    pub async fn target_decisions(&self, id: i64) -> Result<Vec<TargetDecision>, StoreError> {
        let rows = sqlx::query(
            "SELECT at, p0, v0, n, seeds_added, reason FROM target_decisions
             WHERE campaign_id = ? ORDER BY id",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        Ok(rows
            .iter()
            .map(|r| TargetDecision {
                at: r.get("at"),
                p0: r.get("p0"),
                v0: r.get("v0"),
                n: r.get::<i64, _>("n") as usize,
                // The column's name from before extensions were decisions.
                jobs_added: r.get("seeds_added"),
                reason: r.get("reason"),
            })
            .collect())
    }

    /// The stored result (JSON text) of one job.
    pub async fn result(&self, hash: &str) -> Result<Option<String>, StoreError> {
        Ok(sqlx::query("SELECT result FROM results WHERE job_hash = ?")
            .bind(hash)
            .fetch_optional(&self.reader)
            .await?
            .map(|r| r.get("result")))
    }

    /// The stored results (JSON text) of the campaign's finished jobs.
    pub async fn campaign_results(&self, id: i64) -> Result<Vec<String>, StoreError> {
        Ok(self
            .campaign_results_after(id, 0)
            .await?
            .into_iter()
            .map(|r| r.json)
            .collect())
    }

    /// The campaign's results accepted after `position` (0: all), in the
    /// order they were accepted.
    pub async fn campaign_results_after(
        &self,
        id: i64,
        position: i64,
    ) -> Result<Vec<StoredResult>, StoreError> {
        // From the start: the campaign's links, then a result each. After
        // a position: the results since, then a link lookup each, so a
        // refresh costs the new results rather than the campaign's size.
        let sql = if position == 0 {
            "SELECT r.rowid AS position, r.job_hash, r.result FROM campaign_jobs cj
             JOIN results r ON r.job_hash = cj.job_hash
             WHERE cj.campaign_id = ?1 AND r.rowid > ?2 ORDER BY r.rowid"
        } else {
            "SELECT r.rowid AS position, r.job_hash, r.result FROM results r
             WHERE r.rowid > ?2 AND EXISTS (
                 SELECT 1 FROM campaign_jobs cj WHERE cj.campaign_id = ?1 AND cj.job_hash = r.job_hash)
             ORDER BY r.rowid"
        };
        Ok(sqlx::query_as::<_, StoredResult>(sql)
            .bind(id)
            .bind(position)
            .fetch_all(&self.reader)
            .await?)
    }

    /// The campaign's jobs that failed for good.
    pub async fn campaign_failures(&self, id: i64) -> Result<Vec<FailedJob>, StoreError> {
        let rows = sqlx::query(
            // Through the index on the state: failed jobs are few.
            "SELECT j.p0, j.v0, j.n, j.seed, j.error FROM jobs j
             WHERE j.state = 'failed' AND EXISTS (
                 SELECT 1 FROM campaign_jobs cj WHERE cj.campaign_id = ? AND cj.job_hash = j.hash)
             ORDER BY j.p0, j.v0, j.n, j.seed",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        Ok(rows
            .iter()
            .map(|r| FailedJob {
                p0: r.get("p0"),
                v0: r.get("v0"),
                n: r.get::<i64, _>("n") as usize,
                seed: r.get::<i64, _>("seed") as u64,
                error: r
                    .get::<Option<String>, _>("error")
                    .unwrap_or_else(|| "no reason recorded".into()),
            })
            .collect())
    }
}

/// Rows per multi-row INSERT: at 8 parameters each, 16 000 parameters,
/// half SQLite's limit of 32 766; 100 000 jobs take 50 statements per table
/// instead of 100 000.
const INSERT_BATCH: usize = 2000;

/// Inserts jobs not yet known and links all of them to the campaign;
/// returns how many links were new.
async fn insert_jobs(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    campaign: i64,
    jobs: &[ExpandedJob],
    created: f64,
) -> Result<u64, sqlx::Error> {
    // One template per state point; jobs name theirs by id. Templates are
    // found by their hash, a short key, not by their text.
    let mut distinct: Vec<(&str, String)> = Vec::new();
    let mut seen: HashSet<&str> = HashSet::new();
    for job in jobs {
        if seen.insert(&job.template) {
            distinct.push((&job.template, hash_text(TEMPLATE_SALT, &job.template)));
        }
    }
    let mut by_hash: HashMap<&str, &str> = HashMap::with_capacity(distinct.len());
    for (text, hash) in &distinct {
        by_hash.insert(hash.as_str(), text);
    }
    let mut templates: HashMap<&str, i64> = HashMap::with_capacity(distinct.len());
    for batch in distinct.chunks(INSERT_BATCH) {
        let mut insert =
            QueryBuilder::<Sqlite>::new("INSERT OR IGNORE INTO job_templates (hash, spec) ");
        insert.push_values(batch, |mut row, (text, hash)| {
            row.push_bind(hash.as_str()).push_bind(*text);
        });
        insert.build().execute(&mut **tx).await?;
        let mut select =
            QueryBuilder::<Sqlite>::new("SELECT id, hash FROM job_templates WHERE hash IN ");
        select.push_tuples(batch, |mut row, (_, hash)| {
            row.push_bind(hash.as_str());
        });
        for row in select.build().fetch_all(&mut **tx).await? {
            let hash: String = row.get("hash");
            let text = *by_hash.get(hash.as_str()).expect("a template asked for");
            templates.insert(text, row.get("id"));
        }
    }
    let mut linked = 0;
    for batch in jobs.chunks(INSERT_BATCH) {
        let mut insert = QueryBuilder::<Sqlite>::new(
            "INSERT OR IGNORE INTO jobs (hash, spec, template_id, p0, v0, n, seed, created_at) ",
        );
        insert.push_values(batch, |mut row, job| {
            row.push_bind(job.hash.as_str())
                .push_bind("")
                .push_bind(templates[&*job.template])
                .push_bind(job.spec.p0)
                .push_bind(job.spec.v0)
                .push_bind(job.spec.n as i64)
                // Bit for bit: read back with `as u64`.
                .push_bind(job.spec.seed as i64)
                .push_bind(created);
        });
        insert.build().execute(&mut **tx).await?;
        let mut link = QueryBuilder::<Sqlite>::new(
            "INSERT OR IGNORE INTO campaign_jobs (campaign_id, job_hash) ",
        );
        link.push_values(batch, |mut row, job| {
            row.push_bind(campaign).push_bind(job.hash.as_str());
        });
        linked += link.build().execute(&mut **tx).await?.rows_affected();
    }
    Ok(linked)
}
