//! The sections a job and a campaign share: `model`, `run` and `observe`.
//! A campaign holds them as TOML tables (`[model]`, ...); a job holds the
//! same fields flat. Their defaults are written here once.

use serde::{Deserialize, Serialize};

use crate::sim::observe::{Centre, Displacement, Drift};
use crate::sim::{Dynamics, InitialState, Integrator};

/// The cells' mechanics and noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Model {
    /// Area modulus (default 1).
    pub lambda_a: f64,
    /// Perimeter modulus (default 1).
    pub lambda_p: f64,
    /// Rotational diffusion constant `D_r` (default 1).
    pub dr: f64,
    /// T1 threshold `l_T1` (default 0.01).
    pub t1_threshold: f64,
    /// Length of the edge a T1 creates, above `t1_threshold` (default
    /// `1.5 t1_threshold`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t1_new_length: Option<f64>,
    /// Translational noise temperature (default 0: none).
    pub temperature: f64,
    /// Tension of every edge (default 0: none).
    pub line_tension: f64,
    /// `voronoi` (default: the tessellation of random points as it is) or
    /// `relaxed` (that tessellation taken first to a minimum of the energy,
    /// without activity or noise).
    #[serde(skip_serializing_if = "InitialState::is_default")]
    pub initial: InitialState,
}

impl Model {
    pub const FIELDS: &[&str] = &[
        "lambda_a",
        "lambda_p",
        "dr",
        "t1_threshold",
        "t1_new_length",
        "temperature",
        "line_tension",
        "initial",
    ];
}

/// The simulator's defaults, so that a job, a campaign and the commands
/// that build a simulation directly (`mesh`, `bench`) agree.
impl Default for Model {
    fn default() -> Self {
        let d = Dynamics::default();
        Model {
            lambda_a: d.elasticity.lambda_a,
            lambda_p: d.elasticity.lambda_p,
            dr: d.rotational_diffusion,
            t1_threshold: d.t1.threshold,
            t1_new_length: None,
            temperature: d.temperature,
            line_tension: d.elasticity.line_tension,
            initial: InitialState::default(),
        }
    }
}

/// A set of conventions a campaign's `[model]` can name in one line
/// (`conventions = "study"`) instead of writing each field; a field written
/// beside it overrides the set's value. The campaign stores the fields, not
/// the name, so what a stored campaign means never moves with a set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Conventions {
    /// The study's model as `avmfss study calibrate` fitted it to the
    /// study's tau(v0) at p0 = 3.78, N = 256 (docs/conventions.md).
    Study,
}

impl Conventions {
    /// The model the set stands for.
    pub fn model(self) -> Model {
        match self {
            Conventions::Study => Model {
                lambda_a: STUDY_LAMBDA,
                lambda_p: STUDY_LAMBDA,
                t1_threshold: STUDY_T1_THRESHOLD,
                ..Model::default()
            },
        }
    }
}

/// The calibrated conventions (`campaigns/anchors/study-p378.toml`).
pub const STUDY_LAMBDA: f64 = 1.25;
pub const STUDY_T1_THRESHOLD: f64 = 0.133;

/// A campaign's `[model]` as written: every field optional, and the
/// conventions it starts from (the defaults when none is named).
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ModelSection {
    /// A named set of conventions to start from: `study`.
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    conventions: Option<Conventions>,
    /// Area modulus (default 1).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    #[schema(default = 1.0)]
    lambda_a: Option<f64>,
    /// Perimeter modulus (default 1).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    #[schema(default = 1.0)]
    lambda_p: Option<f64>,
    /// Rotational diffusion constant `D_r` (default 1).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    #[schema(default = 1.0)]
    dr: Option<f64>,
    /// T1 threshold `l_T1` (default 0.01).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    #[schema(default = 0.01)]
    t1_threshold: Option<f64>,
    /// Length of the edge a T1 creates, above `t1_threshold` (default
    /// `1.5 t1_threshold`).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    t1_new_length: Option<f64>,
    /// Translational noise temperature (default 0: none).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    #[schema(default = 0.0)]
    temperature: Option<f64>,
    /// Tension of every edge (default 0: none).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    #[schema(default = 0.0)]
    line_tension: Option<f64>,
    /// `voronoi` (default) or `relaxed`.
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    initial: Option<InitialState>,
}

/// A field that is written must hold a value: JSON's `null` is refused as
/// the field's type would refuse it, not read as "left out".
fn present<'de, D: serde::Deserializer<'de>, T: Deserialize<'de>>(
    d: D,
) -> Result<Option<T>, D::Error> {
    T::deserialize(d).map(Some)
}

impl From<ModelSection> for Model {
    fn from(s: ModelSection) -> Model {
        let base = s
            .conventions
            .map_or_else(Model::default, Conventions::model);
        Model {
            lambda_a: s.lambda_a.unwrap_or(base.lambda_a),
            lambda_p: s.lambda_p.unwrap_or(base.lambda_p),
            dr: s.dr.unwrap_or(base.dr),
            t1_threshold: s.t1_threshold.unwrap_or(base.t1_threshold),
            t1_new_length: s.t1_new_length.or(base.t1_new_length),
            temperature: s.temperature.unwrap_or(base.temperature),
            line_tension: s.line_tension.unwrap_or(base.line_tension),
            initial: s.initial.unwrap_or(base.initial),
        }
    }
}

/// A campaign's `[model]` read through [`ModelSection`].
pub fn model_section<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Model, D::Error> {
    ModelSection::deserialize(d).map(Model::from)
}

/// How long and how finely a job integrates. A campaign's `[run]` has the
/// same fields, with `t_run` and `dt` that may vary over its grid
/// (the campaign's `CampaignRun`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Run {
    /// Time step (default 0.01).
    #[schema(default = 0.01)]
    pub dt: f64,
    /// `euler` (default) or `heun`.
    #[schema(default = "euler")]
    pub integrator: Integrator,
    /// Time of dynamics before measuring (default 100), not measured.
    #[schema(default = 100.0)]
    pub t_equil: f64,
    /// Time of measured dynamics (default 1000).
    #[schema(default = 1000.0)]
    pub t_run: f64,
    /// Threads one job may use (default 1): the step's passes split into
    /// fixed chunks, the result bitwise the same for any value; worth it
    /// from N of about 10^4. The worker pool lends them from its own.
    #[schema(default = 1)]
    #[serde(skip_serializing_if = "is_one")]
    pub threads: u32,
}

pub fn is_one(k: &u32) -> bool {
    *k == 1
}

impl Run {
    pub const FIELDS: &[&str] = &["dt", "integrator", "t_equil", "t_run", "threads"];
}

/// The default run length and equilibration.
pub const T_RUN: f64 = 1000.0;
pub const T_EQUIL: f64 = 100.0;

impl Default for Run {
    fn default() -> Self {
        let d = Dynamics::default();
        Run {
            dt: d.dt,
            integrator: d.integrator,
            t_equil: T_EQUIL,
            t_run: T_RUN,
            threads: 1,
        }
    }
}

/// What is sampled, and how often.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Observe {
    /// Wave number of Fs (default 4.5).
    pub k: f64,
    /// `plain` (default) or `cage_relative`.
    pub displacement: Displacement,
    /// The point of a cell that Fs, the MSD and chi4 follow: `centroid`
    /// (default: the area-weighted centroid) or `vertex_mean` (the mean of
    /// its vertices, as cellGPU).
    #[serde(skip_serializing_if = "Centre::is_default")]
    pub centre: Centre,
    /// `subtracted` (default: the sheet's mean displacement removed before
    /// Fs and the MSD) or `kept`.
    #[serde(skip_serializing_if = "Drift::is_default")]
    pub drift: Drift,
    /// Lags per decade (default 10).
    pub lags_per_decade: u32,
    /// Time between samples, a multiple of `dt` (default 0.1).
    pub dt_sample: f64,
    /// The longest lag, at most `t_run` (default `min(100, t_run)`: it
    /// follows a short run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_lag_max: Option<f64>,
    /// Time between two time origins, a multiple of `dt_sample` (default 10).
    pub origin_interval: f64,
    /// Also keep the monolayer at the end of the run: the polygons, each
    /// cell's shape index, and its displacement over `snapshot_lag`
    /// (default false: costs nothing).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub snapshot: bool,
    /// The lag of the snapshot's displacements, at most `t_run` (default:
    /// the job's own tau, the first lag where its Fs falls to 0.3, where
    /// the mobile regions stand out; `t_lag_max` when Fs does not fall
    /// that far or is not measured).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub snapshot_lag: Option<f64>,
    /// Also measure the static structure factor S(k) of the cell centres
    /// (all cells and alpha cells, in shells of |k| up to 10), at time
    /// origins, about 50 times a run (default false: costs nothing; a
    /// snapshot of it costs about `N^2` complex products).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub structure_factor: bool,
}

impl Observe {
    pub const FIELDS: &[&str] = &[
        "k",
        "displacement",
        "centre",
        "drift",
        "lags_per_decade",
        "dt_sample",
        "t_lag_max",
        "origin_interval",
        "snapshot",
        "snapshot_lag",
        "structure_factor",
    ];
}

impl Default for Observe {
    fn default() -> Self {
        Observe {
            k: 4.5,
            displacement: Displacement::Plain,
            centre: Centre::default(),
            drift: Drift::default(),
            lags_per_decade: 10,
            dt_sample: 0.1,
            t_lag_max: None,
            origin_interval: 10.0,
            snapshot: false,
            snapshot_lag: None,
            structure_factor: false,
        }
    }
}

/// The longest lag unless the run is shorter.
const T_LAG_MAX: f64 = 100.0;

/// The default longest lag of a run of length `t_run`: `min(100, t_run)`.
pub fn default_t_lag_max(t_run: f64) -> f64 {
    T_LAG_MAX.min(t_run)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The key lists are what the sections serialise to (with every
    /// optional field set), so the job parser's unknown-field check and
    /// the sections cannot drift apart.
    #[test]
    fn field_lists_match_the_serialised_sections() {
        let keys = |v: serde_json::Value| -> Vec<String> {
            let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            k.sort();
            k
        };
        let sorted = |f: &[&str]| -> Vec<String> {
            let mut k: Vec<String> = f.iter().map(|s| s.to_string()).collect();
            k.sort();
            k
        };
        let model = serde_json::to_value(Model {
            t1_new_length: Some(0.02),
            initial: InitialState::Relaxed,
            ..Model::default()
        })
        .unwrap();
        assert_eq!(keys(model), sorted(Model::FIELDS));
        // `threads` is written only when it is not 1.
        let run = serde_json::to_value(Run {
            threads: 2,
            ..Run::default()
        })
        .unwrap();
        assert_eq!(keys(run), sorted(Run::FIELDS));
        let observe = Observe {
            centre: Centre::VertexMean,
            drift: Drift::Kept,
            t_lag_max: Some(1.0),
            snapshot: true,
            snapshot_lag: Some(1.0),
            structure_factor: true,
            ..Observe::default()
        };
        assert_eq!(
            keys(serde_json::to_value(observe).unwrap()),
            sorted(Observe::FIELDS)
        );
    }

    #[test]
    fn the_default_longest_lag_follows_a_short_run() {
        assert_eq!(default_t_lag_max(1000.0), 100.0);
        assert_eq!(default_t_lag_max(20.0), 20.0);
    }
}
