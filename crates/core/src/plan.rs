//! What a campaign will cost before it runs: core-seconds per job from a
//! cost model of this machine (the step, the per-sample centroid pass and
//! the per-lag sums, each per cell), per state point and in total, and the
//! wall time on a number of cores. The model is calibrated by a few short
//! jobs ([`calibrate`]); campaigns correct it from their measured
//! `wall_seconds` ([`Correction`]).

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::campaign::{expand, CampaignSpec, Limits};
use crate::job::{run_job, FieldError, JobError, JobSpec, Observable};
use crate::sim::initial::RELAX_TIME_MAX;
use crate::sim::{InitialState, Integrator, SIM_VERSION};

/// The cost of a job's parts on one core, in nanoseconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CostModel {
    /// One time step of one vertex (two vertices a cell).
    pub ns_per_vertex_step: f64,
    /// One sample of one cell: its centroid and shape.
    pub ns_per_cell_sample: f64,
    /// One lag of one time origin of one cell: its Fs and MSD terms.
    pub ns_per_cell_lag: f64,
    /// The simulator the model was measured with.
    pub sim_version: String,
}

/// The cost of a vertex-step assumed before anything was measured (one
/// core of a recent machine runs the step at 27–34 ns a vertex): what the
/// targets price a state point at before its first job is done, when the
/// campaign has finished none to measure by.
pub const NOMINAL_NS_PER_VERTEX_STEP: f64 = 30.0;

/// What a job's cost is made of, in the units of [`CostModel`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Work {
    pub vertex_steps: f64,
    pub cell_samples: f64,
    pub cell_lags: f64,
}

impl Work {
    /// The work of one job of `spec`.
    pub fn of(spec: &JobSpec) -> Work {
        let plan = spec.sampling_plan();
        let n = spec.n as f64;
        let mut steps = ((spec.run.t_equil + spec.run.t_run) / spec.run.dt).round();
        if spec.model.initial == InitialState::Relaxed {
            // A relaxation runs until it settles, at most this long.
            steps += (RELAX_TIME_MAX / spec.run.dt).round();
        }
        // Heun evaluates the forces twice a step.
        let evaluations = match spec.run.integrator {
            Integrator::Euler => 1.0,
            Integrator::Heun => 2.0,
        };
        let sampled = plan.fs || plan.msd || plan.shape;
        let samples = if sampled {
            (spec.run.t_run / spec.observe.dt_sample).floor()
        } else {
            0.0
        };
        let tracked = spec.observables.contains(&Observable::Fs)
            || spec.observables.contains(&Observable::Msd);
        // Every time origin reaches every lag (but those past the run's end,
        // a small share for t_lag_max << t_run).
        let origins = (spec.run.t_run / spec.observe.origin_interval).floor();
        let cell_lags = if tracked {
            n * origins * plan.lags.len() as f64
        } else {
            0.0
        };
        Work {
            vertex_steps: 2.0 * n * steps * evaluations,
            cell_samples: n * samples,
            cell_lags,
        }
    }
}

impl CostModel {
    /// Predicted core-seconds of `work`.
    pub fn seconds(&self, work: Work) -> f64 {
        1e-9 * (self.ns_per_vertex_step * work.vertex_steps
            + self.ns_per_cell_sample * work.cell_samples
            + self.ns_per_cell_lag * work.cell_lags)
    }
}

/// The calibration's jobs: the same state point with no observables, with
/// sparse origins, and with dense ones, so the three costs separate.
fn calibration_specs() -> [JobSpec; 3] {
    let base = || {
        let mut s = JobSpec::new(256, 0.5, 3.8, 1);
        s.run.t_equil = 0.0;
        s.run.t_run = 300.0;
        s.observe.t_lag_max = Some(20.0);
        s
    };
    let mut bare = base();
    bare.observables = Vec::new();
    let mut sparse = base();
    sparse.observe.origin_interval = 50.0;
    let mut dense = base();
    dense.observe.origin_interval = 0.1;
    [bare, sparse, dense]
}

/// Measures the cost model on this machine: three short jobs (about a
/// second each at N = 256), each the faster of two runs.
pub fn calibrate() -> Result<CostModel, JobError> {
    let [bare, sparse, dense] = calibration_specs();
    let time = |spec: &JobSpec| -> Result<f64, JobError> {
        let mut best = f64::INFINITY;
        for _ in 0..2 {
            let started = Instant::now();
            run_job(spec)?;
            best = best.min(started.elapsed().as_secs_f64());
        }
        Ok(best)
    };
    let (t_bare, t_sparse, t_dense) = (time(&bare)?, time(&sparse)?, time(&dense)?);
    let (w_bare, w_sparse, w_dense) = (Work::of(&bare), Work::of(&sparse), Work::of(&dense));
    let step = t_bare / w_bare.vertex_steps;
    // The two sampled jobs step alike; what they add over the bare one is
    // the samples (equal in both) and the lags (many more in the dense one).
    let extra = |t: f64, w: Work| (t - step * w.vertex_steps).max(0.0);
    let (e_sparse, e_dense) = (extra(t_sparse, w_sparse), extra(t_dense, w_dense));
    let lag = ((e_dense - e_sparse) / (w_dense.cell_lags - w_sparse.cell_lags)).max(0.0);
    let sample = ((e_sparse - lag * w_sparse.cell_lags) / w_sparse.cell_samples).max(0.0);
    Ok(CostModel {
        ns_per_vertex_step: 1e9 * step,
        ns_per_cell_sample: 1e9 * sample,
        ns_per_cell_lag: 1e9 * lag,
        sim_version: SIM_VERSION.to_string(),
    })
}

/// One state point of a plan.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct PlanRow {
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub seeds: usize,
    /// Predicted core-seconds of one job.
    pub job_core_seconds: f64,
    /// Of all its jobs.
    pub core_seconds: f64,
}

/// A campaign's predicted cost.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Plan {
    pub jobs: usize,
    pub core_hours: f64,
    /// The cores the wall time is for.
    pub cores: usize,
    /// On `cores` cores: the total over the cores, or the longest job if
    /// that is longer (a job runs on one core).
    pub wall_hours: f64,
    /// The longest job, in core-seconds.
    pub longest_job_seconds: f64,
    pub model: CostModel,
    pub statepoints: Vec<PlanRow>,
    /// With targets: the most the campaign may cost, every state point at
    /// `max_seeds` and, with `auto_extend`, every run extended to the
    /// last from its equilibration (or the budget, if lower). The grid is the
    /// first round; how far past it the targets go depends on the errors.
    pub target_max_core_hours: Option<f64>,
    /// What the grid cannot give (a collapse, a power law), and the
    /// smallest grid that would.
    pub warnings: Vec<String>,
}

/// The plan of `jobs` (any list: a campaign's, or one round of seeds) on
/// `cores` cores.
pub fn plan_jobs(jobs: &[JobSpec], model: &CostModel, cores: usize) -> Plan {
    let mut rows: Vec<PlanRow> = Vec::new();
    for spec in jobs {
        let seconds = model.seconds(Work::of(spec));
        let same = |r: &&mut PlanRow| r.p0 == spec.p0 && r.v0 == spec.v0 && r.n == spec.n;
        match rows.iter_mut().find(same) {
            Some(row) => {
                row.seeds += 1;
                row.core_seconds += seconds;
            }
            None => rows.push(PlanRow {
                p0: spec.p0,
                v0: spec.v0,
                n: spec.n,
                seeds: 1,
                job_core_seconds: seconds,
                core_seconds: seconds,
            }),
        }
    }
    let total: f64 = rows.iter().map(|r| r.core_seconds).sum();
    let longest = rows.iter().map(|r| r.job_core_seconds).fold(0.0, f64::max);
    let cores = cores.max(1);
    Plan {
        jobs: jobs.len(),
        core_hours: total / 3600.0,
        cores,
        wall_hours: (total / cores as f64).max(longest) / 3600.0,
        longest_job_seconds: longest,
        model: model.clone(),
        warnings: grid_warnings(&rows),
        statepoints: rows,
        target_max_core_hours: None,
    }
}

/// Per p0, what the analysis cannot do with these state points: a collapse
/// needs two v0 or more with two N or more each, and as many points as its
/// unknowns (a length and a plateau per v0, one length pinned, and the
/// master curve's three: `2 v0 + 2`), so three N at two v0; a power law in
/// `v0^2 - vc^2` has three unknowns, so three v0 fit it exactly and four
/// leave a degree of freedom. A state point of one seed has no error and
/// counts for neither.
pub fn grid_warnings(rows: &[PlanRow]) -> Vec<String> {
    let mut p0s: Vec<f64> = rows.iter().map(|r| r.p0).collect();
    p0s.sort_by(f64::total_cmp);
    p0s.dedup();
    let mut warnings = Vec::new();
    for p0 in p0s {
        let usable: Vec<&PlanRow> = rows.iter().filter(|r| r.p0 == p0 && r.seeds >= 2).collect();
        if usable.is_empty() {
            warnings.push(format!(
                "p0 = {p0}: one seed per state point gives no errors, so no collapse and no fit; use seeds = 2 or more (8 for honest errors)"
            ));
            continue;
        }
        let mut v0s: Vec<f64> = usable.iter().map(|r| r.v0).collect();
        v0s.sort_by(f64::total_cmp);
        v0s.dedup();
        let sizes = |v0: f64| usable.iter().filter(|r| r.v0 == v0).count();
        let curves: Vec<usize> = v0s.iter().map(|&v| sizes(v)).filter(|&n| n >= 2).collect();
        let points: usize = curves.iter().sum();
        if curves.len() < 2 || points < 2 * curves.len() + 2 {
            let most_n = v0s.iter().map(|&v| sizes(v)).max().unwrap_or(0);
            warnings.push(format!(
                "p0 = {p0}: no collapse, so no xi_d, xi_s, nu or z: {} v0 with at most {most_n} N give {points} points for {} unknowns; the smallest grid that collapses is 2 v0 x 3 N (3 v0 x 3 N or more for the lengths to have errors worth reading)",
                v0s.len(),
                2 * curves.len().max(2) + 2
            ));
        }
        match v0s.len() {
            0..=2 => warnings.push(format!(
                "p0 = {p0}: {} v0: no power law in v0^2 - vc^2 (vc, gamma, delta, nu); it needs 3 v0, and 4 or more for a degree of freedom",
                v0s.len()
            )),
            3 => warnings.push(format!(
                "p0 = {p0}: 3 v0 fit the power laws in v0^2 - vc^2 exactly, with no degree of freedom to check them; 4 v0 or more leave one"
            )),
            _ => {}
        }
    }
    warnings
}

/// The plan of a campaign's grid (its first round, before any target adds
/// seeds).
pub fn plan_campaign(
    spec: &CampaignSpec,
    limits: &Limits,
    model: &CostModel,
    cores: usize,
) -> Result<Plan, FieldError> {
    let jobs: Vec<JobSpec> = expand(spec, limits)?.into_iter().map(|j| j.spec).collect();
    let mut plan = plan_jobs(&jobs, model, cores);
    if spec.target.is_set() {
        let seeds = if spec.target.has_precision() {
            spec.target.max_seeds() as f64
        } else {
            spec.grid.seeds.count() as f64
        } * spec.target.max_run_factor();
        let most: f64 = plan
            .statepoints
            .iter()
            .map(|r| r.job_core_seconds * seeds)
            .sum::<f64>()
            / 3600.0;
        plan.target_max_core_hours =
            Some(spec.target.budget_core_hours.map_or(most, |b| b.min(most)));
    }
    Ok(plan)
}

/// Measured against predicted, over a campaign's finished jobs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Correction {
    /// Predicted core-hours of all the campaign's jobs.
    pub predicted_core_hours: f64,
    /// Of the jobs done so far: predicted, and measured (`wall_seconds`).
    pub done_predicted_core_hours: f64,
    pub done_measured_core_hours: f64,
    /// measured / predicted over the jobs done (1 before any is).
    pub factor: f64,
    /// The jobs not done yet, predicted and scaled by `factor`.
    pub remaining_core_hours: f64,
}

impl Correction {
    /// From `(predicted core-seconds, measured core-seconds if done)` per job.
    pub fn new(jobs: impl IntoIterator<Item = (f64, Option<f64>)>) -> Correction {
        let (mut all, mut done_p, mut done_m, mut left) = (0.0, 0.0, 0.0, 0.0);
        for (predicted, measured) in jobs {
            all += predicted;
            match measured {
                Some(m) => {
                    done_p += predicted;
                    done_m += m;
                }
                None => left += predicted,
            }
        }
        let factor = if done_p > 0.0 { done_m / done_p } else { 1.0 };
        Correction {
            predicted_core_hours: all / 3600.0,
            done_predicted_core_hours: done_p / 3600.0,
            done_measured_core_hours: done_m / 3600.0,
            factor,
            remaining_core_hours: factor * left / 3600.0,
        }
    }
}

/// The cost model cached in `path`: its file when it was measured with this
/// simulator on this host, else calibrated now and written there.
pub fn cached_model(path: &std::path::Path) -> anyhow::Result<CostModel> {
    use anyhow::Context;
    #[derive(Serialize, Deserialize)]
    struct Cached {
        host: String,
        model: CostModel,
    }
    let host = host_name();
    if let Ok(text) = std::fs::read_to_string(path) {
        if let Ok(c) = serde_json::from_str::<Cached>(&text) {
            if c.host == host && c.model.sim_version == SIM_VERSION {
                return Ok(c.model);
            }
        }
    }
    let model = calibrate()?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let cached = Cached { host, model };
    std::fs::write(path, serde_json::to_string_pretty(&cached)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(cached.model)
}

/// Where the cost model is cached: `$AVMFSS_COST_MODEL`, else
/// `$XDG_CACHE_HOME/avmfss/cost-model.json`, else under `~/.cache`.
pub fn default_cache_path() -> std::path::PathBuf {
    if let Some(p) = std::env::var_os("AVMFSS_COST_MODEL") {
        return p.into();
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| std::path::Path::new(&h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    base.join("avmfss").join("cost-model.json")
}

/// This machine's name (a cache from another node of a cluster is not
/// this one's).
fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(p0: f64, v0s: &[f64], sizes: &[usize], seeds: usize) -> Vec<PlanRow> {
        let mut rows = Vec::new();
        for &v0 in v0s {
            for &n in sizes {
                rows.push(PlanRow {
                    p0,
                    v0,
                    n,
                    seeds,
                    job_core_seconds: 1.0,
                    core_seconds: seeds as f64,
                });
            }
        }
        rows
    }

    #[test]
    fn a_grid_too_small_for_a_collapse_or_a_power_law_is_named_with_the_smallest_that_works() {
        // 2 v0 x 2 N: 4 points for 6 unknowns, and 2 v0 for a power law.
        let w = grid_warnings(&grid(3.8, &[0.3, 0.4], &[64, 100], 3));
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].contains("no collapse") && w[0].contains("4 points for 6 unknowns"));
        assert!(w[0].contains("2 v0 x 3 N"));
        assert!(w[1].contains("no power law") && w[1].contains("4 or more"));
        // 2 v0 x 3 N collapses; still no power law.
        let w = grid_warnings(&grid(3.8, &[0.3, 0.4], &[64, 100, 144], 3));
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("no power law"));
        // 3 v0: exact power laws, said; 4 v0 x 3 N: nothing to say.
        let w = grid_warnings(&grid(3.8, &[0.3, 0.4, 0.5], &[64, 100, 144], 3));
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("no degree of freedom"));
        assert!(grid_warnings(&grid(3.8, &[0.3, 0.4, 0.5, 0.6], &[64, 100, 144], 3)).is_empty());
        // One N everywhere: no collapse at any number of v0.
        let w = grid_warnings(&grid(3.8, &[0.3, 0.4, 0.5, 0.6], &[256], 3));
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("no collapse"));
        // One seed: nothing has an error.
        let w = grid_warnings(&grid(3.8, &[0.3, 0.4, 0.5, 0.6], &[64, 100, 144], 1));
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("one seed"));
        // Each p0 on its own.
        let mut rows = grid(3.8, &[0.3, 0.4, 0.5, 0.6], &[64, 100, 144], 3);
        rows.extend(grid(3.9, &[0.3], &[64, 100, 144], 3));
        let w = grid_warnings(&rows);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w.iter().all(|w| w.starts_with("p0 = 3.9")));
    }
}
