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
use crate::analysis::p0::LengthRow;
use crate::analysis::state_point::Summary;
use crate::campaign::{extended_template, jobs_for_seeds};
use crate::job::JobResult;
use crate::plan::{Work, NOMINAL_NS_PER_VERTEX_STEP};
use crate::service::events::Event;
use crate::store::{
    FailedJob, JobState, SeedJob, StatePointCost, Store, StoreError, StoredResult, TargetDecision,
};
use crate::targets::{decide, Action, Extent, LengthError, Point, PointProgress, TargetState};

/// How long a request waits for a campaign's first analysis before a 503.
const FIRST_BUILD_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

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

/// A campaign against its precision targets.
#[derive(Clone, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct TargetView {
    pub state: TargetState,
    /// Core-hours spent by the done jobs, and projected with those queued.
    pub spent_core_hours: f64,
    pub projected_core_hours: f64,
    pub statepoints: Vec<PointProgress>,
    /// Every decision so far, oldest first.
    pub decisions: Vec<TargetDecision>,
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

/// The targets' view of each state point: its jobs, its errors, its run's
/// extent and what a job of it costs (a state point without a finished job
/// at what the campaign's finished ones cost per vertex-step).
fn target_points(
    groups: &[StatePointRuns<'_>],
    rows: &[Summary],
    costs: &[StatePointCost],
) -> Vec<Point> {
    let (wall, work) = costs.iter().fold((0.0, 0.0), |(w, v), c| {
        (
            w + c.core_seconds,
            v + c.done as f64 * Work::of(&c.spec).vertex_steps,
        )
    });
    let per_vertex_step = if work > 0.0 {
        wall / work
    } else {
        NOMINAL_NS_PER_VERTEX_STEP / 1e9
    };
    groups
        .iter()
        .map(|g| {
            let c = g.current;
            let s = &c.spec;
            let row = rows
                .iter()
                .find(|r| r.p0 == s.p0 && r.v0 == s.v0 && r.n == s.n);
            Point {
                p0: s.p0,
                v0: s.v0,
                n: s.n,
                done: c.done,
                pending: g.pending,
                failed: g.failed,
                job_seconds: if c.done > 0 {
                    c.core_seconds / c.done as f64
                } else {
                    per_vertex_step * Work::of(s).vertex_steps
                },
                tau_rel_err: row.and_then(|r| relative(r.tau, r.tau_err)),
                chi4_peak_rel_err: row.and_then(|r| relative(r.chi4_peak, r.chi4_peak_err)),
                tau_is_lower_bound: row.is_some_and(|r| r.tau_is_lower_bound),
                extent: Extent {
                    t_run: s.run.t_run,
                    t_lag_max: s.lag_max(),
                    tau: row.and_then(|r| r.tau),
                    extensions: g.runs - 1,
                    lag_cap: s.lag_max_allowed(),
                },
                earlier_seconds: g.earlier_seconds,
            }
        })
        .collect()
}

/// The targets' view of each length: the larger relative error of `xi_d`
/// and `xi_s`, and whether the collapse is flagged.
fn length_errors(lengths: &[LengthRow]) -> Vec<LengthError> {
    lengths
        .iter()
        .map(|l| {
            let (d, s) = (relative(l.xi_d, l.xi_d_err), relative(l.xi_s, l.xi_s_err));
            LengthError {
                p0: l.p0,
                v0: l.v0,
                flagged: !l.flags.is_empty(),
                rel_err: match (d, s) {
                    (Some(d), Some(s)) => Some(d.max(s)),
                    (one, other) => one.or(other),
                },
            }
        })
        .collect()
}

/// A value's relative error, when both are known.
fn relative(value: Option<f64>, error: Option<f64>) -> Option<f64> {
    match (value, error) {
        (Some(v), Some(e)) if v > 0.0 => Some(e / v),
        _ => None,
    }
}

/// A state point's runs as the store holds them: one template per run
/// length (more than one once `auto_extend` lengthened them).
struct StatePointRuns<'a> {
    /// The longest: where new seeds and the next extension go.
    current: &'a StatePointCost,
    runs: u32,
    /// Every length's template, the current one among them.
    all: Vec<&'a StatePointCost>,
    /// Jobs queued or running, and failed, at any length.
    pending: usize,
    failed: usize,
    /// Wall time of the shorter runs' finished jobs.
    earlier_seconds: f64,
    max_seed: u64,
}

fn runs_by_state_point(costs: &[StatePointCost]) -> Vec<StatePointRuns<'_>> {
    let mut groups: Vec<StatePointRuns<'_>> = Vec::new();
    for c in costs {
        let pending = c.jobs - c.done - c.failed;
        let s = &c.spec;
        match groups.iter_mut().find(|g| {
            let t = &g.current.spec;
            (t.p0, t.v0, t.n) == (s.p0, s.v0, s.n)
        }) {
            Some(g) => {
                g.runs += 1;
                g.all.push(c);
                g.pending += pending;
                g.failed += c.failed;
                g.max_seed = g.max_seed.max(c.max_seed);
                if s.run.t_run > g.current.spec.run.t_run {
                    g.earlier_seconds += g.current.core_seconds;
                    g.current = c;
                } else {
                    g.earlier_seconds += c.core_seconds;
                }
            }
            None => groups.push(StatePointRuns {
                current: c,
                all: vec![c],
                runs: 1,
                pending,
                failed: c.failed,
                earlier_seconds: 0.0,
                max_seed: c.max_seed,
            }),
        }
    }
    groups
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
    ) -> Self {
        Analyses {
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
    pub async fn published(&self, campaign: i64) -> Result<Arc<Published>, StoreError> {
        self.store.campaign_exists(campaign).await?;
        let (mut rx, _, _) = self.refresher(campaign);
        let built = tokio::time::timeout(FIRST_BUILD_WAIT, rx.wait_for(|s| s.is_some()))
            .await
            .map_err(|_| {
                StoreError::NotReady(format!(
                    "the tables of campaign {campaign} are being built; ask again in a few seconds"
                ))
            })?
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
                            let targets = match self.apply_targets(campaign, &analysis).await {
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

    /// Applies the campaign's targets to the analysis just built: queues the
    /// seeds they decide on (and logs the decisions), and says where the
    /// campaign stands. `None` for a campaign without targets.
    async fn apply_targets(
        &self,
        campaign: i64,
        analysis: &CampaignAnalysis,
    ) -> Result<Option<TargetView>, StoreError> {
        let row = self.store.campaign(campaign).await?;
        // A cancelled campaign gets no more seeds.
        if row.spec.target.is_none() || row.cancelled {
            return Ok(None);
        }
        let spec = row.spec;
        let costs = self.store.campaign_costs(campaign).await?;
        let groups = runs_by_state_point(&costs);
        let points = target_points(&groups, &analysis.statepoints(), &costs);
        let lengths = length_errors(&analysis.lengths());
        let mut outcome = decide(&spec.target, &points, &lengths);
        let corrupt = |e: serde_json::Error| {
            StoreError::Corrupt(format!("a job template of campaign {campaign}: {e}"))
        };
        // Seeds added to the grid after a state point's runs were extended
        // run at the grid's length: each is first continued to the
        // current one, and the targets decide once they are in.
        let (mut jobs, mut extends, mut logged) = (Vec::new(), Vec::new(), Vec::new());
        for g in groups.iter().filter(|g| g.runs > 1) {
            let behind = self.seeds_behind(campaign, g).await?;
            if behind.is_empty() {
                continue;
            }
            let seeds: Vec<u64> = behind.iter().map(|b| b.0).collect();
            let longer = jobs_for_seeds(&g.current.template, &seeds).map_err(corrupt)?;
            for (job, (_, parent)) in longer.iter().zip(&behind) {
                extends.push((job.hash.clone(), parent.clone()));
            }
            jobs.extend(longer);
            let s = &g.current.spec;
            logged.push(TargetDecision {
                at: self.store.now(),
                p0: s.p0,
                v0: s.v0,
                n: s.n,
                jobs_added: seeds.len() as i64,
                reason: format!(
                    "seeds of a shorter run continued to this state point's t_run = {}",
                    s.run.t_run
                ),
            });
        }
        if !jobs.is_empty() {
            outcome.decisions.clear();
            outcome.state = TargetState::Working;
        }
        if !outcome.decisions.is_empty() {
            let now = self.store.now();
            for d in &outcome.decisions {
                let Some(g) = groups.iter().find(|g| {
                    g.current.spec.p0 == d.p0
                        && g.current.spec.v0 == d.v0
                        && g.current.spec.n == d.n
                }) else {
                    continue;
                };
                let c = g.current;
                let count = match d.action {
                    Action::Seeds(add) => {
                        // The next unused seed numbers of the state point.
                        let seeds: Vec<u64> = (1..=add as u64)
                            .map_while(|k| g.max_seed.checked_add(k))
                            .collect();
                        jobs.extend(jobs_for_seeds(&c.template, &seeds).map_err(corrupt)?);
                        seeds.len()
                    }
                    Action::Extend { t_run, t_lag_max } => {
                        let template = match extended_template(&c.template, t_run, t_lag_max) {
                            Ok(t) => t,
                            Err(e) => {
                                tracing::warn!(
                                    campaign,
                                    p0 = d.p0,
                                    v0 = d.v0,
                                    n = d.n,
                                    "cannot extend: {e}"
                                );
                                continue;
                            }
                        };
                        let done: Vec<SeedJob> = self
                            .store
                            .jobs_of(campaign, &c.template)
                            .await?
                            .into_iter()
                            .filter(|j| j.state == JobState::Done)
                            .collect();
                        let seeds: Vec<u64> = done.iter().map(|j| j.seed).collect();
                        let longer = jobs_for_seeds(&template, &seeds).map_err(corrupt)?;
                        for (job, parent) in longer.iter().zip(&done) {
                            extends.push((job.hash.clone(), parent.hash.clone()));
                        }
                        jobs.extend(longer);
                        seeds.len()
                    }
                };
                tracing::info!(
                    campaign,
                    p0 = d.p0,
                    v0 = d.v0,
                    n = d.n,
                    jobs = count,
                    "target: {}",
                    d.reason
                );
                logged.push(TargetDecision {
                    at: now,
                    p0: d.p0,
                    v0: d.v0,
                    n: d.n,
                    jobs_added: count as i64,
                    reason: d.reason.clone(),
                });
            }
        }
        if !jobs.is_empty() {
            self.store
                .add_target_jobs(campaign, &jobs, &extends, &logged)
                .await?;
            self.wake.notify_waiters();
            let _ = self.events.send(Event::Campaign { id: campaign });
        } else if outcome.state == TargetState::Working && points.iter().all(|p| p.pending == 0) {
            // Every decision fell through (a longer run no job can have):
            // nothing is working.
            outcome.state = TargetState::Blocked;
        }
        Ok(Some(TargetView {
            state: outcome.state,
            spent_core_hours: outcome.spent_core_hours,
            projected_core_hours: outcome.projected_core_hours,
            statepoints: outcome.points,
            decisions: self.store.target_decisions(campaign).await?,
        }))
    }

    /// The seeds a state point's shorter runs hold, done, that its current
    /// length has no job for, each with its longest done run's job.
    async fn seeds_behind(
        &self,
        campaign: i64,
        g: &StatePointRuns<'_>,
    ) -> Result<Vec<(u64, String)>, StoreError> {
        let have: std::collections::HashSet<u64> = self
            .store
            .jobs_of(campaign, &g.current.template)
            .await?
            .into_iter()
            .map(|j| j.seed)
            .collect();
        let mut best: std::collections::BTreeMap<u64, (f64, String)> = Default::default();
        let mut busy = std::collections::HashSet::new();
        for c in g.all.iter().filter(|c| !std::ptr::eq(**c, g.current)) {
            for SeedJob { hash, seed, state } in self.store.jobs_of(campaign, &c.template).await? {
                if have.contains(&seed) {
                    continue;
                }
                match state {
                    JobState::Done => {
                        let t = c.spec.run.t_run;
                        if best.get(&seed).is_none_or(|b| b.0 < t) {
                            best.insert(seed, (t, hash));
                        }
                    }
                    JobState::Failed => {}
                    JobState::Queued | JobState::Running => {
                        busy.insert(seed);
                    }
                }
            }
        }
        Ok(best
            .into_iter()
            .filter(|(seed, _)| !busy.contains(seed))
            .map(|(seed, (_, hash))| (seed, hash))
            .collect())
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job::JobSpec;

    fn cost(n: usize, t_run: f64, jobs: usize, done: usize, core_seconds: f64) -> StatePointCost {
        let mut spec = JobSpec::new(n, 0.3, 3.8, 0);
        spec.run.t_run = t_run;
        StatePointCost {
            template: serde_json::to_string(&spec).unwrap(),
            spec,
            jobs,
            done,
            failed: 0,
            core_seconds,
            wall_seconds: core_seconds,
            max_seed: jobs as u64,
        }
    }

    #[test]
    fn a_state_point_without_a_finished_job_is_priced_at_what_the_finished_ones_cost() {
        // N = 64 has two jobs done in 10 s; N = 256, none: four times the
        // vertices, so four times a job's cost per vertex-step.
        let costs = [cost(64, 100.0, 2, 2, 10.0), cost(256, 100.0, 2, 0, 0.0)];
        let groups = runs_by_state_point(&costs);
        let points = target_points(&groups, &[], &costs);
        assert_eq!(points.len(), 2);
        assert!((points[0].job_seconds - 5.0).abs() < 1e-12);
        assert!(
            (points[1].job_seconds - 20.0).abs() < 1e-9,
            "{}",
            points[1].job_seconds
        );
        assert_eq!((points[1].done, points[1].pending), (0, 2));
        // Before anything finished: the nominal cost of a vertex-step.
        let none = [cost(64, 100.0, 2, 0, 0.0)];
        let points = target_points(&runs_by_state_point(&none), &[], &none);
        let expected = NOMINAL_NS_PER_VERTEX_STEP / 1e9 * Work::of(&none[0].spec).vertex_steps;
        assert!((points[0].job_seconds - expected).abs() < 1e-12 * expected);
    }

    #[test]
    fn a_longer_run_is_the_current_one_and_the_shorter_runs_time_is_counted_as_earlier() {
        let costs = [cost(64, 100.0, 2, 2, 10.0), cost(64, 200.0, 2, 1, 9.0)];
        let groups = runs_by_state_point(&costs);
        assert_eq!(groups.len(), 1);
        let points = target_points(&groups, &[], &costs);
        assert_eq!(points[0].extent.t_run, 200.0);
        assert_eq!(points[0].extent.extensions, 1);
        assert_eq!(points[0].earlier_seconds, 10.0);
        assert_eq!((points[0].done, points[0].pending), (1, 1));
    }
}
