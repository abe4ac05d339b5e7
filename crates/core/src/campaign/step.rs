//! A campaign's time step: a number, or `"auto"`, chosen per state point
//! from the measured bias of tau against dt (the accuracy study's table,
//! kept in the repository as `dt_table.toml`).
//!
//! The rule: among the steps measured for the job's integrator at its p0,
//! in its model conventions, at the measured v0 on either side of its own,
//! the largest dt such that it and every smaller measured dt keep the 95 %
//! bound of tau's bias, `|bias| + 2 err`, within the tolerance at both
//! neighbours. Outside the measured v0 range, or where nothing was
//! measured, the default step is kept and the choice says so.

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::job::{FieldError, Model};
use crate::sim::Integrator;

/// `dt = 0.01` or `dt = "auto"`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Step {
    Fixed(f64),
    Auto,
}

impl Step {
    /// The step, when one is written (none for `"auto"`).
    pub fn fixed(self) -> Option<f64> {
        match self {
            Step::Fixed(dt) => Some(dt),
            Step::Auto => None,
        }
    }
}

impl Serialize for Step {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Step::Fixed(dt) => s.serialize_f64(*dt),
            Step::Auto => s.serialize_str("auto"),
        }
    }
}

impl<'de> Deserialize<'de> for Step {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Step;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(r#"a time step such as 0.01, or "auto" with dt_tolerance"#)
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Step, E> {
                Ok(Step::Fixed(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Step, E> {
                Ok(Step::Fixed(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Step, E> {
                Ok(Step::Fixed(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Step, E> {
                if v == "auto" {
                    Ok(Step::Auto)
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// One rung of one state point: the bias of tau at `dt` against tau's
/// limit dt -> 0, with the paired error of the bias.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DtRow {
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub integrator: Integrator,
    pub dt: f64,
    /// tau extrapolated to dt -> 0 at this state point.
    pub tau: f64,
    /// tau(dt) / tau(0) - 1.
    pub bias: f64,
    pub bias_err: f64,
}

impl DtRow {
    /// The 95 % bound of the bias's size.
    pub fn bound(&self) -> f64 {
        self.bias.abs() + 2.0 * self.bias_err
    }
}

/// The accuracy study's table: the conventions it was measured in and its
/// rows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DtTable {
    /// The simulator version it was measured with.
    pub sim_version: String,
    /// The command that measured it.
    pub command: String,
    pub model: Model,
    pub rows: Vec<DtRow>,
}

impl DtTable {
    /// The table as the file it is kept in.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a table of numbers and strings serialises")
    }

    /// The table kept in the repository.
    pub fn stored() -> &'static DtTable {
        static TABLE: OnceLock<DtTable> = OnceLock::new();
        TABLE.get_or_init(|| {
            toml::from_str(include_str!("dt_table.toml"))
                .expect("dt_table.toml is the accuracy study's table")
        })
    }
}

/// The step a state point runs at, and why.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct DtChoice {
    pub p0: f64,
    pub v0: f64,
    pub dt: f64,
    /// The 95 % bound of tau's bias at `dt`, where measured.
    pub bias_bound: Option<f64>,
    /// Whether `dt` comes from the table (false: the default was kept).
    pub measured: bool,
    pub note: String,
}

/// The step of the jobs at `(p0, v0)` with `model` and `integrator` for a
/// tolerance on tau's relative bias, among the steps `admits` (the jobs'
/// timings); `default` where the table does not reach. An error when the
/// table reaches but no admitted measured step is accurate enough.
pub fn choose_dt(
    table: &DtTable,
    (p0, v0): (f64, f64),
    model: &Model,
    integrator: Integrator,
    tolerance: f64,
    default: f64,
    admits: impl Fn(f64) -> bool,
) -> Result<DtChoice, String> {
    let kept = |note: String| DtChoice {
        p0,
        v0,
        dt: default,
        bias_bound: None,
        measured: false,
        note,
    };
    let name = integrator.name();
    let differ = differing_fields(&table.model, model);
    if !differ.is_empty() {
        return Ok(kept(format!(
            "the accuracy table was measured in other model conventions ({} differ; the table's are conventions = \"study\"): dt = {default} (the default) kept",
            differ.join(", ")
        )));
    }
    let rows: Vec<&DtRow> = table
        .rows
        .iter()
        .filter(|r| r.integrator == integrator && (r.p0 - p0).abs() < 1e-9)
        .collect();
    let mut v0s: Vec<f64> = rows.iter().map(|r| r.v0).collect();
    v0s.sort_by(f64::total_cmp);
    v0s.dedup();
    let (Some(&lo), Some(&hi)) = (
        v0s.iter().rev().find(|&&v| v <= v0 + 1e-12),
        v0s.iter().find(|&&v| v >= v0 - 1e-12),
    ) else {
        return Ok(kept(match (v0s.first(), v0s.last()) {
            (Some(a), Some(b)) => format!(
                "v0 = {v0} is outside the measured range {a} to {b} at p0 = {p0} ({name}): dt = {default} (the default) kept"
            ),
            _ => format!(
                "no accuracy measurement for {name} at p0 = {p0}: dt = {default} (the default) kept"
            ),
        }));
    };
    // A step's bound at v0: the larger of its two neighbours'.
    let at = |v: f64, dt: f64| {
        rows.iter()
            .find(|r| r.v0 == v && (r.dt - dt).abs() < 1e-12)
            .map(|r| r.bound())
    };
    let mut dts: Vec<f64> = rows.iter().map(|r| r.dt).collect();
    dts.sort_by(f64::total_cmp);
    dts.dedup();
    let bounds: Vec<(f64, f64)> = dts
        .iter()
        .filter_map(|&dt| Some((dt, at(lo, dt)?.max(at(hi, dt)?))))
        .collect();
    // Every step up to the chosen one within the tolerance: a noisy small
    // bias at a large step does not jump a failing smaller one.
    let within: Vec<(f64, f64)> = bounds
        .iter()
        .take_while(|(_, b)| *b <= tolerance)
        .copied()
        .collect();
    let range = if lo == hi {
        format!("measured at v0 = {lo}")
    } else {
        format!("the larger of v0 = {lo} and {hi}")
    };
    let skipped: Vec<String> = within
        .iter()
        .rev()
        .take_while(|(dt, _)| !admits(*dt))
        .map(|(dt, _)| dt.to_string())
        .collect();
    match within.iter().rev().find(|(dt, _)| admits(*dt)) {
        Some(&(dt, bound)) => {
            let mut note = format!(
                "dt = {dt}: tau's bias within {:.1} % (95 %; {range}, {name})",
                100.0 * bound
            );
            if !skipped.is_empty() {
                note.push_str(&format!(
                    "; dt = {} is within too, but t_equil, t_run or dt_sample is no whole number of its steps",
                    skipped.join(", ")
                ));
            }
            Ok(DtChoice {
                p0,
                v0,
                dt,
                bias_bound: Some(bound),
                measured: true,
                note,
            })
        }
        None if !within.is_empty() => Err(format!(
            "at p0 = {p0}, v0 = {v0} ({name}) the steps within tau's tolerance {tolerance}, dt = {}, do not divide t_equil, t_run and dt_sample; make them multiples of one of these steps, or give dt",
            skipped.join(", ")
        )),
        None => {
            let (dt, bound) = bounds.first().copied().unwrap_or((default, f64::NAN));
            Err(format!(
                "no measured step keeps tau's bias within {tolerance} at p0 = {p0}, v0 = {v0} ({name}): the smallest, dt = {dt}, is within {bound:.3}; raise dt_tolerance, or give dt"
            ))
        }
    }
}

/// The `[model]` fields in which two models differ, the new edge's length
/// compared as used (left out, it is 1.5 times the threshold).
fn differing_fields(a: &Model, b: &Model) -> Vec<&'static str> {
    let edge = |m: &Model| {
        m.t1_new_length
            .unwrap_or(crate::sim::t1::DEFAULT_NEW_LENGTH_FACTOR * m.t1_threshold)
    };
    let same = |x: f64, y: f64| (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1.0);
    let mut out = Vec::new();
    for (field, x, y) in [
        ("lambda_a", a.lambda_a, b.lambda_a),
        ("lambda_p", a.lambda_p, b.lambda_p),
        ("dr", a.dr, b.dr),
        ("t1_threshold", a.t1_threshold, b.t1_threshold),
        ("t1_new_length", edge(a), edge(b)),
        ("temperature", a.temperature, b.temperature),
        ("line_tension", a.line_tension, b.line_tension),
    ] {
        if !same(x, y) {
            out.push(field);
        }
    }
    if a.initial != b.initial {
        out.push("initial");
    }
    out
}

/// A campaign's `dt` and `dt_tolerance` together: the tolerance, or the
/// error of the field at fault.
pub fn tolerance(step: Step, tolerance: Option<f64>) -> Result<Option<f64>, FieldError> {
    match (step, tolerance) {
        (Step::Fixed(_), None) => Ok(None),
        (Step::Fixed(dt), Some(_)) => Err(FieldError::new(
            "run.dt_tolerance",
            format!("applies only with dt = \"auto\"; this campaign's dt is {dt} (written, or the default): write dt = \"auto\", or drop dt_tolerance"),
        )),
        (Step::Auto, None) => Err(FieldError::new(
            "run.dt_tolerance",
            "dt = \"auto\" needs a tolerance: the relative bias of tau it accepts, e.g. dt_tolerance = 0.03",
        )),
        (Step::Auto, Some(t)) if !(t > 0.0 && t < 1.0) => Err(FieldError::new(
            "run.dt_tolerance",
            format!("must be a relative bias between 0 and 1, e.g. 0.03, got {t}"),
        )),
        (Step::Auto, Some(t)) => Ok(Some(t)),
    }
}
