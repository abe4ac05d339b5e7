//! Routes for remote (pilot) workers: lease, heartbeat, result, fail. The
//! same lease rules as the local pool: a result counts only with the current
//! token, and only once.

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::job::JobResult;
use crate::queue::Event;

use super::{blocking, ApiError, AppState};

fn parse<T: DeserializeOwned>(raw: Result<Bytes, BytesRejection>) -> Result<T, ApiError> {
    let raw = raw.map_err(|r| ApiError::field(r.status(), "body", r.body_text()))?;
    let mut de = serde_json::Deserializer::from_slice(&raw);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." {
            "body".to_string()
        } else {
            path
        };
        ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            &field,
            e.inner().to_string(),
        )
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeaseRequest {
    /// A name for the worker, unique across workers (e.g. host and Slurm job).
    worker: String,
}

/// A job handed out: the spec to run and the lease that covers it.
#[derive(Serialize, Deserialize, Debug, Clone)]
pub struct Lease {
    pub hash: String,
    pub spec: serde_json::Value,
    pub token: String,
    pub attempts: i64,
    /// Heartbeat at least every third of this.
    pub lease_secs: f64,
}

pub async fn lease(
    State(state): State<AppState>,
    raw: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let request: LeaseRequest = parse(raw)?;
    if request.worker.trim().is_empty() || request.worker.len() > 200 {
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "worker",
            "a name of 1 to 200 characters",
        ));
    }
    let owner = format!("remote:{}", request.worker);
    match state.store.claim(&owner, state.lease_secs).await? {
        None => Ok(StatusCode::NO_CONTENT.into_response()),
        Some(claimed) => {
            let spec = serde_json::from_str(&claimed.spec).map_err(|e| {
                tracing::error!("stored spec unreadable: {e}");
                ApiError::internal()
            })?;
            tracing::info!(worker = %owner, job = %claimed.hash, "leased to a remote worker");
            Ok(Json(Lease {
                hash: claimed.hash,
                spec,
                token: claimed.token,
                attempts: claimed.attempts,
                lease_secs: state.lease_secs,
            })
            .into_response())
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Heartbeat {
    hash: String,
    token: String,
}

fn lease_lost() -> ApiError {
    ApiError::field(
        StatusCode::CONFLICT,
        "token",
        "the lease is no longer yours (it expired and the job went back to the queue, or the job is finished)",
    )
}

pub async fn heartbeat(
    State(state): State<AppState>,
    raw: Result<Bytes, BytesRejection>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let beat: Heartbeat = parse(raw)?;
    if state
        .store
        .heartbeat(&beat.hash, &beat.token, state.lease_secs)
        .await?
    {
        Ok(Json(
            serde_json::json!({"ok": true, "lease_secs": state.lease_secs}),
        ))
    } else if state.store.job_state(&beat.hash).await?.as_deref() == Some("done") {
        // Another copy was accepted: the worker may stop its run.
        Err(ApiError::field(
            StatusCode::GONE,
            "hash",
            "the job is done (another copy of its result was accepted); stop running it",
        ))
    } else {
        Err(lease_lost())
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Delivery {
    hash: String,
    token: String,
    /// The pilot's name, recorded when its lease has moved on.
    worker: Option<String>,
    result: JobResult,
}

pub async fn result(
    State(state): State<AppState>,
    raw: Result<Bytes, BytesRejection>,
) -> Result<Json<serde_json::Value>, ApiError> {
    // A result is up to a few MB of numbers: parse and check it off the runtime.
    let (delivery, checked) = blocking(move || {
        parse::<Delivery>(raw).map(|d| {
            let checked = d.result.check(&d.hash);
            (d, checked)
        })
    })
    .await??;
    if let Err(e) = checked {
        let field = format!("result.{}", e.field);
        tracing::warn!(job = %delivery.hash, "result refused: {field}: {}", e.message);
        // Counted on the job; the lease stays, a good result may follow.
        state
            .store
            .record_bad_result(&delivery.hash, &format!("{field}: {}", e.message))
            .await?;
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            &field,
            e.message,
        ));
    }
    let text = serde_json::to_string(&delivery.result).expect("results serialise");
    let by = format!(
        "remote:{}",
        clip(delivery.worker.as_deref().unwrap_or("unnamed"), 200)
    );
    match state
        .store
        .complete(
            &delivery.hash,
            &delivery.token,
            &by,
            &text,
            delivery.result.wall_seconds,
        )
        .await?
    {
        Some(finished) => {
            let _ = state.events.send(Event::JobDone(finished));
            Ok(Json(serde_json::json!({"accepted": true})))
        }
        None => Err(
            match state.store.job_state(&delivery.hash).await?.as_deref() {
                Some("done") => ApiError::field(
                    StatusCode::CONFLICT,
                    "hash",
                    "the job is done already (another copy of its result was accepted first)",
                ),
                _ => ApiError::field(
                    StatusCode::CONFLICT,
                    "token",
                    "this token was never issued for this job; lease it first",
                ),
            },
        ),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Failure {
    hash: String,
    token: String,
    error: String,
}

/// At most `chars` characters of a client's text, for what the store keeps
/// and the event streams carry.
fn clip(text: &str, chars: usize) -> String {
    text.chars().take(chars).collect()
}

pub async fn fail(
    State(state): State<AppState>,
    raw: Result<Bytes, BytesRejection>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let mut failure: Failure = parse(raw)?;
    failure.error = clip(&failure.error, 2000);
    if state
        .store
        .fail(
            &failure.hash,
            &failure.token,
            &failure.error,
            state.max_attempts,
        )
        .await?
    {
        let _ = state.events.send(Event::JobFailed {
            hash: failure.hash,
            error: failure.error,
        });
        Ok(Json(serde_json::json!({"recorded": true})))
    } else {
        Err(lease_lost())
    }
}

/// The workers holding leases now.
pub async fn list(
    State(state): State<AppState>,
) -> Result<Json<Vec<crate::store::ActiveWorker>>, ApiError> {
    Ok(Json(state.store.active_workers().await?))
}
