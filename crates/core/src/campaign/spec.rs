//! The campaign spec: the same structure in TOML (files in `campaigns/`) and
//! JSON (over REST). Every field but `name` and `[grid]` has a default.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::analysis::p0::AnalysisSettings;
use crate::job::FieldError;
pub use crate::job::{Model, Observe, Run};
use crate::sim::Integrator;

use super::step::Step;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CampaignSpec {
    /// A name, unique among campaigns.
    pub name: String,
    /// What the campaign measures, for people.
    #[serde(default)]
    pub description: String,
    pub grid: Grid,
    /// Optionally `conventions = "study"`, the fields written beside it
    /// overriding the set's.
    #[serde(default, deserialize_with = "crate::job::sections::model_section")]
    #[schema(value_type = crate::job::sections::ModelSection)]
    pub model: Model,
    #[serde(default)]
    pub run: CampaignRun,
    #[serde(default)]
    pub observe: Observe,
    /// Where the power laws are fitted; not part of any job's identity.
    #[serde(default)]
    pub analysis: AnalysisSettings,
    /// Precision targets: seeds are added where the errors are above them
    /// (none by default: the grid is run as given).
    #[serde(default, skip_serializing_if = "Target::is_none")]
    pub target: Target,
}

/// Precision targets, all optional. The grid's seeds are the first round;
/// the service then adds seeds to the state points whose seed-bootstrap
/// error is above its target, cheapest reduction first, until every target
/// is met, `max_seeds` is reached or the budget is spent.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Target {
    /// Relative error of tau, per state point.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tau_rel_err: Option<f64>,
    /// Relative error of the chi4 peak, per state point.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chi4_peak_rel_err: Option<f64>,
    /// Relative error of xi_d and xi_s, per (p0, v0), from the collapse
    /// bootstrap.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub xi_rel_err: Option<f64>,
    /// Most seeds a state point may get (default 64).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_seeds: Option<u64>,
    /// Most core-hours the whole campaign may spend (default: no limit).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub budget_core_hours: Option<f64>,
    /// Continue the runs of a state point flagged as too short (tau a
    /// lower bound, `t_run < 20 tau`, `t_lag_max < 3 tau`) to twice their
    /// `t_run` (and `t_lag_max`, when the lags are short), at most three
    /// times, from the checkpoints its jobs keep (default false: finished
    /// jobs keep none).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub auto_extend: bool,
}

impl Target {
    /// Seeds a state point may have when `max_seeds` is left out.
    pub const DEFAULT_MAX_SEEDS: u64 = 64;

    /// Most times `auto_extend` doubles one state point's runs (to 8x).
    pub const MAX_EXTENSIONS: u32 = 3;

    /// The most core-seconds one job's seed may cost, in units of its
    /// first run: with `auto_extend`, each doubled run may start again
    /// from the equilibration (1 + 2 + 4 + 8).
    pub fn max_run_factor(&self) -> f64 {
        if self.auto_extend {
            f64::from((1u32 << (Self::MAX_EXTENSIONS + 1)) - 1)
        } else {
            1.0
        }
    }

    /// No target set: the campaign runs its grid and stops.
    pub fn is_none(&self) -> bool {
        !self.has_precision() && !self.auto_extend
    }

    /// Some error target is set (seeds may be added).
    pub fn has_precision(&self) -> bool {
        self.tau_rel_err.is_some() || self.chi4_peak_rel_err.is_some() || self.xi_rel_err.is_some()
    }

    /// Some target is set.
    pub fn is_set(&self) -> bool {
        !self.is_none()
    }

    pub fn max_seeds(&self) -> u64 {
        self.max_seeds.unwrap_or(Self::DEFAULT_MAX_SEEDS)
    }
}

/// Every combination of `p0`, `v0` and `N`, each with every seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    pub p0: Vec<f64>,
    pub v0: Vec<f64>,
    #[serde(rename = "N")]
    pub n: Vec<usize>,
    pub seeds: Seeds,
}

/// `seeds = 8` means seeds 0..8; a list names them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(
    untagged,
    expecting = "must be a count of seeds (seeds = 4: seeds 0..3) or a list of seeds (seeds = [3, 7]), whole numbers >= 0"
)]
pub enum Seeds {
    Count(u64),
    List(Vec<u64>),
}

impl Seeds {
    /// How many seeds, without listing them.
    pub fn count(&self) -> u64 {
        match self {
            Seeds::Count(k) => *k,
            Seeds::List(v) => v.len() as u64,
        }
    }

    pub fn list(&self) -> Vec<u64> {
        match self {
            Seeds::Count(k) => (0..*k).collect(),
            Seeds::List(v) => v.clone(),
        }
    }
}

/// A campaign's `[run]`: a job's fields, with a `t_run` that may be a table
/// by `v0` and a `dt` that may be chosen by accuracy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CampaignRun {
    /// A time step (default 0.01), or `"auto"`: per state point the largest
    /// measured step whose bias of tau is within `dt_tolerance`.
    #[schema(value_type = Object, default = 0.01)]
    pub dt: Step,
    /// With `dt = "auto"`: the relative bias of tau accepted, e.g. 0.03.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_tolerance: Option<f64>,
    /// `euler` (default) or `heun`.
    #[schema(default = "euler")]
    pub integrator: Integrator,
    /// Time of dynamics before measuring (default 100), not measured.
    #[schema(default = 100.0)]
    pub t_equil: f64,
    /// Time of measured dynamics (default 1000): one number, or a table by v0.
    pub t_run: RunLength,
    /// Threads one job may use (default 1), as a job's.
    #[schema(default = 1)]
    #[serde(skip_serializing_if = "crate::job::sections::is_one")]
    pub threads: u32,
}

impl Default for CampaignRun {
    fn default() -> Self {
        let job = Run::default();
        CampaignRun {
            dt: Step::Fixed(job.dt),
            dt_tolerance: None,
            integrator: job.integrator,
            t_equil: job.t_equil,
            t_run: RunLength::Fixed(job.t_run),
            threads: job.threads,
        }
    }
}

/// `t_run = 1000` for every `v0`, or a table `{"0.5" = 200, ...}` by `v0`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum RunLength {
    Fixed(f64),
    PerV0(BTreeMap<String, f64>),
}

impl From<f64> for RunLength {
    fn from(t: f64) -> Self {
        RunLength::Fixed(t)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Most jobs one campaign may expand to.
    pub max_jobs: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { max_jobs: 100_000 }
    }
}

/// Parses a JSON campaign; an error names the field by its path.
/// Text that is not JSON at all is an error of the field `body`.
pub fn parse_json(text: &[u8]) -> Result<CampaignSpec, FieldError> {
    parse_json_as(text)
}

/// Whether `text` is one JSON value and nothing more; an error is of the
/// field `body`.
pub fn check_json_syntax(text: &[u8]) -> Result<(), FieldError> {
    let mut de = serde_json::Deserializer::from_slice(text);
    serde::de::IgnoredAny::deserialize(&mut de)
        .map_err(|e| FieldError::new("body", format!("not valid JSON: {e}")))?;
    de.end()
        .map_err(|e| FieldError::new("body", format!("trailing characters after the JSON: {e}")))
}

/// Parses a JSON object into any type under the same rules: text that is
/// not JSON (or has trailing characters) is an error of the field `body`,
/// checked before the shape; so is JSON that is not an object; a wrong
/// shape names the field by its path.
pub fn parse_json_as<T: serde::de::DeserializeOwned>(text: &[u8]) -> Result<T, FieldError> {
    check_json_syntax(text)?;
    parse_json_object(text)
}

/// [`parse_json_as`] for text already known to be JSON
/// ([`check_json_syntax`]): the object check and the typed parse.
pub fn parse_json_object<T: serde::de::DeserializeOwned>(text: &[u8]) -> Result<T, FieldError> {
    // Every body and spec is an object; serde would also read a struct
    // from an array of its fields in order, which no one means.
    if text.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        return Err(FieldError::new("body", "must be a JSON object ({...})"));
    }
    let mut de = serde_json::Deserializer::from_slice(text);
    serde_path_to_error::deserialize(&mut de).map_err(path_error)
}

/// Parses a TOML campaign; an error names the field by its path.
pub fn parse_toml(text: &str) -> Result<CampaignSpec, FieldError> {
    let value: toml::Value = toml::from_str(text).map_err(|e| {
        // Where it broke, as JSON's errors say it: line and column, from 1.
        let at = e.span().map_or(String::new(), |span| {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.chars().rev().take_while(|&c| c != '\n').count() + 1;
            format!("line {line}, column {column}: ")
        });
        FieldError::new("toml", format!("{at}{}", e.message()))
    })?;
    // JSON has no NaN or infinity: the conversion below would turn them
    // into null, which an optional field reads as "left out".
    if let Some((path, x)) = non_finite(&value, String::new()) {
        return Err(FieldError::new(
            &path,
            format!("must be a finite number, got {x}"),
        ));
    }
    // Through a JSON value, so that both formats share one typed parser.
    let json = serde_json::to_value(value).map_err(|e| FieldError::new("toml", e.to_string()))?;
    serde_path_to_error::deserialize(json).map_err(path_error)
}

/// The path and value of the first NaN or infinity in a TOML value.
fn non_finite(value: &toml::Value, path: String) -> Option<(String, f64)> {
    match value {
        toml::Value::Float(x) if !x.is_finite() => Some((path, *x)),
        toml::Value::Array(items) => items
            .iter()
            .enumerate()
            .find_map(|(i, v)| non_finite(v, format!("{path}[{i}]"))),
        toml::Value::Table(table) => table.iter().find_map(|(k, v)| {
            let inner = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            non_finite(v, inner)
        }),
        _ => None,
    }
}

fn path_error<E: std::fmt::Display>(e: serde_path_to_error::Error<E>) -> FieldError {
    let path = e.path().to_string();
    let message = e.inner().to_string();
    // serde reports a missing or repeated field at its parent; name the
    // field itself. A job spec's own parser puts its field first.
    let named = ["missing field `", "duplicate field `"]
        .iter()
        .find_map(|p| message.strip_prefix(p))
        .and_then(|rest| rest.split('`').next())
        .map(|name| (name.to_string(), message.clone()))
        .or_else(|| {
            crate::job::JobSpec::split_error(&message).map(|(f, m)| (f.to_string(), m.to_string()))
        });
    let (field, message) = match (path.as_str(), named) {
        (".", Some((name, message))) => (name, message),
        (".", None) => ("body".to_string(), message),
        (_, Some((name, message))) => (format!("{path}.{name}"), message),
        _ => (path, message),
    };
    FieldError::new(&field, message)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(json: &str) -> String {
        parse_json(json.as_bytes()).unwrap_err().field
    }

    /// A NaN or infinity in TOML is refused by its path, not read as a
    /// field left out.
    #[test]
    fn a_non_finite_number_in_toml_is_refused_by_name() {
        let base = "name = \"a\"\n[grid]\np0 = [3.8]\nv0 = [0.1, nan]\nN = [16]\nseeds = 1\n";
        let e = parse_toml(base).unwrap_err();
        assert_eq!(
            (e.field.as_str(), e.message.contains("finite")),
            ("grid.v0[1]", true)
        );
        let e = parse_toml(&format!(
            "{}[model]\nt1_new_length = inf\n",
            base.replace(", nan", "")
        ))
        .unwrap_err();
        assert_eq!(e.field, "model.t1_new_length");
    }

    /// `conventions = "study"` is the study's model in one line; a field
    /// beside it wins; the stored spec holds the fields, and an unknown
    /// set, a misspelt field or a repeated one is refused by its path.
    #[test]
    fn a_named_set_of_conventions_fills_the_model_and_written_fields_override_it() {
        let base = "name = \"a\"\n[grid]\np0 = [3.8]\nv0 = [0.1]\nN = [16]\nseeds = 1\n";
        let study = parse_toml(&format!("{base}[model]\nconventions = \"study\"\n")).unwrap();
        assert_eq!(
            study.model,
            crate::job::sections::Conventions::Study.model()
        );
        assert_ne!(study.model, Model::default());
        let plain = parse_toml(base).unwrap();
        assert_eq!(
            plain.model,
            Model::default(),
            "no conventions line: the defaults"
        );
        let over = parse_toml(&format!(
            "{base}[model]\nconventions = \"study\"\nlambda_p = 0.3\n"
        ))
        .unwrap();
        assert_eq!(over.model.lambda_p, 0.3);
        assert_eq!(over.model.lambda_a, study.model.lambda_a);
        assert_eq!(over.model.t1_threshold, study.model.t1_threshold);
        // Stored as fields: the spec read back has no conventions line and
        // is the same campaign.
        let json = serde_json::to_string(&study).unwrap();
        assert!(!json.contains("conventions"), "{json}");
        assert_eq!(parse_json(json.as_bytes()).unwrap(), study);
        let e = parse_toml(&format!("{base}[model]\nconventions = \"paper\"\n")).unwrap_err();
        assert_eq!(e.field, "model.conventions", "{e}");
        assert!(e.message.contains("study"), "{e}");
        assert_eq!(
            field_of(
                r#"{"name": "a", "grid": {"p0": [3.8], "v0": [0.1], "N": [16], "seeds": 1}, "model": {"lamda_a": 1}}"#
            ),
            "model.lamda_a"
        );
        let e = parse_json(
            br#"{"name": "a", "grid": {"p0": [3.8], "v0": [0.1], "N": [16], "seeds": 1}, "model": {"lambda_a": 1, "lambda_a": 2}}"#,
        )
        .unwrap_err();
        assert_eq!(e.field, "model.lambda_a", "{e}");
        // A null is not a field left out.
        for field in ["lambda_a", "conventions", "initial"] {
            let json = format!(
                r#"{{"name": "a", "grid": {{"p0": [3.8], "v0": [0.1], "N": [16], "seeds": 1}}, "model": {{"{field}": null}}}}"#
            );
            assert_eq!(field_of(&json), format!("model.{field}"));
        }
    }

    #[test]
    fn path_errors_name_the_field_itself() {
        // A missing field is reported by serde at its parent: named in full.
        assert_eq!(
            field_of(r#"{"grid": {"p0": [3.8], "v0": [0.1], "N": [16], "seeds": 1}}"#),
            "name"
        );
        assert_eq!(
            field_of(r#"{"name": "a", "grid": {"p0": [3.8], "v0": [0.1], "N": [16]}}"#),
            "grid.seeds"
        );
        // A wrong value by its path, into lists.
        assert_eq!(
            field_of(
                r#"{"name": "a", "grid": {"p0": [3.8, "x"], "v0": [0.1], "N": [16], "seeds": 1}}"#
            ),
            "grid.p0[1]"
        );
        assert_eq!(
            field_of(
                r#"{"name": "a", "grid": {"p0": [3.8], "v0": [0.1], "N": [16], "seeds": 1}, "run": {"dt": "x"}}"#
            ),
            "run.dt"
        );
        // Not JSON, or JSON with more after it: the body.
        assert_eq!(field_of("{"), "body");
        assert_eq!(
            field_of(
                r#"{"name": "a", "grid": {"p0": [3.8], "v0": [0.1], "N": [16], "seeds": 1}} 1"#
            ),
            "body"
        );
    }
}
