//! Live analysis: one refresher task per campaign owns its
//! `CampaignAnalysis` and publishes it, immutable, after each
//! refresh. Readers clone an `Arc` out of a `watch` channel and never wait
//! on an analysis in progress.
//!
//! A refresher wakes on a poke (a result accepted, a job failed, events
//! missed), reads from the store what it has not folded in yet (results by
//! their position in the `results` table, so none is folded twice or
//! missed), and folds it on a blocking thread. A panic there is caught by
//! the blocking task: it is logged and shown as the campaign's
//! `analysis_error`, the last good analysis stays served, and the next poke
//! rebuilds the analysis from the store.

use std::collections::HashMap;
use std::fmt;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use tokio::sync::{broadcast, watch, Notify};

use crate::analysis::campaign::{CampaignAnalysis, FailedSeed, JobSample, Key};
use crate::job::JobResult;
use crate::service::cost::CostModels;
use crate::service::events::Event;
use crate::service::targets::{self, TargetView};
use crate::store::{FailedJob, Store, StoreError, StoredResult};

/// How long a request waits for a campaign's first analysis before a 503.
const FIRST_BUILD_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// Why a campaign's analysis cannot be served.
#[derive(Debug, thiserror::Error)]
pub enum NotPublished {
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Its first build is still running: worth asking again shortly.
    #[error("the tables of campaign {0} are being built; ask again in a few seconds")]
    Building(i64),
}

/// What the tables are served from.
#[derive(Debug, Default)]
pub struct Published {
    /// The last analysis that completed.
    pub analysis: Arc<CampaignAnalysis>,
    /// Results folded into `analysis`.
    pub results: usize,
    /// Why the latest refresh failed, when it did (the tables are then
    /// those of the refresh before).
    pub error: Option<String>,
    /// The number of the full build this analysis grew from (see
    /// [`Analyses::rebuild`]).
    pub build: u64,
    /// Where the campaign stands against its targets, after this analysis
    /// (none without targets).
    pub targets: Option<Arc<TargetView>>,
    /// Its tables as served, each serialised once.
    pub serialised: Serialised,
}

/// The tables of one published analysis as the API serves them: each is
/// serialised on its first request and answered from these bytes until the
/// next analysis is published (with its own, empty, cache).
#[derive(Debug, Default)]
pub struct Serialised(std::sync::Mutex<HashMap<String, axum::body::Bytes>>);

impl Serialised {
    /// The bytes under `key`, made (outside the lock) if they are not there.
    pub fn get_or_make<E>(
        &self,
        key: String,
        make: impl FnOnce() -> Result<Vec<u8>, E>,
    ) -> Result<axum::body::Bytes, E> {
        if let Some(bytes) = self.0.lock().expect("table cache").get(&key) {
            return Ok(bytes.clone());
        }
        let bytes = axum::body::Bytes::from(make()?);
        self.0
            .lock()
            .expect("table cache")
            .insert(key, bytes.clone());
        Ok(bytes)
    }
}

/// Called on every batch of samples before it is folded in, on the blocking
/// thread that folds it. Tests inject panics with it.
#[derive(Clone)]
pub struct AnalysisHook(pub Arc<HookFn>);

pub type HookFn = dyn Fn(&[JobSample]) + Send + Sync;

impl fmt::Debug for AnalysisHook {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("AnalysisHook")
    }
}

struct Refresher {
    published: watch::Receiver<Option<Arc<Published>>>,
    poke: Arc<Notify>,
    /// Set when the campaign's jobs changed (an extension may link results
    /// accepted long ago): the next refresh starts from the store.
    rebuild: Arc<AtomicBool>,
}

#[derive(Clone)]
pub struct Analyses {
    store: Store,
    /// Held only to look up or insert a campaign's refresher.
    refreshers: Arc<Mutex<HashMap<i64, Refresher>>>,
    hook: Option<AnalysisHook>,
    stop: watch::Receiver<bool>,
    events: broadcast::Sender<Event>,
    /// Full builds started, over all campaigns.
    builds: Arc<AtomicU64>,
    /// Wakes the workers when the targets queue jobs.
    wake: Arc<Notify>,
    /// This machine's cost model, once measured: what prices the targets'
    /// state points before their first job is done.
    cost_model: Arc<CostModels>,
}

/// Most `state_point` events one refresh sends: a full build of a large
/// campaign would otherwise flood the event channel.
const MAX_STATE_POINT_EVENTS: usize = 100;

/// The message of a panic payload.
pub(crate) fn panic_message(payload: Box<dyn std::any::Any + Send>) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// The samples of stored results; one that does not parse or is not whole
/// and consistent (stored by an older version) is left out and logged.
fn samples(stored: &[StoredResult]) -> Vec<JobSample> {
    stored
        .iter()
        .filter_map(|r| {
            let result = match serde_json::from_str::<JobResult>(&r.json) {
                Ok(result) => result,
                Err(e) => {
                    tracing::error!(job = %r.hash, "a stored result does not parse: {e}; left out");
                    return None;
                }
            };
            match result.check_contents() {
                Ok(()) => Some(JobSample::from(&result)),
                Err(e) => {
                    tracing::error!(job = %r.hash, "a stored result fails its checks ({e}); left out");
                    None
                }
            }
        })
        .collect()
}

fn failed_seeds(failed: Vec<FailedJob>) -> Vec<FailedSeed> {
    failed
        .into_iter()
        .map(|f| FailedSeed {
            key: Key::new(f.p0, f.v0, f.n),
            seed: f.seed,
            error: f.error,
        })
        .collect()
}

/// One campaign's analysis as its refresher holds it.
struct Folded {
    analysis: CampaignAnalysis,
    /// Its full build's number.
    build: u64,
    /// Position of the last result folded in.
    position: i64,
    results: usize,
}

/// What a refresh leaves: the refresher's new state, and what changed.
struct Refreshed {
    folded: Folded,
    /// `None` when the store had nothing new.
    changed: Option<Changed>,
}

/// A refresh that folded something in: the copy to publish, and the state
/// points whose numbers changed.
struct Changed {
    analysis: Arc<CampaignAnalysis>,
    touched: Vec<Key>,
}

impl Analyses {
    pub fn new(
        store: Store,
        events: broadcast::Sender<Event>,
        hook: Option<AnalysisHook>,
        stop: watch::Receiver<bool>,
        wake: Arc<Notify>,
        cost_model: Arc<CostModels>,
    ) -> Self {
        Analyses {
            cost_model,
            store,
            refreshers: Arc::new(Mutex::new(HashMap::new())),
            hook,
            stop,
            events,
            builds: Arc::new(AtomicU64::new(0)),
            wake,
        }
    }

    /// The refresher of `campaign`, started if this is the first ask.
    fn refresher(
        &self,
        campaign: i64,
    ) -> (
        watch::Receiver<Option<Arc<Published>>>,
        Arc<Notify>,
        Arc<AtomicBool>,
    ) {
        let mut map = self.refreshers.lock().expect("refresher map");
        let r = map.entry(campaign).or_insert_with(|| {
            let (publish, published) = watch::channel(None);
            let poke = Arc::new(Notify::new());
            let rebuild = Arc::new(AtomicBool::new(false));
            tokio::spawn(self.clone().refresh_loop(
                campaign,
                publish,
                poke.clone(),
                rebuild.clone(),
            ));
            Refresher {
                published,
                poke,
                rebuild,
            }
        });
        (r.published.clone(), r.poke.clone(), r.rebuild.clone())
    }

    /// The campaign's latest published analysis, waiting only for its first build,
    /// and for that at most `FIRST_BUILD_WAIT`.
    pub async fn published(&self, campaign: i64) -> Result<Arc<Published>, NotPublished> {
        self.store.campaign_exists(campaign).await?;
        let (mut rx, _, _) = self.refresher(campaign);
        let built = tokio::time::timeout(FIRST_BUILD_WAIT, rx.wait_for(|s| s.is_some()))
            .await
            .map_err(|_| NotPublished::Building(campaign))?
            .map(|s| s.clone().expect("built"));
        // The refresher only ends when the server stops.
        Ok(built.unwrap_or_default())
    }

    /// The latest published analysis if one was built, without starting anything.
    pub fn peek(&self, campaign: i64) -> Option<Arc<Published>> {
        let map = self.refreshers.lock().expect("refresher map");
        map.get(&campaign)
            .and_then(|r| r.published.borrow().clone())
    }

    /// Starts the refreshers of the stored campaigns, so their first
    /// requests find their tables built.
    pub async fn start_all(&self) -> Result<(), StoreError> {
        for id in self.store.campaign_ids().await? {
            self.refresher(id);
        }
        Ok(())
    }

    fn poke(&self, campaign: i64) {
        self.refresher(campaign).1.notify_one();
    }

    /// Makes the campaign's next refresh start from the store (its jobs
    /// changed: an extension may link results accepted long ago). Returns
    /// the build number a published analysis has once that rebuild is in it.
    pub fn rebuild(&self, campaign: i64) -> u64 {
        let (_, poke, rebuild) = self.refresher(campaign);
        let ticket = self.builds.load(Ordering::SeqCst) + 1;
        rebuild.store(true, Ordering::SeqCst);
        poke.notify_one();
        ticket
    }

    fn poke_all(&self) {
        let map = self.refreshers.lock().expect("refresher map");
        for r in map.values() {
            r.poke.notify_one();
        }
    }

    async fn refresh_loop(
        self,
        campaign: i64,
        publish: watch::Sender<Option<Arc<Published>>>,
        poke: Arc<Notify>,
        rebuild: Arc<AtomicBool>,
    ) {
        let mut stop = self.stop.clone();
        let mut folded: Option<Folded> = None;
        loop {
            if rebuild.swap(false, Ordering::SeqCst) {
                folded = None;
            }
            match self.refresh(campaign, folded.take()).await {
                Ok(Refreshed {
                    folded: next,
                    changed,
                }) => {
                    let touched = match changed {
                        Some(Changed { analysis, touched }) => {
                            let targets = match self.apply_targets(campaign, analysis.clone()).await
                            {
                                Ok(t) => t.map(Arc::new),
                                Err(e) => {
                                    tracing::error!(campaign, "targets: {e}");
                                    None
                                }
                            };
                            publish.send_replace(Some(Arc::new(Published {
                                analysis,
                                results: next.results,
                                error: None,
                                build: next.build,
                                targets,
                                serialised: Serialised::default(),
                            })));
                            touched
                        }
                        None => {
                            if publish.borrow().is_none() {
                                publish.send_replace(Some(Arc::new(Published {
                                    build: next.build,
                                    ..Published::default()
                                })));
                            }
                            Vec::new()
                        }
                    };
                    for key in touched.into_iter().take(MAX_STATE_POINT_EVENTS) {
                        let _ = self.events.send(Event::StatePoint {
                            campaign,
                            p0: key.p0.0,
                            v0: key.v0.0,
                            n: key.n,
                        });
                    }
                    folded = Some(next);
                }
                Err(error) => {
                    tracing::error!(campaign, "live analysis failed: {error}");
                    let last = publish.borrow().clone().unwrap_or_default();
                    publish.send_replace(Some(Arc::new(Published {
                        analysis: last.analysis.clone(),
                        results: last.results,
                        error: Some(error),
                        build: last.build,
                        targets: last.targets.clone(),
                        serialised: Serialised::default(),
                    })));
                }
            }
            tokio::select! {
                _ = poke.notified() => {}
                _ = stop.changed() => return,
            }
        }
    }

    /// Folds in what the store has that `folded` lacks (everything when it
    /// is `None`).
    async fn refresh(&self, campaign: i64, folded: Option<Folded>) -> Result<Refreshed, String> {
        let store_error = |e: StoreError| format!("reading the store: {e}");
        let position = folded.as_ref().map_or(0, |f| f.position);
        let new = self
            .store
            .campaign_results_after(campaign, position)
            .await
            .map_err(store_error)?;
        let failed = self
            .store
            .campaign_failures(campaign)
            .await
            .map_err(store_error)?;
        let mut folded = match folded {
            Some(f) => f,
            None => {
                let settings = self
                    .store
                    .campaign(campaign)
                    .await
                    .map_err(store_error)?
                    .spec
                    .analysis;
                Folded {
                    analysis: CampaignAnalysis::new(settings),
                    build: self.builds.fetch_add(1, Ordering::SeqCst) + 1,
                    position: 0,
                    results: 0,
                }
            }
        };
        let failed = failed_seeds(failed);
        if new.is_empty() && folded.analysis.failures_are(&failed) {
            return Ok(Refreshed {
                folded,
                changed: None,
            });
        }
        let hook = self.hook.clone();
        let count = new.len();
        let last = new.last().map(|r| r.position);
        let worked = tokio::task::spawn_blocking(move || {
            let batch = samples(&new);
            if let Some(hook) = hook {
                (hook.0)(&batch);
            }
            let touched = folded.analysis.add_many(batch);
            folded.analysis.set_failures(failed);
            // The published copy is made here too, off the runtime.
            let published = Arc::new(folded.analysis.clone());
            (folded, published, touched)
        })
        .await;
        match worked {
            Ok((mut folded, analysis, touched)) => {
                folded.position = last.unwrap_or(folded.position);
                folded.results += count;
                Ok(Refreshed {
                    folded,
                    changed: Some(Changed { analysis, touched }),
                })
            }
            // The analysis it held may be half-updated: the next poke
            // rebuilds from the store.
            Err(e) if e.is_panic() => Err(format!(
                "the analysis panicked: {}; the tables are those of the last good refresh, and the next result tries again",
                panic_message(e.into_panic())
            )),
            Err(e) => Err(format!("the analysis task was cancelled: {e}")),
        }
    }

    /// Applies the campaign's targets to the analysis just built, and
    /// wakes the workers when they queued jobs.
    async fn apply_targets(
        &self,
        campaign: i64,
        analysis: Arc<CampaignAnalysis>,
    ) -> anyhow::Result<Option<TargetView>> {
        let applied = targets::apply(&self.store, &self.cost_model, campaign, analysis).await?;
        if applied.as_ref().is_some_and(|a| a.queued > 0) {
            self.wake.notify_waiters();
            let _ = self.events.send(Event::Campaign { id: campaign });
        }
        Ok(applied.map(|a| a.view))
    }

    /// Follows the queue's events until the channel closes, poking the
    /// refreshers of the campaigns they touch.
    pub fn spawn_listener(&self, events: &broadcast::Sender<Event>) -> tokio::task::JoinHandle<()> {
        let me = self.clone();
        let mut events = events.subscribe();
        tokio::spawn(async move {
            loop {
                match events.recv().await {
                    Ok(Event::JobDone(job)) => {
                        for &campaign in &job.campaigns {
                            me.poke(campaign);
                        }
                    }
                    // A failure may be final: the state-point table lists it.
                    Ok(Event::JobFailed { .. }) => me.poke_all(),
                    Ok(_) => {}
                    // Reading by position misses nothing: a poke is enough.
                    Err(broadcast::error::RecvError::Lagged(missed)) => {
                        tracing::warn!("live analysis missed {missed} events; refreshing all");
                        me.poke_all();
                    }
                    Err(broadcast::error::RecvError::Closed) => return,
                }
            }
        })
    }
}
