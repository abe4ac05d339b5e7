//! The job spec (what to simulate) and the job result (what came out).

use serde::{Deserialize, Serialize};

use super::sections::{default_t_lag_max, Model, Observe, Run};
use crate::sim::observe::{log_spaced_lags, SamplingPlan};
use crate::sim::snapshot::Snapshot;
use crate::sim::structure::{self, StructureSums};
use crate::sim::t1::DEFAULT_NEW_LENGTH_FACTOR;
use crate::sim::{
    dynamics::validate_activity, validate_cell_count, validate_shape_index, Dynamics, Elasticity,
    SimError, T1Rule, MAX_JOB_P0,
};

/// The observables a job can ask for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Observable {
    /// The self-intermediate scattering function of the alpha cells (and chi4).
    Fs,
    /// The mean squared displacement of all cells.
    Msd,
    /// The mean shape index `p_i / sqrt(a_i)`.
    ShapeIndex,
}

impl Observable {
    pub const ALL: [Observable; 3] = [Observable::Fs, Observable::Msd, Observable::ShapeIndex];
}

/// One job. Every field but `N`, `v0`, `p0` and `seed` has a default; unknown
/// or repeated fields are refused. Times are in units of `1 / (mu a0)`
/// (unit friction and mean target area), whatever the moduli. The fields of the model, run and observe sections
/// sit flat beside the state point, with the defaults a campaign has.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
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
    #[serde(flatten)]
    pub model: Model,
    #[serde(flatten)]
    pub run: Run,
    #[serde(flatten)]
    pub observe: Observe,
    /// What to measure (default all: `fs`, `msd`, `shape_index`); an empty
    /// list samples nothing and costs nothing.
    #[serde(default = "all_observables")]
    #[schema(default = all_observables)]
    pub observables: Vec<Observable>,
}

/// The fields of a job outside its sections.
#[derive(Deserialize)]
struct StatePoint {
    #[serde(rename = "N")]
    n: usize,
    v0: f64,
    p0: f64,
    seed: u64,
    #[serde(default = "all_observables")]
    observables: Vec<Observable>,
}

impl StatePoint {
    const FIELDS: &[&str] = &["N", "v0", "p0", "seed", "observables"];
}

fn all_observables() -> Vec<Observable> {
    Observable::ALL.to_vec()
}

/// The object's entries in order, a key given twice refused (a map would
/// keep the last and hide the mistake).
struct Entries(Vec<(String, serde_json::Value)>);

impl<'de> Deserialize<'de> for Entries {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = Entries;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a job spec (an object)")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<Entries, A::Error> {
                let mut entries: Vec<(String, serde_json::Value)> = Vec::new();
                while let Some(key) = map.next_key::<String>()? {
                    if entries.iter().any(|(k, _)| *k == key) {
                        return Err(serde::de::Error::custom(format!(
                            "{key}: duplicate field `{key}`"
                        )));
                    }
                    let value = map.next_value()?;
                    entries.push((key, value));
                }
                Ok(Entries(entries))
            }
        }
        deserializer.deserialize_map(Visitor)
    }
}

impl JobSpec {
    /// The sections' field lists and the state point's, in that order.
    fn field_lists() -> [&'static [&'static str]; 4] {
        [
            StatePoint::FIELDS,
            Model::FIELDS,
            Run::FIELDS,
            Observe::FIELDS,
        ]
    }

    /// Splits an error of this parser, `"dt: invalid type ..."`, into the
    /// field's path within the spec and the message, so that a caller that
    /// tracks paths (the spec inside a result, say) names the field in full.
    pub fn split_error(message: &str) -> Option<(&str, &str)> {
        let (head, rest) = message.split_once(": ")?;
        let name = head.split(['[', '.']).next()?;
        Self::field_lists()
            .iter()
            .any(|l| l.contains(&name))
            .then_some((head, rest))
    }
}

/// Flattened sections cannot refuse unknown fields (serde's `flatten` and
/// `deny_unknown_fields` do not mix), and their errors would not name the
/// field: so the object is split by hand, each part parsed on its own, and
/// an error says its field first (see [`JobSpec::split_error`]).
impl<'de> Deserialize<'de> for JobSpec {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let Entries(entries) = Entries::deserialize(deserializer)?;
        let lists = JobSpec::field_lists();
        let mut parts: [serde_json::Map<String, serde_json::Value>; 4] = Default::default();
        for (key, value) in entries {
            let Some(i) = lists.iter().position(|l| l.contains(&key.as_str())) else {
                let known: Vec<&str> = lists.concat();
                return Err(D::Error::custom(format!(
                    "{key}: unknown field `{key}`, expected one of `{}`",
                    known.join("`, `")
                )));
            };
            parts[i].insert(key, value);
        }
        fn part<T: serde::de::DeserializeOwned, E: Error>(
            map: serde_json::Map<String, serde_json::Value>,
        ) -> Result<T, E> {
            serde_path_to_error::deserialize(serde_json::Value::Object(map)).map_err(|e| {
                let path = e.path().to_string();
                let message = e.into_inner().to_string();
                // A missing field is reported at its parent; name it.
                let missing = message
                    .strip_prefix("missing field `")
                    .and_then(|rest| rest.split('`').next())
                    .map(str::to_string);
                match (path.as_str(), missing) {
                    (".", Some(name)) => E::custom(format!("{name}: {message}")),
                    (".", None) => E::custom(message),
                    _ => E::custom(format!("{path}: {message}")),
                }
            })
        }
        let [point, model, run, observe] = parts;
        let point: StatePoint = part(point)?;
        Ok(JobSpec {
            n: point.n,
            v0: point.v0,
            p0: point.p0,
            seed: point.seed,
            model: part(model)?,
            run: part(run)?,
            observe: part(observe)?,
            observables: point.observables,
        })
    }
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
/// Whether `ratio` is a whole number of at least one (of steps, samples).
pub fn whole(ratio: f64) -> Option<u64> {
    let r = ratio.round();
    ((ratio - r).abs() <= 1e-9 * r.max(1.0) && r >= 1.0).then_some(r as u64)
}

/// Largest N that may ask for a snapshot: about 32 MB of JSON, which the
/// service's limit on result bodies admits.
pub const MAX_SNAPSHOT_CELLS: usize = 100_000;

impl JobSpec {
    /// A spec with the given state point and every default.
    pub fn new(n: usize, v0: f64, p0: f64, seed: u64) -> Self {
        serde_json::from_value(serde_json::json!({"N": n, "v0": v0, "p0": p0, "seed": seed}))
            .expect("the defaults form a valid spec")
    }

    /// The longest `t_lag_max` its `origin_interval` allows (the open time
    /// origins are bounded).
    pub fn lag_max_allowed(&self) -> f64 {
        MAX_OPEN_ORIGINS * self.observe.origin_interval
    }

    /// The longest lag: the value given, else `min(100, t_run)`.
    pub fn lag_max(&self) -> f64 {
        self.observe
            .t_lag_max
            .unwrap_or_else(|| default_t_lag_max(self.run.t_run))
    }

    /// The spec with every default filled in (what a result echoes and a
    /// job's identity is taken of). A snapshot's lag left out stays out: it
    /// is the job's own tau, known only once it has run (the snapshot says
    /// which lag it took).
    pub fn resolved(&self) -> JobSpec {
        let mut spec = self.clone();
        spec.observe.t_lag_max = Some(self.lag_max());
        // The default new edge written out is the job that leaves it out.
        let default_length = DEFAULT_NEW_LENGTH_FACTOR * self.model.t1_threshold;
        if self
            .model
            .t1_new_length
            .is_some_and(|l| (l - default_length).abs() <= 1e-12 * default_length)
        {
            spec.model.t1_new_length = None;
        }
        spec
    }

    /// The dynamics of this job.
    pub fn dynamics(&self) -> Dynamics {
        Dynamics {
            elasticity: Elasticity {
                lambda_a: self.model.lambda_a,
                lambda_p: self.model.lambda_p,
                line_tension: self.model.line_tension,
            },
            v0: self.v0,
            rotational_diffusion: self.model.dr,
            temperature: self.model.temperature,
            dt: self.run.dt,
            integrator: self.run.integrator,
            t1: T1Rule::with_new_length(self.model.t1_threshold, self.model.t1_new_length),
            threads: self.run.threads as usize,
        }
    }

    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.validate_except_the_stability_bounds()?;
        self.validate_within_the_stability_map()
    }

    /// The bounds the stability map sets on a job (`avmfss study
    /// stability`): p0 and the activity. The simulator runs beyond them.
    fn validate_within_the_stability_map(&self) -> Result<(), FieldError> {
        validate_shape_index(self.p0)?;
        if self.p0 > MAX_JOB_P0 {
            return Err(FieldError::new(
                "p0",
                format!(
                    "must be at most {MAX_JOB_P0}, got {}: beyond it the initial meshes grow fragile (at p0 = 4.4, 6 of 2000 seeds at N = 256 and 576 crush a cell within t = 1) and the cells floppy enough to crush without activity (at p0 = 5.5, 1 of 8 runs of N = 256 within t = 20), and this model has no T2s to remove them",
                    self.p0
                ),
            ));
        }
        validate_activity(&self.dynamics())?;
        Ok(())
    }

    /// Every check but those of the stability map: what the stability study
    /// asks of its runs, which go beyond the map on purpose.
    pub fn validate_except_the_stability_bounds(&self) -> Result<(), FieldError> {
        validate_cell_count(self.n)?;
        if self.observe.snapshot && self.n > MAX_SNAPSHOT_CELLS {
            return Err(FieldError::new(
                "snapshot",
                format!(
                    "at most N = {MAX_SNAPSHOT_CELLS} (a snapshot is about 320 bytes a cell, and a result a pilot delivers is at most 64 MiB), got {}; ask for snapshots in a campaign of its own with smaller N",
                    self.n
                ),
            ));
        }
        validate_shape_index(self.p0)?;
        if self.model.t1_threshold == 0.0 && self.model.t1_new_length.is_some() {
            return Err(FieldError::new(
                "t1_new_length",
                "has no effect with t1_threshold = 0 (no T1s); leave it out",
            ));
        }
        self.dynamics().validate()?;
        self.validate_times()?;
        if !(self.observe.k.is_finite() && self.observe.k > 0.0) {
            return Err(FieldError::new(
                "k",
                format!("must be a finite wave number > 0, got {}", self.observe.k),
            ));
        }
        if !(1..=100).contains(&self.observe.lags_per_decade) {
            return Err(FieldError::new(
                "lags_per_decade",
                format!(
                    "must be between 1 and 100, got {}",
                    self.observe.lags_per_decade
                ),
            ));
        }
        self.validate_whole_steps()?;
        self.validate_lags()
    }

    /// The run's and the sampling's times are finite and positive (`t_equil`
    /// may be 0).
    fn validate_times(&self) -> Result<(), FieldError> {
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
        time("t_equil", self.run.t_equil, true)?;
        time("t_run", self.run.t_run, false)?;
        time("dt_sample", self.observe.dt_sample, false)?;
        time("t_lag_max", self.lag_max(), false)?;
        time("origin_interval", self.observe.origin_interval, false)?;
        Ok(())
    }

    /// The times are whole numbers of steps, and the origins of samples.
    fn validate_whole_steps(&self) -> Result<(), FieldError> {
        if whole(self.run.t_run / self.run.dt).is_none() {
            return Err(FieldError::new(
                "t_run",
                format!("must be a whole number of steps dt = {}", self.run.dt),
            ));
        }
        if whole(self.run.t_equil / self.run.dt).is_none() && self.run.t_equil != 0.0 {
            return Err(FieldError::new(
                "t_equil",
                format!("must be a whole number of steps dt = {}", self.run.dt),
            ));
        }
        if whole(self.observe.dt_sample / self.run.dt).is_none() {
            return Err(FieldError::new(
                "dt_sample",
                format!(
                    "must be a whole multiple of dt = {}, got {}",
                    self.run.dt, self.observe.dt_sample
                ),
            ));
        }
        if whole(self.observe.origin_interval / self.observe.dt_sample).is_none() {
            return Err(FieldError::new(
                "origin_interval",
                format!(
                    "must be a whole multiple of dt_sample = {}, got {}",
                    self.observe.dt_sample, self.observe.origin_interval
                ),
            ));
        }
        Ok(())
    }

    /// The lags, the snapshot's among them, lie within the run and its
    /// samples, with not too many origins open at once.
    fn validate_lags(&self) -> Result<(), FieldError> {
        let lag_max = self.lag_max();
        let (dt_sample, t_run) = (self.observe.dt_sample, self.run.t_run);
        match self.observe.t_lag_max {
            // The default follows t_run: only a run shorter than one sample
            // can make it wrong, and then the fault is t_run's.
            None if lag_max < dt_sample => {
                return Err(FieldError::new(
                    "t_run",
                    format!("must be at least one sample, dt_sample = {dt_sample}, got {t_run}"),
                ))
            }
            Some(l) if l < dt_sample => {
                return Err(FieldError::new(
                    "t_lag_max",
                    format!("must be at least dt_sample = {dt_sample}, got {l}; raise it, or leave it out for min(100, t_run)"),
                ))
            }
            Some(l) if l > t_run => {
                return Err(FieldError::new(
                    "t_lag_max",
                    format!("must be at most t_run = {t_run}, got {l}; lower it, or leave it out for min(100, t_run)"),
                ))
            }
            _ => {}
        }
        if let Some(lag) = self.observe.snapshot_lag {
            if !self.observe.snapshot {
                return Err(FieldError::new(
                    "snapshot_lag",
                    "is the lag of a snapshot; set snapshot = true as well, or leave it out",
                ));
            }
            if !(lag.is_finite() && lag >= self.observe.dt_sample && lag <= self.run.t_run) {
                return Err(FieldError::new(
                    "snapshot_lag",
                    format!(
                        "must lie between dt_sample = {} and t_run = {}, got {lag}",
                        self.observe.dt_sample, self.run.t_run
                    ),
                ));
            }
        }
        if lag_max / self.observe.origin_interval > MAX_OPEN_ORIGINS {
            return Err(FieldError::new(
                "origin_interval",
                format!(
                    "t_lag_max / origin_interval = {:.0} open origins is more than {MAX_OPEN_ORIGINS}; raise origin_interval",
                    lag_max / self.observe.origin_interval
                ),
            ));
        }
        Ok(())
    }

    /// The sampling plan; call after [`JobSpec::validate`].
    pub fn sampling_plan(&self) -> SamplingPlan {
        let steps_per_sample = whole(self.observe.dt_sample / self.run.dt).unwrap_or(1);
        // The lags are whole samples up to t_lag_max: a t_lag_max that is a
        // multiple of dt_sample in the decimals the user wrote (0.3 / 0.1 is
        // 2.9999999999999996 in binary) is the last lag.
        let ratio = self.lag_max() / self.observe.dt_sample;
        let last_lag = whole(ratio).unwrap_or(ratio.floor() as u64);
        SamplingPlan {
            steps_per_sample,
            samples_per_origin: whole(self.observe.origin_interval / self.observe.dt_sample)
                .unwrap_or(1),
            lags: log_spaced_lags(last_lag, self.observe.lags_per_decade),
            wave_number: self.observe.k,
            displacement: self.observe.displacement,
            centre: self.observe.centre,
            drift: self.observe.drift,
            fs: self.observables.contains(&Observable::Fs),
            msd: self.observables.contains(&Observable::Msd),
            shape: self.observables.contains(&Observable::ShapeIndex),
            structure_every: if self.observe.structure_factor {
                // At time origins, at most MAX_SAMPLES of them.
                let per_origin =
                    whole(self.observe.origin_interval / self.observe.dt_sample).unwrap_or(1);
                let samples = (self.run.t_run / self.run.dt).round() as u64 / steps_per_sample;
                let origins = samples.div_ceil(per_origin).max(1);
                per_origin * origins.div_ceil(structure::MAX_SAMPLES)
            } else {
                0
            },
        }
    }
}

/// What one job produced: mergeable sums per lag and the run's counters.
/// Unknown fields are refused, as in every wire type.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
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
    /// Wall-clock time of the whole job; with `cpu_seconds`, the only
    /// fields that differ between two runs of the same spec.
    pub wall_seconds: f64,
    /// CPU time of the thread that ran it: its cost in core-seconds, not
    /// inflated by the machine's load (0 where unmeasured: results of
    /// releases before it was, and jobs continued from such a release's
    /// checkpoint).
    /// A job on a team of `threads` counts that many cores for its wall
    /// time.
    #[serde(default)]
    pub cpu_seconds: f64,
    /// Mean of `p_i / sqrt(a_i)` over cells and samples (null unless asked for).
    pub mean_shape_index: Option<f64>,
    /// Largest relative error of the area sum seen at the invariant checks.
    pub area_sum_rel_error_max: f64,
    /// Steps whose move would have crushed a cell, taken again in substeps
    /// (absent from results of releases without substeps: none).
    #[serde(default)]
    pub rescued_steps: u64,
    /// The most substeps one of them needed.
    #[serde(default)]
    pub substeps_max: u32,
    /// The monolayer at the end, when the spec asks for it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub snapshot: Option<Snapshot>,
    /// The summed static structure factor, when the spec asks for it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub structure: Option<StructureSums>,
}
