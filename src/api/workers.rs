//! Routes for remote (pilot) workers: lease, heartbeat, result, fail and
//! checkpoint, with
//! the wire types of `crate::pilot::protocol`. The same lease rules as the local
//! pool: a result counts once, with a token issued for its job.

use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;

use crate::job::checkpoint::{remove_spent, Checkpoint, Kept};
use crate::job::identity::job_hash;
use crate::job::JobSpec;
use crate::pilot::protocol::{
    Accepted, Delivery, Failure, Heartbeat, Lease, LeaseRequest, Paused, Recorded, Renewed,
};
use crate::service::events::Event;
use crate::store::JobState;

use super::error::ErrorBody;
use super::extract::{decode, JsonBody, RawBody};
use super::RESULT_BODY_LIMIT;
use super::{blocking, ApiError, AppState};

/// Claims the next queued job under a lease.
#[utoipa::path(post, path = "/api/workers/lease", tag = "workers",
    request_body = LeaseRequest, security(("bearer" = [])),
    responses(
        (status = 200, description = "a job and the lease that covers it", body = Lease),
        (status = 204, description = "nothing queued; ask again later"),
        (status = 400, description = "the body is not JSON", body = ErrorBody),
        (status = 422, description = "a field is wrong (`field` names it)", body = ErrorBody),
    ))]
pub async fn lease(
    State(state): State<AppState>,
    JsonBody(request): JsonBody<LeaseRequest>,
) -> Result<Response, ApiError> {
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
            let spec: serde_json::Value = serde_json::from_str(&claimed.spec).map_err(|e| {
                tracing::error!("stored spec unreadable: {e}");
                ApiError::internal()
            })?;
            // Where an earlier run paused, if anywhere: the pilot goes on.
            let (dir, hash, extends, value) = (
                state.checkpoints.clone(),
                claimed.hash.clone(),
                claimed.extends.clone(),
                spec.clone(),
            );
            let checkpoint = blocking(move || {
                serde_json::from_value::<JobSpec>(value)
                    .ok()
                    .and_then(|s| Checkpoint::to_continue(&dir, &hash, extends.as_deref(), &s))
            })
            .await?;
            tracing::info!(worker = %owner, job = %claimed.hash, resumes = checkpoint.is_some(), "leased to a remote worker");
            Ok(Json(Lease {
                hash: claimed.hash,
                spec,
                token: claimed.token,
                attempts: claimed.attempts,
                lease_secs: state.lease_secs,
                checkpoint: checkpoint.map(Box::new),
                keep_checkpoints: claimed.keep_checkpoints,
            })
            .into_response())
        }
    }
}

fn lease_lost() -> ApiError {
    ApiError::field(
        StatusCode::CONFLICT,
        "token",
        "the lease is no longer yours (it expired and the job went back to the queue, or the job is finished)",
    )
}

/// Renews a lease; a worker sends one at least every third of `lease_secs`.
#[utoipa::path(post, path = "/api/workers/heartbeat", tag = "workers",
    request_body = Heartbeat, security(("bearer" = [])),
    responses(
        (status = 200, description = "the lease runs another `lease_secs`", body = Renewed),
        (status = 409, description = "the lease is no longer this worker's", body = ErrorBody),
        (status = 410, description = "the job is done elsewhere: stop running it", body = ErrorBody),
        (status = 400, description = "the body is not JSON", body = ErrorBody),
        (status = 422, description = "a field is wrong", body = ErrorBody),
    ))]
pub async fn heartbeat(
    State(state): State<AppState>,
    JsonBody(beat): JsonBody<Heartbeat>,
) -> Result<Json<Renewed>, ApiError> {
    if state
        .store
        .heartbeat(&beat.hash, &beat.token, state.lease_secs)
        .await?
    {
        Ok(Json(Renewed {
            ok: true,
            lease_secs: state.lease_secs,
        }))
    } else if state.store.job_state(&beat.hash).await? == Some(JobState::Done) {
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

/// Delivers a job's result; it is checked before it is stored.
#[utoipa::path(post, path = "/api/workers/result", tag = "workers",
    request_body = Delivery, security(("bearer" = [])),
    responses(
        (status = 200, description = "stored (once: a second copy is a 409)", body = Accepted),
        (status = 409, description = "`hash`: done already; `token`: never issued for this job", body = ErrorBody),
        (status = 422, description = "the result failed a check; `field` is `result.<field>`", body = ErrorBody),
        (status = 400, description = "the body is not JSON", body = ErrorBody),
        (status = 413, description = "the body is larger than the limit", body = ErrorBody),
    ))]
pub async fn result(
    State(state): State<AppState>,
    RawBody(raw): RawBody<RESULT_BODY_LIMIT>,
) -> Result<Json<Accepted>, ApiError> {
    // A result with a snapshot is megabytes: decode and check it off the
    // runtime, and with it the kept checkpoints, if any.
    let (delivery, checked, kept) = blocking(move || {
        decode::<Delivery>(&raw).map(|mut d| {
            let checked = d.result.check(&d.hash);
            let kept = d.kept.take().filter(|k| kept_of_job(k, &d.hash));
            (d, checked, kept)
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
            crate::store::JobCost::of(&delivery.result),
        )
        .await?
    {
        Some(finished) => {
            // Its checkpoints, if it ever paused, are spent, and so are
            // those of the shorter run it continued.
            // The kept ones (a campaign that extends its runs) stay for a
            // longer run.
            let (dir, hash, extends) = (
                state.checkpoints.clone(),
                delivery.hash.clone(),
                finished.extends.clone(),
            );
            let checkpoints_kept = blocking(move || {
                let written = kept.is_some_and(|k| match k.write(&dir, &hash) {
                    Ok(()) => true,
                    Err(e) => {
                        tracing::error!(job = %hash, "kept checkpoints not written: {e}");
                        false
                    }
                });
                remove_spent(&dir, &hash, extends.as_deref(), written);
                written
            })
            .await?;
            let _ = state.events.send(Event::JobDone(finished));
            Ok(Json(Accepted {
                accepted: true,
                checkpoints_kept,
            }))
        }
        None => Err(match state.store.job_state(&delivery.hash).await? {
            Some(JobState::Done) => ApiError::field(
                StatusCode::CONFLICT,
                "hash",
                "the job is done already (another copy of its result was accepted first)",
            ),
            _ => ApiError::field(
                StatusCode::CONFLICT,
                "token",
                "this token was never issued for this job; lease it first",
            ),
        }),
    }
}

/// Whether a pilot's kept checkpoints are its job's and can be continued;
/// ones that are not are dropped (the result still counts, and a longer
/// run starts from the beginning).
fn kept_of_job(kept: &Kept, hash: &str) -> bool {
    let checkpoints = std::iter::once(&kept.last).chain(&kept.equilibrated);
    let fine = checkpoints.into_iter().all(|c| {
        job_hash(&c.spec) == hash
            && crate::sim::Simulation::resume(c.sim.clone(), c.spec.dynamics()).is_ok()
    });
    if !fine {
        tracing::warn!(job = %hash, "kept checkpoints dropped: not of this job, or they cannot be continued");
    }
    fine
}

/// At most `chars` characters of a client's text, for what the store keeps
/// and the event streams carry.
fn clip(text: &str, chars: usize) -> String {
    text.chars().take(chars).collect()
}

/// Reports a run that failed; the job is retried up to the attempt limit,
/// unless the failure is `deterministic` (then it is failed at once).
#[utoipa::path(post, path = "/api/workers/fail", tag = "workers",
    request_body = Failure, security(("bearer" = [])),
    responses(
        (status = 200, description = "recorded", body = Recorded),
        (status = 409, description = "the lease is no longer this worker's", body = ErrorBody),
        (status = 400, description = "the body is not JSON", body = ErrorBody),
        (status = 422, description = "a field is wrong", body = ErrorBody),
    ))]
pub async fn fail(
    State(state): State<AppState>,
    JsonBody(mut failure): JsonBody<Failure>,
) -> Result<Json<Recorded>, ApiError> {
    failure.error = clip(&failure.error, 2000);
    if state
        .store
        .fail(
            &failure.hash,
            &failure.token,
            &failure.error,
            if failure.deterministic {
                1
            } else {
                state.max_attempts
            },
        )
        .await?
    {
        let _ = state.events.send(Event::JobFailed {
            hash: failure.hash,
            error: failure.error,
        });
        Ok(Json(Recorded { recorded: true }))
    } else {
        Err(lease_lost())
    }
}

/// Hands a paused job back with its checkpoint (a pilot at the end of its
/// allocation): the checkpoint is kept beside the database, the job goes
/// back to the queue without counting an attempt, and whoever leases it
/// next continues from there. With `keep_lease`, a periodic checkpoint of
/// a run that goes on: kept, and the lease renewed.
#[utoipa::path(post, path = "/api/workers/checkpoint", tag = "workers",
    request_body = Paused, security(("bearer" = [])),
    responses(
        (status = 200, description = "kept; the job is queued again", body = Recorded),
        (status = 409, description = "the lease is no longer this worker's", body = ErrorBody),
        (status = 400, description = "the body is not JSON", body = ErrorBody),
        (status = 413, description = "the body is larger than the limit", body = ErrorBody),
        (status = 422, description = "`checkpoint`: not of this job", body = ErrorBody),
    ))]
pub async fn checkpoint(
    State(state): State<AppState>,
    RawBody(raw): RawBody<RESULT_BODY_LIMIT>,
) -> Result<Json<Recorded>, ApiError> {
    let paused: Paused = blocking(move || decode::<Paused>(&raw)).await??;
    if job_hash(&paused.checkpoint.spec) != paused.hash {
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "checkpoint",
            "its spec is not the job's: a checkpoint is handed back with the lease of the job it is of",
        ));
    }
    // Its state must resume: a broken one is refused now, not left to fail
    // the next run.
    let (sim, dynamics) = (
        paused.checkpoint.sim.clone(),
        paused.checkpoint.spec.dynamics(),
    );
    blocking(move || crate::sim::Simulation::resume(sim, dynamics).map(drop))
        .await?
        .map_err(|e| {
            ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "checkpoint",
                format!("its state cannot be continued: {e}"),
            )
        })?;
    let path = state.checkpoints.join(Checkpoint::file_name(
        &paused.hash,
        paused.checkpoint.sim.time,
    ));
    let checkpoint = paused.checkpoint.clone();
    blocking(move || checkpoint.write(&path))
        .await?
        .map_err(|e| {
            tracing::error!("checkpoint not kept: {e}");
            ApiError::internal()
        })?;
    if paused.keep_lease {
        return if state
            .store
            .heartbeat(&paused.hash, &paused.token, state.lease_secs)
            .await?
        {
            Ok(Json(Recorded { recorded: true }))
        } else {
            Err(lease_lost())
        };
    }
    if state.store.release(&paused.hash, &paused.token).await? {
        state.wake.notify_waiters();
        tracing::info!(job = %paused.hash, t = paused.checkpoint.sim.time, "a pilot handed back its job with a checkpoint");
        Ok(Json(Recorded { recorded: true }))
    } else {
        Err(lease_lost())
    }
}

/// The workers holding leases now.
#[utoipa::path(get, path = "/api/workers", tag = "workers", operation_id = "list_workers",
    responses((status = 200, description = "lease owners with running jobs", body = Vec<crate::store::ActiveWorker>)))]
pub async fn list(
    State(state): State<AppState>,
) -> Result<Json<Vec<crate::store::ActiveWorker>>, ApiError> {
    Ok(Json(state.store.active_workers().await?))
}
