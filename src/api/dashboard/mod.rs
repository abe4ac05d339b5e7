//! The browser dashboard: pages, their script and style (compiled into the
//! binary, so nothing is fetched from the internet), and the campaign's
//! figures (drawn by `crate::figures`). Pages update from the server-sent
//! events of `/api/events`.

use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::Router;

use super::extract::CampaignId;
use super::{ApiError, AppState};
use crate::figures::{self, FIGURES};

const INDEX: &str = include_str!("assets/index.html");
const CAMPAIGN: &str = include_str!("assets/campaign.html");
const SCRIPT: &str = include_str!("assets/dashboard.js");
const STYLE: &str = include_str!("assets/dashboard.css");

pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/", get(|| async { Html(INDEX) }))
        .route("/campaigns/{id}", get(campaign_page))
        .route("/campaigns/{id}/plots/{name}", get(figure))
        .route(
            "/static/dashboard.js",
            get(|| async {
                (
                    [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
                    SCRIPT,
                )
            }),
        )
        .route(
            "/static/dashboard.css",
            get(|| async { ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], STYLE) }),
        )
}

async fn campaign_page(
    State(state): State<AppState>,
    CampaignId(id): CampaignId,
) -> Result<Html<String>, ApiError> {
    let campaign = state.store.campaign(id).await?;
    let figures: String = FIGURES
        .iter()
        .map(|(name, what)| {
            format!(r#"<figure class="plot" data-name="{name}"><div class="svg"></div><figcaption>{what} · <a href="/campaigns/{id}/plots/{name}.svg" download>SVG</a></figcaption></figure>"#)
        })
        .collect();
    let name = campaign.name.replace('&', "&amp;").replace('<', "&lt;");
    Ok(Html(
        CAMPAIGN
            .replace("{{id}}", &id.to_string())
            .replace("{{name}}", &name)
            .replace("{{figures}}", &figures),
    ))
}

async fn figure(
    State(state): State<AppState>,
    path: Result<Path<(i64, String)>, PathRejection>,
) -> Result<Response, ApiError> {
    let Path((id, file)) = path.map_err(|_| {
        ApiError::field(
            StatusCode::BAD_REQUEST,
            "id",
            "a campaign id is a whole number",
        )
    })?;
    let name = file.strip_suffix(".svg").unwrap_or(&file).to_string();
    let snapshot = state.analyses.snapshot(id).await?;
    let plot = figures::figure(&snapshot.analysis, &name);
    let Some(plot) = plot else {
        let names: Vec<&str> = FIGURES.iter().map(|f| f.0).collect();
        return Err(ApiError::field(
            StatusCode::NOT_FOUND,
            "name",
            format!("no figure '{name}'; there are {}", names.join(", ")),
        ));
    };
    Ok((
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        plot.render(),
    )
        .into_response())
}
