//! The analysis tables: JSON by default, CSV with `?format=csv`.

use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};

use crate::analysis::campaign::{CampaignAnalysis, Key};
use crate::analysis::p0::{FitRow, LengthRow};
use crate::analysis::statepoint::{Curves, Summary};
use crate::report::{to_csv, FitCsvRow};

use super::error::ErrorBody;
use super::extract::CampaignId;
use super::{ApiError, AppState};

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Format {
    format: Option<String>,
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Json,
    Csv,
}

fn kind(format: &Option<String>) -> Result<Kind, ApiError> {
    match format.as_deref() {
        None | Some("json") => Ok(Kind::Json),
        Some("csv") => Ok(Kind::Csv),
        Some(other) => Err(ApiError::field(
            StatusCode::BAD_REQUEST,
            "format",
            format!("unknown format '{other}'; use json or csv"),
        )),
    }
}

fn query<T>(q: Result<Query<T>, QueryRejection>) -> Result<T, ApiError> {
    q.map(|Query(q)| q)
        .map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "query", e.body_text()))
}

/// Rows as JSON or as CSV with a header line.
fn table<T: Serialize>(rows: &[T], kind: Kind) -> Result<Response, ApiError> {
    if kind == Kind::Json {
        return Ok(Json(rows).into_response());
    }
    let bytes = to_csv(rows).map_err(|e| {
        tracing::error!("csv: {e}");
        ApiError::internal()
    })?;
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], bytes).into_response())
}

/// The rows `pick` takes from the campaign's analysis, and the format asked for.
async fn analysis_rows<T>(
    state: &AppState,
    id: i64,
    q: Result<Query<Format>, QueryRejection>,
    pick: impl FnOnce(&CampaignAnalysis) -> Vec<T>,
) -> Result<(Vec<T>, Kind), ApiError> {
    let kind = kind(&query(q)?.format)?;
    let snapshot = state.analyses.snapshot(id).await?;
    let rows = pick(&snapshot.analysis);
    Ok((rows, kind))
}

/// Per state point: tau, the chi4 peak, D_eff, the shape index, with errors and flags.
#[utoipa::path(get, path = "/api/campaigns/{id}/statepoints", tag = "tables",
    params(("id" = i64, Path, description = "the campaign's id"), ("format" = Option<String>, Query, description = "json (default) or csv")),
    responses(
        (status = 200, description = "one row per (p0, v0, N) (CSV with a header line under ?format=csv)", body = Vec<Summary>),
        (status = 400, description = "an unknown format or query field", body = ErrorBody),
        (status = 404, description = "no such campaign", body = ErrorBody),
        (status = 503, description = "the first analysis is still being built; ask again", body = ErrorBody),
    ))]
pub async fn statepoints(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    q: Result<Query<Format>, QueryRejection>,
) -> Result<Response, ApiError> {
    let (rows, kind) = analysis_rows(&state, id, q, CampaignAnalysis::statepoints).await?;
    table(&rows, kind)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurveQuery {
    p0: Option<f64>,
    v0: Option<f64>,
    #[serde(rename = "N")]
    n: Option<usize>,
    format: Option<String>,
}

#[derive(Serialize)]
struct CurveRow {
    t: f64,
    fs: f64,
    fs_err: Option<f64>,
    chi4: f64,
    chi4_err: Option<f64>,
    msd: f64,
    msd_err: Option<f64>,
}

/// Fs, chi4 and the MSD against the lag at one state point.
#[utoipa::path(get, path = "/api/campaigns/{id}/curves", tag = "tables",
    params(("id" = i64, Path, description = "the campaign's id"), ("format" = Option<String>, Query, description = "json (default) or csv"),
        ("p0" = f64, Query, description = "the state point's p0"),
        ("v0" = f64, Query, description = "the state point's v0"),
        ("N" = usize, Query, description = "the state point's N")),
    responses(
        (status = 200, description = "the pooled curves with bootstrap errors (rows t, fs, fs_err, ... under ?format=csv)", body = Curves),
        (status = 400, description = "a state-point field is missing, or an unknown query field", body = ErrorBody),
        (status = 404, description = "no such campaign, or no finished job at that state point", body = ErrorBody),
        (status = 503, description = "the first analysis is still being built; ask again", body = ErrorBody),
    ))]
pub async fn curves(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    q: Result<Query<CurveQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let q = query(q)?;
    let kind = kind(&q.format)?;
    let missing = |name: &str| {
        ApiError::field(
            StatusCode::BAD_REQUEST,
            name,
            format!("give the state point: ?p0=..&v0=..&N=.. ({name} is missing)"),
        )
    };
    let key = Key::new(
        q.p0.ok_or_else(|| missing("p0"))?,
        q.v0.ok_or_else(|| missing("v0"))?,
        q.n.ok_or_else(|| missing("N"))?,
    );
    let snapshot = state.analyses.snapshot(id).await?;
    let Some(c) = snapshot.analysis.curves(&key) else {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!(
                "no finished job at p0 = {}, v0 = {}, N = {} yet",
                key.p0.0, key.v0.0, key.n
            ),
        ));
    };
    if kind == Kind::Json {
        return Ok(Json(c).into_response());
    }
    let rows: Vec<CurveRow> = (0..c.t.len())
        .map(|i| CurveRow {
            t: c.t[i],
            fs: c.fs[i],
            fs_err: c.fs_err[i],
            chi4: c.chi4[i],
            chi4_err: c.chi4_err[i],
            msd: c.msd[i],
            msd_err: c.msd_err[i],
        })
        .collect();
    table(&rows, kind)
}

/// Per (p0, v0): xi_d and xi_s from the collapses, with errors and flags.
#[utoipa::path(get, path = "/api/campaigns/{id}/lengths", tag = "tables",
    params(("id" = i64, Path, description = "the campaign's id"), ("format" = Option<String>, Query, description = "json (default) or csv")),
    responses(
        (status = 200, description = "one row per (p0, v0) (CSV with a header line under ?format=csv)", body = Vec<LengthRow>),
        (status = 400, description = "an unknown format or query field", body = ErrorBody),
        (status = 404, description = "no such campaign", body = ErrorBody),
        (status = 503, description = "the first analysis is still being built; ask again", body = ErrorBody),
    ))]
pub async fn lengths(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    q: Result<Query<Format>, QueryRejection>,
) -> Result<Response, ApiError> {
    let (rows, kind) = analysis_rows(&state, id, q, CampaignAnalysis::lengths).await?;
    table(&rows, kind)
}

/// The power-law fits per p0 and quantity: exponent, vc, amplitude, chi2, points used and dropped.
#[utoipa::path(get, path = "/api/campaigns/{id}/fits", tag = "tables",
    params(("id" = i64, Path, description = "the campaign's id"), ("format" = Option<String>, Query, description = "json (default) or csv")),
    responses(
        (status = 200, description = "one row per (p0, quantity) (CSV with a header line under ?format=csv)", body = Vec<FitRow>),
        (status = 400, description = "an unknown format or query field", body = ErrorBody),
        (status = 404, description = "no such campaign", body = ErrorBody),
        (status = 503, description = "the first analysis is still being built; ask again", body = ErrorBody),
    ))]
pub async fn fits(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    q: Result<Query<Format>, QueryRejection>,
) -> Result<Response, ApiError> {
    let (rows, kind) = analysis_rows(&state, id, q, CampaignAnalysis::fits).await?;
    if kind == Kind::Json {
        return Ok(Json(rows).into_response());
    }
    let csv_rows: Vec<FitCsvRow> = rows.iter().map(FitCsvRow::from).collect();
    table(&csv_rows, kind)
}

/// `z` and the beta regime per p0.
#[utoipa::path(get, path = "/api/campaigns/{id}/mct", tag = "tables", params(("id" = i64, Path, description = "the campaign's id")),
    responses(
        (status = 200, description = "per p0: `z`, and the beta-regime exponents per v0", body = Vec<serde_json::Value>),
        (status = 404, description = "no such campaign", body = ErrorBody),
        (status = 503, description = "the first analysis is still being built; ask again", body = ErrorBody),
    ))]
pub async fn mct(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
) -> Result<Response, ApiError> {
    let snapshot = state.analyses.snapshot(id).await?;
    let rows = snapshot.analysis.mct();
    Ok(Json(rows).into_response())
}
