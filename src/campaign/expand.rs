//! Validation of a campaign and its expansion into jobs.

use sha2::{Digest, Sha256};

use crate::job::{FieldError, JobSpec, Observable};
use crate::sim::SIM_VERSION;

use super::spec::{CampaignSpec, Limits, RunLength};

/// One job of a campaign with its identity.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpandedJob {
    pub hash: String,
    pub spec: JobSpec,
}

/// The identity of a job: SHA-256 of the simulator version and the job's
/// canonical JSON (numbers normalised, so `1` and `1.0` hash alike).
pub fn job_hash(spec: &JobSpec) -> String {
    canonical_hash(SIM_VERSION, spec)
}

/// SHA-256 (hex) of `salt` and the canonical JSON of `value`.
pub fn canonical_hash<T: serde::Serialize>(salt: &str, value: &T) -> String {
    let mut value = serde_json::to_value(value).expect("specs serialise");
    normalise_numbers(&mut value);
    let mut hasher = Sha256::new();
    hasher.update(salt.as_bytes());
    hasher.update([0u8]);
    hasher.update(
        serde_json::to_string(&value)
            .expect("a value serialises")
            .as_bytes(),
    );
    hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Floats as floats (`-0.0` as `0.0`); integers stay integers.
fn normalise_numbers(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Number(n) if n.is_f64() => {
            let x = n.as_f64().expect("f64") + 0.0;
            *value = serde_json::json!(x);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(normalise_numbers),
        serde_json::Value::Object(map) => map.values_mut().for_each(normalise_numbers),
        _ => {}
    }
}

/// Where a job field lives in a campaign.
fn campaign_field(job_field: &str) -> String {
    match job_field {
        "N" | "v0" | "p0" | "seed" => format!("grid.{job_field}"),
        "dt" | "integrator" | "t_equil" | "t_run" => format!("run.{job_field}"),
        "lambda_a" | "lambda_p" | "dr" | "t1_threshold" | "temperature" | "line_tension" => {
            format!("model.{job_field}")
        }
        "k" | "displacement" | "lags_per_decade" | "dt_sample" | "t_lag_max"
        | "origin_interval" => {
            format!("observe.{job_field}")
        }
        other => other.to_string(),
    }
}

fn require_list<T>(field: &str, list: &[T]) -> Result<(), FieldError> {
    if list.is_empty() {
        Err(FieldError::new(field, "must list at least one value"))
    } else {
        Ok(())
    }
}

fn no_duplicates(field: &str, values: &[f64]) -> Result<(), FieldError> {
    for (i, x) in values.iter().enumerate() {
        if !x.is_finite() {
            return Err(FieldError::new(
                &format!("{field}[{i}]"),
                format!("must be a finite number, got {x}"),
            ));
        }
        if values[..i].contains(x) {
            return Err(FieldError::new(
                &format!("{field}[{i}]"),
                format!("{x} is listed twice"),
            ));
        }
    }
    Ok(())
}

/// The run length of the jobs at `v0`.
fn t_run_at(spec: &CampaignSpec, v0: f64) -> Result<f64, FieldError> {
    match &spec.run.t_run {
        RunLength::Fixed(t) => Ok(*t),
        RunLength::PerV0(table) => table
            .iter()
            .find(|(key, _)| key.trim().parse::<f64>().ok() == Some(v0))
            .map(|(_, &t)| t)
            .ok_or_else(|| {
                FieldError::new(
                    "run.t_run",
                    format!("the table has no entry for v0 = {v0}; add \"{v0}\" = <time>"),
                )
            }),
    }
}

/// Checks a campaign whole and expands it to its jobs, in grid order
/// (p0, then v0, then N, then seed). Nothing is returned unless every job is
/// valid.
pub fn expand(spec: &CampaignSpec, limits: &Limits) -> Result<Vec<ExpandedJob>, FieldError> {
    if spec.name.trim().is_empty() {
        return Err(FieldError::new("name", "must not be empty"));
    }
    let grid = &spec.grid;
    require_list("grid.p0", &grid.p0)?;
    require_list("grid.v0", &grid.v0)?;
    require_list("grid.N", &grid.n)?;
    no_duplicates("grid.p0", &grid.p0)?;
    no_duplicates("grid.v0", &grid.v0)?;
    for (i, &n) in grid.n.iter().enumerate() {
        if grid.n[..i].contains(&n) {
            return Err(FieldError::new(
                &format!("grid.N[{i}]"),
                format!("{n} is listed twice"),
            ));
        }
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
    let seeds = grid.seeds.list();
    require_list("grid.seeds", &seeds)?;
    for (i, s) in seeds.iter().enumerate() {
        if seeds[..i].contains(s) {
            return Err(FieldError::new(
                &format!("grid.seeds[{i}]"),
                format!("seed {s} is listed twice"),
            ));
        }
    }
    if let RunLength::PerV0(table) = &spec.run.t_run {
        for key in table.keys() {
            match key.trim().parse::<f64>() {
                Ok(v) if grid.v0.contains(&v) => {}
                _ => {
                    return Err(FieldError::new(
                        &format!("run.t_run.{key}"),
                        format!("'{key}' is not one of the grid's v0 values {:?}", grid.v0),
                    ))
                }
            }
        }
    }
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
        if !grid.n.contains(&n) {
            return Err(FieldError::new(
                "analysis.fit_n",
                format!(
                    "{n} is not one of the grid's N {:?}; pick one, or leave it out for the largest N measured at every v0",
                    grid.n
                ),
            ));
        }
    }
    let count = grid.p0.len() * grid.v0.len() * grid.n.len() * seeds.len();
    if count > limits.max_jobs {
        return Err(FieldError::new(
            "grid",
            format!(
                "expands to {count} jobs, more than this server's limit of {}; split the campaign",
                limits.max_jobs
            ),
        ));
    }
    let mut jobs = Vec::with_capacity(count);
    for &p0 in &grid.p0 {
        for &v0 in &grid.v0 {
            let t_run = t_run_at(spec, v0)?;
            for &n in &grid.n {
                for &seed in &seeds {
                    let job = JobSpec {
                        n,
                        v0,
                        p0,
                        seed,
                        dt: spec.run.dt,
                        integrator: spec.run.integrator,
                        t_equil: spec.run.t_equil,
                        t_run,
                        lambda_a: spec.model.lambda_a,
                        lambda_p: spec.model.lambda_p,
                        dr: spec.model.dr,
                        t1_threshold: spec.model.t1_threshold,
                        temperature: spec.model.temperature,
                        line_tension: spec.model.line_tension,
                        k: spec.observe.k,
                        displacement: spec.observe.displacement,
                        lags_per_decade: spec.observe.lags_per_decade,
                        dt_sample: spec.observe.dt_sample,
                        t_lag_max: spec.observe.t_lag_max,
                        origin_interval: spec.observe.origin_interval,
                        observables: vec![Observable::Fs, Observable::Msd, Observable::ShapeIndex],
                    };
                    job.validate().map_err(|e| {
                        let message = if e.field == "t_run" || e.field == "t_lag_max" {
                            format!("{} (at v0 = {v0})", e.message)
                        } else {
                            e.message
                        };
                        FieldError::new(&campaign_field(&e.field), message)
                    })?;
                    jobs.push(ExpandedJob {
                        hash: job_hash(&job),
                        spec: job,
                    });
                }
            }
        }
    }
    Ok(jobs)
}

/// The message of a parameter error without its field name (the caller
/// names the field by its campaign path).
fn strip(e: crate::sim::SimError) -> String {
    match e {
        crate::sim::SimError::Parameter { message, .. } => message,
        other => other.to_string(),
    }
}
