//! `avmfss serve`: the store, the queue and the API on one port.

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::TcpListener;
use tokio::sync::{broadcast, watch, Notify};

use crate::api::{app, AppState};
use crate::campaign::Limits;
use crate::live::Analyses;
use crate::queue::{Queue, QueueConfig};
use crate::store::Store;

#[derive(Clone, Debug)]
pub struct ServeConfig {
    pub db: PathBuf,
    pub addr: String,
    /// Local workers (0: remote workers only).
    pub workers: usize,
    pub queue: QueueConfig,
    pub token: Option<String>,
    pub limits: Limits,
}

/// Runs the service until `shutdown` resolves; then stops taking jobs,
/// returns the running ones to the queue and closes the server.
pub async fn serve(
    config: ServeConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let store = Store::open(&config.db).await?;
    let (events, _) = broadcast::channel(1024);
    let wake = Arc::new(Notify::new());
    let listener = TcpListener::bind(&config.addr).await?;
    let addr = listener.local_addr()?;
    tracing::info!("listening on http://{addr}");

    let (stop, stopped) = watch::channel(false);
    let shutdown_flag = stopped.clone();
    let queue = Queue {
        store: store.clone(),
        config: config.queue,
        events: events.clone(),
        wake: wake.clone(),
    };
    let background = queue.start(config.workers, stopped.clone());
    tracing::info!(workers = config.workers, db = %config.db.display(), "queue started");

    let analyses = Analyses::new(store.clone(), events.clone());
    let listener_task = analyses.spawn_listener();
    let state = AppState {
        shutdown: shutdown_flag,
        analyses,
        store,
        limits: config.limits,
        token: config.token.map(Arc::from),
        events,
        wake,
    };
    let mut closing = stopped;
    axum::serve(listener, app(state))
        .with_graceful_shutdown(async move {
            shutdown.await;
            tracing::info!("shutting down: returning running jobs to the queue");
            let _ = stop.send(true);
        })
        .await?;
    let _ = closing.changed().await;
    for handle in background {
        let _ = tokio::time::timeout(Duration::from_secs(10), handle).await;
    }
    listener_task.abort();
    tracing::info!("stopped");
    Ok(())
}

/// Resolves on SIGINT or SIGTERM.
pub async fn signal() {
    let interrupt = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .expect("a SIGTERM handler");
        tokio::select! {
            _ = interrupt => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = interrupt.await;
    }
}
