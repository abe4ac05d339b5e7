//! `GET /api/events`: the service's events as server-sent events, one per
//! finished or failed job, per campaign change and per refreshed state point.

use std::convert::Infallible;

use axum::extract::State;
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use futures_util::stream::{self, Stream};
use tokio::sync::broadcast::error::RecvError;

use super::AppState;

pub async fn stream(
    State(state): State<AppState>,
) -> Sse<impl Stream<Item = Result<SseEvent, Infallible>>> {
    let receiver = state.events.subscribe();
    let shutdown = state.shutdown.clone();
    let events = stream::unfold(
        (receiver, shutdown),
        |(mut receiver, mut shutdown)| async move {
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
            Some((Ok(sse), (receiver, shutdown)))
        },
    );
    Sse::new(events).keep_alive(KeepAlive::default())
}
