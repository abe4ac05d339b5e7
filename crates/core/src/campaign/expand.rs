//! Validation of a campaign and its expansion into jobs.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::Arc;

use crate::analysis::state_point::MIN_ORIGINS;
use crate::job::identity::{canonical_json, canonical_value, hash_text, spec_from_template};
use crate::job::{FieldError, JobSpec, Model, Observable, Observe, Run};
use crate::num::Num;
use crate::sim::SIM_VERSION;

use super::spec::{CampaignSpec, Grid, Limits, RunLength, Seeds};
use super::step::{choose_dt, tolerance, DtChoice, DtTable, Step};

/// One job of a campaign with its identity.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpandedJob {
    pub hash: String,
    pub spec: JobSpec,
    /// The canonical JSON of the job's spec with seed 0, shared by the jobs
    /// of its state point; the store keeps it once.
    pub template: Arc<str>,
}

/// Where a job field lives in a campaign: the grid, or the section whose
/// field list names it.
fn campaign_field(job_field: &str) -> String {
    // The grid names its lists: `seeds` holds the seeds.
    let section = if job_field == "seed" {
        return "grid.seeds".to_string();
    } else if ["N", "v0", "p0"].contains(&job_field) {
        "grid"
    } else if Run::FIELDS.contains(&job_field) {
        "run"
    } else if Model::FIELDS.contains(&job_field) {
        "model"
    } else if Observe::FIELDS.contains(&job_field) {
        "observe"
    } else {
        return job_field.to_string();
    };
    format!("{section}.{job_field}")
}

fn require_list<T>(field: &str, list: &[T]) -> Result<(), FieldError> {
    if list.is_empty() {
        Err(FieldError::new(field, "must list at least one value"))
    } else {
        Ok(())
    }
}

/// Finite and each listed once; a hash set keeps this linear in the list.
fn no_duplicates(field: &str, values: &[f64]) -> Result<(), FieldError> {
    let mut seen = HashSet::with_capacity(values.len());
    for (i, x) in values.iter().enumerate() {
        if !x.is_finite() {
            return Err(FieldError::new(
                &format!("{field}[{i}]"),
                format!("must be a finite number, got {x}"),
            ));
        }
        if !seen.insert(Num(*x)) {
            return Err(FieldError::new(
                &format!("{field}[{i}]"),
                format!("{x} is listed twice"),
            ));
        }
    }
    Ok(())
}

/// The first value listed twice, by position.
fn first_repeat<T: std::hash::Hash + Eq + Copy>(values: &[T]) -> Option<(usize, T)> {
    let mut seen = HashSet::with_capacity(values.len());
    values
        .iter()
        .enumerate()
        .find(|(_, v)| !seen.insert(**v))
        .map(|(i, v)| (i, *v))
}

/// Refuses a grid of more than `limits.max_jobs` jobs before any job exists.
pub fn check_job_count(grid: &Grid, limits: &Limits) -> Result<usize, FieldError> {
    let count = [
        grid.p0.len() as u128,
        grid.v0.len() as u128,
        grid.n.len() as u128,
        grid.seeds.count() as u128,
    ]
    .iter()
    .fold(1u128, |a, &b| a.saturating_mul(b));
    if count > limits.max_jobs as u128 {
        return Err(FieldError::new(
            "grid",
            format!(
                "expands to {count} jobs, more than this server's limit of {}; split the campaign, or use fewer seeds or grid values",
                limits.max_jobs
            ),
        ));
    }
    Ok(count as usize)
}

/// The run lengths of a `t_run` table by grid key of their v0; a key that
/// is not a number, or names a v0 twice (`"0.5"` and `"0.50"`), is refused.
pub fn run_lengths(table: &BTreeMap<String, f64>) -> Result<HashMap<Num, f64>, FieldError> {
    let mut out = HashMap::with_capacity(table.len());
    for (key, &t) in table {
        let v0 = key.trim().parse::<f64>().map_err(|_| {
            FieldError::new(
                &format!("run.t_run.{key}"),
                format!("'{key}' is not a number; key the table by v0 values"),
            )
        })?;
        if out.insert(Num(v0), t).is_some() {
            return Err(FieldError::new(
                &format!("run.t_run.{key}"),
                format!("v0 = {v0} has two entries; keep one"),
            ));
        }
    }
    Ok(out)
}

/// chi4 is a variance over a run's time origins: a campaign whose runs hold
/// fewer than [`MIN_ORIGINS`] of them cannot measure it, and is refused by
/// the field to change. (A job on its own is not: the stored jobs of
/// earlier releases keep their meaning.)
fn enough_origins(t_run: f64, origin_interval: f64, v0: f64) -> Result<(), FieldError> {
    let origins = (t_run / origin_interval).floor();
    if origins >= MIN_ORIGINS as f64 {
        return Ok(());
    }
    Err(FieldError::new(
        "observe.origin_interval",
        format!(
            "t_run = {t_run} at v0 = {v0} holds {origins} time origins {origin_interval} apart; chi4 needs at least {MIN_ORIGINS} per run: set origin_interval to at most {} or lengthen t_run",
            t_run / MIN_ORIGINS as f64
        ),
    ))
}

/// The run length of the jobs at `v0`.
fn t_run_at(spec: &CampaignSpec, table: &HashMap<Num, f64>, v0: f64) -> Result<f64, FieldError> {
    match &spec.run.t_run {
        RunLength::Fixed(t) => Ok(*t),
        RunLength::PerV0(_) => table.get(&Num(v0)).copied().ok_or_else(|| {
            FieldError::new(
                "run.t_run",
                format!("the table has no entry for v0 = {v0}; add \"{v0}\" = <time>"),
            )
        }),
    }
}

/// With `dt = "auto"`, the step of each (p0, v0) of the grid and why, from
/// the stored accuracy table, among the steps its jobs' timings admit (a
/// whole number of steps in `t_equil`, `t_run` and `dt_sample`); empty for
/// a fixed step.
pub fn dt_choices(spec: &CampaignSpec) -> Result<Vec<DtChoice>, FieldError> {
    let Some(tol) = tolerance(spec.run.dt, spec.run.dt_tolerance)? else {
        return Ok(Vec::new());
    };
    let table = match &spec.run.t_run {
        RunLength::PerV0(t) => run_lengths(t)?,
        RunLength::Fixed(_) => HashMap::new(),
    };
    let default = Run::default().dt;
    let mut out = Vec::new();
    for &p0 in &spec.grid.p0 {
        for &v0 in &spec.grid.v0 {
            let t_run = t_run_at(spec, &table, v0)?;
            // Only the timing: a fault of another field is the job check's
            // to name, with the chosen step, not a reason to pass a step by.
            let admits = |dt: f64| {
                let steps = |t: f64| t == 0.0 || crate::job::whole(t / dt).is_some();
                steps(spec.run.t_equil)
                    && steps(t_run)
                    && crate::job::whole(spec.observe.dt_sample / dt).is_some()
            };
            let choice = choose_dt(
                DtTable::stored(),
                (p0, v0),
                &spec.model,
                spec.run.integrator,
                tol,
                default,
                admits,
            )
            .map_err(|e| FieldError::new("run.dt_tolerance", e))?;
            out.push(choice);
        }
    }
    Ok(out)
}

/// Checks a campaign whole and expands it to its jobs, in grid order
/// (p0, then v0, then N, then seed). Nothing is returned unless every job is
/// valid.
pub fn expand(spec: &CampaignSpec, limits: &Limits) -> Result<Vec<ExpandedJob>, FieldError> {
    if spec.name.trim().is_empty() {
        return Err(FieldError::new("name", "must not be empty"));
    }
    let grid = &spec.grid;
    check_grid_values(grid)?;
    // Before anything the size of the grid is built.
    let count = check_job_count(grid, limits)?;
    let seeds = grid.seeds.list();
    if let Some((i, s)) = first_repeat(&seeds) {
        return Err(FieldError::new(
            &format!("grid.seeds[{i}]"),
            format!("seed {s} is listed twice"),
        ));
    }
    let run_lengths = grid_run_lengths(spec)?;
    check_analysis(spec)?;
    check_target(spec)?;
    let choices = dt_choices(spec)?;
    let mut jobs = Vec::with_capacity(count);
    for &p0 in &grid.p0 {
        for &v0 in &grid.v0 {
            let t_run = t_run_at(spec, &run_lengths, v0)?;
            enough_origins(t_run, spec.observe.origin_interval, v0)?;
            let dt = match spec.run.dt {
                Step::Fixed(dt) => dt,
                Step::Auto => {
                    choices
                        .iter()
                        .find(|c| c.p0 == p0 && c.v0 == v0)
                        .expect("a choice per grid point")
                        .dt
                }
            };
            for &n in &grid.n {
                let template = JobSpec {
                    n,
                    v0,
                    p0,
                    seed: 0,
                    model: spec.model.clone(),
                    run: Run {
                        dt,
                        integrator: spec.run.integrator,
                        t_equil: spec.run.t_equil,
                        t_run,
                        threads: spec.run.threads,
                    },
                    observe: spec.observe.clone(),
                    observables: Observable::ALL.to_vec(),
                };
                push_state_point_jobs(template, &seeds, &mut jobs)?;
            }
        }
    }
    Ok(jobs)
}

/// The grid's lists are given, each value listed once and in range, and
/// its seeds are some.
fn check_grid_values(grid: &Grid) -> Result<(), FieldError> {
    require_list("grid.p0", &grid.p0)?;
    require_list("grid.v0", &grid.v0)?;
    require_list("grid.N", &grid.n)?;
    no_duplicates("grid.p0", &grid.p0)?;
    no_duplicates("grid.v0", &grid.v0)?;
    if let Some((i, n)) = first_repeat(&grid.n) {
        return Err(FieldError::new(
            &format!("grid.N[{i}]"),
            format!("{n} is listed twice"),
        ));
    }
    for (i, &n) in grid.n.iter().enumerate() {
        crate::sim::validate_cell_count(n)
            .map_err(|e| FieldError::new(&format!("grid.N[{i}]"), strip(e)))?;
    }
    for (i, &p0) in grid.p0.iter().enumerate() {
        crate::sim::validate_shape_index(p0)
            .map_err(|e| FieldError::new(&format!("grid.p0[{i}]"), strip(e)))?;
    }
    for (i, &v0) in grid.v0.iter().enumerate() {
        if v0 < 0.0 {
            return Err(FieldError::new(
                &format!("grid.v0[{i}]"),
                format!("must be >= 0, got {v0}"),
            ));
        }
    }
    match &grid.seeds {
        Seeds::Count(0) => Err(FieldError::new(
            "grid.seeds",
            "must be at least 1 (a count: seeds = 4 runs seeds 0..3), got 0",
        )),
        Seeds::List(l) if l.is_empty() => Err(FieldError::new(
            "grid.seeds",
            "must list at least one seed, e.g. [3, 7], or give a count, e.g. 4",
        )),
        _ => Ok(()),
    }
}

/// The `t_run` table's run lengths by v0, each key one of the grid's v0;
/// empty for a fixed run length.
fn grid_run_lengths(spec: &CampaignSpec) -> Result<HashMap<Num, f64>, FieldError> {
    match &spec.run.t_run {
        RunLength::PerV0(table) => {
            let lengths = run_lengths(table)?;
            let v0s: HashSet<Num> = spec.grid.v0.iter().map(|&v| Num(v)).collect();
            for key in table.keys() {
                let v0 = key.trim().parse::<f64>().expect("checked by run_lengths");
                if !v0s.contains(&Num(v0)) {
                    return Err(FieldError::new(
                        &format!("run.t_run.{key}"),
                        format!("'{key}' is not one of the grid's v0 values"),
                    ));
                }
            }
            Ok(lengths)
        }
        RunLength::Fixed(_) => Ok(HashMap::new()),
    }
}

/// The `[analysis]` settings are in range and name the grid's N.
fn check_analysis(spec: &CampaignSpec) -> Result<(), FieldError> {
    let a = &spec.analysis;
    if let Some(t) = a.fit_tau_min {
        if !(t > 0.0 && t.is_finite()) {
            return Err(FieldError::new(
                "analysis.fit_tau_min",
                format!("must be a positive time, got {t}; leave it out to fit every tau"),
            ));
        }
    }
    if let Some(v) = a.fit_v0_max {
        if !(v > 0.0 && v.is_finite()) {
            return Err(FieldError::new(
                "analysis.fit_v0_max",
                format!("must be a positive v0, got {v}; leave it out to fit every v0"),
            ));
        }
    }
    if let Some(n) = a.fit_n {
        if !spec.grid.n.contains(&n) {
            return Err(FieldError::new(
                "analysis.fit_n",
                format!(
                    "{n} is not one of the grid's N {:?}; pick one, or leave it out for the largest N measured at every v0",
                    spec.grid.n
                ),
            ));
        }
    }
    Ok(())
}

/// The jobs of one state point, one per seed of `seeds`, from its
/// `template` (seed 0), checked once.
fn push_state_point_jobs(
    template: JobSpec,
    seeds: &[u64],
    jobs: &mut Vec<ExpandedJob>,
) -> Result<(), FieldError> {
    // The seed takes no part in validity: one check per state point.
    template.validate().map_err(|e| {
        let message = if e.field == "t_run" || e.field == "t_lag_max" {
            format!("{} (at v0 = {})", e.message, template.v0)
        } else {
            e.message
        };
        FieldError::new(&campaign_field(&e.field), message)
    })?;
    // Resolved after the check (which tells a default from a value
    // given), so the job's identity names the values used.
    let template = template.resolved();
    // Only the seed differs between the jobs of a state point:
    // the canonical form is built once and the seed set in it.
    let mut canonical = canonical_value(&template);
    let shared: Arc<str> = Arc::from(canonical.to_string());
    for &seed in seeds {
        let job = JobSpec {
            seed,
            ..template.clone()
        };
        canonical["seed"] = serde_json::json!(seed);
        let json = serde_json::to_string(&canonical).expect("a value serialises");
        debug_assert_eq!(json, canonical_json(&job));
        jobs.push(ExpandedJob {
            hash: hash_text(SIM_VERSION, &json),
            spec: job,
            template: shared.clone(),
        });
    }
    Ok(())
}

/// The targets are positive, and `max_seeds` leaves room for the grid's.
fn check_target(spec: &CampaignSpec) -> Result<(), FieldError> {
    let t = &spec.target;
    for (name, value) in [
        ("tau_rel_err", t.tau_rel_err),
        ("chi4_peak_rel_err", t.chi4_peak_rel_err),
        ("xi_rel_err", t.xi_rel_err),
        ("budget_core_hours", t.budget_core_hours),
    ] {
        if let Some(x) = value {
            if !(x.is_finite() && x > 0.0) {
                return Err(FieldError::new(
                    &format!("target.{name}"),
                    format!("must be a positive number, got {x}; leave it out for no such target"),
                ));
            }
        }
    }
    if t.is_none() && t.budget_core_hours.is_some() {
        return Err(FieldError::new(
            "target",
            "budget_core_hours bounds what the targets add; set tau_rel_err, chi4_peak_rel_err, xi_rel_err or auto_extend as well",
        ));
    }
    if !t.has_precision() {
        if t.max_seeds.is_some() {
            return Err(FieldError::new(
                "target",
                "max_seeds bounds the seeds a target adds; set tau_rel_err, chi4_peak_rel_err or xi_rel_err as well",
            ));
        }
        return Ok(());
    }
    if t.xi_rel_err.is_some() && (spec.grid.v0.len() < 2 || spec.grid.n.len() < 2) {
        return Err(FieldError::new(
            "target.xi_rel_err",
            "the lengths come from collapses of two v0 or more, each at two N or more; the grid has fewer, so this target could never be measured",
        ));
    }
    let seeds = spec.grid.seeds.count();
    if t.max_seeds() < seeds.max(1) || t.max_seeds() > MAX_TARGET_SEEDS {
        return Err(FieldError::new(
            "target.max_seeds",
            format!(
                "must lie between the grid's seeds ({seeds}) and {MAX_TARGET_SEEDS}, got {}",
                t.max_seeds()
            ),
        ));
    }
    Ok(())
}

/// Most seeds a target may give one state point.
pub const MAX_TARGET_SEEDS: u64 = 10_000;

/// The jobs of one state point for more `seeds`, from its stored template
/// (the canonical JSON of its spec with seed 0), under the same identity
/// rules as the grid's.
pub fn jobs_for_seeds(
    template: &str,
    seeds: &[u64],
) -> Result<Vec<ExpandedJob>, serde_json::Error> {
    let shared: Arc<str> = Arc::from(template);
    let mut canonical: serde_json::Value = serde_json::from_str(template)?;
    seeds
        .iter()
        .map(|&seed| {
            canonical["seed"] = serde_json::json!(seed);
            let json = serde_json::to_string(&canonical)?;
            Ok(ExpandedJob {
                hash: hash_text(SIM_VERSION, &json),
                spec: serde_json::from_str(&json)?,
                template: shared.clone(),
            })
        })
        .collect()
}

/// The template of a state point's longer runs: `template` (a stored
/// one) with `t_run` and `t_lag_max` set, checked as the grid's are.
pub fn extended_template(template: &str, t_run: f64, t_lag_max: f64) -> Result<String, FieldError> {
    let mut spec = spec_from_template(template, 0)
        .map_err(|e| FieldError::new("template", format!("does not parse: {e}")))?;
    spec.run.t_run = t_run;
    spec.observe.t_lag_max = Some(t_lag_max);
    spec.validate()?;
    Ok(canonical_value(&spec.resolved()).to_string())
}

/// The message of a parameter error without its field name (the caller
/// names the field by its campaign path).
fn strip(e: crate::sim::SimError) -> String {
    match e {
        crate::sim::SimError::Parameter { message, .. } => message,
        other => other.to_string(),
    }
}
