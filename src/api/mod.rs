//! The REST API (axum). `app(state)` builds the router, so tests can drive
//! it; the server binds it to a port.

mod campaigns;
mod dashboard;
mod error;
mod events;
pub mod extract;
pub mod openapi;
mod tables;
pub mod workers;

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{header, Method, StatusCode};
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::{Json, Router};
use tokio::sync::{broadcast, watch, Notify, Semaphore};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::trace::TraceLayer;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::campaign::Limits;
use crate::service::events::Event;
use crate::service::live::Analyses;
use crate::store::Store;

pub use error::ApiError;

/// Largest request body accepted (a campaign spec is a few kB).
pub const BODY_LIMIT: usize = 1 << 20;

/// Largest result a pilot may deliver: a result is a few kB of sums, but a
/// snapshot adds about 320 bytes a cell (`job::MAX_SNAPSHOT_CELLS` fits).
pub const RESULT_BODY_LIMIT: usize = crate::pilot::protocol::MAX_BODY_BYTES;

/// What every handler can reach.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub limits: Limits,
    /// When set, mutating routes need `Authorization: Bearer <token>`.
    pub token: Option<Arc<str>>,
    pub events: broadcast::Sender<Event>,
    pub wake: Arc<Notify>,
    pub analyses: Analyses,
    /// Lease length and attempts, the same for remote workers as for the pool.
    pub lease_secs: f64,
    pub max_attempts: i64,
    /// Turns true when the server shuts down (ends the event streams).
    pub shutdown: watch::Receiver<bool>,
    /// One permit per open event stream.
    pub event_streams: Arc<Semaphore>,
    /// Where paused jobs' checkpoints are kept (beside the database).
    pub checkpoints: std::path::PathBuf,
    /// This machine's cost model, measured (or read from its cache) once and
    /// re-read when the cache changes.
    pub cost_model: Arc<crate::service::cost::CostModels>,
}

impl AppState {
    /// The cost model as the cache holds it now, if it is measured already.
    pub fn cost_model_if_ready(&self) -> Option<crate::plan::CostModel> {
        self.cost_model.current().map(|(model, _)| model)
    }

    /// The cost model, calibrated on first use (a few seconds, off the
    /// runtime) or read from its cache, with the correction the jobs
    /// finished since have made: the cache as it stands now, which is what
    /// `avmfss plan` reads, so a dry run and `plan` price a campaign alike.
    pub async fn cost_model(
        &self,
    ) -> Result<(crate::plan::CostModel, crate::plan::ModelSource), ApiError> {
        self.cost_model.get().await.map_err(|e| {
            tracing::error!("cost model: {e:#}");
            ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                "the cost model could not be measured",
            )
        })
    }
}

/// Every route, each registered with its OpenAPI description (a route
/// added outside this list would be missing from the document; a test
/// compares the router's paths with the document's).
pub fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(openapi::Head::openapi())
        .merge(dashboard::routes())
        .routes(routes!(healthz))
        .routes(routes!(openapi::document))
        .routes(routes!(openapi::page))
        .routes(routes!(events::stream))
        .routes(routes!(campaigns::list, campaigns::create))
        .routes(routes!(campaigns::show))
        .routes(routes!(campaigns::jobs))
        .routes(routes!(campaigns::cancel))
        .routes(routes!(campaigns::extend))
        .routes(routes!(tables::statepoints))
        .routes(routes!(tables::curves))
        .routes(routes!(tables::lengths))
        .routes(routes!(tables::fits))
        .routes(routes!(tables::mct))
        .routes(routes!(tables::flags))
        .routes(routes!(workers::list))
        .routes(routes!(workers::lease))
        .routes(routes!(workers::heartbeat))
        .routes(routes!(workers::result))
        .routes(routes!(workers::fail))
        .routes(routes!(workers::checkpoint))
}

/// The routes as an axum router, before layers and state (what the tests
/// read the route table from).
pub fn router() -> Router<AppState> {
    routes().split_for_parts().0
}

/// The router with its layers and state.
pub fn app(state: AppState) -> Router {
    router()
        // After routing, so it knows which route was asked (no route, no check).
        .route_layer(middleware::from_fn(declared_query))
        .fallback(|| async {
            ApiError::new(
                StatusCode::NOT_FOUND,
                "no such route; see /api/docs or /api/openapi.json",
            )
        })
        .layer(middleware::from_fn(pilot_protocol))
        .layer(middleware::from_fn_with_state(state.clone(), require_token))
        // A panicking handler is answered 500 (and logged) instead of
        // dropping the connection; every request is traced at debug level.
        .layer(CatchPanicLayer::custom(panicked))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

#[derive(serde::Serialize, utoipa::ToSchema)]
struct Health {
    /// Always `ok`: the server answers.
    status: &'static str,
}

/// Liveness: answers while the server runs.
#[utoipa::path(get, path = "/healthz", tag = "service",
    responses((status = 200, description = "the server answers", body = Health)))]
async fn healthz() -> Json<Health> {
    Json(Health { status: "ok" })
}

fn panicked(payload: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let message = crate::service::live::panic_message(payload);
    tracing::error!("a request handler panicked: {message}");
    axum::response::IntoResponse::into_response(ApiError::internal())
}

/// Equal strings, in a time that depends on their lengths only, so the
/// token cannot be guessed a byte at a time from response times.
fn same_secret(given: &[u8], expected: &[u8]) -> bool {
    let mut differ = given.len() ^ expected.len();
    for (i, &b) in expected.iter().enumerate() {
        differ |= usize::from(given.get(i).copied().unwrap_or(!b) ^ b);
    }
    differ == 0
}

/// Runs CPU-heavy request work on a blocking thread, so the runtime keeps
/// answering; a panic there is logged and answered 500.
pub(crate) async fn blocking<T: Send + 'static>(
    work: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(work).await.map_err(|e| {
        tracing::error!("request work failed: {e}");
        ApiError::internal()
    })
}

/// A pilot's request is read only in a protocol version this server
/// speaks: one of another release is told both versions (before its body
/// is decoded, so not about a field it does not know). A request without
/// the header is of version 1, the previous release's pilots.
async fn pilot_protocol(request: Request, next: Next) -> Response {
    use crate::pilot::protocol::{OLDEST_PROTOCOL, PROTOCOL_HEADER, PROTOCOL_VERSION};
    let pilot_route =
        request.method() == Method::POST && request.uri().path().starts_with("/api/workers/");
    if pilot_route {
        let given = request
            .headers()
            .get(PROTOCOL_HEADER)
            .map(|v| v.to_str().ok().and_then(|v| v.trim().parse::<u32>().ok()));
        let version = match given {
            None => Some(1),
            Some(v) => v,
        };
        if !version.is_some_and(|v| (OLDEST_PROTOCOL..=PROTOCOL_VERSION).contains(&v)) {
            let theirs = match (version, request.headers().get(PROTOCOL_HEADER)) {
                (Some(v), _) => format!("speaks protocol version {v}"),
                (None, Some(raw)) => format!(
                    "sent the version '{}', which is not a version number",
                    String::from_utf8_lossy(raw.as_bytes())
                ),
                (None, None) => unreachable!("no header reads as version 1"),
            };
            let mut refusal = axum::response::IntoResponse::into_response(ApiError::field(
                StatusCode::UPGRADE_REQUIRED,
                PROTOCOL_HEADER,
                format!(
                    "this pilot {theirs}; this server (avmfss {}) speaks version {PROTOCOL_VERSION} and accepts {OLDEST_PROTOCOL} to {PROTOCOL_VERSION}: run pilots of the server's release",
                    env!("CARGO_PKG_VERSION")
                ),
            ));
            let headers = refusal.headers_mut();
            headers.insert(PROTOCOL_HEADER, header::HeaderValue::from(PROTOCOL_VERSION));
            // 426 names the protocol to upgrade to (RFC 9110).
            headers.insert(
                header::UPGRADE,
                header::HeaderValue::from_str(&format!("avmfss-protocol/{PROTOCOL_VERSION}"))
                    .expect("an ASCII header"),
            );
            return refusal;
        }
    }
    let mut response = next.run(request).await;
    if pilot_route {
        response
            .headers_mut()
            .insert(PROTOCOL_HEADER, header::HeaderValue::from(PROTOCOL_VERSION));
    }
    response
}

/// The query parameters each route declares in the OpenAPI document, by
/// method and path template.
static DECLARED_QUERY: std::sync::LazyLock<
    std::collections::HashMap<(String, String), Vec<String>>,
> = std::sync::LazyLock::new(|| {
    let mut declared = std::collections::HashMap::new();
    let paths = openapi::DOCUMENT["paths"]
        .as_object()
        .cloned()
        .unwrap_or_default();
    for (path, item) in paths {
        for (method, op) in item.as_object().into_iter().flatten() {
            let names = op["parameters"]
                .as_array()
                .into_iter()
                .flatten()
                .filter(|p| p["in"] == "query")
                .filter_map(|p| p["name"].as_str().map(str::to_string))
                .collect();
            declared.insert((method.to_uppercase(), path.clone()), names);
        }
    }
    declared
});

/// One rule for every route: a query parameter the route does not declare
/// in the OpenAPI document is a 400 that names it and lists those it takes
/// (a misspelt `dry_run` must not run the campaign for real).
async fn declared_query(
    matched: Option<axum::extract::MatchedPath>,
    request: Request,
    next: Next,
) -> Result<Response, ApiError> {
    if let (Some(route), Some(_)) = (matched, request.uri().query()) {
        let key = (
            request.method().as_str().to_string(),
            route.as_str().to_string(),
        );
        let declared = DECLARED_QUERY.get(&key).map(Vec::as_slice).unwrap_or(&[]);
        let axum::extract::Query(pairs) =
            axum::extract::Query::<Vec<(String, String)>>::try_from_uri(request.uri())
                .map_err(|e| ApiError::field(StatusCode::BAD_REQUEST, "query", e.body_text()))?;
        if let Some((unknown, _)) = pairs.iter().find(|(k, _)| !declared.contains(k)) {
            let takes = if declared.is_empty() {
                "this route takes none".to_string()
            } else {
                format!("this route takes {}", declared.join(", "))
            };
            return Err(ApiError::field(
                StatusCode::BAD_REQUEST,
                "query",
                format!("unknown query parameter '{unknown}'; {takes} (see /api/openapi.json)"),
            ));
        }
    }
    Ok(next.run(request).await)
}

/// Read-only requests are open; anything else needs the token if one is set.
async fn require_token(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> Result<Response, ApiError> {
    let reads = [Method::GET, Method::HEAD, Method::OPTIONS];
    if let Some(token) = &state.token {
        if !reads.contains(request.method()) {
            let given = request
                .headers()
                .get(header::AUTHORIZATION)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.strip_prefix("Bearer "));
            if !given.is_some_and(|g| same_secret(g.as_bytes(), token.as_bytes())) {
                return Err(ApiError::field(
                    StatusCode::UNAUTHORIZED,
                    "authorization",
                    "this server needs 'Authorization: Bearer <token>' for changes",
                ));
            }
        }
    }
    Ok(next.run(request).await)
}
