//! Campaign routes.

use std::collections::{BTreeMap, HashSet};

use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::StatusCode;
use axum::Json;
use serde::{Deserialize, Serialize};

use crate::campaign::{check_job_count, expand, run_lengths, CampaignSpec, Limits, Seeds};
use crate::job::FieldError;
use crate::num::Num;
use crate::plan::StatePointCost;
use crate::plan::{plan_campaign, Correction, Plan};
use crate::service::events::Event;
use crate::service::live::Analyses;
use crate::service::targets::TargetView;
use crate::store::{CampaignJobState, CampaignRow, JobCounts, JobRow};
use crate::targets::TargetState;

use super::error::{CampaignAnswers, ErrorBody};
use super::extract::{decode, CampaignId, JsonBody, RawBody};
use super::{blocking, ApiError, AppState};

/// A campaign as the API shows it.
#[derive(Serialize, utoipa::ToSchema)]
pub struct CampaignView {
    pub id: i64,
    pub name: String,
    pub description: String,
    pub state: CampaignState,
    pub jobs: JobCounts,
    pub job_count: i64,
    pub created_at: f64,
    /// Mean wall time of the finished jobs, seconds.
    pub mean_job_seconds: Option<f64>,
    /// Workers running this campaign's jobs now.
    pub active_workers: i64,
    /// Remaining jobs times the mean job time over the active workers.
    pub eta_seconds: Option<f64>,
    /// Delivered results refused by their checks (see the jobs' `bad_result`).
    pub bad_results: i64,
    /// Results in the tables now (null before the first analysis).
    pub results_analysed: Option<usize>,
    /// Why the latest refresh of the tables failed; they are then those of
    /// the refresh before.
    pub analysis_error: Option<String>,
    /// Predicted core-hours against measured, once the cost model is
    /// measured (null before).
    pub cost: Option<Correction>,
    /// `met`, `working`, `budget_spent` or `max_seeds`; null without
    /// targets (or before the first analysis).
    pub target_state: Option<TargetState>,
    /// Each state point's error against its target, and every seed the
    /// targets added.
    pub target: Option<TargetView>,
    pub spec: CampaignSpec,
}

/// Where a campaign stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum CampaignState {
    /// Jobs are queued or running, its targets may add seeds, or its tables
    /// do not hold every finished job yet.
    Running,
    /// Nothing left to run, and the tables hold every result.
    Done,
    /// Cancelled: its queued jobs will not run for it.
    Cancelled,
}

impl CampaignView {
    fn new(row: CampaignRow, analyses: &Analyses) -> Self {
        let published = analyses.peek(row.id);
        let mut view = CampaignView::from(row);
        view.results_analysed = published.as_ref().map(|s| s.results);
        view.analysis_error = published.as_ref().and_then(|s| s.error.clone());
        view.target = published.and_then(|s| s.targets.as_deref().cloned());
        view.target_state = view.target.as_ref().map(|t| t.state);
        // Seeds may follow the last job: done means the targets add none
        // (and have been looked at), and that the tables hold every
        // finished job (the refresher folds results in just after they
        // are stored) or say why they cannot (a failed analysis keeps its
        // last good count, which no later result would raise).
        let undecided = view.spec.target.is_set() && view.target.is_none();
        let unfolded = view.analysis_error.is_none()
            && (view.results_analysed.unwrap_or(0) as i64) < view.jobs.done;
        if view.state == CampaignState::Done
            && (view.target_state == Some(TargetState::Working) || undecided || unfolded)
        {
            view.state = CampaignState::Running;
        }
        view
    }
}

impl From<CampaignRow> for CampaignView {
    fn from(row: CampaignRow) -> Self {
        let remaining = row.jobs.queued + row.jobs.running;
        let state = if row.cancelled {
            CampaignState::Cancelled
        } else if remaining > 0 {
            CampaignState::Running
        } else {
            CampaignState::Done
        };
        let eta_seconds = row.mean_job_seconds.map(|mean| {
            if remaining == 0 {
                0.0
            } else {
                remaining as f64 * mean / row.active_workers.max(1) as f64
            }
        });
        CampaignView {
            id: row.id,
            name: row.name,
            description: row.spec.description.clone(),
            state,
            job_count: row.jobs.total(),
            jobs: row.jobs,
            created_at: row.created_at,
            mean_job_seconds: row.mean_job_seconds,
            active_workers: row.active_workers,
            eta_seconds,
            bad_results: row.bad_results,
            results_analysed: None,
            analysis_error: None,
            cost: None,
            target_state: None,
            target: None,
            spec: row.spec,
        }
    }
}

/// The campaign's cost, predicted per job by the cost model and measured
/// for the jobs done; `None` until the model is measured.
async fn cost_of(state: &AppState, id: i64) -> Result<Option<Correction>, ApiError> {
    let Some(model) = state.cost_model_if_ready() else {
        return Ok(None);
    };
    let points = state.store.campaign_costs(id).await?;
    Ok(Some(StatePointCost::correction(&points, &model)))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateQuery {
    #[serde(default)]
    dry_run: bool,
}

/// What a submission answers: the campaign stored, or a dry run's plan.
#[derive(Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum CreateAnswer {
    Submitted(Submitted),
    Plan(Plan),
}

/// A stored campaign, its number of jobs, and what its grid is planned to
/// cost on this machine.
#[derive(Serialize, utoipa::ToSchema)]
pub struct Submitted {
    pub id: i64,
    pub job_count: usize,
    /// The grid's predicted core-hours (its first round, before targets).
    pub core_hours: f64,
    /// What the grid cannot give, and a long campaign said to be long.
    pub warnings: Vec<String>,
    /// With `dt = "auto"`: the step of each (p0, v0), and why.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub dt_choices: Vec<crate::campaign::DtChoice>,
}

/// Past this many core-hours a submission's answer says it is long.
pub const LONG_CAMPAIGN_CORE_HOURS: f64 = 24.0;

/// A campaign after an extension: its jobs in all, and those just queued.
#[derive(Serialize, utoipa::ToSchema)]
pub struct Extended {
    pub id: i64,
    pub job_count: usize,
    pub added: u64,
}

/// Submits a campaign; the same spec again returns the campaign stored.
/// With `dry_run=true`, answers its plan (the predicted cost of its grid on
/// this machine) and stores and queues nothing.
#[utoipa::path(post, path = "/api/campaigns", tag = "campaigns",
    request_body = CampaignSpec, security(("bearer" = [])),
    params(("dry_run" = Option<bool>, Query, description = "true: answer the plan, queue nothing")),
    responses(
        (status = 201, description = "stored, its jobs queued", body = Submitted),
        (status = 200, description = "this spec was submitted before (`Submitted`), or the dry run's plan (`Plan`)", body = CreateAnswer),
        (status = 400, description = "the body is not JSON, or the query is wrong", body = ErrorBody),
        (status = 401, description = "the token is missing or wrong", body = ErrorBody),
        (status = 409, description = "the name is taken by another spec", body = ErrorBody),
        (status = 413, description = "the body is larger than the limit", body = ErrorBody),
        (status = 422, description = "a field is wrong (`field` names it)", body = ErrorBody),
    ))]
pub async fn create(
    State(state): State<AppState>,
    query: Result<Query<CreateQuery>, QueryRejection>,
    RawBody(raw): RawBody,
) -> Result<(StatusCode, Json<CreateAnswer>), ApiError> {
    let Query(query) =
        query.map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "query", e.body_text()))?;
    let limits = state.limits;
    if query.dry_run {
        let spec: CampaignSpec = blocking(move || decode(&raw)).await??;
        let (model, source) = state.cost_model().await?;
        let mut plan = blocking(move || -> Result<Plan, ApiError> {
            Ok(plan_campaign(&spec, &limits, &model, 1)?)
        })
        .await??;
        plan.model_source = Some(source);
        return Ok((StatusCode::OK, Json(CreateAnswer::Plan(plan))));
    }
    let started = std::time::Instant::now();
    // Parsing, checking, expanding and hashing cost up to a second for a
    // campaign at the job limit: never on the runtime's threads.
    let (spec, jobs) = blocking(move || -> Result<_, ApiError> {
        let spec = decode(&raw)?;
        let jobs = expand(&spec, &limits)?;
        Ok((spec, jobs))
    })
    .await??;
    let expanded = started.elapsed();
    let model = state.cost_model().await?.0;
    let specs: Vec<_> = jobs.iter().map(|j| j.spec.clone()).collect();
    let plan = blocking(move || crate::plan::plan_jobs(&specs, &model, 1)).await?;
    let grid = plan.core_hours;
    let mut warnings = plan.warnings;
    if grid > LONG_CAMPAIGN_CORE_HOURS {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        warnings.push(format!(
            "a long campaign: {grid:.0} core-hours predicted for its grid by this machine's cost model, about {:.0} hours on its {cores} cores; POST /api/campaigns/{{id}}/cancel stops it",
            grid / cores as f64
        ));
    }
    // A budget below what the grid itself costs cannot be kept.
    if let Some(budget) = spec.target.budget_core_hours {
        if budget < grid {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "target.budget_core_hours",
                format!("is {budget}, below the {grid:.4} core-hours the grid's first round is predicted to cost; raise it, or shrink the grid"),
            ));
        }
    }
    let (id, created) = state.store.create_campaign(&spec, &jobs).await?;
    // The tables (and the targets) are built now, not at the first result:
    // a grid computed before may have every result already.
    state.analyses.rebuild(id);
    tracing::info!(
        expand_ms = expanded.as_millis() as u64,
        store_ms = (started.elapsed() - expanded).as_millis() as u64,
        "campaign stored"
    );
    state.wake.notify_waiters();
    let _ = state.events.send(Event::Campaign { id });
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    tracing::info!(id, name = %spec.name, jobs = jobs.len(), created, "campaign submitted");
    Ok((
        status,
        Json(CreateAnswer::Submitted(Submitted {
            id,
            job_count: jobs.len(),
            core_hours: grid,
            warnings,
            dt_choices: crate::campaign::dt_choices(&spec)?,
        })),
    ))
}

#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    /// Only the campaign of this name (an empty list if there is none).
    name: Option<String>,
}

/// Every campaign with its progress, or the one of a name.
#[utoipa::path(get, path = "/api/campaigns", tag = "campaigns", operation_id = "list_campaigns",
    params(ListQuery),
    responses(
        (status = 200, description = "the campaigns, oldest first (with `name`: that one, or none)", body = Vec<CampaignView>),
        (status = 400, description = "an unknown query parameter", body = ErrorBody),
    ))]
pub async fn list(
    State(state): State<AppState>,
    query: Result<Query<ListQuery>, QueryRejection>,
) -> Result<Json<Vec<CampaignView>>, ApiError> {
    let Query(query) =
        query.map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "query", e.body_text()))?;
    let rows = match &query.name {
        Some(name) => state
            .store
            .campaign_by_name(name)
            .await?
            .into_iter()
            .collect(),
        None => state.store.campaigns().await?,
    };
    // The costs of all campaigns in one query, not one per campaign.
    let model = state.cost_model_if_ready();
    let mut costs = match (&model, &query.name, rows.first()) {
        (None, ..) | (_, _, None) => Default::default(),
        (Some(_), Some(_), Some(row)) => {
            std::collections::HashMap::from([(row.id, state.store.campaign_costs(row.id).await?)])
        }
        (Some(_), None, Some(_)) => state.store.all_campaign_costs().await?,
    };
    let views = rows
        .into_iter()
        .map(|row| {
            let mut view = CampaignView::new(row, &state.analyses);
            view.cost = model.as_ref().map(|model| {
                StatePointCost::correction(&costs.remove(&view.id).unwrap_or_default(), model)
            });
            view
        })
        .collect();
    Ok(Json(views))
}

/// One campaign with its progress, its spec and the state of its tables.
#[utoipa::path(get, path = "/api/campaigns/{id}", tag = "campaigns", params(("id" = i64, Path, description = "the campaign's id")),
    responses(
        (status = 200, description = "the campaign", body = CampaignView),
        (status = 400, description = "the id is not a whole number", body = ErrorBody),
        CampaignAnswers,
    ))]
pub async fn show(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
) -> Result<Json<CampaignView>, ApiError> {
    let mut view = CampaignView::new(state.store.campaign(id).await?, &state.analyses);
    view.cost = cost_of(&state, id).await?;
    Ok(Json(view))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobsQuery {
    state: Option<String>,
    /// At most this many rows (1 to 10 000).
    limit: Option<i64>,
    /// The rows after this job (the hash of a page's last row).
    after: Option<String>,
}

/// The campaign's jobs with their parameters, attempts and errors.
#[utoipa::path(get, path = "/api/campaigns/{id}/jobs", tag = "campaigns",
    params(("id" = i64, Path, description = "the campaign's id"),
        ("state" = Option<String>, Query, description = "only jobs in this state: queued, running, done, failed, or cancelled (queued in this cancelled campaign and in no active one)"),
        ("limit" = Option<i64>, Query, description = "at most this many rows, 1 to 10 000 (default: all)"),
        ("after" = Option<String>, Query, description = "the rows after this job's hash (the last row of the page before)")),
    responses(
        (status = 200, description = "the jobs, ordered by p0, v0, N, seed", body = Vec<JobRow>),
        (status = 400, description = "an unknown state or query field", body = ErrorBody),
        CampaignAnswers,
    ))]
pub async fn jobs(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    query: Result<Query<JobsQuery>, QueryRejection>,
) -> Result<Json<Vec<JobRow>>, ApiError> {
    let Query(query) =
        query.map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "query", e.body_text()))?;
    let job_state = match &query.state {
        Some(s) => Some(
            s.parse::<CampaignJobState>()
                .map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "state", e))?,
        ),
        None => None,
    };
    if query.limit.is_some_and(|l| !(1..=10_000).contains(&l)) {
        return Err(ApiError::field(
            StatusCode::BAD_REQUEST,
            "limit",
            "a page is 1 to 10 000 rows",
        ));
    }
    if let Some(after) = &query.after {
        if state.store.job_state(after).await?.is_none() {
            return Err(ApiError::field(
                StatusCode::BAD_REQUEST,
                "after",
                format!("no job '{after}'; give the hash of the last row of the page before"),
            ));
        }
    }
    Ok(Json(
        state
            .store
            .campaign_jobs_page(id, job_state, query.after.as_deref(), query.limit)
            .await?,
    ))
}

/// Stops the campaign's queued jobs; running ones finish.
#[utoipa::path(post, path = "/api/campaigns/{id}/cancel", tag = "campaigns", params(("id" = i64, Path, description = "the campaign's id")),
    security(("bearer" = [])),
    responses(
        (status = 200, description = "the campaign, cancelled", body = CampaignView),
        CampaignAnswers,
    ))]
pub async fn cancel(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
) -> Result<Json<CampaignView>, ApiError> {
    state.store.cancel_campaign(id).await?;
    let _ = state.events.send(Event::Campaign { id });
    tracing::info!(id, "campaign cancelled");
    let mut view = CampaignView::new(state.store.campaign(id).await?, &state.analyses);
    view.cost = cost_of(&state, id).await?;
    Ok(Json(view))
}

/// More of a campaign: values added to the grid lists, more seeds, and run
/// lengths for new `v0` values.
#[derive(Deserialize, Default, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Extension {
    #[serde(default)]
    grid: GridExtension,
    /// `t_run` entries for new `v0` values, when the campaign keys `t_run` by `v0`.
    #[serde(default)]
    t_run: BTreeMap<String, f64>,
}

#[derive(Deserialize, Default, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct GridExtension {
    #[serde(default)]
    p0: Vec<f64>,
    #[serde(default)]
    v0: Vec<f64>,
    #[serde(default, rename = "N")]
    n: Vec<usize>,
    /// A count raises the seeds to `0..count`; a list adds those seeds.
    seeds: Option<Seeds>,
}

/// Appends the values of `new` not in `list` yet, in order.
fn append_new<T: Copy, K: std::hash::Hash + Eq>(
    list: &mut Vec<T>,
    new: Vec<T>,
    key: impl Fn(T) -> K,
) {
    let mut seen: HashSet<K> = list.iter().map(|&x| key(x)).collect();
    for x in new {
        if seen.insert(key(x)) {
            list.push(x);
        }
    }
}

impl Extension {
    fn apply(self, mut spec: CampaignSpec, limits: &Limits) -> Result<CampaignSpec, FieldError> {
        let grid = &mut spec.grid;
        append_new(&mut grid.p0, self.grid.p0, Num);
        append_new(&mut grid.v0, self.grid.v0, Num);
        append_new(&mut grid.n, self.grid.n, |n| n);
        if let Some(seeds) = self.grid.seeds {
            // A count is checked against the limit before it is listed.
            if let Seeds::Count(k) = seeds {
                let mut probe = grid.clone();
                probe.seeds = Seeds::Count(k.max(grid.seeds.count()));
                check_job_count(&probe, limits)?;
            }
            let mut list = grid.seeds.list();
            let new = match seeds {
                Seeds::Count(k) => {
                    if k < list.len() as u64 {
                        return Err(FieldError::new(
                            "grid.seeds",
                            format!(
                                "the campaign has {} seeds already; a count only raises it",
                                list.len()
                            ),
                        ));
                    }
                    (0..k).collect()
                }
                Seeds::List(v) => v,
            };
            append_new(&mut list, new, |s| s);
            grid.seeds = Seeds::List(list);
        }
        if !self.t_run.is_empty() {
            match &mut spec.run.t_run {
                crate::campaign::RunLength::PerV0(table) => {
                    // A v0 keeps its run length: another would be new jobs
                    // at the same state points, mixed into its averages.
                    let known = run_lengths(table)?;
                    // Its keys are numbers, each v0 once (named as in the body).
                    run_lengths(&self.t_run).map_err(|e| {
                        let field = e.field.strip_prefix("run.").unwrap_or(&e.field).to_string();
                        FieldError::new(&field, e.message)
                    })?;
                    for (key, t) in self.t_run {
                        let v0 = Num(key.trim().parse::<f64>().expect("checked"));
                        match known.get(&v0) {
                            Some(&old) if old != t => {
                                return Err(FieldError::new(
                                    &format!("t_run.{key}"),
                                    format!("this v0 runs for {old} already; a campaign keeps one run length per v0 (start a new campaign for another)"),
                                ))
                            }
                            Some(_) => {}
                            None => {
                                table.insert(key, t);
                            }
                        }
                    }
                }
                crate::campaign::RunLength::Fixed(_) => {
                    return Err(FieldError::new(
                        "t_run",
                        "this campaign has one t_run for every v0; a table cannot be added",
                    ))
                }
            }
        }
        Ok(spec)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtendQuery {
    #[serde(default)]
    dry_run: bool,
}

/// What an extension answers: the campaign extended, or a dry run's plan.
#[derive(Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum ExtendAnswer {
    Extended(Extended),
    Plan(Box<ExtensionPlan>),
}

/// An extension not made: the jobs it would add and their predicted cost.
#[derive(Serialize, utoipa::ToSchema)]
pub struct ExtensionPlan {
    pub id: i64,
    /// The campaign's jobs after the extension.
    pub job_count: usize,
    /// The jobs the extension would add.
    pub added: usize,
    /// The plan of the added jobs alone.
    pub plan: Plan,
}

/// Adds grid values, seeds or run lengths; only the new jobs are queued.
/// With `dry_run=true`, answers the jobs it would add and their plan, and
/// stores and queues nothing.
#[utoipa::path(post, path = "/api/campaigns/{id}/extend", tag = "campaigns",
    params(("id" = i64, Path, description = "the campaign's id"),
        ("dry_run" = Option<bool>, Query, description = "true: answer the jobs it would add and their plan, change nothing")),
    request_body = Extension, security(("bearer" = [])),
    responses(
        (status = 200, description = "the campaign's jobs now, and those added (`Extended`), or the dry run's (`ExtensionPlan`)", body = ExtendAnswer),
        (status = 400, description = "the body is not JSON, or the query is wrong", body = ErrorBody),
        CampaignAnswers,
        (status = 409, description = "the campaign is cancelled", body = ErrorBody),
        (status = 422, description = "a field is wrong (`field` names it)", body = ErrorBody),
    ))]
pub async fn extend(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    query: Result<Query<ExtendQuery>, QueryRejection>,
    JsonBody(extension): JsonBody<Extension>,
) -> Result<Json<ExtendAnswer>, ApiError> {
    let Query(query) =
        query.map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "query", e.body_text()))?;
    let current = state.store.campaign(id).await?;
    if current.cancelled {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "this campaign is cancelled: its new jobs would never run; submit a new campaign (under another name) instead",
        ));
    }
    let limits = state.limits;
    let (spec, jobs) = blocking(move || -> Result<_, ApiError> {
        let spec = extension.apply(current.spec, &limits)?;
        let jobs = expand(&spec, &limits)?;
        Ok((spec, jobs))
    })
    .await??;
    if query.dry_run {
        let known: HashSet<String> = state
            .store
            .campaign_jobs(id, None)
            .await?
            .into_iter()
            .map(|j| j.hash)
            .collect();
        let job_count = jobs.len();
        let new: Vec<_> = jobs
            .into_iter()
            .filter(|j| !known.contains(&j.hash))
            .map(|j| j.spec)
            .collect();
        let (model, source) = state.cost_model().await?;
        let added = new.len();
        let mut plan = blocking(move || crate::plan::plan_jobs(&new, &model, 1)).await?;
        plan.model_source = Some(source);
        return Ok(Json(ExtendAnswer::Plan(Box::new(ExtensionPlan {
            id,
            job_count,
            added,
            plan,
        }))));
    }
    let added = state.store.extend_campaign(id, &spec, &jobs).await?;
    state.wake.notify_waiters();
    // Its jobs may include results accepted long ago, for another campaign.
    state.analyses.rebuild(id);
    let _ = state.events.send(Event::Campaign { id });
    tracing::info!(id, added, "campaign extended");
    Ok(Json(ExtendAnswer::Extended(Extended {
        id,
        job_count: jobs.len(),
        added,
    })))
}
