//! `avmfss serve`: the store, the queue and the API on one port.

use std::future::{Future, IntoFuture};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::TcpListener;
use tokio::sync::{broadcast, watch, Notify};
use tokio::task::JoinHandle;

use crate::api::{app, AppState};
use crate::campaign::Limits;
use crate::service::live::{Analyses, AnalysisHook};
use crate::service::queue::{Queue, QueueConfig};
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
    /// Most open `/api/events` streams; one more is answered 503.
    pub max_event_streams: usize,
    /// Runs before each fold of the live analysis (tests inject faults).
    pub analysis_hook: Option<AnalysisHook>,
}

impl ServeConfig {
    /// The defaults of `avmfss serve` for a database and an address.
    pub fn new(db: PathBuf, addr: String, workers: usize) -> Self {
        ServeConfig {
            db,
            addr,
            workers,
            queue: QueueConfig::default(),
            token: None,
            limits: Limits::default(),
            max_event_streams: 64,
            analysis_hook: None,
        }
    }
}

/// Holds an exclusive lock on `<db>.lock` for as long as the server runs:
/// one server per database, so the local leases of any other instance in
/// the file are those of a dead one. The kernel drops the lock with the
/// process, even on SIGKILL.
/// Where the local workers keep the checkpoints of jobs stopped by a
/// shutdown: a folder beside the database (`<db>.checkpoints/`).
pub fn checkpoint_dir(db: &std::path::Path) -> std::path::PathBuf {
    let mut name = db.as_os_str().to_os_string();
    name.push(".checkpoints");
    name.into()
}

fn lock_database(db: &std::path::Path) -> anyhow::Result<std::fs::File> {
    let mut name = db.as_os_str().to_owned();
    name.push(".lock");
    let path = PathBuf::from(name);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| anyhow::anyhow!("opening {}: {e}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(anyhow::anyhow!(
            "another avmfss server (or run) is using {}; stop it, or choose another --db",
            db.display()
        )),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(anyhow::anyhow!("locking {}: {e}", path.display()))
        }
    }
}

/// A started service: the HTTP server, the queue and the live analysis.
pub struct Running {
    /// Where the server listens (the real port when 0 was asked for).
    pub addr: SocketAddr,
    pub state: AppState,
    stop: watch::Sender<bool>,
    server: JoinHandle<std::io::Result<()>>,
    background: Vec<JoinHandle<()>>,
    listener_task: JoinHandle<()>,
    _lock: std::fs::File,
}

/// Opens the store, binds the address (falling back to a free port when
/// `fallback_port` is set and the address is taken) and starts everything.
pub async fn start(config: ServeConfig, fallback_port: bool) -> anyhow::Result<Running> {
    // The lock first: a second server must not even migrate a live database.
    if let Some(parent) = config.db.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let lock = lock_database(&config.db)?;
    let store = Store::open(&config.db).await?;
    let instance = uuid::Uuid::new_v4().simple().to_string()[..12].to_string();
    let recovered = store
        .start_instance(&instance, config.queue.max_attempts)
        .await?;
    if recovered > 0 {
        tracing::info!(
            instance,
            "returned {recovered} job(s) of an earlier instance's local workers to the queue"
        );
    }
    let (events, _) = broadcast::channel(1024);
    let wake = Arc::new(Notify::new());
    let listener = match TcpListener::bind(&config.addr).await {
        Ok(l) => l,
        Err(e) if fallback_port => {
            let host = config.addr.rsplit_once(':').map_or("127.0.0.1", |(h, _)| h);
            tracing::warn!("{} is taken ({e}); using a free port", config.addr);
            TcpListener::bind((host, 0)).await?
        }
        Err(e) => return Err(anyhow::anyhow!("binding {}: {e}", config.addr)),
    };
    let addr = listener.local_addr()?;
    tracing::info!("listening on http://{addr}");

    let (stop, stopped) = watch::channel(false);
    let queue = Queue {
        store: store.clone(),
        config: config.queue,
        events: events.clone(),
        wake: wake.clone(),
        instance: instance.clone(),
        checkpoints: checkpoint_dir(&config.db),
    };
    let background = queue.start(config.workers, stopped.clone());
    tracing::info!(workers = config.workers, db = %config.db.display(), instance, "queue started");

    let cost_model = Arc::new(crate::service::cost::CostModels::new(
        crate::plan::default_cache_path(),
    ));
    let analyses = Analyses::new(
        store.clone(),
        events.clone(),
        config.analysis_hook.clone(),
        stopped.clone(),
        wake.clone(),
        cost_model.clone(),
    );
    let listener_task = analyses.spawn_listener(&events);
    analyses.start_all().await?;
    let state = AppState {
        event_streams: Arc::new(tokio::sync::Semaphore::new(config.max_event_streams)),
        lease_secs: config.queue.lease_secs,
        max_attempts: config.queue.max_attempts,
        shutdown: stopped.clone(),
        analyses,
        store,
        limits: config.limits,
        token: config.token.map(Arc::from),
        events,
        wake,
        cost_model,
        checkpoints: checkpoint_dir(&config.db),
    };
    // Measured now, so the first plan or campaign view need not wait.
    let calibrating = state.clone();
    tokio::spawn(async move {
        let _ = calibrating.cost_model().await;
    });
    let mut closing = stopped;
    let server = tokio::spawn(
        axum::serve(listener, app(state.clone()))
            .with_graceful_shutdown(async move {
                let _ = closing.changed().await;
            })
            .into_future(),
    );
    Ok(Running {
        addr,
        state,
        stop,
        server,
        background,
        listener_task,
        _lock: lock,
    })
}

impl Running {
    /// Stops taking jobs, returns the running ones to the queue, closes the
    /// event streams and the server.
    pub async fn stop(self) -> anyhow::Result<()> {
        tracing::info!("shutting down: returning running jobs to the queue");
        let _ = self.stop.send(true);
        for handle in self.background {
            let _ = tokio::time::timeout(Duration::from_secs(10), handle).await;
        }
        match tokio::time::timeout(Duration::from_secs(10), self.server).await {
            Ok(joined) => joined??,
            Err(_) => tracing::warn!("connections still open after 10 s; closing anyway"),
        }
        self.listener_task.abort();
        tracing::info!("stopped");
        Ok(())
    }
}

/// Runs the service until `shutdown` resolves.
pub async fn serve(config: ServeConfig, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
    let running = start(config, false).await?;
    shutdown.await;
    running.stop().await
}

/// Resolves on SIGINT or SIGTERM. The handlers are registered when this is
/// called, not when it is first awaited: a signal in between (a Ctrl-C just
/// after the line that says to press it) is not lost. Called within a
/// runtime.
pub fn signal() -> impl Future<Output = ()> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let mut interrupt = signal(SignalKind::interrupt()).expect("a SIGINT handler");
        let mut term = signal(SignalKind::terminate()).expect("a SIGTERM handler");
        async move {
            tokio::select! {
                _ = interrupt.recv() => {}
                _ = term.recv() => {}
            }
        }
    }
    #[cfg(not(unix))]
    {
        async {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}
