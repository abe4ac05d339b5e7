//! `avmfss run CAMPAIGN.toml`: a campaign to completion on the local pool,
//! with the dashboard served meanwhile, and its tables and figures written
//! at the end. Interrupted and run again on the same database, it resumes:
//! finished jobs stay finished.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use crate::analysis::campaign::CampaignAnalysis;
use crate::campaign::{changes, expand, parse_toml, CampaignSpec, Limits};
use crate::service::live::NotPublished;
use crate::service::server::{signal, start, Running, ServeConfig};
use crate::service::targets::TargetView;
use crate::targets::EXTENDED;

use super::tables;

#[derive(Clone, Debug)]
pub struct RunConfig {
    pub campaign: PathBuf,
    /// Where the tables and figures go (default `out/<campaign name>`).
    pub out: Option<PathBuf>,
    pub pool: Pool,
    /// Run the file even if it changed since its campaign last ran here.
    pub extend: bool,
    /// Start a campaign planned past [`LONG_RUN_HOURS`] of wall time.
    pub yes: bool,
}

/// Past this many hours of wall time on the local workers a run is said to
/// be long before it starts.
pub const LONG_RUN_WARN_HOURS: f64 = 1.0;
/// Past this many it starts only with `--yes`.
pub const LONG_RUN_HOURS: f64 = 24.0;

/// The campaign's plan on the local pool, printed, and refused past
/// [`LONG_RUN_HOURS`] without `yes`. The plan is of the whole grid: jobs
/// this database has done already are not run again.
fn say_the_plan(spec: &crate::campaign::CampaignSpec, config: &RunConfig) -> Result<()> {
    use crate::plan::{cached_model, default_cache_path, plan_campaign};
    let workers = config.pool.workers;
    let (model, _) = cached_model(&default_cache_path())?;
    let plan = plan_campaign(spec, &Limits::default(), &model, workers.max(1))
        .map_err(|e| anyhow::anyhow!("{}: {e}", config.campaign.display()))?;
    for c in &plan.dt_choices {
        println!("dt at p0 = {}, v0 = {}: {}", c.p0, c.v0, c.note);
    }
    if workers == 0 {
        println!(
            "plan: {} jobs, {:.2} core-hours, for the pilots to run (no local workers)",
            plan.jobs, plan.core_hours
        );
        return Ok(());
    }
    println!(
        "plan: {} jobs, {:.2} core-hours; on {workers} workers about {:.2} hours (jobs done on this database before are not run again)",
        plan.jobs, plan.core_hours, plan.wall_hours
    );
    if plan.wall_hours > LONG_RUN_HOURS && !config.yes {
        bail!(
            "{}: planned at {:.0} hours on {workers} workers ({:.0} core-hours), past {LONG_RUN_HOURS} hours: pass --yes to start it, or cut the grid, set target.budget_core_hours, or run it on pilots (avmfss slurm)",
            config.campaign.display(),
            plan.wall_hours,
            plan.core_hours
        );
    }
    if plan.wall_hours > LONG_RUN_WARN_HOURS {
        println!("warning: a long run; Ctrl-C stops it, and the same command resumes it");
    }
    Ok(())
}

/// How a run ended.
pub enum Outcome {
    /// The tables and figures are written; the server is still up, for
    /// the caller to stop or leave serving.
    Finished {
        out: PathBuf,
        files: Vec<String>,
        id: i64,
        server: Box<Running>,
    },
    Interrupted,
}

pub async fn run(config: RunConfig) -> Result<Outcome> {
    let text = std::fs::read_to_string(&config.campaign)
        .with_context(|| format!("reading {}", config.campaign.display()))?;
    let spec =
        parse_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", config.campaign.display()))?;
    say_the_plan(&spec, &config)?;
    let Some(Ran { finished, server }) = run_campaigns(
        std::slice::from_ref(&spec),
        &config.pool,
        config.extend,
        |e| anyhow::anyhow!("{}: {e}", config.campaign.display()),
    )
    .await?
    else {
        return Ok(Outcome::Interrupted);
    };
    let Finished {
        id,
        analysis,
        targets,
        failed,
        run_lengths,
    } = finished
        .into_iter()
        .next()
        .expect("one campaign in, one out");
    let out = config
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&spec.name));
    let mut files = crate::report::write_all(&out, &analysis)?;
    let record = RunRecord {
        spec: &spec,
        sim_version: crate::sim::SIM_VERSION,
        finished_at: crate::plan::utc(crate::plan::unix_now()),
        database: &config.pool.db,
        campaign_id: id,
        run_lengths,
        // The campaign expanded before it ran: its choices are valid.
        dt_choices: crate::campaign::dt_choices(&spec).unwrap_or_default(),
    };
    std::fs::write(
        out.join("campaign.json"),
        serde_json::to_vec_pretty(&record)?,
    )
    .with_context(|| format!("writing {}", out.join("campaign.json").display()))?;
    files.push("campaign.json".into());
    tables::print(&analysis);
    if let Some(t) = targets {
        let extended = t
            .decisions
            .iter()
            .filter(|d| d.reason.contains(EXTENDED))
            .count();
        println!(
            "targets: {}; {} seed batches and {} extensions queued; {:.4} core-hours spent",
            serde_json::to_value(t.state)
                .expect("a state serialises")
                .as_str()
                .unwrap_or(""),
            t.decisions.len() - extended,
            extended,
            t.spent_core_hours
        );
    }
    if failed > 0 {
        server.stop().await?;
        bail!("{failed} job(s) failed; see GET /api/campaigns/{id}/jobs?state=failed (tables written to {})", out.display());
    }
    Ok(Outcome::Finished {
        out,
        files,
        id,
        server: Box::new(server),
    })
}

/// The local pool campaigns run on: its database, workers and dashboard.
#[derive(Clone, Debug)]
pub struct Pool {
    pub db: PathBuf,
    pub workers: usize,
    /// The dashboard's address (a free port if it is taken).
    pub addr: String,
}

/// A campaign run to its end.
pub struct Finished {
    pub id: i64,
    pub analysis: Arc<CampaignAnalysis>,
    pub targets: Option<Arc<TargetView>>,
    /// Jobs that failed for good.
    pub failed: i64,
    /// The run lengths each state point ran at (more than one once its
    /// targets extended it).
    pub run_lengths: Vec<RunLengths>,
}

/// The run lengths of one state point, shortest first.
#[derive(serde::Serialize)]
pub struct RunLengths {
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub t_run: Vec<f64>,
    pub t_lag_max: Vec<f64>,
}

/// `campaign.json`: what was run, for whoever reads the tables later.
#[derive(serde::Serialize)]
struct RunRecord<'a> {
    /// The campaign as run.
    spec: &'a CampaignSpec,
    sim_version: &'a str,
    finished_at: String,
    database: &'a std::path::Path,
    campaign_id: i64,
    run_lengths: Vec<RunLengths>,
    /// With `dt = "auto"`: the step each (p0, v0) ran at, and why.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    dt_choices: Vec<crate::campaign::DtChoice>,
}

/// The run lengths of a campaign's state points, as the store holds them.
async fn run_lengths(store: &crate::store::Store, id: i64) -> Result<Vec<RunLengths>> {
    let mut out: Vec<RunLengths> = Vec::new();
    for c in store.campaign_costs(id).await? {
        let s = &c.spec;
        let (t_run, t_lag_max) = (s.run.t_run, s.lag_max());
        match out
            .iter_mut()
            .find(|r| (r.p0, r.v0, r.n) == (s.p0, s.v0, s.n))
        {
            Some(r) => {
                r.t_run.push(t_run);
                r.t_lag_max.push(t_lag_max);
            }
            None => out.push(RunLengths {
                p0: s.p0,
                v0: s.v0,
                n: s.n,
                t_run: vec![t_run],
                t_lag_max: vec![t_lag_max],
            }),
        }
    }
    for r in &mut out {
        r.t_run.sort_by(f64::total_cmp);
        r.t_lag_max.sort_by(f64::total_cmp);
    }
    Ok(out)
}

/// Runs campaigns to completion on one local pool, all queued at once (a
/// campaign already in the database resumes; one whose spec changed gets
/// the jobs it adds), with the dashboard served meanwhile; `None` when
/// interrupted (running jobs go back to the queue). The caller stops the
/// server. `context` labels an error of a spec.
pub async fn run_campaigns(
    specs: &[CampaignSpec],
    pool: &Pool,
    extend: bool,
    context: impl Fn(crate::job::FieldError) -> anyhow::Error,
) -> Result<Option<Ran>> {
    let mut expanded = Vec::with_capacity(specs.len());
    for spec in specs {
        expanded.push(expand(spec, &Limits::default()).map_err(&context)?);
    }
    let edits = edits_allowed(specs, pool, extend).await?;
    let running = start(
        ServeConfig::new(pool.db.clone(), pool.addr.clone(), pool.workers),
        true,
    )
    .await?;
    let store = running.state.store.clone();
    let ids = queue_campaigns(&store, specs, &expanded, &edits, pool).await?;
    running.state.wake.notify_waiters();
    // The live analysis starts each campaign over (an edited file may link
    // results accepted earlier, or change the [analysis] settings); the
    // tables taken at the end come from that build or a later one.
    let builds: Vec<u64> = ids
        .iter()
        .map(|&id| running.state.analyses.rebuild(id))
        .collect();
    match ids.as_slice() {
        [id] => println!("dashboard: http://{}/campaigns/{id}", running.addr),
        _ => println!(
            "dashboard: http://{}/ ({} campaigns)",
            running.addr,
            ids.len()
        ),
    }

    if show_progress(&running, &store, &ids, pool).await? {
        running.stop().await?;
        println!(
            "interrupted: running jobs are back in the queue; run the same command again to resume"
        );
        return Ok(None);
    }

    take_tables(running, &store, &ids, &builds).await.map(Some)
}

/// Per spec, the changes its file makes to the campaign of its name in the
/// database (none for a new or an unchanged one); an edited file without
/// `extend` is refused.
async fn edits_allowed(
    specs: &[CampaignSpec],
    pool: &Pool,
    extend: bool,
) -> Result<Vec<Option<Vec<String>>>> {
    // An edited file is refused (as REST refuses a changed spec under a
    // taken name) before the pool starts, so no job is claimed by a run
    // that stops at once; with `extend` the file is the truth, and only the
    // jobs it adds are queued.
    let mut edits = Vec::with_capacity(specs.len());
    if pool.db.exists() {
        let store = crate::store::Store::open(&pool.db).await?;
        for spec in specs {
            let said: Option<Vec<String>> = store
                .campaign_by_name(&spec.name)
                .await?
                .filter(|existing| existing.spec != *spec)
                .map(|existing| {
                    changes(&existing.spec, spec)
                        .iter()
                        .map(|c| format!("  {c}"))
                        .collect()
                });
            if let (Some(said), false) = (&said, extend) {
                bail!(
                    "campaign '{}' in {} was run with another spec; the file changes\n{}\nrun again with --extend to queue the jobs it adds (finished results are kept), or give the campaign another name",
                    spec.name,
                    pool.db.display(),
                    said.join("\n")
                );
            }
            edits.push(said);
        }
    } else {
        edits.resize(specs.len(), None);
    }
    Ok(edits)
}

/// Each campaign's id, created, resumed or extended by the jobs its `edits`
/// add.
async fn queue_campaigns(
    store: &crate::store::Store,
    specs: &[CampaignSpec],
    expanded: &[Vec<crate::campaign::ExpandedJob>],
    edits: &[Option<Vec<String>>],
    pool: &Pool,
) -> Result<Vec<i64>> {
    let mut ids = Vec::with_capacity(specs.len());
    for ((spec, jobs), said) in specs.iter().zip(expanded).zip(edits) {
        let id = match store.campaign_by_name(&spec.name).await? {
            None => store.create_campaign(spec, jobs).await?.0,
            Some(existing) if existing.spec == *spec => {
                println!(
                    "resuming campaign '{}' (id {}) from {}",
                    spec.name,
                    existing.id,
                    pool.db.display()
                );
                existing.id
            }
            Some(existing) => {
                let added = store.extend_campaign(existing.id, spec, jobs).await?;
                println!(
                    "campaign '{}' (id {}) extended: {added} new jobs; the file changes\n{}\n(a campaign only grows: values taken out of the file keep their jobs and results)",
                    spec.name,
                    existing.id,
                    said.as_deref().unwrap_or_default().join("\n")
                );
                existing.id
            }
        };
        ids.push(id);
    }
    Ok(ids)
}

/// The jobs of the campaigns, by state, summed.
struct JobsNow {
    total: i64,
    finished: i64,
    active: i64,
    failed: i64,
    /// Whether no campaign's targets are still to queue jobs.
    settled: bool,
}

impl JobsNow {
    async fn of(
        store: &crate::store::Store,
        state: &crate::api::AppState,
        ids: &[i64],
    ) -> Result<JobsNow> {
        let (mut total, mut finished, mut active, mut failed) = (0, 0, 0, 0);
        let mut settled = true;
        for &id in ids {
            let c = store.campaign(id).await?;
            total += c.jobs.total();
            finished += c.jobs.done + c.jobs.failed;
            active += c.jobs.queued + c.jobs.running;
            failed += c.jobs.failed;
            settled &= targets_settled(state, id, &c);
        }
        Ok(JobsNow {
            total,
            finished,
            active,
            failed,
            settled,
        })
    }
}

/// The campaigns' costs, predicted and measured, summed.
#[derive(Default)]
struct CostsNow {
    /// The `(total, finished)` jobs they were queried at.
    at: Option<(i64, i64)>,
    predicted: f64,
    done_predicted: f64,
    left: f64,
    wall: f64,
    core: f64,
}

impl CostsNow {
    /// Queried again where `jobs` were added or finished since.
    async fn refresh(
        &mut self,
        store: &crate::store::Store,
        ids: &[i64],
        model: &crate::plan::CostModel,
        jobs: &JobsNow,
    ) -> Result<()> {
        if self.at == Some((jobs.total, jobs.finished)) {
            return Ok(());
        }
        *self = CostsNow {
            at: Some((jobs.total, jobs.finished)),
            ..CostsNow::default()
        };
        for &id in ids {
            let costs = store.campaign_costs(id).await?;
            self.wall += costs.iter().map(|c| c.wall_seconds).sum::<f64>();
            self.core += costs.iter().map(|c| c.core_seconds).sum::<f64>();
            let cost = crate::plan::StatePointCost::correction(&costs, model);
            self.predicted += cost.predicted_core_hours;
            self.done_predicted += cost.done_predicted_core_hours;
            self.left += cost.remaining_core_hours;
        }
        Ok(())
    }

    /// The time left on `workers`, or a dash without a cost model.
    fn eta(&self, has_model: bool, workers: usize) -> String {
        // The cost left is CPU time; a wait is wall time, which a busy
        // machine stretches as the jobs done show.
        let stretch = if self.core > 0.0 {
            (self.wall / self.core).max(1.0)
        } else {
            1.0
        };
        match (has_model, self.done_predicted > 0.0) {
            (false, _) => "ETA –".to_string(),
            (true, measured) => format!(
                "ETA {} ({})",
                short_duration(self.left * 3600.0 * stretch / workers.max(1) as f64),
                if measured {
                    "corrected by the jobs done"
                } else {
                    "predicted"
                }
            ),
        }
    }
}

/// A progress bar of the campaigns until their jobs are done and their
/// targets settled; whether it was interrupted first.
async fn show_progress(
    running: &Running,
    store: &crate::store::Store,
    ids: &[i64],
    pool: &Pool,
) -> Result<bool> {
    // The bar fills by predicted cost, not by job count (a campaign's slow
    // state points are its last jobs), and its ETA is the cost left,
    // corrected by what the done jobs measured, over the workers.
    let bar = ProgressBar::new(0).with_style(
        ProgressStyle::with_template("{bar:40.cyan/blue} {msg}").expect("a valid template"),
    );
    let model = running
        .state
        .cost_model()
        .await
        .ok()
        .map(|(model, _)| model);
    let interrupted = {
        let stop = signal();
        tokio::pin!(stop);
        // The costs change only when jobs are added or finish: their query
        // (a pass over the campaign's jobs) runs then, not every tick.
        let mut costs = CostsNow::default();
        loop {
            let jobs = JobsNow::of(store, &running.state, ids).await?;
            if let Some(model) = &model {
                costs.refresh(store, ids, model, &jobs).await?;
            }
            let eta = costs.eta(model.is_some(), pool.workers);
            // In predicted core-milliseconds (failed jobs are not in it, so
            // it fills), or in jobs without a model.
            let (length, position) = if costs.predicted > 0.0 {
                (
                    (costs.predicted * 3.6e6) as u64,
                    (costs.done_predicted * 3.6e6) as u64,
                )
            } else {
                (jobs.total as u64, jobs.finished as u64)
            };
            bar.set_length(length.max(1));
            bar.set_position(position);
            bar.set_message(format!(
                "{}/{} jobs · {eta} · {} running or queued, {} failed",
                jobs.finished, jobs.total, jobs.active, jobs.failed
            ));
            if jobs.active == 0 && jobs.settled {
                break false;
            }
            tokio::select! {
                _ = &mut stop => break true,
                _ = tokio::time::sleep(Duration::from_millis(300)) => {}
            }
        }
    };
    if interrupted {
        // Left where it stood: the jobs not done are not drawn as done.
        bar.abandon();
    } else {
        bar.finish();
    }
    Ok(interrupted)
}

/// Each campaign's tables, once the live analysis has folded in every
/// result, and the server still up; the server stopped where the analysis
/// failed.
async fn take_tables(
    running: Running,
    store: &crate::store::Store,
    ids: &[i64],
    builds: &[u64],
) -> Result<Ran> {
    let mut finished = Vec::with_capacity(ids.len());
    for (&id, &build) in ids.iter().zip(builds) {
        let analysis = loop {
            let published = match running.state.analyses.published(id).await {
                Ok(s) => s,
                // A large campaign's first build takes a while.
                Err(NotPublished::Building(_)) => continue,
                Err(e) => return Err(e.into()),
            };
            if let Some(error) = &published.error {
                running.stop().await?;
                bail!("the analysis failed, no tables written: {error}");
            }
            let c = store.campaign(id).await?;
            if published.build >= build && published.results as i64 >= c.jobs.done {
                break published.analysis.clone();
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        finished.push(Finished {
            id,
            analysis,
            targets: running
                .state
                .analyses
                .peek(id)
                .and_then(|s| s.targets.clone()),
            failed: store.campaign(id).await?.jobs.failed,
            run_lengths: run_lengths(store, id).await?,
        });
    }
    Ok(Ran {
        finished,
        server: running,
    })
}

/// Campaigns run to their end, and the server that ran them, still up (so
/// that `run --serve` can leave the dashboard on).
pub struct Ran {
    pub finished: Vec<Finished>,
    pub server: Running,
}

/// Whether the campaign's targets add no more seeds: none are set, or the
/// analysis of every result so far found them met or out of reach.
fn targets_settled(state: &crate::api::AppState, id: i64, c: &crate::store::CampaignRow) -> bool {
    if c.spec.target.is_none() {
        return true;
    }
    state.analyses.peek(id).is_some_and(|s| {
        s.results as i64 >= c.jobs.done
            && s.targets
                .as_ref()
                .is_some_and(|t| t.state != crate::targets::TargetState::Working)
    })
}

/// Seconds as a person reads a wait: `40 s`, `12 min`, `3.5 h`.
fn short_duration(seconds: f64) -> String {
    if seconds < 90.0 {
        format!("{:.0} s", seconds.max(0.0))
    } else if seconds < 5400.0 {
        format!("{:.0} min", seconds / 60.0)
    } else {
        format!("{:.1} h", seconds / 3600.0)
    }
}
