//! The job spec (what to simulate) and the job result (what came out).

use serde::{Deserialize, Serialize};

use crate::sim::observe::{log_spaced_lags, Displacement, SamplingPlan};
use crate::sim::{
    validate_cell_count, validate_shape_index, Dynamics, Elasticity, Integrator, SimError, T1Rule,
};

/// The observables a job can ask for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Observable {
    /// The self-intermediate scattering function of the alpha cells (and chi4).
    Fs,
    /// The mean squared displacement of all cells.
    Msd,
    /// The mean shape index `p_i / sqrt(a_i)`.
    ShapeIndex,
}

/// One job. Every field but `N`, `v0`, `p0` and `seed` has a default; unknown
/// fields are refused. Times are in units of `1 / (lambda_A mu a0)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// Number of cells (even, at least 16).
    #[serde(rename = "N")]
    pub n: usize,
    /// Self-propulsion speed.
    pub v0: f64,
    /// Shape parameter.
    pub p0: f64,
    /// Seed of the initial points, cell types, polarities and noise.
    pub seed: u64,
    /// Time step (default 0.01).
    #[serde(default = "default::dt")]
    pub dt: f64,
    /// `euler` (default) or `heun`.
    #[serde(default)]
    pub integrator: Integrator,
    /// Time of dynamics before measuring (default 100), not measured.
    #[serde(default = "default::t_equil")]
    pub t_equil: f64,
    /// Time of measured dynamics (default 1000).
    #[serde(default = "default::t_run")]
    pub t_run: f64,
    /// Area modulus (default 1).
    #[serde(default = "default::one")]
    pub lambda_a: f64,
    /// Perimeter modulus (default 1).
    #[serde(default = "default::one")]
    pub lambda_p: f64,
    /// Rotational diffusion constant `D_r` (default 1).
    #[serde(default = "default::one")]
    pub dr: f64,
    /// T1 threshold `l_T1` (default 0.01).
    #[serde(default = "default::t1_threshold")]
    pub t1_threshold: f64,
    /// Translational noise temperature (default 0: none).
    #[serde(default)]
    pub temperature: f64,
    /// Tension of every edge (default 0: none).
    #[serde(default)]
    pub line_tension: f64,
    /// Wave number of Fs (default 4.5).
    #[serde(default = "default::k")]
    pub k: f64,
    /// `plain` (default) or `cage_relative`.
    #[serde(default)]
    pub displacement: Displacement,
    /// Lags per decade (default 10).
    #[serde(default = "default::lags_per_decade")]
    pub lags_per_decade: u32,
    /// Time between samples, a multiple of `dt` (default 0.1).
    #[serde(default = "default::dt_sample")]
    pub dt_sample: f64,
    /// The longest lag, at most `t_run` (default `min(100, t_run)`: it follows
    /// a short run). `None` until resolved; see [`JobSpec::lag_max`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_lag_max: Option<f64>,
    /// Time between two time origins, a multiple of `dt_sample` (default 10).
    #[serde(default = "default::origin_interval")]
    pub origin_interval: f64,
    /// What to measure (default all: `fs`, `msd`, `shape_index`); an empty
    /// list samples nothing and costs nothing.
    #[serde(default = "default::observables")]
    pub observables: Vec<Observable>,
}

mod default {
    use super::Observable;
    pub fn dt() -> f64 {
        0.01
    }
    pub fn t_equil() -> f64 {
        100.0
    }
    pub fn t_run() -> f64 {
        1000.0
    }
    pub fn one() -> f64 {
        1.0
    }
    pub fn t1_threshold() -> f64 {
        0.01
    }
    pub fn k() -> f64 {
        4.5
    }
    pub fn lags_per_decade() -> u32 {
        10
    }
    pub fn dt_sample() -> f64 {
        0.1
    }
    /// The longest lag unless the run is shorter.
    const T_LAG_MAX: f64 = 100.0;

    /// The default longest lag of a run of length `t_run`.
    pub fn t_lag_max(t_run: f64) -> f64 {
        T_LAG_MAX.min(t_run)
    }
    pub fn origin_interval() -> f64 {
        10.0
    }
    pub fn observables() -> Vec<Observable> {
        vec![Observable::Fs, Observable::Msd, Observable::ShapeIndex]
    }
}

/// The default longest lag of a run of length `t_run`: `min(100, t_run)`.
pub fn default_t_lag_max(t_run: f64) -> f64 {
    default::t_lag_max(t_run)
}

/// A field that is wrong and what to do about it.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    pub field: String,
    pub message: String,
}

impl FieldError {
    pub fn new(field: &str, message: impl Into<String>) -> Self {
        FieldError {
            field: field.to_string(),
            message: message.into(),
        }
    }
}

impl From<SimError> for FieldError {
    fn from(e: SimError) -> Self {
        match e {
            SimError::Parameter { name, message } => FieldError::new(name, message),
            other => FieldError::new("job", other.to_string()),
        }
    }
}

/// Most open time origins a job may keep (each holds N positions).
const MAX_OPEN_ORIGINS: f64 = 10_000.0;

/// `ratio` as a whole number if it is one (to 1e-9), else `None`.
fn whole(ratio: f64) -> Option<u64> {
    let r = ratio.round();
    ((ratio - r).abs() <= 1e-9 * r.max(1.0) && r >= 1.0).then_some(r as u64)
}

impl JobSpec {
    /// A spec with the given state point and every default.
    pub fn new(n: usize, v0: f64, p0: f64, seed: u64) -> Self {
        serde_json::from_value(serde_json::json!({"N": n, "v0": v0, "p0": p0, "seed": seed}))
            .expect("the defaults form a valid spec")
    }

    /// The longest lag: the value given, else `min(100, t_run)`.
    pub fn lag_max(&self) -> f64 {
        self.t_lag_max
            .unwrap_or_else(|| default_t_lag_max(self.t_run))
    }

    /// The spec with every default filled in (what a result echoes and a
    /// job's identity is taken of).
    pub fn resolved(&self) -> JobSpec {
        JobSpec {
            t_lag_max: Some(self.lag_max()),
            ..self.clone()
        }
    }

    /// The dynamics of this job.
    pub fn dynamics(&self) -> Dynamics {
        Dynamics {
            elasticity: Elasticity {
                lambda_a: self.lambda_a,
                lambda_p: self.lambda_p,
                line_tension: self.line_tension,
            },
            v0: self.v0,
            rotational_diffusion: self.dr,
            temperature: self.temperature,
            dt: self.dt,
            integrator: self.integrator,
            t1: T1Rule::with_threshold(self.t1_threshold),
        }
    }

    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result<(), FieldError> {
        validate_cell_count(self.n)?;
        validate_shape_index(self.p0)?;
        self.dynamics().validate()?;
        let time = |name: &str, x: f64, allow_zero: bool| -> Result<(), FieldError> {
            if x.is_finite() && (x > 0.0 || (allow_zero && x == 0.0)) {
                Ok(())
            } else {
                let bound = if allow_zero { ">= 0" } else { "> 0" };
                Err(FieldError::new(
                    name,
                    format!("must be a finite time {bound}, got {x}"),
                ))
            }
        };
        time("t_equil", self.t_equil, true)?;
        time("t_run", self.t_run, false)?;
        time("dt_sample", self.dt_sample, false)?;
        time("t_lag_max", self.lag_max(), false)?;
        time("origin_interval", self.origin_interval, false)?;
        if !(self.k.is_finite() && self.k > 0.0) {
            return Err(FieldError::new(
                "k",
                format!("must be a finite wave number > 0, got {}", self.k),
            ));
        }
        if !(1..=100).contains(&self.lags_per_decade) {
            return Err(FieldError::new(
                "lags_per_decade",
                format!("must be between 1 and 100, got {}", self.lags_per_decade),
            ));
        }
        if whole(self.t_run / self.dt).is_none() {
            return Err(FieldError::new(
                "t_run",
                format!("must be a whole number of steps dt = {}", self.dt),
            ));
        }
        if whole(self.t_equil / self.dt).is_none() && self.t_equil != 0.0 {
            return Err(FieldError::new(
                "t_equil",
                format!("must be a whole number of steps dt = {}", self.dt),
            ));
        }
        if whole(self.dt_sample / self.dt).is_none() {
            return Err(FieldError::new(
                "dt_sample",
                format!(
                    "must be a whole multiple of dt = {}, got {}",
                    self.dt, self.dt_sample
                ),
            ));
        }
        if whole(self.origin_interval / self.dt_sample).is_none() {
            return Err(FieldError::new(
                "origin_interval",
                format!(
                    "must be a whole multiple of dt_sample = {}, got {}",
                    self.dt_sample, self.origin_interval
                ),
            ));
        }
        let lag_max = self.lag_max();
        if lag_max < self.dt_sample || lag_max > self.t_run {
            return Err(FieldError::new(
                "t_lag_max",
                format!(
                    "must lie between dt_sample = {} and t_run = {}, got {lag_max}; lower it, or leave it out for min(100, t_run)",
                    self.dt_sample, self.t_run
                ),
            ));
        }
        if lag_max / self.origin_interval > MAX_OPEN_ORIGINS {
            return Err(FieldError::new(
                "origin_interval",
                format!(
                    "t_lag_max / origin_interval = {:.0} open origins is more than {MAX_OPEN_ORIGINS}; raise origin_interval",
                    lag_max / self.origin_interval
                ),
            ));
        }
        Ok(())
    }

    /// The sampling plan; call after [`JobSpec::validate`].
    pub fn sampling_plan(&self) -> SamplingPlan {
        let steps_per_sample = whole(self.dt_sample / self.dt).unwrap_or(1);
        let last_lag = (self.lag_max() / self.dt_sample).floor() as u64;
        SamplingPlan {
            steps_per_sample,
            samples_per_origin: whole(self.origin_interval / self.dt_sample).unwrap_or(1),
            lags: log_spaced_lags(last_lag, self.lags_per_decade),
            wave_number: self.k,
            displacement: self.displacement,
            fs: self.observables.contains(&Observable::Fs),
            msd: self.observables.contains(&Observable::Msd),
            shape: self.observables.contains(&Observable::ShapeIndex),
        }
    }
}

/// What one job produced: mergeable sums per lag and the run's counters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    /// The spec with every default filled in.
    pub spec: JobSpec,
    /// The physics code that produced it.
    pub sim_version: String,
    /// Number of alpha cells, the `N_alpha` of chi4.
    pub n_alpha: usize,
    /// The lags in time units (the first is 0). Empty when neither `fs` nor
    /// `msd` was asked for.
    pub lags: Vec<f64>,
    /// Per lag: origins compared.
    pub n: Vec<u64>,
    /// Per lag: sum over origins of Fs~ (empty unless `fs` was asked for).
    pub sum_fs: Vec<f64>,
    /// Per lag: sum over origins of Fs~^2 (empty unless `fs` was asked for).
    pub sum_fs2: Vec<f64>,
    /// Per lag: sum over origins of the MSD (empty unless `msd` was asked for).
    pub sum_msd: Vec<f64>,
    /// T1 transitions during `t_run`.
    pub t1_count: u64,
    /// T1 transitions during `t_equil`.
    pub t1_count_equil: u64,
    /// Time steps in all (`t_equil` and `t_run`).
    pub steps: u64,
    /// Wall-clock time of the whole job; the only field that differs between
    /// two runs of the same spec.
    pub wall_seconds: f64,
    /// Mean of `p_i / sqrt(a_i)` over cells and samples (null unless asked for).
    pub mean_shape_index: Option<f64>,
    /// Largest relative error of the area sum seen at the invariant checks.
    pub area_sum_rel_error_max: f64,
}
