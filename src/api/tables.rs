//! The analysis tables: JSON by default, CSV with `?format=csv`.

use axum::extract::rejection::QueryRejection;
use axum::extract::{FromRequestParts, Query, State};
use axum::http::request::Parts;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

use crate::analysis::campaign::{CampaignAnalysis, Key};
use crate::analysis::p0::{FitRow, LengthRow};
use crate::analysis::state_point::{Curves, StatePointRow};
use crate::report::{flag_rows, to_csv, FitCsvRow, FlagRow};

use super::error::{AnalysisAnswers, ErrorBody};
use super::extract::CampaignId;
use super::{blocking, ApiError, AppState};

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Json,
    Csv,
}

impl Kind {
    fn content_type(self) -> &'static str {
        match self {
            Kind::Json => "application/json",
            Kind::Csv => "text/csv; charset=utf-8",
        }
    }

    fn name(self) -> &'static str {
        match self {
            Kind::Json => "json",
            Kind::Csv => "csv",
        }
    }
}

/// A table route's `?format=json|csv` (json when absent), as one
/// extractor for every table. It reads only `format`: the route's other
/// query fields are its own, and the router refuses undeclared ones.
pub struct TableFormat(Kind);

impl<S: Send + Sync> FromRequestParts<S> for TableFormat {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, ApiError> {
        let Query(pairs) = Query::<Vec<(String, String)>>::try_from_uri(&parts.uri)
            .map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "query", e.body_text()))?;
        match pairs
            .iter()
            .rev()
            .find(|(k, _)| k == "format")
            .map(|(_, v)| v.as_str())
        {
            None | Some("json") => Ok(TableFormat(Kind::Json)),
            Some("csv") => Ok(TableFormat(Kind::Csv)),
            Some(other) => Err(ApiError::field(
                StatusCode::BAD_REQUEST,
                "format",
                format!("unknown format '{other}'; use json or csv"),
            )),
        }
    }
}

/// Rows as JSON, or as CSV with a header line.
fn encode<T: Serialize>(rows: &[T], kind: Kind) -> Result<Vec<u8>, ApiError> {
    let bytes = match kind {
        Kind::Json => serde_json::to_vec(rows).map_err(|e| e.to_string()),
        Kind::Csv => to_csv(rows).map_err(|e| e.to_string()),
    };
    bytes.map_err(|e| {
        tracing::error!("serialising a table: {e}");
        ApiError::internal()
    })
}

/// A table of the campaign's published analysis, made by `make`: serialised
/// off the runtime on its first request, then served from those bytes
/// until the next analysis is published.
async fn served(
    state: &AppState,
    id: i64,
    table: String,
    kind: Kind,
    make: impl FnOnce(&CampaignAnalysis) -> Result<Vec<u8>, ApiError> + Send + 'static,
) -> Result<Response, ApiError> {
    let published = state.analyses.published(id).await?;
    let key = format!("{table}.{}", kind.name());
    let bytes = blocking(move || {
        published
            .serialised
            .get_or_make(key, || make(&published.analysis))
    })
    .await??;
    Ok(([(header::CONTENT_TYPE, kind.content_type())], bytes).into_response())
}

/// A lag as the decimal it stands for: `k * dt_sample` in binary is
/// `0.30000000000000004` for k = 3, dt = 0.1; twelve significant digits
/// give back the 0.3 the user wrote.
fn decimal(t: f64) -> f64 {
    format!("{t:.11e}").parse().unwrap_or(t)
}

/// Per state point: tau, the chi4 peak, D_eff, the shape index, with errors and flags.
#[utoipa::path(get, path = "/api/campaigns/{id}/statepoints", tag = "tables",
    params(("id" = i64, Path, description = "the campaign's id"), ("format" = Option<String>, Query, description = "json (default) or csv")),
    responses(
        (status = 200, description = "one row per (p0, v0, N) (CSV with a header line under ?format=csv)", body = Vec<StatePointRow>),
        (status = 400, description = "an unknown format or query field", body = ErrorBody),
        AnalysisAnswers,
    ))]
pub async fn statepoints(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    TableFormat(kind): TableFormat,
) -> Result<Response, ApiError> {
    served(&state, id, "statepoints".into(), kind, move |a| {
        encode(&a.statepoints(), kind)
    })
    .await
}

/// The state point of `/curves`. Its `format` is [`TableFormat`]'s, and
/// fields the route does not declare are refused by the router, so this
/// takes the three it needs and lets the rest be.
#[derive(Deserialize)]
pub struct CurveQuery {
    p0: Option<f64>,
    v0: Option<f64>,
    #[serde(rename = "N")]
    n: Option<usize>,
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
    TableFormat(kind): TableFormat,
    q: Result<Query<CurveQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) =
        q.map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "query", e.body_text()))?;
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
    let table = format!("curves {} {} {}", key.p0.0, key.v0.0, key.n);
    served(&state, id, table, kind, move |analysis| {
        let Some(c) = analysis.curves(&key) else {
            return Err(ApiError::new(
                StatusCode::NOT_FOUND,
                format!(
                    "no finished job at p0 = {}, v0 = {}, N = {} yet",
                    key.p0.0, key.v0.0, key.n
                ),
            ));
        };
        let mut c = c.clone();
        c.t = c.t.iter().map(|&t| decimal(t)).collect();
        if kind == Kind::Json {
            return serde_json::to_vec(&c).map_err(|e| {
                tracing::error!("serialising curves: {e}");
                ApiError::internal()
            });
        }
        let rows: Vec<_> = crate::report::lag_rows(&c, None).collect();
        encode(&rows, kind)
    })
    .await
}

/// Per (p0, v0): xi_d and xi_s from the collapses, with errors and flags.
#[utoipa::path(get, path = "/api/campaigns/{id}/lengths", tag = "tables",
    params(("id" = i64, Path, description = "the campaign's id"), ("format" = Option<String>, Query, description = "json (default) or csv")),
    responses(
        (status = 200, description = "one row per (p0, v0) (CSV with a header line under ?format=csv)", body = Vec<LengthRow>),
        (status = 400, description = "an unknown format or query field", body = ErrorBody),
        AnalysisAnswers,
    ))]
pub async fn lengths(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    TableFormat(kind): TableFormat,
) -> Result<Response, ApiError> {
    served(&state, id, "lengths".into(), kind, move |a| {
        encode(&a.lengths(), kind)
    })
    .await
}

/// The power-law fits per p0 and quantity: exponent, vc, amplitude, chi2, points used and dropped.
#[utoipa::path(get, path = "/api/campaigns/{id}/fits", tag = "tables",
    params(("id" = i64, Path, description = "the campaign's id"), ("format" = Option<String>, Query, description = "json (default) or csv")),
    responses(
        (status = 200, description = "one row per (p0, quantity) (CSV with a header line under ?format=csv)", body = Vec<FitRow>),
        (status = 400, description = "an unknown format or query field", body = ErrorBody),
        AnalysisAnswers,
    ))]
pub async fn fits(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    TableFormat(kind): TableFormat,
) -> Result<Response, ApiError> {
    served(&state, id, "fits".into(), kind, move |a| {
        let rows = a.fits();
        match kind {
            Kind::Json => encode(&rows, kind),
            Kind::Csv => encode(&rows.iter().map(FitCsvRow::from).collect::<Vec<_>>(), kind),
        }
    })
    .await
}

/// Every flag of the statepoints, lengths and fits tables and of z (mct),
/// one per row, with its kind's code: what the tables' `flags` and
/// `flag_codes` hold, flat.
#[utoipa::path(get, path = "/api/campaigns/{id}/flags", tag = "tables",
    params(("id" = i64, Path, description = "the campaign's id"), ("format" = Option<String>, Query, description = "json (default) or csv")),
    responses(
        (status = 200, description = "one row per flag (CSV with a header line under ?format=csv)", body = Vec<FlagRow>),
        (status = 400, description = "an unknown format or query field", body = ErrorBody),
        AnalysisAnswers,
    ))]
pub async fn flags(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    TableFormat(kind): TableFormat,
) -> Result<Response, ApiError> {
    served(&state, id, "flags".into(), kind, move |a| {
        encode(&flag_rows(a), kind)
    })
    .await
}

/// `z` and the beta regime per p0.
#[utoipa::path(get, path = "/api/campaigns/{id}/mct", tag = "tables", params(("id" = i64, Path, description = "the campaign's id")),
    responses(
        (status = 200, description = "per p0: `z`, and the beta-regime exponents per v0", body = Vec<crate::analysis::campaign::MctRow>),
        AnalysisAnswers,
    ))]
pub async fn mct(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
) -> Result<Response, ApiError> {
    served(&state, id, "mct".into(), Kind::Json, |a| {
        encode(&a.mct(), Kind::Json)
    })
    .await
}
