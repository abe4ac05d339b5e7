//! What a campaign will cost before it runs: core-seconds per job from a
//! cost model of this machine (the step, the per-sample centroid pass and
//! the per-lag sums, each per cell), per state point and in total, and the
//! wall time on a number of cores. Costs are CPU time, which the machine's
//! load does not inflate as it does the wall clock. The model is calibrated
//! by a few short jobs ([`calibrate`]); every finished job corrects it per
//! term ([`record_job`]), and a campaign's own jobs correct its remaining
//! cost ([`Correction`]).

use serde::{Deserialize, Serialize};

use crate::campaign::{expand, CampaignSpec, Limits};
use crate::job::{run_job, FieldError, JobError, JobSpec, Observable};
use crate::num::Num;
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
    /// The model assumed before anything was measured: every vertex-step
    /// at [`NOMINAL_NS_PER_VERTEX_STEP`], samples and lags free. Scaled by a
    /// campaign's [`Correction`], it prices a job at what the campaign's
    /// finished jobs cost per vertex-step.
    pub fn nominal() -> CostModel {
        CostModel {
            ns_per_vertex_step: NOMINAL_NS_PER_VERTEX_STEP,
            ns_per_cell_sample: 0.0,
            ns_per_cell_lag: 0.0,
            sim_version: SIM_VERSION.to_string(),
        }
    }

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
/// second each at N = 256), each the faster of two runs, in CPU seconds.
pub fn calibrate() -> Result<CostModel, JobError> {
    let [bare, sparse, dense] = calibration_specs();
    // CPU seconds, as the jobs that correct the model are measured: a
    // machine busy with other work slows the wall clock, not these.
    let time = |spec: &JobSpec| -> Result<f64, JobError> {
        let mut best = f64::INFINITY;
        for _ in 0..2 {
            best = best.min(run_job(spec)?.core_seconds());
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
    /// Where `model` comes from (set by the caller that read it).
    pub model_source: Option<ModelSource>,
    pub statepoints: Vec<PlanRow>,
    /// With targets: the most the campaign may cost, every state point at
    /// `max_seeds` and, with `auto_extend`, every run extended to the
    /// last from its equilibration (or the budget, if lower). The grid is the
    /// first round; how far past it the targets go depends on the errors.
    pub target_max_core_hours: Option<f64>,
    /// What the grid cannot give (a collapse, a power law), and the
    /// smallest grid that would.
    pub warnings: Vec<String>,
    /// With `dt = "auto"`: the step of each (p0, v0) and why.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub dt_choices: Vec<crate::campaign::DtChoice>,
    /// With `dt = "auto"`: the grid's core-hours at the default step, to
    /// set against `core_hours`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub core_hours_at_default_dt: Option<f64>,
}

/// The plan of `jobs` (any list: a campaign's, or one round of seeds) on
/// `cores` cores.
pub fn plan_jobs(jobs: &[JobSpec], model: &CostModel, cores: usize) -> Plan {
    let mut rows: Vec<PlanRow> = Vec::new();
    // Keyed, so that a grid of many state points plans in linear time.
    let mut index: std::collections::HashMap<(Num, Num, usize), usize> =
        std::collections::HashMap::new();
    for spec in jobs {
        let seconds = model.seconds(Work::of(spec));
        let key = (Num(spec.p0), Num(spec.v0), spec.n);
        match index.get(&key) {
            Some(&i) => {
                rows[i].seeds += 1;
                rows[i].core_seconds += seconds;
            }
            None => {
                index.insert(key, rows.len());
                rows.push(PlanRow {
                    p0: spec.p0,
                    v0: spec.v0,
                    n: spec.n,
                    seeds: 1,
                    job_core_seconds: seconds,
                    core_seconds: seconds,
                });
            }
        }
    }
    // A float sum starts from -0.0: a plan of no jobs would say -0.0 hours.
    let total: f64 = rows.iter().map(|r| r.core_seconds).fold(0.0, |a, b| a + b);
    let longest = rows.iter().map(|r| r.job_core_seconds).fold(0.0, f64::max);
    let cores = cores.max(1);
    Plan {
        jobs: jobs.len(),
        core_hours: total / 3600.0,
        cores,
        wall_hours: (total / cores as f64).max(longest) / 3600.0,
        longest_job_seconds: longest,
        model: model.clone(),
        model_source: None,
        warnings: grid_warnings(&rows),
        statepoints: rows,
        target_max_core_hours: None,
        dt_choices: Vec::new(),
        core_hours_at_default_dt: None,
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
    plan.dt_choices = crate::campaign::dt_choices(spec)?;
    if !plan.dt_choices.is_empty() {
        let mut fixed = spec.clone();
        fixed.run.dt = crate::campaign::Step::Fixed(crate::job::Run::default().dt);
        fixed.run.dt_tolerance = None;
        // The default step may be refused where a chosen one is not (a
        // run length that is no whole number of its steps): then no
        // comparison.
        plan.core_hours_at_default_dt = expand(&fixed, limits).ok().map(|jobs| {
            let jobs: Vec<JobSpec> = jobs.into_iter().map(|j| j.spec).collect();
            plan_jobs(&jobs, model, cores).core_hours
        });
    }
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
    /// Of the jobs done so far: predicted, and measured (CPU seconds where
    /// the results measured them, else wall seconds).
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

/// One state point of a campaign, for its cost and its targets: the spec
/// (as its template, seed 0), the number of jobs, of those done and failed,
/// the done ones' measured core-seconds, and the largest seed.
#[derive(Clone, Debug, PartialEq)]
pub struct StatePointCost {
    pub spec: JobSpec,
    /// The canonical JSON the spec was read from.
    pub template: String,
    /// The store's number of that template (none for jobs of an older
    /// version, stored without one): the key of its jobs.
    pub template_id: Option<i64>,
    pub jobs: usize,
    pub done: usize,
    pub failed: usize,
    /// The done jobs' cost: their CPU seconds, or their wall seconds where
    /// a result did not measure CPU time.
    pub core_seconds: f64,
    /// Their wall seconds (what a wait on the workers takes).
    pub wall_seconds: f64,
    pub max_seed: u64,
}

impl StatePointCost {
    /// Measured against predicted over a campaign's state points: each
    /// job priced by `model`, each done one at its state point's mean
    /// measured cost; a failed job is neither done nor left to do.
    pub fn correction(points: &[StatePointCost], model: &CostModel) -> Correction {
        Correction::new(points.iter().flat_map(|p| {
            let job = model.seconds(Work::of(&p.spec));
            let mean = if p.done > 0 {
                p.core_seconds / p.done as f64
            } else {
                0.0
            };
            let pending = p.jobs.saturating_sub(p.done + p.failed);
            std::iter::repeat_n((job, Some(mean)), p.done)
                .chain(std::iter::repeat_n((job, None), pending))
        }))
    }
}

/// A job shorter than this is not learned from: the model has no term for
/// what every job costs once (its mesh, its start), which dominates a job
/// of a fraction of a second (the test suite's are such).
pub const MIN_LEARNED_SECONDS: f64 = 0.2;

/// How many of the latest finished jobs the correction remembers: enough
/// that one slow job moves it little, few enough that a machine that got
/// busier (or a calibration taken while it was busy) is caught up with
/// after a handful.
const CORRECTION_MEMORY: f64 = 8.0;

/// The cost model as cached for one host: its calibration, and what the
/// jobs the host finished since say about it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Cached {
    host: String,
    /// As calibrated.
    model: CostModel,
    /// When, in seconds since the Unix epoch (absent in caches written
    /// before the correction existed).
    #[serde(default)]
    calibrated_at: Option<f64>,
    #[serde(default)]
    learned: Learned,
}

/// The correction the finished jobs make to a calibration.
///
/// **Overall**, the running mean of `ln(measured / predicted)` over the
/// latest [`CORRECTION_MEMORY`] jobs (an exponential moving average once
/// there are that many): `factor`.
///
/// **Per term**, since one factor cannot mend a model whose terms are off
/// by different amounts (a campaign at dt 0.02 is more samples and lags per
/// step than one at dt 0.01): a job's ratio `y = measured / predicted` is
/// the mix `s . f` of the terms' factors `f` (step, sample, lag), weighted
/// by their shares `s` of its predicted cost. `f` is the least-squares fit
/// over the same memory, pulled weakly ([`TERM_PRIOR`]) towards the overall
/// factor, so a term the jobs do not tell apart from the others follows it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
struct Learned {
    jobs: u64,
    ln_factor: f64,
    last_at: Option<f64>,
    /// The fit's normal equations, weighted as the mean: the mean of
    /// `s s^T` and of `s y` (absent from caches written before the fit).
    #[serde(default)]
    shares: [[f64; 3]; 3],
    #[serde(default)]
    ratios: [f64; 3],
}

/// How strongly the per-term factors are held to the overall one, against
/// the jobs' weight of 1: enough to keep the fit solvable when the jobs all
/// mix the terms alike, little enough to let them part when they do not.
const TERM_PRIOR: f64 = 0.02;

impl Learned {
    fn add(&mut self, shares: [f64; 3], predicted: f64, measured: f64, at: f64) {
        if !(predicted > 0.0 && measured > 0.0 && predicted.is_finite() && measured.is_finite()) {
            return;
        }
        self.jobs += 1;
        let weight = 1.0 / (self.jobs as f64).min(CORRECTION_MEMORY);
        let y = measured / predicted;
        self.ln_factor += weight * (y.ln() - self.ln_factor);
        for i in 0..3 {
            for j in 0..3 {
                self.shares[i][j] += weight * (shares[i] * shares[j] - self.shares[i][j]);
            }
            self.ratios[i] += weight * (shares[i] * y - self.ratios[i]);
        }
        self.last_at = Some(at);
    }

    fn factor(&self) -> f64 {
        self.ln_factor.exp()
    }

    /// The factors of the step, sample and lag terms (each the overall
    /// factor before any job taught the fit).
    fn term_factors(&self) -> TermFactors {
        let g = self.factor();
        let a = nalgebra::Matrix3::from_fn(|i, j| {
            self.shares[i][j] + if i == j { TERM_PRIOR } else { 0.0 }
        });
        let b = nalgebra::Vector3::from_fn(|i, _| self.ratios[i] + TERM_PRIOR * g);
        let f = a
            .cholesky()
            .map(|c| c.solve(&b))
            .filter(|f| f.iter().all(|x| x.is_finite()))
            .unwrap_or_else(|| nalgebra::Vector3::repeat(g));
        // A term the fit drives to nothing or to an absurd cost is not
        // measured by these jobs: keep it within a factor 10 of the rest.
        let keep = |x: f64| x.clamp(g / 10.0, g * 10.0);
        TermFactors {
            step: keep(f[0]),
            sample: keep(f[1]),
            lag: keep(f[2]),
        }
    }
}

/// What the finished jobs taught each term of the cost model: measured
/// over calibrated cost of a vertex-step, a cell sample and a cell lag.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct TermFactors {
    pub step: f64,
    pub sample: f64,
    pub lag: f64,
}

impl Default for TermFactors {
    fn default() -> Self {
        TermFactors {
            step: 1.0,
            sample: 1.0,
            lag: 1.0,
        }
    }
}

/// Where a plan's cost model comes from: its calibration and the
/// correction the jobs finished on this host have made to it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ModelSource {
    /// When it was calibrated (seconds since the Unix epoch), if known.
    pub calibrated_at: Option<f64>,
    /// Finished jobs on this host that corrected it.
    pub jobs: u64,
    /// Measured over calibrated cost, as learned from those jobs (1
    /// before any): the mean correction of a job.
    pub factor: f64,
    /// The same per term: the model's costs are the calibration's, each
    /// term times its factor.
    pub factors: TermFactors,
    /// When the last of those jobs finished.
    pub last_job_at: Option<f64>,
}

impl ModelSource {
    /// One line for a person: where the numbers come from, and a warning
    /// when the calibration was far off the jobs.
    pub fn describe(&self) -> String {
        let when = self
            .calibrated_at
            .map_or("at an unknown time".to_string(), utc);
        let mut line = format!("calibrated {when} on this host");
        if self.jobs == 0 {
            line += "; no finished job has corrected it yet";
        } else {
            let f = self.factors;
            line += &format!(
                "; corrected x{:.2} by the {} jobs finished here since (the last {}; per term: steps x{:.2}, samples x{:.2}, lags x{:.2})",
                self.factor,
                self.jobs,
                self.last_job_at.map_or("at an unknown time".into(), utc),
                f.step,
                f.sample,
                f.lag,
            );
            if !(0.5..=2.0).contains(&self.factor) && self.jobs >= 3 {
                line += &format!(
                    "; the calibration was {:.1} times off these jobs' CPU time: the correction replaces it",
                    if self.factor > 1.0 { self.factor } else { 1.0 / self.factor }
                );
            }
        }
        line
    }
}

/// A time in seconds since the Unix epoch as `YYYY-MM-DD HH:MM UTC`.
pub fn utc(t: f64) -> String {
    let secs = t.max(0.0) as i64;
    let (days, rest) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02} UTC",
        rest / 3600,
        rest % 3600 / 60
    )
}

/// Now, in seconds since the Unix epoch.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl CostModel {
    /// The model with every cost times `factor`.
    #[cfg(test)]
    fn scaled(&self, factor: f64) -> CostModel {
        self.corrected(TermFactors {
            step: factor,
            sample: factor,
            lag: factor,
        })
    }

    /// The model with each term's cost times its factor.
    fn corrected(&self, f: TermFactors) -> CostModel {
        CostModel {
            ns_per_vertex_step: self.ns_per_vertex_step * f.step,
            ns_per_cell_sample: self.ns_per_cell_sample * f.sample,
            ns_per_cell_lag: self.ns_per_cell_lag * f.lag,
            sim_version: self.sim_version.clone(),
        }
    }

    /// The shares of a job's predicted cost: step, samples, lags.
    fn shares(&self, work: Work) -> [f64; 3] {
        let parts = [
            self.ns_per_vertex_step * work.vertex_steps,
            self.ns_per_cell_sample * work.cell_samples,
            self.ns_per_cell_lag * work.cell_lags,
        ];
        let total: f64 = parts.iter().sum();
        if total > 0.0 {
            parts.map(|p| p / total)
        } else {
            [1.0, 0.0, 0.0]
        }
    }
}

/// The cache in `path`, if it is this host's and this simulator's.
fn read_cache(path: &std::path::Path, host: &str) -> Option<Cached> {
    let text = std::fs::read_to_string(path).ok()?;
    let c: Cached = serde_json::from_str(&text).ok()?;
    (c.host == host && c.model.sim_version == SIM_VERSION).then_some(c)
}

/// Writes the cache through a file of its own and a rename, so a reader
/// never sees half a file.
fn write_cache(path: &std::path::Path, cached: &Cached) -> anyhow::Result<()> {
    use anyhow::Context;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let own = path.with_extension(format!(
        "tmp-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::write(&own, serde_json::to_string_pretty(cached)?)
        .with_context(|| format!("writing {}", own.display()))?;
    std::fs::rename(&own, path).with_context(|| format!("writing {}", path.display()))
}

/// The cost model cached in `path`, corrected by the jobs this host has
/// finished, and where it comes from: its file when it was measured with
/// this simulator on this host, else calibrated now and written there.
pub fn cached_model(path: &std::path::Path) -> anyhow::Result<(CostModel, ModelSource)> {
    match read_cache(path, &host_name()) {
        Some(cached) => Ok(corrected(&cached)),
        None => recalibrate(path),
    }
}

/// The cost model cached in `path` as the jobs finished since have
/// corrected it, without calibrating: `None` when there is no cache of this
/// host and simulator.
pub fn learned_model(path: &std::path::Path) -> Option<(CostModel, ModelSource)> {
    read_cache(path, &host_name()).map(|cached| corrected(&cached))
}

/// A new calibration, written to `path` (the correction starts again).
pub fn recalibrate(path: &std::path::Path) -> anyhow::Result<(CostModel, ModelSource)> {
    let cached = Cached {
        host: host_name(),
        model: calibrate()?,
        calibrated_at: Some(unix_now()),
        learned: Learned::default(),
    };
    write_cache(path, &cached)?;
    Ok(corrected(&cached))
}

fn corrected(cached: &Cached) -> (CostModel, ModelSource) {
    let factors = cached.learned.term_factors();
    (
        cached.model.corrected(factors),
        ModelSource {
            calibrated_at: cached.calibrated_at,
            jobs: cached.learned.jobs,
            factor: cached.learned.factor(),
            factors,
            last_job_at: cached.learned.last_at,
        },
    )
}

/// Teaches the cost model in `path` what a job finished on this host cost:
/// `measured` core-seconds (its CPU time, [`crate::job::JobResult::core_seconds`]) for
/// a job of `spec` run from its start (a run continued from a checkpoint
/// measures only its part, and is not passed here). Only a job on one
/// thread is learned from (its thread's CPU time is all its cost), and
/// only one of [`MIN_LEARNED_SECONDS`] or more. Without a
/// cache of this host and simulator there is nothing to correct. The threads of one process take turns; two processes that
/// finish jobs at the same instant may lose one of the two updates, which
/// the next job makes up for.
pub fn record_job(path: &std::path::Path, spec: &JobSpec, measured: f64) -> anyhow::Result<()> {
    if spec.run.threads > 1 || measured < MIN_LEARNED_SECONDS {
        return Ok(());
    }
    static TURNS: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _turn = TURNS.lock().unwrap_or_else(|e| e.into_inner());
    let Some(mut cached) = read_cache(path, &host_name()) else {
        return Ok(());
    };
    let work = Work::of(spec);
    let predicted = cached.model.seconds(work);
    cached
        .learned
        .add(cached.model.shares(work), predicted, measured, unix_now());
    write_cache(path, &cached)
}

/// Where the cost model is cached: `$AVMFSS_COST_MODEL`, else
/// `$XDG_CACHE_HOME/avmfss/cost-model-HOST.json`, else under `~/.cache`.
/// A file per host: the nodes of a cluster share one `$HOME`, and each
/// has its own speed to calibrate and to learn.
pub fn default_cache_path() -> std::path::PathBuf {
    if let Some(p) = std::env::var_os("AVMFSS_COST_MODEL") {
        return p.into();
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| std::path::Path::new(&h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    base.join("avmfss").join(cache_file_name(&host_name()))
}

/// `cost-model-HOST.json`, the host's name kept to the characters a file
/// name takes anywhere (`cost-model.json` without a name).
fn cache_file_name(host: &str) -> String {
    let host: String = host
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if host.is_empty() {
        "cost-model.json".into()
    } else {
        format!("cost-model-{host}.json")
    }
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
    fn a_plan_of_no_jobs_costs_zero_not_minus_zero() {
        let model = CostModel {
            ns_per_vertex_step: 30.0,
            ns_per_cell_sample: 100.0,
            ns_per_cell_lag: 10.0,
            sim_version: SIM_VERSION.into(),
        };
        let plan = plan_jobs(&[], &model, 2);
        assert_eq!(plan.core_hours.to_bits(), 0.0f64.to_bits());
        assert_eq!(serde_json::to_string(&plan.core_hours).unwrap(), "0.0");
    }

    #[test]
    fn each_host_has_its_own_cache_file() {
        assert_eq!(
            cache_file_name("node-017.cluster"),
            "cost-model-node-017.cluster.json"
        );
        assert_eq!(cache_file_name("a/b c"), "cost-model-a_b_c.json");
        assert_eq!(cache_file_name(""), "cost-model.json");
        assert_ne!(cache_file_name("node1"), cache_file_name("node2"));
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

    /// A cache file of this test's own, removed when dropped.
    struct TempCache(std::path::PathBuf);

    impl TempCache {
        fn new(name: &str) -> TempCache {
            let dir = std::env::temp_dir().join(format!(
                "avmfss-plan-{name}-{}-{:?}",
                std::process::id(),
                std::thread::current().id()
            ));
            std::fs::create_dir_all(&dir).unwrap();
            TempCache(dir.join("cost-model.json"))
        }
    }

    impl Drop for TempCache {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(self.0.parent().unwrap());
        }
    }

    fn truth() -> CostModel {
        CostModel {
            ns_per_vertex_step: 30.0,
            ns_per_cell_sample: 60.0,
            ns_per_cell_lag: 2.0,
            sim_version: SIM_VERSION.to_string(),
        }
    }

    #[test]
    fn a_calibration_three_times_too_high_is_corrected_to_within_30_percent_by_a_handful_of_jobs() {
        let cache = TempCache::new("learn");
        let calibrated = Cached {
            host: host_name(),
            model: truth().scaled(3.0),
            calibrated_at: Some(1.766e9),
            learned: Learned::default(),
        };
        write_cache(&cache.0, &calibrated).unwrap();
        let specs: Vec<JobSpec> = [256, 1024, 4096]
            .iter()
            .zip([0.2, 0.3, 0.5])
            .map(|(&n, v0)| JobSpec::new(n, v0, 3.8, 1))
            .collect();
        let off = |model: &CostModel, spec: &JobSpec| {
            model.seconds(Work::of(spec)) / truth().seconds(Work::of(spec))
        };
        let (before, source) = cached_model(&cache.0).unwrap();
        assert!((off(&before, &specs[0]) - 3.0).abs() < 1e-12);
        assert!(source
            .describe()
            .contains("no finished job has corrected it"));
        // Five jobs, each measured at the true cost within 10 %.
        for (k, noise) in [1.1, 0.9, 1.05, 0.95, 1.08].into_iter().enumerate() {
            let spec = &specs[k % specs.len()];
            record_job(&cache.0, spec, noise * truth().seconds(Work::of(spec))).unwrap();
        }
        let (after, source) = cached_model(&cache.0).unwrap();
        for spec in &specs {
            let ratio = off(&after, spec);
            assert!((0.7..=1.3).contains(&ratio), "{ratio}");
        }
        assert_eq!(source.jobs, 5);
        assert!(
            (source.factor - 1.0 / 3.0).abs() < 0.05,
            "{}",
            source.factor
        );
        let said = source.describe();
        assert!(said.contains("corrected x0.3"), "{said}");
        assert!(said.contains("by the 5 jobs finished here"), "{said}");
        assert!(said.contains("3.0 times off"), "{said}");
        assert!(said.starts_with("calibrated 2025-12-17"), "{said}");
    }

    #[test]
    fn a_machine_that_got_slower_is_followed_by_the_latest_jobs() {
        let cache = TempCache::new("drift");
        let calibrated = Cached {
            host: host_name(),
            model: truth(),
            calibrated_at: None,
            learned: Learned::default(),
        };
        write_cache(&cache.0, &calibrated).unwrap();
        let spec = JobSpec::new(256, 0.3, 3.8, 1);
        let cost = truth().seconds(Work::of(&spec));
        for _ in 0..20 {
            record_job(&cache.0, &spec, cost).unwrap();
        }
        // Then twice as slow: within 30 % of it after a dozen jobs.
        for _ in 0..12 {
            record_job(&cache.0, &spec, 2.0 * cost).unwrap();
        }
        let (model, source) = cached_model(&cache.0).unwrap();
        let ratio = model.seconds(Work::of(&spec)) / (2.0 * cost);
        assert!((0.7..=1.0).contains(&ratio), "{ratio}");
        assert_eq!(source.jobs, 32);
    }

    /// A calibration whose terms are off by different amounts (steps 2x
    /// too cheap, samples 2x too dear) is mended per term by jobs that mix
    /// the terms differently (dt 0.01 and 0.02, sampled every 0.02 or 0.1,
    /// sparse and dense origins),
    /// which one factor cannot do: after them every kind of job is priced
    /// within 10 %, where the overall factor alone is 25 % off or more on
    /// some.
    #[test]
    fn terms_off_by_different_amounts_are_mended_per_term() {
        let cache = TempCache::new("terms");
        let truth = truth();
        let calibrated = CostModel {
            ns_per_vertex_step: truth.ns_per_vertex_step / 2.0,
            ns_per_cell_sample: truth.ns_per_cell_sample * 2.0,
            ..truth.clone()
        };
        write_cache(
            &cache.0,
            &Cached {
                host: host_name(),
                model: calibrated.clone(),
                calibrated_at: None,
                learned: Learned::default(),
            },
        )
        .unwrap();
        let kind = |dt: f64, dt_sample: f64, origin_interval: f64| {
            let mut spec = JobSpec::new(256, 0.3, 3.8, 1);
            spec.run.dt = dt;
            spec.run.t_run = 400.0;
            spec.observe.dt_sample = dt_sample;
            spec.observe.origin_interval = origin_interval;
            spec
        };
        let kinds = [
            kind(0.01, 0.1, 10.0),
            kind(0.02, 0.02, 10.0),
            kind(0.02, 0.1, 1.0),
            kind(0.01, 0.02, 1.0),
        ];
        let mut rng = crate::analysis::bootstrap::generator("terms");
        for k in 0..24 {
            let spec = &kinds[k % kinds.len()];
            let noise = 1.0 + 0.03 * crate::analysis::bootstrap::normal(&mut rng);
            record_job(&cache.0, spec, noise * truth.seconds(Work::of(spec))).unwrap();
        }
        let (model, source) = cached_model(&cache.0).unwrap();
        for spec in &kinds {
            let ratio = model.seconds(Work::of(spec)) / truth.seconds(Work::of(spec));
            assert!(
                (0.9..=1.1).contains(&ratio),
                "per term: {ratio}, {source:?}"
            );
        }
        let scalar = calibrated.scaled(source.factor);
        let worst = kinds
            .iter()
            .map(|s| {
                (scalar.seconds(Work::of(s)) / truth.seconds(Work::of(s)))
                    .ln()
                    .abs()
            })
            .fold(0.0, f64::max);
        assert!(worst > 0.25f64.ln_1p(), "one factor would do: {worst}");
        // Each term moves the right way, most of the way (the prior holds
        // back what the jobs' mixes do not pin).
        assert!((source.factors.step / 2.0 - 1.0).abs() < 0.15, "{source:?}");
        assert!(
            (source.factors.sample / 0.5 - 1.0).abs() < 0.35,
            "{source:?}"
        );
        assert!(
            source.describe().contains("per term: steps x"),
            "{}",
            source.describe()
        );
    }

    #[test]
    fn jobs_never_touch_a_cache_of_another_host_or_simulator() {
        let cache = TempCache::new("foreign");
        let mut foreign = Cached {
            host: "another-host".into(),
            model: truth(),
            calibrated_at: None,
            learned: Learned::default(),
        };
        write_cache(&cache.0, &foreign).unwrap();
        let spec = JobSpec::new(64, 0.3, 3.8, 1);
        record_job(&cache.0, &spec, 1.0).unwrap();
        let text = std::fs::read_to_string(&cache.0).unwrap();
        let read: Cached = serde_json::from_str(&text).unwrap();
        assert_eq!(read, foreign);
        foreign.host = host_name();
        foreign.model.sim_version = "avm-0.0.0".into();
        write_cache(&cache.0, &foreign).unwrap();
        record_job(&cache.0, &spec, 1.0).unwrap();
        let read: Cached =
            serde_json::from_str(&std::fs::read_to_string(&cache.0).unwrap()).unwrap();
        assert_eq!(read.learned.jobs, 0);
    }

    #[test]
    fn dates_are_the_civil_calendar_in_utc() {
        assert_eq!(utc(0.0), "1970-01-01 00:00 UTC");
        assert_eq!(utc(951_782_400.0), "2000-02-29 00:00 UTC");
        assert_eq!(
            utc(1_766_275_200.0 + 3_600.0 * 13.0 + 60.0 * 7.0),
            "2025-12-21 13:07 UTC"
        );
    }
}
