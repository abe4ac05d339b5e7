//! The browser dashboard: pages, their script and style (compiled into the
//! binary, so nothing is fetched from the internet), and the campaign's
//! figures (drawn by `crate::figures`). Pages update from the server-sent
//! events of `/api/events`.

use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use serde::Deserialize;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::extract::CampaignId;
use super::{blocking, ApiError, AppState};
use crate::figures::{self, Section, FIGURES};

const INDEX: &str = include_str!("assets/index.html");
const CAMPAIGN: &str = include_str!("assets/campaign.html");
const SCRIPT: &str = include_str!("assets/dashboard.js");
const STYLE: &str = include_str!("assets/dashboard.css");

const FAVICON: &str = include_str!("assets/favicon.svg");

pub fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(index))
        .routes(routes!(campaign_page))
        .routes(routes!(api_figure))
        .routes(routes!(script))
        .routes(routes!(style))
        .routes(routes!(favicon))
}

/// The list of campaigns.
#[utoipa::path(get, path = "/", tag = "dashboard",
    responses((status = 200, description = "an HTML page", content_type = "text/html")))]
async fn index() -> Html<&'static str> {
    Html(INDEX)
}

/// The pages' script.
#[utoipa::path(get, path = "/static/dashboard.js", tag = "dashboard",
    responses((status = 200, description = "JavaScript", content_type = "text/javascript")))]
async fn script() -> impl IntoResponse {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        SCRIPT,
    )
}

/// The pages' style.
#[utoipa::path(get, path = "/static/dashboard.css", tag = "dashboard",
    responses((status = 200, description = "CSS", content_type = "text/css")))]
async fn style() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], STYLE)
}

/// The tab icon (SVG, which browsers take from `/favicon.ico` too).
#[utoipa::path(get, path = "/favicon.ico", tag = "dashboard",
    responses((status = 200, description = "an SVG icon", content_type = "image/svg+xml")))]
async fn favicon() -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            (header::CACHE_CONTROL, "max-age=86400"),
        ],
        FAVICON,
    )
}

/// How the campaign page runs.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PageQuery {
    live: Option<bool>,
}

/// One campaign: progress, tables and figures, updated live. The page sets
/// `data-drawn="true"` on its body once the tables and figures of its
/// latest refresh are in.
#[utoipa::path(get, path = "/campaigns/{id}", tag = "dashboard",
    params(("id" = i64, Path, description = "the campaign's id"),
        ("live" = Option<bool>, Query, description = "false: load once and do not follow the events, so that a headless browser's page settles (e.g. `chromium --headless --virtual-time-budget=30000 --screenshot URL?live=false`)")),
    responses(
        (status = 200, description = "an HTML page", content_type = "text/html"),
        (status = 400, description = "live that is not true or false", body = super::error::ErrorBody),
        super::error::CampaignAnswers,
    ))]
async fn campaign_page(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
    query: Result<Query<PageQuery>, QueryRejection>,
) -> Result<Html<String>, ApiError> {
    let Query(query) =
        query.map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "live", e.body_text()))?;
    let campaign = state.store.campaign(id).await?;
    // Each part of the study: its figures in a grid, open by default.
    let sections: String = Section::ALL
        .iter()
        .map(|&section| {
            let figures: String = FIGURES
                .iter()
                .filter(|f| f.section == section)
                .map(|f| {
                    let (name, what) = (f.name, f.caption);
                    let across = if f.compares_p0() { r#" data-across-p0="""# } else { "" };
                    format!(r#"<figure class="plot" data-name="{name}"{across}><div class="svg" title="click to enlarge"></div><figcaption>{what} · <a href="/api/campaigns/{id}/figures/{name}.svg" download>SVG</a></figcaption></figure>"#)
                })
                .collect();
            let (name, title) = (section.name(), section.title());
            format!(r#"<details class="section" id="{name}" open><summary><h2>{title}</h2></summary><div class="grid">{figures}</div></details>"#)
        })
        .collect();
    let name = campaign.name.replace('&', "&amp;").replace('<', "&lt;");
    Ok(Html(
        CAMPAIGN
            .replace("{{id}}", &id.to_string())
            .replace(
                "{{live}}",
                if query.live == Some(false) {
                    "false"
                } else {
                    "true"
                },
            )
            .replace("{{name}}", &name)
            .replace("{{figure_sections}}", &sections),
    ))
}

/// A figure of one p0 only.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FigureQuery {
    p0: Option<f64>,
}

/// One of the campaign's figures as SVG (the names are those of the
/// dashboard: `fs`, `master`, `angell`, ...), drawn from its published tables.
#[utoipa::path(get, path = "/api/campaigns/{id}/figures/{name}", tag = "tables",
    params(("id" = i64, Path, description = "the campaign's id"),
        ("name" = String, Path, description = "the figure's name, with or without `.svg`"),
        ("p0" = Option<f64>, Query, description = "only this p0's state points (the figures that compare p0 values, vc and chi4_p0, show them all)")),
    responses(
        (status = 200, description = "the figure", content_type = "image/svg+xml"),
        (status = 400, description = "an id that is not a whole number, a p0 that is not a number, or a query field other than p0", body = super::error::ErrorBody),
        (status = 404, description = "no such campaign, figure (the answer lists the figures) or p0 (the answer lists the campaign's)", body = super::error::ErrorBody),
        (status = 503, description = "the first analysis is still being built; ask again", body = super::error::ErrorBody),
    ))]
pub async fn api_figure(
    State(state): State<AppState>,
    path: Result<Path<(i64, String)>, PathRejection>,
    query: Result<Query<FigureQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    draw(state, path, query).await
}

async fn draw(
    state: AppState,
    path: Result<Path<(i64, String)>, PathRejection>,
    query: Result<Query<FigureQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(query) =
        query.map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "query", e.body_text()))?;
    let Path((id, file)) = path.map_err(|_| {
        ApiError::field(
            StatusCode::BAD_REQUEST,
            "id",
            "a campaign id is a whole number; find a campaign by its name with GET /api/campaigns?name=NAME",
        )
    })?;
    let name = file.strip_suffix(".svg").unwrap_or(&file).to_string();
    let Some(entry) = FIGURES.iter().find(|f| f.name == name) else {
        let names: Vec<&str> = FIGURES.iter().map(|f| f.name).collect();
        return Err(ApiError::field(
            StatusCode::NOT_FOUND,
            "name",
            format!("no figure '{name}'; there are {}", names.join(", ")),
        ));
    };
    let published = state.analyses.published(id).await?;
    if let Some(p0) = query.p0 {
        let p0s = published.analysis.p0s();
        if !p0s.contains(&p0) {
            let listed: Vec<String> = p0s.iter().map(f64::to_string).collect();
            return Err(ApiError::field(
                StatusCode::NOT_FOUND,
                "p0",
                format!(
                    "no p0 = {p0} with results in this campaign; it has {}",
                    listed.join(", ")
                ),
            ));
        }
    }
    // Figures that compare the p0 values show them all.
    let only = query.p0.filter(|_| !entry.compares_p0());
    let svg = blocking(move || {
        let drawing = match only {
            Some(p0) => figures::figure(&published.analysis.only_p0(p0), &name),
            None => figures::figure(&published.analysis, &name),
        };
        drawing.map(|d| d.render())
    })
    .await?
    .ok_or_else(ApiError::internal)?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        svg,
    )
        .into_response())
}
