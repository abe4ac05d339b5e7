//! `avmfss study sensitivity`: what each convention the study leaves
//! unstated does to tau, the chi4 peak and the Fs plateau near the glass
//! transition. A base campaign names the state points and the conventions
//! taken as the reference; each arm changes one knob from it and runs as a
//! campaign of its own on the service's pool (same seeds, same state
//! points), so its cost is planned, it shows on the dashboard and it scales
//! out on pilots. The table sets each arm against the base:
//!
//! ```text
//! ratio = tau_arm / tau_base                       (every knob)
//! d ln tau / d ln x = ln ratio / ln(x_arm / x_base)  (knobs with a number)
//! ```
//!
//! with errors from the seed bootstrap of both, combined in quadrature.
//! That treats the arms as independent of the base, which they are not
//! quite: they run the same seeds, so they start from the same mesh and
//! polarities, and an arm that changes only the measurement (`centre`,
//! `drift`) runs the base's very trajectory. The shared part cancels in a
//! ratio, so the quadrature error is an upper bound on its spread.

use serde::Serialize;

use crate::analysis::state_point::StatePointRow;
use crate::campaign::{CampaignSpec, Run, Step};
use crate::figures::svg::{Bar, BarBound, BarChart, BarGroup};
use crate::sim::initial::InitialState;
use crate::sim::observe::{Centre, Drift};
use crate::sim::t1::DEFAULT_NEW_LENGTH_FACTOR;
use crate::sim::Integrator;

/// The conventions a sensitivity study can vary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Knob {
    LambdaA,
    LambdaP,
    /// Both moduli together: an energy written with a factor 1/2 is both
    /// halved.
    Lambda,
    T1Threshold,
    T1NewLength,
    Centre,
    Drift,
    Initial,
    Dt,
    Integrator,
}

impl Knob {
    pub const ALL: [Knob; 10] = [
        Knob::LambdaA,
        Knob::LambdaP,
        Knob::Lambda,
        Knob::T1Threshold,
        Knob::T1NewLength,
        Knob::Centre,
        Knob::Drift,
        Knob::Initial,
        Knob::Dt,
        Knob::Integrator,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Knob::LambdaA => "lambda_a",
            Knob::LambdaP => "lambda_p",
            Knob::Lambda => "lambda",
            Knob::T1Threshold => "t1_threshold",
            Knob::T1NewLength => "t1_new_length",
            Knob::Centre => "centre",
            Knob::Drift => "drift",
            Knob::Initial => "initial",
            Knob::Dt => "dt",
            Knob::Integrator => "integrator",
        }
    }

    pub fn parse(name: &str) -> Option<Knob> {
        Knob::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The knob's value in `spec`, as a number where it has one.
    fn number(self, spec: &CampaignSpec) -> Option<f64> {
        let m = &spec.model;
        match self {
            Knob::LambdaA | Knob::Lambda => Some(m.lambda_a),
            Knob::LambdaP => Some(m.lambda_p),
            Knob::T1Threshold => Some(m.t1_threshold),
            Knob::T1NewLength => Some(
                m.t1_new_length
                    .unwrap_or(DEFAULT_NEW_LENGTH_FACTOR * m.t1_threshold),
            ),
            Knob::Dt => spec.run.dt.fixed(),
            Knob::Centre | Knob::Drift | Knob::Initial | Knob::Integrator => None,
        }
    }

    /// The base changed in this knob alone: numbers by a factor (halved
    /// moduli and time step, a threshold four times and a new edge twice
    /// as long), the others to their other value. Returns the value's label.
    fn apply(self, spec: &mut CampaignSpec) -> String {
        let m = &mut spec.model;
        match self {
            Knob::LambdaA => {
                m.lambda_a *= 0.5;
                short(m.lambda_a)
            }
            Knob::LambdaP => {
                m.lambda_p *= 0.5;
                short(m.lambda_p)
            }
            Knob::Lambda => {
                m.lambda_a *= 0.5;
                m.lambda_p *= 0.5;
                short(m.lambda_a)
            }
            Knob::T1Threshold => {
                // The new edge keeps its ratio to the threshold.
                let factor = m
                    .t1_new_length
                    .map_or(DEFAULT_NEW_LENGTH_FACTOR, |l| l / m.t1_threshold);
                m.t1_threshold *= 4.0;
                m.t1_new_length = m.t1_new_length.map(|_| factor * m.t1_threshold);
                short(m.t1_threshold)
            }
            Knob::T1NewLength => {
                let now = m
                    .t1_new_length
                    .unwrap_or(DEFAULT_NEW_LENGTH_FACTOR * m.t1_threshold);
                m.t1_new_length = Some(2.0 * now);
                short(2.0 * now)
            }
            Knob::Centre => {
                spec.observe.centre = match spec.observe.centre {
                    Centre::Centroid => Centre::VertexMean,
                    Centre::VertexMean => Centre::Centroid,
                };
                label(&spec.observe.centre)
            }
            Knob::Drift => {
                spec.observe.drift = match spec.observe.drift {
                    Drift::Subtracted => Drift::Kept,
                    Drift::Kept => Drift::Subtracted,
                };
                label(&spec.observe.drift)
            }
            Knob::Initial => {
                m.initial = match m.initial {
                    InitialState::Voronoi => InitialState::Relaxed,
                    InitialState::Relaxed => InitialState::Voronoi,
                };
                label(&m.initial)
            }
            Knob::Dt => {
                // A base of dt = "auto" is refused before any arm is built.
                let dt = 0.5 * spec.run.dt.fixed().unwrap_or(Run::default().dt);
                spec.run.dt = Step::Fixed(dt);
                short(dt)
            }
            Knob::Integrator => {
                spec.run.integrator = match spec.run.integrator {
                    Integrator::Euler => Integrator::Heun,
                    Integrator::Heun => Integrator::Euler,
                };
                label(&spec.run.integrator)
            }
        }
    }
}

/// A number as a label: twelve significant digits, so that round-off in a
/// product (`3 x 0.07`) does not reach a campaign's name.
fn short(x: f64) -> String {
    let rounded: f64 = format!("{x:.12e}").parse().unwrap_or(x);
    format!("{rounded}")
}

/// A unit enum's name as its spec writes it.
fn label<T: Serialize>(value: &T) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// One campaign of the study: the base, or the base with one knob changed.
#[derive(Clone, Debug)]
pub struct Arm {
    /// `None` for the base.
    pub knob: Option<Knob>,
    pub value: String,
    /// `(x_base, x_arm)` for a knob with a number.
    pub numbers: Option<(f64, f64)>,
    pub spec: CampaignSpec,
}

/// The base and one arm per knob (a knob named twice counts once), each a
/// campaign named after the base (`<base>-<knob>-<value>`), same grid and
/// seeds.
pub fn arms(base: &CampaignSpec, knobs: &[Knob]) -> Vec<Arm> {
    let mut once: Vec<Knob> = Vec::new();
    for &k in knobs {
        if !once.contains(&k) {
            once.push(k);
        }
    }
    let mut out = vec![Arm {
        knob: None,
        value: "base".into(),
        numbers: None,
        spec: base.clone(),
    }];
    for knob in once {
        let mut spec = base.clone();
        let value = knob.apply(&mut spec);
        spec.name = format!("{}-{}-{}", base.name, knob.name(), value);
        spec.description = format!("{} with {} = {value}", base.name, knob.name());
        let numbers = knob.number(base).zip(knob.number(&spec));
        out.push(Arm {
            knob: Some(knob),
            value,
            numbers,
            spec,
        });
    }
    out
}

/// Whether a number is a value or a bound on one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Bound {
    #[default]
    Value,
    /// The true value is at least this.
    Lower,
    /// The true value is at most this.
    Upper,
}

impl Bound {
    fn flipped(self) -> Bound {
        match self {
            Bound::Value => Bound::Value,
            Bound::Lower => Bound::Upper,
            Bound::Upper => Bound::Lower,
        }
    }
}

/// A number with its error, and whether it is a bound.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Measured {
    value: Option<f64>,
    err: Option<f64>,
    bound: Bound,
}

/// One arm at one state point, against the base there: flat, so that it
/// is one CSV record.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SensitivityRow {
    pub knob: String,
    pub value: String,
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub seeds: usize,
    pub tau: Option<f64>,
    pub tau_err: Option<f64>,
    pub tau_is_lower_bound: bool,
    pub chi4_peak: Option<f64>,
    pub chi4_peak_err: Option<f64>,
    pub fs_plateau: Option<f64>,
    pub fs_plateau_err: Option<f64>,
    /// `tau / tau_base`: a lower bound where this tau is one, an upper
    /// bound where the base's is; none where both are.
    pub tau_ratio: Option<f64>,
    pub tau_ratio_err: Option<f64>,
    /// Whether the ratio is a value or a bound (empty without a ratio).
    pub tau_ratio_bound: Option<Bound>,
    /// `d ln tau / d ln x`, for a knob with a number.
    pub dln_tau_dln_x: Option<f64>,
    pub dln_tau_dln_x_err: Option<f64>,
    pub dln_tau_dln_x_bound: Option<Bound>,
    /// The chi4 peak over the base's; a peak at the longest lag is a lower
    /// bound.
    pub chi4_peak_ratio: Option<f64>,
    pub chi4_peak_ratio_err: Option<f64>,
    pub chi4_peak_ratio_bound: Option<Bound>,
    /// What makes a number of this row unsafe to read, `; ` between.
    pub flags: String,
}

/// `a / b` with the relative errors in quadrature. A bound over a value is
/// a bound of the same kind; a value over a lower bound is an upper bound;
/// two bounds give nothing. A bound's error is left out (the bound is not
/// a measurement).
fn ratio(a: Measured, b: Measured) -> Measured {
    let (Some(x), Some(y)) = (a.value, b.value) else {
        return Measured::default();
    };
    if x <= 0.0 || y <= 0.0 {
        return Measured::default();
    }
    let bound = match (a.bound, b.bound) {
        (Bound::Value, Bound::Value) => Bound::Value,
        (bound, Bound::Value) => bound,
        (Bound::Value, bound) => bound.flipped(),
        _ => return Measured::default(),
    };
    let r = x / y;
    let err = match (a.err, b.err, bound) {
        (Some(ea), Some(eb), Bound::Value) => {
            Some(r * ((ea / x).powi(2) + (eb / y).powi(2)).sqrt())
        }
        _ => None,
    };
    Measured {
        value: Some(r),
        err,
        bound,
    }
}

/// `ln r / ln(x_arm / x_base)` with its error, from a ratio (a bound stays
/// one, turned over when the knob was lowered).
fn log_slope(r: Measured, numbers: Option<(f64, f64)>) -> Measured {
    let (Some(value), Some((x0, x1))) = (r.value, numbers) else {
        return Measured::default();
    };
    let d = (x1 / x0).ln();
    if d == 0.0 || !d.is_finite() {
        return Measured::default();
    }
    Measured {
        value: Some(value.ln() / d),
        err: r.err.map(|e| e / value / d.abs()),
        bound: if d > 0.0 { r.bound } else { r.bound.flipped() },
    }
}

fn tau_of(s: &StatePointRow) -> Measured {
    Measured {
        value: s.tau,
        err: s.tau_err,
        bound: if s.tau_is_lower_bound {
            Bound::Lower
        } else {
            Bound::Value
        },
    }
}

fn peak_of(s: &StatePointRow) -> Measured {
    Measured {
        value: s.chi4_peak,
        err: s.chi4_peak_err,
        bound: if s.chi4_peak_at_edge {
            Bound::Lower
        } else {
            Bound::Value
        },
    }
}

/// The table: every arm at every state point of the base (rows in arm
/// order), `statepoints[i]` being arm `i`'s state-point table.
pub fn rows(arms: &[Arm], statepoints: &[Vec<StatePointRow>]) -> Vec<SensitivityRow> {
    let Some(base) = statepoints.first() else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for (arm, table) in arms.iter().zip(statepoints) {
        for b in base {
            let Some(s) = table
                .iter()
                .find(|s| s.p0 == b.p0 && s.v0 == b.v0 && s.n == b.n)
            else {
                continue;
            };
            // The base against itself is 1 by definition, not a measurement.
            let (tau_ratio, peak_ratio) = if arm.knob.is_none() {
                let one = Measured {
                    value: Some(1.0),
                    ..Measured::default()
                };
                (one, one)
            } else {
                (ratio(tau_of(s), tau_of(b)), ratio(peak_of(s), peak_of(b)))
            };
            let slope = log_slope(tau_ratio, arm.numbers);
            let mut flags: Vec<String> = s.flags.iter().map(str::to_string).collect();
            if b.tau_is_lower_bound && arm.knob.is_some() {
                flags.push(
                    "the base's tau is a lower bound: the ratio is an upper bound, or unknown"
                        .into(),
                );
            }
            out.push(SensitivityRow {
                knob: arm.knob.map_or("base", Knob::name).to_string(),
                value: arm.value.clone(),
                p0: s.p0,
                v0: s.v0,
                n: s.n,
                seeds: s.seeds,
                tau: s.tau,
                tau_err: s.tau_err,
                tau_is_lower_bound: s.tau_is_lower_bound,
                chi4_peak: s.chi4_peak,
                chi4_peak_err: s.chi4_peak_err,
                fs_plateau: s.fs_plateau,
                fs_plateau_err: s.fs_plateau_err,
                tau_ratio: tau_ratio.value,
                tau_ratio_err: tau_ratio.err,
                tau_ratio_bound: tau_ratio.value.map(|_| tau_ratio.bound),
                dln_tau_dln_x: slope.value,
                dln_tau_dln_x_err: slope.err,
                dln_tau_dln_x_bound: slope.value.map(|_| slope.bound),
                chi4_peak_ratio: peak_ratio.value,
                chi4_peak_ratio_err: peak_ratio.err,
                chi4_peak_ratio_bound: peak_ratio.value.map(|_| peak_ratio.bound),
                flags: flags.join("; "),
            });
        }
    }
    out
}

/// One bar per knob and value, a group per state point: `tau / tau_base`
/// on a log axis, with its error; a hollow bar is a lower bound.
pub fn chart(rows: &[SensitivityRow]) -> BarChart {
    let mut categories: Vec<String> = Vec::new();
    let mut points: Vec<(f64, f64, usize)> = Vec::new();
    for r in rows.iter().filter(|r| r.knob != "base") {
        let c = format!("{} = {}", r.knob, r.value);
        if !categories.contains(&c) {
            categories.push(c);
        }
        if !points.iter().any(|p| (p.0, p.1, p.2) == (r.p0, r.v0, r.n)) {
            points.push((r.p0, r.v0, r.n));
        }
    }
    let groups = points
        .iter()
        .map(|&(p0, v0, n)| BarGroup {
            label: format!("p0 {p0}, v0 {v0}, N {n}"),
            values: categories
                .iter()
                .map(|c| {
                    let r = rows.iter().find(|r| {
                        format!("{} = {}", r.knob, r.value) == *c
                            && (r.p0, r.v0, r.n) == (p0, v0, n)
                    })?;
                    Some(Bar {
                        value: r.tau_ratio?,
                        error: r.tau_ratio_err,
                        bound: match r.tau_ratio_bound? {
                            Bound::Value => BarBound::Value,
                            Bound::Lower => BarBound::Lower,
                            Bound::Upper => BarBound::Upper,
                        },
                    })
                })
                .collect(),
        })
        .collect();
    BarChart {
        title: "What each convention does to tau".into(),
        y_label: "tau / tau(base)".into(),
        y_log: true,
        base: 1.0,
        categories,
        groups,
        caption: "Each bar: the base campaign with one convention changed; tau over the base's tau at the same state point, seed-bootstrap errors of both in quadrature.".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::parse_toml;

    fn base() -> CampaignSpec {
        parse_toml(
            r#"
name = "s"
[grid]
p0 = [3.78]
v0 = [0.2]
N = [64]
seeds = 2
"#,
        )
        .unwrap()
    }

    /// Each arm differs from the base in its knob alone, and carries the
    /// numbers of the log-derivative.
    #[test]
    fn each_arm_changes_one_knob() {
        let base = base();
        let all = arms(&base, &Knob::ALL);
        assert_eq!(all.len(), 11);
        for arm in &all[1..] {
            let mut undone = arm.spec.clone();
            undone.name = base.name.clone();
            undone.description = base.description.clone();
            assert_ne!(undone, base, "{:?} changed nothing", arm.knob);
            let knob = arm.knob.unwrap();
            match knob {
                Knob::LambdaA => assert_eq!(arm.numbers, Some((1.0, 0.5))),
                Knob::Lambda => {
                    assert_eq!((undone.model.lambda_a, undone.model.lambda_p), (0.5, 0.5))
                }
                Knob::T1Threshold => assert_eq!(arm.numbers, Some((0.01, 0.04))),
                Knob::T1NewLength => {
                    assert_eq!(arm.numbers, Some((0.015, 0.03)));
                    assert_eq!(undone.model.t1_new_length, Some(0.03));
                }
                Knob::Dt => assert_eq!(arm.numbers, Some((0.01, 0.005))),
                Knob::Centre | Knob::Drift | Knob::Initial | Knob::Integrator => {
                    assert_eq!(arm.numbers, None)
                }
                Knob::LambdaP => assert_eq!(arm.numbers, Some((1.0, 0.5))),
            }
            assert!(arm.spec.name.starts_with("s-") && arm.spec.name.contains(knob.name()));
        }
        let names: Vec<&str> = all.iter().map(|a| a.spec.name.as_str()).collect();
        let mut unique = names.clone();
        unique.dedup();
        assert_eq!(names, unique);
    }

    fn summary(tau: f64, err: f64, lower: bool) -> StatePointRow {
        StatePointRow {
            p0: 3.78,
            v0: 0.2,
            n: 64,
            seeds: 4,
            tau: Some(tau),
            tau_err: Some(err),
            tau_is_lower_bound: lower,
            ..StatePointRow::default()
        }
    }

    /// tau halves when lambda halves: the ratio is 1/2 and the slope 1,
    /// with the errors in quadrature; a lower-bound base gives no ratio.
    #[test]
    fn ratios_and_slopes_have_their_errors() {
        let base = base();
        let all = arms(&base, &[Knob::Lambda, Knob::Drift]);
        let tables = vec![
            vec![summary(100.0, 3.0, false)],
            vec![summary(50.0, 2.0, false)],
            vec![summary(120.0, 3.0, true)],
        ];
        let table = rows(&all, &tables);
        assert_eq!(table.len(), 3);
        let lambda = &table[1];
        assert_eq!(lambda.tau_ratio, Some(0.5));
        let rel = ((3.0f64 / 100.0).powi(2) + (2.0f64 / 50.0).powi(2)).sqrt();
        assert!((lambda.tau_ratio_err.unwrap() - 0.5 * rel).abs() < 1e-12);
        assert!((lambda.dln_tau_dln_x.unwrap() - 1.0).abs() < 1e-12);
        assert!((lambda.dln_tau_dln_x_err.unwrap() - rel / 2f64.ln()).abs() < 1e-12);
        let drift = &table[2];
        assert!(drift.tau_is_lower_bound && drift.tau_ratio == Some(1.2));
        assert_eq!(drift.tau_ratio_bound, Some(Bound::Lower));
        assert_eq!((drift.tau_ratio_err, drift.dln_tau_dln_x), (None, None));
        // The base row is 1 by definition.
        assert_eq!(
            (table[0].tau_ratio, table[0].tau_ratio_err),
            (Some(1.0), None)
        );
        let bounded = rows(
            &all,
            &[
                vec![summary(100.0, 3.0, true)],
                vec![summary(50.0, 2.0, false)],
                vec![summary(50.0, 2.0, false)],
            ],
        );
        // A value over a lower bound is an upper bound; halving lambda
        // turns it into a lower bound on the slope.
        assert_eq!(bounded[1].tau_ratio, Some(0.5));
        assert_eq!(bounded[1].tau_ratio_bound, Some(Bound::Upper));
        assert_eq!(bounded[1].dln_tau_dln_x_bound, Some(Bound::Lower));
        assert!(bounded[1].flags.contains("base's tau is a lower bound"));
        let both = rows(
            &all,
            &[
                vec![summary(100.0, 3.0, true)],
                vec![summary(150.0, 2.0, true)],
                vec![summary(50.0, 2.0, false)],
            ],
        );
        assert_eq!((both[1].tau_ratio, both[1].tau_ratio_bound), (None, None));
        // A knob named twice is one arm; a product's round-off is not in a
        // name.
        assert_eq!(arms(&base, &[Knob::Drift, Knob::Drift]).len(), 2);
        let mut odd = base.clone();
        odd.model.t1_threshold = 0.07;
        let named = arms(&odd, &[Knob::T1NewLength]);
        assert_eq!(named[1].spec.name, "s-t1_new_length-0.21");
        // One CSV record a row.
        let mut csv = csv::Writer::from_writer(Vec::new());
        for row in &table {
            csv.serialize(row).unwrap();
        }
        let text = String::from_utf8(csv.into_inner().unwrap()).unwrap();
        assert_eq!(text.lines().count(), 4);
        let svg = chart(&table).render();
        assert_eq!(svg.matches(r#"class="bar""#).count(), 2);
    }
}
