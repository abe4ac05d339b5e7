//! `GET /api/events`: the service's events as server-sent events, one per
//! finished or failed job, per campaign change and per refreshed state point.

use std::convert::Infallible;

use axum::extract::State;
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use futures_util::stream::{self, Stream};
use tokio::sync::broadcast::error::RecvError;

use axum::http::StatusCode;

use super::{ApiError, AppState};

/// The service's events, as server-sent events: `job_done`, `job_failed`,
/// `campaign` and `state_point`, each with a JSON payload (and `lagged`,
/// with the number of events missed, when the client fell behind).
#[utoipa::path(get, path = "/api/events", tag = "events",
    responses(
        (status = 200, description = "an endless stream of events", content_type = "text/event-stream", body = String),
        (status = 503, description = "too many open event streams", body = super::error::ErrorBody),
    ))]
pub async fn stream(
    State(state): State<AppState>,
) -> Result<Sse<impl Stream<Item = Result<SseEvent, Infallible>>>, ApiError> {
    // Each open stream holds a permit until the client goes away.
    let permit = state.event_streams.clone().try_acquire_owned().map_err(|_| {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "too many open event streams on this server; close one (or raise --max-event-streams) and try again",
        )
    })?;
    let receiver = state.events.subscribe();
    let shutdown = state.shutdown.clone();
    let events = stream::unfold(
        (receiver, shutdown, permit),
        |(mut receiver, mut shutdown, permit)| async move {
            if *shutdown.borrow() {
                return None;
            }
            let sse = tokio::select! {
                received = receiver.recv() => match received {
                    Ok(event) => {
                        let data = serde_json::to_string(&event).expect("events serialise");
                        SseEvent::default().event(event.name()).data(data)
                    }
                    // A slow client missed some: tell it to reload.
                    Err(RecvError::Lagged(missed)) => SseEvent::default().event("lagged").data(missed.to_string()),
                    Err(RecvError::Closed) => return None,
                },
                // The server is stopping: end the stream so it can.
                _ = shutdown.changed() => return None,
            };
            Some((Ok(sse), (receiver, shutdown, permit)))
        },
    );
    Ok(Sse::new(events).keep_alive(KeepAlive::default()))
}
