//! The REST API (axum). `app(state)` builds the router, so tests can drive
//! it; `crate::server` binds it to a port.

mod campaigns;
mod dashboard;
mod error;
mod events;
pub mod extract;
mod openapi;
mod tables;
pub mod workers;

use std::sync::Arc;

use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{header, Method, StatusCode};
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::routing::{get, post};
use axum::{Json, Router};
use tokio::sync::{broadcast, watch, Notify, Semaphore};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::trace::TraceLayer;

use crate::campaign::Limits;
use crate::events::Event;
use crate::live::Analyses;
use crate::store::Store;

pub use error::ApiError;

/// Largest request body accepted (a campaign spec is a few kB).
pub const BODY_LIMIT: usize = 1 << 20;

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
}

pub fn app(state: AppState) -> Router {
    Router::new()
        .merge(dashboard::routes())
        .route("/api/events", get(events::stream))
        .route(
            "/healthz",
            get(|| async { Json(serde_json::json!({"status": "ok"})) }),
        )
        .route("/api/openapi.json", get(openapi::document))
        .route(
            "/api/campaigns",
            get(campaigns::list).post(campaigns::create),
        )
        .route("/api/campaigns/{id}", get(campaigns::show))
        .route("/api/campaigns/{id}/jobs", get(campaigns::jobs))
        .route("/api/campaigns/{id}/cancel", post(campaigns::cancel))
        .route("/api/campaigns/{id}/extend", post(campaigns::extend))
        .route("/api/campaigns/{id}/statepoints", get(tables::statepoints))
        .route("/api/campaigns/{id}/curves", get(tables::curves))
        .route("/api/campaigns/{id}/lengths", get(tables::lengths))
        .route("/api/campaigns/{id}/fits", get(tables::fits))
        .route("/api/campaigns/{id}/mct", get(tables::mct))
        .route("/api/workers", get(workers::list))
        .route("/api/workers/lease", post(workers::lease))
        .route("/api/workers/heartbeat", post(workers::heartbeat))
        .route("/api/workers/result", post(workers::result))
        .route("/api/workers/fail", post(workers::fail))
        .fallback(|| async {
            ApiError::new(
                StatusCode::NOT_FOUND,
                "no such route; see /api/openapi.json",
            )
        })
        .layer(middleware::from_fn_with_state(state.clone(), require_token))
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        // A panicking handler is answered 500 (and logged) instead of
        // dropping the connection; every request is traced at debug level.
        .layer(CatchPanicLayer::custom(panicked))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

fn panicked(payload: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let message = crate::live::panic_message(payload);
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
