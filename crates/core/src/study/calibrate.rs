//! `avmfss study calibrate`: the model's unstated conventions fitted to a
//! study's published curve. An anchor file names a base campaign (its state
//! points, run lengths and fixed conventions), the anchors (a state point, a
//! target value of tau, the chi4 peak or the Fs plateau, and its relative
//! tolerance) and the knobs (model fields, each with the values to try).
//! The design is every combination of the knobs' values, each a campaign
//! of its own on the service's pool, so it is planned first and resumes.
//!
//! The fit works in logs. For each anchor the measured `ln Q` over the
//! design is fitted by weighted least squares (weights from the seed
//! bootstrap) with a quadratic in the knobs' coordinates (`ln x` for a knob
//! whose values are all positive, `x` otherwise; a knob with two values
//! enters linearly). That surface is what makes a seed-noisy design
//! usable: the noise of every design point informs the prediction at each.
//! Then
//!
//! ```text
//! chi2(x) = sum_a (ln Q_a(x) - ln target_a)^2 / (rel_tol_a^2 + var_a(x))
//! ```
//!
//! with `var_a` the surface's prediction variance, is minimised over the
//! design's box (never outside it: a quadratic does not extrapolate), and
//! each knob's interval is the projection of the region where chi2 is within
//! 1 of its minimum. `chi2 / dof`, with `dof` = anchors − knobs, says whether
//! the model family can reproduce the curve's shape at all.

use serde::{Deserialize, Serialize};

use crate::analysis::state_point::StatePointRow;
use crate::campaign::CampaignSpec;
use crate::figures::svg::{Plot, Series};
use crate::job::FieldError;
use crate::sim::t1::DEFAULT_NEW_LENGTH_FACTOR;

/// The anchor file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnchorFile {
    /// The base campaign, a path relative to the anchor file.
    pub base: String,
    #[serde(default)]
    pub description: String,
    /// Seeds of every design point [default: the base's]: a base campaign
    /// can then be run with more seeds to check the calibrated model.
    pub seeds: Option<u64>,
    pub anchor: Vec<Anchor>,
    pub knob: Vec<KnobRange>,
}

impl AnchorFile {
    /// The file's TOML, refused with where it broke and what was expected.
    pub fn parse(text: &str) -> Result<AnchorFile, FieldError> {
        toml::from_str(text).map_err(|e| {
            let at = e.span().map_or(String::new(), |span| {
                let before = &text[..span.start.min(text.len())];
                format!("line {}: ", before.matches('\n').count() + 1)
            });
            FieldError::new("toml", format!("{at}{}", e.message()))
        })
    }
}

/// A target the model must meet at one state point.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Anchor {
    /// Left out: the base's one value.
    pub p0: Option<f64>,
    pub v0: f64,
    /// Left out: the base's one value.
    #[serde(rename = "N")]
    pub n: Option<usize>,
    #[serde(default)]
    pub observable: Observable,
    pub target: f64,
    /// The target's relative uncertainty: its sigma in the chi2.
    pub rel_tol: f64,
}

impl Anchor {
    /// The anchor's state point in a state-point table.
    fn state_point<'a>(&self, table: &'a [StatePointRow]) -> Option<&'a StatePointRow> {
        table
            .iter()
            .find(|s| Some(s.p0) == self.p0 && s.v0 == self.v0 && Some(s.n) == self.n)
    }
}

/// What an anchor fixes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Observable {
    #[default]
    Tau,
    Chi4Peak,
    FsPlateau,
}

impl Observable {
    pub fn name(self) -> &'static str {
        match self {
            Observable::Tau => "tau",
            Observable::Chi4Peak => "chi4_peak",
            Observable::FsPlateau => "fs_plateau",
        }
    }

    /// The value and seed error at a state point, and whether the value is
    /// only a bound (tau where Fs never fell, a peak at the longest lag).
    fn of(self, s: &StatePointRow) -> Option<(f64, Option<f64>, bool)> {
        match self {
            Observable::Tau => s.tau.map(|v| (v, s.tau_err, s.tau_is_lower_bound)),
            Observable::Chi4Peak => s
                .chi4_peak
                .map(|v| (v, s.chi4_peak_err, s.chi4_peak_at_edge)),
            Observable::FsPlateau => s.fs_plateau.map(|v| (v, s.fs_plateau_err, false)),
        }
    }
}

/// A knob and the values the design tries.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnobRange {
    pub name: String,
    pub values: Vec<f64>,
}

/// The model fields a calibration can set, in the order they are applied
/// (a ratio after what it is a ratio of).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Knob {
    /// `lambda_a = lambda_p`.
    Lambda,
    LambdaA,
    LambdaP,
    /// `lambda_p / lambda_a`, with `lambda_a` as set.
    LambdaPOverA,
    /// The new edge keeps its ratio to the threshold.
    T1Threshold,
    T1NewLength,
    /// `t1_new_length / t1_threshold`.
    T1NewFactor,
    Dr,
}

impl Knob {
    pub const ALL: [Knob; 8] = [
        Knob::Lambda,
        Knob::LambdaA,
        Knob::LambdaP,
        Knob::LambdaPOverA,
        Knob::T1Threshold,
        Knob::T1NewLength,
        Knob::T1NewFactor,
        Knob::Dr,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Knob::Lambda => "lambda",
            Knob::LambdaA => "lambda_a",
            Knob::LambdaP => "lambda_p",
            Knob::LambdaPOverA => "lambda_p_over_a",
            Knob::T1Threshold => "t1_threshold",
            Knob::T1NewLength => "t1_new_length",
            Knob::T1NewFactor => "t1_new_factor",
            Knob::Dr => "dr",
        }
    }

    fn parse(name: &str) -> Option<Knob> {
        Knob::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The knob as a figure writes it.
    fn symbol(self) -> &'static str {
        match self {
            Knob::Lambda => "λ",
            Knob::LambdaA => "λ_A",
            Knob::LambdaP => "λ_P",
            Knob::LambdaPOverA => "λ_P/λ_A",
            Knob::T1Threshold => "l_T1",
            Knob::T1NewLength => "l_new",
            Knob::T1NewFactor => "l_new/l_T1",
            Knob::Dr => "D_r",
        }
    }

    /// Knobs that set the same field and cannot be set together.
    fn clashes_with(self, other: Knob) -> bool {
        use Knob::*;
        matches!(
            (self.min(other), self.max(other)),
            (Lambda, LambdaA)
                | (Lambda, LambdaP)
                | (LambdaP, LambdaPOverA)
                | (T1NewLength, T1NewFactor)
        )
    }

    fn apply(self, x: f64, spec: &mut CampaignSpec) {
        let m = &mut spec.model;
        match self {
            Knob::Lambda => {
                m.lambda_a = x;
                m.lambda_p = x;
            }
            Knob::LambdaA => m.lambda_a = x,
            Knob::LambdaP => m.lambda_p = x,
            Knob::LambdaPOverA => m.lambda_p = x * m.lambda_a,
            Knob::T1Threshold => {
                let factor = m
                    .t1_new_length
                    .map_or(DEFAULT_NEW_LENGTH_FACTOR, |l| l / m.t1_threshold);
                m.t1_threshold = x;
                m.t1_new_length = m.t1_new_length.map(|_| factor * x);
            }
            Knob::T1NewLength => m.t1_new_length = Some(x),
            Knob::T1NewFactor => m.t1_new_length = Some(x * m.t1_threshold),
            Knob::Dr => m.dr = x,
        }
    }
}

/// The anchor file checked against its base: every anchor a state point of
/// the base's grid, every knob known, with at least two distinct values.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The base cut to the anchors' state points, with the design's seeds.
    pub base: CampaignSpec,
    /// The same with the base file's own seeds: what the best point's
    /// check runs.
    pub check_base: CampaignSpec,
    /// With `p0` and `N` filled in.
    pub anchors: Vec<Anchor>,
    /// In the order they are applied.
    pub knobs: Vec<(Knob, Vec<f64>)>,
}

impl Calibration {
    pub fn new(file: AnchorFile, base: CampaignSpec) -> Result<Calibration, FieldError> {
        if !base.target.is_none() {
            return Err(FieldError::new(
                "base",
                format!("the base campaign '{}' has a [target]: it would give the design points different seeds and run lengths; remove it from the base", base.name),
            ));
        }
        if file.anchor.is_empty() {
            return Err(FieldError::new("anchor", "give at least one [[anchor]]"));
        }
        if file.knob.is_empty() {
            return Err(FieldError::new("knob", "give at least one [[knob]]"));
        }
        let anchors = checked_anchors(&file.anchor, &base)?;
        let knobs = checked_knobs(&file.knob)?;
        if anchors.len() < knobs.len() {
            return Err(FieldError::new(
                "anchor",
                format!("{} anchor(s) cannot fix {} knobs: give at least as many anchors as knobs, more to test the fit", anchors.len(), knobs.len()),
            ));
        }
        if terms(&knobs.iter().map(|(_, v)| v.len()).collect::<Vec<_>>()).len()
            > design_size(&knobs)
        {
            return Err(FieldError::new(
                "knob",
                "too few design points for the surface: give more values",
            ));
        }
        let check_base = only_the_anchors(base, &anchors);
        let mut base = check_base.clone();
        if let Some(seeds) = file.seeds {
            if seeds == 0 {
                return Err(FieldError::new("seeds", "must be at least 1"));
            }
            base.grid.seeds = crate::campaign::Seeds::Count(seeds);
        }
        Ok(Calibration {
            base,
            check_base,
            anchors,
            knobs,
        })
    }

    /// Every combination of the knobs' values (the last knob fastest), each
    /// the base campaign with those values, named after them.
    pub fn design(&self) -> Vec<DesignPoint> {
        let mut points = vec![Vec::new()];
        for (_, values) in &self.knobs {
            points = points
                .into_iter()
                .flat_map(|p: Vec<f64>| {
                    values.iter().map(move |&v| {
                        let mut q = p.clone();
                        q.push(v);
                        q
                    })
                })
                .collect();
        }
        points
            .into_iter()
            .map(|values| self.point(values))
            .collect()
    }

    /// The base campaign at the given knob values.
    pub fn point(&self, values: Vec<f64>) -> DesignPoint {
        self.at(&self.base, values, "")
    }

    /// The best point's check: the base with its own seeds at these
    /// values, a campaign apart from the design's (`-check`).
    pub fn check(&self, values: Vec<f64>) -> DesignPoint {
        self.at(&self.check_base, values, "-check")
    }

    fn at(&self, base: &CampaignSpec, values: Vec<f64>, suffix: &str) -> DesignPoint {
        let mut spec = base.clone();
        let mut label = Vec::new();
        for ((knob, _), &x) in self.knobs.iter().zip(&values) {
            knob.apply(x, &mut spec);
            label.push(format!("{}-{}", knob.name(), short(x)));
        }
        spec.name = format!("{}-{}{suffix}", self.base.name, label.join("-"));
        spec.description = format!(
            "{} with {}",
            self.base.name,
            label.join(", ").replace('-', " = ")
        );
        DesignPoint { values, spec }
    }

    /// The `[model]` block of a campaign at these knob values.
    pub fn model_block(&self, values: &[f64]) -> String {
        let spec = self.point(values.to_vec()).spec;
        let m = &spec.model;
        let mut out = String::from("[model]\n");
        out += &format!(
            "lambda_a = {}\nlambda_p = {}\n",
            short(m.lambda_a),
            short(m.lambda_p)
        );
        out += &format!("t1_threshold = {}\n", short(m.t1_threshold));
        if let Some(l) = m.t1_new_length {
            out += &format!("t1_new_length = {}\n", short(l));
        }
        let default = crate::job::Model::default();
        for (field, value, unset) in [
            ("dr", m.dr, default.dr),
            ("temperature", m.temperature, default.temperature),
            ("line_tension", m.line_tension, default.line_tension),
        ] {
            if value != unset {
                out += &format!("{field} = {}\n", short(value));
            }
        }
        if m.initial != default.initial {
            out += "initial = \"relaxed\"\n";
        }
        out
    }
}

/// The anchors, each a state point of `base` given once, with a positive
/// target and a tolerance in (0, 1], their `p0` and `N` filled in.
fn checked_anchors(
    file_anchors: &[Anchor],
    base: &CampaignSpec,
) -> Result<Vec<Anchor>, FieldError> {
    let mut anchors = Vec::with_capacity(file_anchors.len());
    for (i, a) in file_anchors.iter().enumerate() {
        let at = |f: &str| format!("anchor[{i}].{f}");
        let p0 = given_or_the_one(a.p0, &base.grid.p0).ok_or_else(|| {
            FieldError::new(&at("p0"), "the base has several p0 values: name one")
        })?;
        let n = given_or_the_one(a.n, &base.grid.n)
            .ok_or_else(|| FieldError::new(&at("N"), "the base has several N values: name one"))?;
        if !base.grid.p0.contains(&p0) || !base.grid.v0.contains(&a.v0) || !base.grid.n.contains(&n)
        {
            return Err(FieldError::new(
                &at("v0"),
                format!(
                    "(p0 {p0}, v0 {}, N {n}) is not a state point of the base campaign '{}': add it to its grid",
                    a.v0, base.name
                ),
            ));
        }
        if !(a.target.is_finite() && a.target > 0.0) {
            return Err(FieldError::new(&at("target"), "must be a positive number"));
        }
        if !(a.rel_tol.is_finite() && a.rel_tol > 0.0 && a.rel_tol <= 1.0) {
            return Err(FieldError::new(
                &at("rel_tol"),
                "must be in (0, 1], e.g. 0.1 for 10 %",
            ));
        }
        let same = |b: &Anchor| {
            b.p0 == Some(p0) && b.v0 == a.v0 && b.n == Some(n) && b.observable == a.observable
        };
        if anchors.iter().any(same) {
            return Err(FieldError::new(
                &at("v0"),
                format!(
                    "a second {} anchor at the same state point",
                    a.observable.name()
                ),
            ));
        }
        anchors.push(Anchor {
            p0: Some(p0),
            n: Some(n),
            ..a.clone()
        });
    }
    Ok(anchors)
}

/// The knobs, each known and set by no other, with two or more distinct
/// values (sorted) that name distinct campaigns; in the order they are
/// applied.
fn checked_knobs(file_knobs: &[KnobRange]) -> Result<Vec<(Knob, Vec<f64>)>, FieldError> {
    let mut knobs: Vec<(Knob, Vec<f64>)> = Vec::new();
    for (i, k) in file_knobs.iter().enumerate() {
        let at = |f: &str| format!("knob[{i}].{f}");
        let knob = Knob::parse(&k.name).ok_or_else(|| {
            let names: Vec<&str> = Knob::ALL.iter().map(|k| k.name()).collect();
            FieldError::new(
                &at("name"),
                format!("no knob `{}`; choose from {}", k.name, names.join(", ")),
            )
        })?;
        if let Some((other, _)) = knobs
            .iter()
            .find(|(o, _)| *o == knob || o.clashes_with(knob))
        {
            return Err(FieldError::new(
                &at("name"),
                format!(
                    "`{}` sets what `{}` sets: keep one",
                    knob.name(),
                    other.name()
                ),
            ));
        }
        let mut values = k.values.clone();
        if values.iter().any(|v| !v.is_finite()) {
            return Err(FieldError::new(&at("values"), "must be finite numbers"));
        }
        if let Some(j) = (1..values.len()).find(|&j| values[..j].contains(&values[j])) {
            return Err(FieldError::new(
                &at(&format!("values[{j}]")),
                format!("{} is listed twice", values[j]),
            ));
        }
        values.sort_by(f64::total_cmp);
        // Each design point is a campaign named by its values to four
        // digits: two values that name one campaign would share it.
        if let Some(w) = values.windows(2).find(|w| short(w[0]) == short(w[1])) {
            return Err(FieldError::new(
                &at("values"),
                format!("{} and {} are the same to four significant digits, which name the design's campaigns: space them further", w[0], w[1]),
            ));
        }
        if values.len() < 2 {
            return Err(FieldError::new(
                &at("values"),
                "give at least two distinct values to fit between",
            ));
        }
        knobs.push((knob, values));
    }
    if knobs.len() > MAX_KNOBS {
        return Err(FieldError::new(
            "knob",
            format!("at most {MAX_KNOBS} knobs"),
        ));
    }
    knobs.sort_by_key(|(k, _)| *k);
    Ok(knobs)
}

/// A value the anchor names, else the base's only one.
fn given_or_the_one<T: Copy>(given: Option<T>, list: &[T]) -> Option<T> {
    match (given, list) {
        (Some(x), _) => Some(x),
        (None, [one]) => Some(*one),
        (None, _) => None,
    }
}

/// The base cut to the anchors' state points (its grid lists and its
/// `t_run` table), so the design runs nothing the fit does not use.
fn only_the_anchors(mut base: CampaignSpec, anchors: &[Anchor]) -> CampaignSpec {
    let g = &mut base.grid;
    g.p0.retain(|p| anchors.iter().any(|a| a.p0 == Some(*p)));
    g.v0.retain(|v| anchors.iter().any(|a| a.v0 == *v));
    g.n.retain(|n| anchors.iter().any(|a| a.n == Some(*n)));
    if let crate::campaign::RunLength::PerV0(table) = &mut base.run.t_run {
        table.retain(|key, _| {
            key.parse::<f64>()
                .is_ok_and(|v| anchors.iter().any(|a| a.v0 == v))
        });
    }
    base
}

/// One campaign of the design.
#[derive(Clone, Debug)]
pub struct DesignPoint {
    /// One per knob, in the calibration's order.
    pub values: Vec<f64>,
    pub spec: CampaignSpec,
}

fn design_size(knobs: &[(Knob, Vec<f64>)]) -> usize {
    knobs.iter().map(|(_, v)| v.len()).product()
}

/// A number as a label, to four significant digits.
fn short(x: f64) -> String {
    let rounded: f64 = format!("{x:.3e}").parse().unwrap_or(x);
    format!("{rounded}")
}

/// The surface's terms: the constant, each coordinate, the square of each
/// that has three values or more, and each product of two.
fn terms(value_counts: &[usize]) -> Vec<Term> {
    let d = value_counts.len();
    let mut out = vec![Term::One];
    out.extend((0..d).map(Term::Linear));
    out.extend((0..d).filter(|&k| value_counts[k] >= 3).map(Term::Square));
    for j in 0..d {
        for k in j + 1..d {
            out.push(Term::Product(j, k));
        }
    }
    out
}

#[derive(Clone, Copy, Debug)]
enum Term {
    One,
    Linear(usize),
    Square(usize),
    Product(usize, usize),
}

impl Term {
    fn at(self, u: &[f64]) -> f64 {
        match self {
            Term::One => 1.0,
            Term::Linear(k) => u[k],
            Term::Square(k) => u[k] * u[k],
            Term::Product(j, k) => u[j] * u[k],
        }
    }
}

/// One design point's measurement of one anchor's observable.
#[derive(Clone, Debug, Serialize)]
pub struct Measurement {
    pub values: Vec<f64>,
    pub value: f64,
    pub err: Option<f64>,
    /// A bound, not a value: left out of the surface.
    pub bound: bool,
}

/// The relative error a point without a seed error is given (one seed), and
/// the floor of any, so that no point weighs infinitely.
const REL_ERR_WITHOUT_SEEDS: f64 = 0.1;
const REL_ERR_FLOOR: f64 = 0.002;

/// The fitted surface of one anchor.
#[derive(Clone, Debug)]
struct Surface {
    terms: Vec<Term>,
    coef: nalgebra::DVector<f64>,
    cov: nalgebra::DMatrix<f64>,
}

impl Surface {
    fn fit(terms: Vec<Term>, points: &[(Vec<f64>, f64, f64)]) -> Result<Surface, String> {
        let (n, p) = (points.len(), terms.len());
        if n < p {
            return Err(format!(
                "{n} design points measured it (a value, not a bound), too few for the surface's {p} terms"
            ));
        }
        let mut x = nalgebra::DMatrix::zeros(n, p);
        let mut y = nalgebra::DVector::zeros(n);
        for (i, (u, ln_q, sigma)) in points.iter().enumerate() {
            for (j, t) in terms.iter().enumerate() {
                x[(i, j)] = t.at(u) / sigma;
            }
            y[i] = ln_q / sigma;
        }
        // The measured points must fix every term: a pattern of bounds can
        // leave a direction of the design unmeasured even with enough points.
        let singular = x.clone().svd(false, false).singular_values;
        let (lo, hi) = (singular.min(), singular.max());
        if lo.is_nan() || lo <= 1e-9 * hi {
            return Err("the design points that measured it (values, not bounds) do not fix the surface: a knob's measured values are too few or aligned".into());
        }
        let xtx = x.transpose() * &x;
        let inv = xtx
            .try_inverse()
            .ok_or("the surface's normal equations are singular")?;
        let coef = &inv * x.transpose() * &y;
        let resid = &y - &x * &coef;
        // A surface that misses its points by more than their errors says
        // so through a larger prediction error.
        let scale = if n > p {
            (resid.norm_squared() / (n - p) as f64).max(1.0)
        } else {
            1.0
        };
        Ok(Surface {
            terms,
            coef,
            cov: inv * scale,
        })
    }

    /// `(ln Q, its variance)` at coordinates `u`, without allocating: the
    /// search calls it some 10^5 times per anchor.
    fn predict(&self, u: &[f64]) -> (f64, f64) {
        let mut row = [0.0; MAX_TERMS];
        let p = self.terms.len();
        for (r, t) in row.iter_mut().zip(&self.terms) {
            *r = t.at(u);
        }
        let value: f64 = (0..p).map(|j| row[j] * self.coef[j]).sum();
        let var: f64 = (0..p)
            .map(|i| row[i] * (0..p).map(|j| self.cov[(i, j)] * row[j]).sum::<f64>())
            .sum();
        (value, var.max(0.0))
    }
}

/// At most this many knobs, so that the surface has at most
/// `1 + 6 + 6 + 15` terms.
pub const MAX_KNOBS: usize = 6;
const MAX_TERMS: usize = 28;

/// A knob's fitted value.
#[derive(Clone, Debug, Serialize)]
pub struct KnobFit {
    pub knob: String,
    pub best: f64,
    /// The projection of the region where chi2 is within 1 of its minimum.
    pub lo: f64,
    pub hi: f64,
    /// The region reaches the end of the knob's range: widen the design.
    pub at_edge: bool,
}

/// An anchor at the best point.
#[derive(Clone, Debug, Serialize)]
pub struct Residual {
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub observable: &'static str,
    pub target: f64,
    pub rel_tol: f64,
    /// The surface's prediction at the best point, and its relative error.
    pub predicted: Option<f64>,
    pub predicted_rel_err: Option<f64>,
    /// `predicted / target - 1`.
    pub rel_residual: Option<f64>,
    /// Why the anchor has no surface: too few measured points (values, not
    /// bounds), or points that do not fix its terms.
    pub reason: Option<String>,
}

/// What the calibration found.
#[derive(Clone, Debug, Serialize)]
pub struct Fit {
    pub knobs: Vec<KnobFit>,
    pub chi2: f64,
    /// Anchors less knobs.
    pub dof: i64,
    pub chi2_per_dof: Option<f64>,
    pub residuals: Vec<Residual>,
    /// Design points whose value was a bound, per anchor: left out.
    pub bounds_left_out: usize,
}

/// The coordinate of a knob's value: logs where every value is positive.
fn coordinate(log: bool, x: f64) -> f64 {
    if log {
        x.ln()
    } else {
        x
    }
}

fn value_of(log: bool, u: f64) -> f64 {
    if log {
        u.exp()
    } else {
        u
    }
}

/// Grid points per knob of the search: about 40 000 in all up to three
/// knobs, 11 a knob beyond (a tenth of each range: the intervals are then
/// coarse).
fn search_resolution(d: usize) -> usize {
    match d {
        1 => 2001,
        2 => 201,
        3 => 35,
        _ => 11,
    }
}

/// The fit: `measured[a]` holds anchor `a`'s measurements over the design.
/// `None` where no anchor has a surface.
pub fn fit(cal: &Calibration, measured: &[Vec<Measurement>]) -> Option<Fit> {
    let d = cal.knobs.len();
    let logs: Vec<bool> = cal
        .knobs
        .iter()
        .map(|(_, v)| v.iter().all(|&x| x > 0.0))
        .collect();
    let (surfaces, bounds_left_out) = anchor_surfaces(cal, measured, &logs);
    if surfaces.iter().all(Result::is_err) {
        return None;
    }
    let chi2_at = |u: &[f64]| -> f64 {
        cal.anchors
            .iter()
            .zip(&surfaces)
            .filter_map(|(a, s)| {
                let (y, var) = s.as_ref().ok()?.predict(u);
                Some((y - a.target.ln()).powi(2) / (a.rel_tol.powi(2) + var))
            })
            .sum()
    };
    let search = SearchGrid::over(cal, &logs);
    let grid = search.chi2_everywhere(chi2_at);
    let (best_index, chi2) = grid
        .iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, c)| (i.clone(), *c))?;
    let best_u = search.at(&best_index);
    let mut knobs = Vec::with_capacity(d);
    for k in 0..d {
        let (u_lo, u_hi, at_edge) = search.interval(&grid, chi2, k);
        knobs.push(KnobFit {
            knob: cal.knobs[k].0.name().to_string(),
            best: value_of(logs[k], best_u[k]),
            lo: value_of(logs[k], u_lo),
            hi: value_of(logs[k], u_hi),
            at_edge,
        });
    }
    let residuals = residuals(cal, &surfaces, &best_u);
    let fitted = residuals.iter().filter(|r| r.predicted.is_some()).count() as i64;
    let dof = fitted - d as i64;
    Some(Fit {
        knobs,
        chi2,
        dof,
        chi2_per_dof: (dof > 0).then(|| chi2 / dof as f64),
        residuals,
        bounds_left_out,
    })
}

/// Each anchor's surface over the knobs' coordinates (`logs`: which are
/// logs), or why it has none; and the design points left out as bounds.
fn anchor_surfaces(
    cal: &Calibration,
    measured: &[Vec<Measurement>],
    logs: &[bool],
) -> (Vec<Result<Surface, String>>, usize) {
    let d = cal.knobs.len();
    let to_u = |values: &[f64]| -> Vec<f64> {
        values
            .iter()
            .zip(logs)
            .map(|(&x, &l)| coordinate(l, x))
            .collect()
    };
    let mut bounds_left_out = 0;
    let mut surfaces = Vec::with_capacity(cal.anchors.len());
    for m in measured {
        let points: Vec<(Vec<f64>, f64, f64)> = m
            .iter()
            .filter(|p| {
                bounds_left_out += usize::from(p.bound);
                !p.bound && p.value > 0.0
            })
            .map(|p| {
                let rel = p
                    .err
                    .map_or(REL_ERR_WITHOUT_SEEDS, |e| e / p.value)
                    .max(REL_ERR_FLOOR);
                (to_u(&p.values), p.value.ln(), rel)
            })
            .collect();
        // The terms this anchor's points can fix: a knob measured at two
        // values only enters linearly, one measured at one value not at all.
        let counts: Vec<usize> = (0..d)
            .map(|k| {
                let mut seen: Vec<f64> = points.iter().map(|p| p.0[k]).collect();
                seen.sort_by(f64::total_cmp);
                seen.dedup();
                seen.len()
            })
            .collect();
        surfaces.push(match counts.iter().position(|&c| c < 2) {
            Some(k) => Err(format!(
                "measured (a value, not a bound) at fewer than two values of {}",
                cal.knobs[k].0.name()
            )),
            None => Surface::fit(terms(&counts), &points),
        });
    }
    (surfaces, bounds_left_out)
}

/// The search: a regular grid over the design's box in coordinates, `m`
/// points a knob from `lo` to `hi`.
struct SearchGrid {
    lo: Vec<f64>,
    hi: Vec<f64>,
    m: usize,
}

impl SearchGrid {
    fn over(cal: &Calibration, logs: &[bool]) -> SearchGrid {
        let lo: Vec<f64> = cal
            .knobs
            .iter()
            .zip(logs)
            .map(|((_, v), &l)| coordinate(l, v[0]))
            .collect();
        let hi: Vec<f64> = cal
            .knobs
            .iter()
            .zip(logs)
            .map(|((_, v), &l)| coordinate(l, *v.last().unwrap()))
            .collect();
        SearchGrid {
            lo,
            hi,
            m: search_resolution(cal.knobs.len()),
        }
    }

    /// The coordinates of the grid point `index`.
    fn at(&self, index: &[usize]) -> Vec<f64> {
        let (lo, hi, m) = (&self.lo, &self.hi, self.m);
        (0..lo.len())
            .map(|k| lo[k] + (hi[k] - lo[k]) * index[k] as f64 / (m - 1) as f64)
            .collect()
    }

    /// Every grid point's index and `chi2_at` it, the last knob fastest.
    fn chi2_everywhere(&self, chi2_at: impl Fn(&[f64]) -> f64) -> Vec<(Vec<usize>, f64)> {
        let (d, m) = (self.lo.len(), self.m);
        let total = m.pow(d as u32);
        let mut grid = Vec::with_capacity(total);
        let mut index = vec![0; d];
        for _ in 0..total {
            let u = self.at(&index);
            grid.push((index.clone(), chi2_at(&u)));
            for k in (0..d).rev() {
                index[k] += 1;
                if index[k] < m {
                    break;
                }
                index[k] = 0;
            }
        }
        grid
    }

    /// Knob `k`'s projection of the grid's region where chi2 is within 1
    /// of its minimum `chi2`, in coordinates, and whether it reaches the
    /// end of the knob's range.
    fn interval(&self, grid: &[(Vec<usize>, f64)], chi2: f64, k: usize) -> (f64, f64, bool) {
        let (lo, hi, m) = (&self.lo, &self.hi, self.m);
        let inside = grid
            .iter()
            .filter(|(_, c)| *c <= chi2 + 1.0)
            .map(|(i, _)| i[k]);
        let (first, last) = inside.fold((m, 0), |(a, b), i| (a.min(i), b.max(i)));
        // Half a grid step beyond the last point inside, within the box.
        let step = (hi[k] - lo[k]) / (m - 1) as f64;
        let u_lo = (lo[k] + step * (first as f64 - 0.5)).max(lo[k]);
        let u_hi = (lo[k] + step * (last as f64 + 0.5)).min(hi[k]);
        (u_lo, u_hi, first == 0 || last == m - 1)
    }
}

/// Each anchor against its surface's prediction at the best point `best_u`.
fn residuals(
    cal: &Calibration,
    surfaces: &[Result<Surface, String>],
    best_u: &[f64],
) -> Vec<Residual> {
    cal.anchors
        .iter()
        .zip(surfaces)
        .map(|(a, s)| {
            let predicted = s.as_ref().ok().map(|s| s.predict(best_u));
            Residual {
                p0: a.p0.unwrap_or_default(),
                v0: a.v0,
                n: a.n.unwrap_or_default(),
                observable: a.observable.name(),
                target: a.target,
                rel_tol: a.rel_tol,
                predicted: predicted.map(|(y, _)| y.exp()),
                predicted_rel_err: predicted.map(|(_, var)| var.sqrt()),
                rel_residual: predicted.map(|(y, _)| y.exp() / a.target - 1.0),
                reason: s.as_ref().err().cloned(),
            }
        })
        .collect()
}

/// Each anchor's measurements over the design: `tables[j]` is design point
/// `j`'s state-point table.
pub fn measurements(
    cal: &Calibration,
    design: &[DesignPoint],
    tables: &[Vec<StatePointRow>],
) -> Vec<Vec<Measurement>> {
    cal.anchors
        .iter()
        .map(|a| {
            design
                .iter()
                .zip(tables)
                .filter_map(|(point, table)| {
                    let (value, err, bound) = a.observable.of(a.state_point(table)?)?;
                    Some(Measurement {
                        values: point.values.clone(),
                        value,
                        err,
                        bound,
                    })
                })
                .collect()
        })
        .collect()
}

/// One design point at one anchor, flat, for the CSV.
#[derive(Clone, Debug, Serialize)]
pub struct DesignRow {
    pub campaign: String,
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub observable: &'static str,
    pub value: Option<f64>,
    pub err: Option<f64>,
    pub bound: bool,
    pub target: f64,
    /// The state point's flags, as codes: what to doubt in `value`.
    pub flag_codes: String,
}

pub fn design_rows(
    cal: &Calibration,
    design: &[DesignPoint],
    tables: &[Vec<StatePointRow>],
) -> Vec<DesignRow> {
    let mut out = Vec::new();
    for (point, table) in design.iter().zip(tables) {
        for a in &cal.anchors {
            let s = a.state_point(table);
            let got = s.and_then(|s| a.observable.of(s));
            out.push(DesignRow {
                campaign: point.spec.name.clone(),
                p0: a.p0.unwrap_or_default(),
                v0: a.v0,
                n: a.n.unwrap_or_default(),
                observable: a.observable.name(),
                value: got.map(|g| g.0),
                err: got.and_then(|g| g.1),
                bound: got.is_some_and(|g| g.2),
                target: a.target,
                flag_codes: s.map_or_else(String::new, |s| s.flags.codes().to_string()),
            });
        }
    }
    out
}

/// The figure: the first observable's anchors against v0^2 with their
/// tolerance, the surface at the best point, the measured curves of the
/// design points nearest to it, and the best point's own run (`check`, per
/// anchor) where it has run.
pub fn curve_plot(
    cal: &Calibration,
    fit: &Fit,
    design: &[DesignPoint],
    measured: &[Vec<Measurement>],
    check: Option<&[Vec<Measurement>]>,
) -> Plot {
    let observable = cal.anchors[0].observable;
    let name = observable.name();
    let mut plot = Plot {
        title: format!("{name} against v0², the anchors and the calibrated model"),
        x_label: "v0²".into(),
        y_label: name.into(),
        x_log: true,
        y_log: true,
        caption: format!(
            "the anchors ({name} with their tolerance), the fitted surface at the best point, and the design points nearest to it as measured (seed errors); chi2/dof {}",
            fit.chi2_per_dof.map_or("–".into(), |c| format!("{c:.2}"))
        ),
        ..Plot::default()
    };
    let of_kind: Vec<usize> = (0..cal.anchors.len())
        .filter(|&a| cal.anchors[a].observable == observable)
        .collect();
    plot.series.push(Series {
        label: "anchors (target ± tolerance)".into(),
        points: of_kind
            .iter()
            .map(|&a| {
                let x = &cal.anchors[a];
                (x.v0 * x.v0, x.target, Some(x.rel_tol * x.target))
            })
            .collect(),
        ..Series::default()
    });
    let best: Vec<String> = cal
        .knobs
        .iter()
        .zip(&fit.knobs)
        .map(|((k, _), f)| format!("{} {}", k.symbol(), short(f.best)))
        .collect();
    plot.series.push(Series {
        label: format!("surface at the best point ({})", best.join(", ")),
        points: of_kind
            .iter()
            .filter_map(|&a| {
                let r = &fit.residuals[a];
                Some((
                    r.v0 * r.v0,
                    r.predicted?,
                    r.predicted_rel_err.zip(r.predicted).map(|(e, p)| e * p),
                ))
            })
            .collect(),
        connect: true,
        fit_line: false,
    });
    for point in nearest_design_points(cal, fit, design) {
        let label: Vec<String> = cal
            .knobs
            .iter()
            .zip(&point.values)
            .map(|((k, _), x)| format!("{} {}", k.symbol(), short(*x)))
            .collect();
        let at_point = |a: usize| measured[a].iter().find(|m| m.values == point.values);
        plot.series.push(measured_series(
            cal,
            &of_kind,
            format!("measured at {}", label.join(", ")),
            at_point,
        ));
    }
    if let Some(check) = check {
        plot.series.push(measured_series(
            cal,
            &of_kind,
            "measured at the best point (its own run)".into(),
            |a| check[a].first(),
        ));
    }
    plot.inset = Some(Box::new(over_the_targets(
        cal,
        &of_kind,
        name,
        &plot.series[1..],
    )));
    plot
}

/// The three design points nearest to the best point, by distance in the
/// knobs' ranges.
fn nearest_design_points<'a>(
    cal: &Calibration,
    fit: &Fit,
    design: &'a [DesignPoint],
) -> impl Iterator<Item = &'a DesignPoint> {
    let spans: Vec<(f64, f64)> = cal
        .knobs
        .iter()
        .map(|(_, v)| (v[0], v[v.len() - 1]))
        .collect();
    let distance = |values: &[f64]| -> f64 {
        values
            .iter()
            .zip(&fit.knobs)
            .zip(&spans)
            .map(|((&x, k), (a, b))| ((x - k.best) / (b - a)).powi(2))
            .sum()
    };
    let mut order: Vec<&DesignPoint> = design.iter().collect();
    order.sort_by(|p, q| distance(&p.values).total_cmp(&distance(&q.values)));
    order.into_iter().take(3)
}

/// A measured curve over the anchors `of_kind`: `at(a)` is anchor `a`'s
/// measurement, if any (a bound is left out).
fn measured_series<'m>(
    cal: &Calibration,
    of_kind: &[usize],
    label: String,
    at: impl Fn(usize) -> Option<&'m Measurement>,
) -> Series {
    Series {
        label,
        points: of_kind
            .iter()
            .filter_map(|&a| {
                let m = at(a)?;
                let v0 = cal.anchors[a].v0;
                (!m.bound).then_some((v0 * v0, m.value, m.err))
            })
            .collect(),
        connect: true,
        fit_line: false,
    }
}

/// The inset beside the plot: every one of `curves` (the main plot's, its
/// anchors left out) over the targets of the anchors `of_kind`. The shape
/// the family misses shows there, where on the log axis it is a few pixels.
fn over_the_targets(cal: &Calibration, of_kind: &[usize], name: &str, curves: &[Series]) -> Plot {
    let target_at = |x: f64| {
        of_kind
            .iter()
            .map(|&a| &cal.anchors[a])
            .find(|a| a.v0 * a.v0 == x)
            .map(|a| (a.target, a.rel_tol))
    };
    let mut inset = Plot {
        title: format!("{name} / target"),
        x_label: "v0²".into(),
        y_label: format!("{name} / target"),
        x_log: true,
        ..Plot::default()
    };
    // The anchors at 1 with their tolerance, then every curve in the main
    // plot's order, so that each keeps its colour.
    inset.series.push(Series {
        label: "anchors (1 ± tolerance)".into(),
        points: of_kind
            .iter()
            .map(|&a| {
                let x = &cal.anchors[a];
                (x.v0 * x.v0, 1.0, Some(x.rel_tol))
            })
            .collect(),
        ..Series::default()
    });
    for series in curves {
        inset.series.push(Series {
            points: series
                .points
                .iter()
                .filter_map(|&(x, y, e)| {
                    let (t, _) = target_at(x)?;
                    Some((x, y / t, e.map(|e| e / t)))
                })
                .collect(),
            ..series.clone()
        });
    }
    inset
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::bootstrap::{generator, normal};

    /// The base of the synthetic calibrations: one state point per v0.
    fn base() -> CampaignSpec {
        crate::campaign::parse_toml(
            r#"
name = "synthetic"
[grid]
p0 = [3.78]
v0 = [0.12, 0.16, 0.2, 0.25, 0.3]
N = [256]
seeds = 4
[run]
t_run = 100
[observe]
t_lag_max = 50
"#,
        )
        .unwrap()
    }

    /// A known model: ln tau a quadratic in (ln lambda, ln l) whose
    /// coefficients differ with v0, so that the anchors fix both knobs.
    fn ln_tau(v0: f64, lambda: f64, l: f64) -> f64 {
        let (a, b) = (lambda.ln(), l.ln());
        let s = 0.2 / v0;
        3.0 + 2.0 * s.ln() * s + (0.8 + 0.3 * s) * a - 0.1 * a * a - (0.1 + 0.4 * s * s) * (b + 2.3)
            + 0.05 * b * b
            + 0.1 * a * b
    }

    fn calibration(targets: impl Fn(f64) -> f64, rel_tol: f64) -> Calibration {
        let anchors = [0.12, 0.16, 0.2, 0.25, 0.3]
            .iter()
            .map(|&v0| Anchor {
                p0: None,
                v0,
                n: None,
                observable: Observable::Tau,
                target: targets(v0),
                rel_tol,
            })
            .collect();
        let file = AnchorFile {
            base: "base.toml".into(),
            description: String::new(),
            seeds: None,
            anchor: anchors,
            knob: vec![
                KnobRange {
                    name: "lambda".into(),
                    values: vec![0.5, 0.7, 1.0, 1.4],
                },
                KnobRange {
                    name: "t1_threshold".into(),
                    values: vec![0.04, 0.07, 0.1, 0.15],
                },
            ],
        };
        Calibration::new(file, base()).unwrap()
    }

    /// The design measured with Gaussian relative noise `noise` (0: exact).
    fn measure(cal: &Calibration, noise: f64, label: &str) -> Vec<Vec<Measurement>> {
        let mut rng = generator(label);
        let design = cal.design();
        cal.anchors
            .iter()
            .map(|a| {
                design
                    .iter()
                    .map(|p| {
                        let exact = ln_tau(a.v0, p.values[0], p.values[1]);
                        let value = (exact + noise * normal(&mut rng)).exp();
                        Measurement {
                            values: p.values.clone(),
                            value,
                            err: Some(noise.max(0.01) * value),
                            bound: false,
                        }
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn the_design_is_every_combination_and_each_campaign_carries_its_knobs() {
        let cal = calibration(|_| 100.0, 0.1);
        let design = cal.design();
        assert_eq!(design.len(), 16);
        let p = &design[6];
        assert_eq!(p.values, vec![0.7, 0.1]);
        assert_eq!(p.spec.model.lambda_a, 0.7);
        assert_eq!(p.spec.model.lambda_p, 0.7);
        assert_eq!(p.spec.model.t1_threshold, 0.1);
        assert_eq!(p.spec.name, "synthetic-lambda-0.7-t1_threshold-0.1");
        let names: std::collections::BTreeSet<_> =
            design.iter().map(|p| p.spec.name.clone()).collect();
        assert_eq!(names.len(), 16, "every campaign has its own name");
        assert!(cal
            .model_block(&[0.7, 0.1])
            .contains("lambda_p = 0.7\nt1_threshold = 0.1\n"));
    }

    #[test]
    fn anchors_outside_the_base_and_clashing_knobs_are_refused_by_field() {
        let mut file = AnchorFile {
            base: "b".into(),
            description: String::new(),
            seeds: Some(2),
            anchor: vec![Anchor {
                p0: None,
                v0: 0.5,
                n: None,
                observable: Observable::Tau,
                target: 10.0,
                rel_tol: 0.1,
            }],
            knob: vec![KnobRange {
                name: "lambda".into(),
                values: vec![0.5, 1.0],
            }],
        };
        let e = Calibration::new(file.clone(), base()).unwrap_err();
        assert_eq!(e.field, "anchor[0].v0", "{e}");
        file.anchor[0].v0 = 0.2;
        // The file's seeds, not the base's four, in every design point.
        let design = Calibration::new(file.clone(), base()).unwrap().design();
        assert!(design.iter().all(|p| p.spec.grid.seeds.count() == 2));
        file.knob.push(KnobRange {
            name: "lambda_a".into(),
            values: vec![0.5, 1.0],
        });
        let e = Calibration::new(file.clone(), base()).unwrap_err();
        assert_eq!(e.field, "knob[1].name", "{e}");
        file.knob[1] = KnobRange {
            name: "t1_threshold".into(),
            values: vec![0.1, 0.1],
        };
        let e = Calibration::new(file.clone(), base()).unwrap_err();
        assert_eq!(e.field, "knob[1].values[1]", "{e}");
        // Two values that would name one campaign.
        file.knob[1].values = vec![0.1, 0.100001];
        let e = Calibration::new(file.clone(), base()).unwrap_err();
        assert_eq!(e.field, "knob[1].values", "{e}");
        assert!(e.message.contains("four significant digits"), "{e}");
        // One anchor cannot fix two knobs.
        file.knob[1].values = vec![0.05, 0.1];
        let e = Calibration::new(file.clone(), base()).unwrap_err();
        assert_eq!(e.field, "anchor", "{e}");
        // The design runs the anchors' state points only, with the file's
        // seeds; the check, the base's own.
        file.knob.pop();
        let cal = Calibration::new(file, base()).unwrap();
        let point = cal.point(vec![0.5]);
        assert_eq!(point.spec.grid.v0, vec![0.2]);
        assert_eq!(point.spec.grid.seeds.count(), 2);
        let check = cal.check(vec![0.5]);
        assert_eq!(check.spec.grid.v0, vec![0.2]);
        assert_eq!(check.spec.grid.seeds.count(), 4);
        assert_ne!(check.spec.name, point.spec.name);
    }

    #[test]
    fn an_anchor_whose_points_are_bounds_along_a_knob_gets_no_surface_and_says_why() {
        let cal = calibration(|v0| ln_tau(v0, 0.83, 0.062).exp(), 0.05);
        let mut measured = measure(&cal, 0.0, "exact");
        // The slowest anchor measured at one threshold only: the others are
        // bounds (Fs never fell).
        for m in &mut measured[0] {
            m.bound = m.values[1] != 0.15;
        }
        let fit = fit(&cal, &measured).unwrap();
        let r = &fit.residuals[0];
        assert!(r.predicted.is_none(), "{r:?}");
        assert!(
            r.reason.as_deref().unwrap().contains("t1_threshold"),
            "{r:?}"
        );
        assert_eq!(
            fit.dof,
            4 - 2,
            "an anchor without a surface is no degree of freedom"
        );
    }

    #[test]
    fn anchors_made_at_a_known_setting_give_it_back_from_exact_data() {
        let (lambda, l) = (0.83, 0.062);
        let cal = calibration(|v0| ln_tau(v0, lambda, l).exp(), 0.05);
        let fit = fit(&cal, &measure(&cal, 0.0, "exact")).unwrap();
        assert!(fit.chi2 < 1e-3, "{fit:?}");
        assert_eq!(fit.dof, 3);
        for (k, truth) in fit.knobs.iter().zip([lambda, l]) {
            // To the search grid's step (1/200 of the range in logs).
            assert!((k.best / truth - 1.0).abs() < 0.01, "{k:?} against {truth}");
            assert!(k.lo <= truth && truth <= k.hi, "{k:?} against {truth}");
            assert!(!k.at_edge);
        }
        for r in &fit.residuals {
            assert!(r.rel_residual.unwrap().abs() < 0.01, "{r:?}");
        }
        // The figure's inset holds the surface over the targets: 1.
        let design = cal.design();
        let plot = curve_plot(&cal, &fit, &design, &measure(&cal, 0.0, "exact"), None);
        let inset = plot.inset.expect("the ratio inset");
        let surface = inset
            .series
            .iter()
            .find(|s| s.label.starts_with("surface"))
            .unwrap();
        assert_eq!(surface.points.len(), 5);
        for &(_, y, _) in &surface.points {
            assert!((y - 1.0).abs() < 0.01, "{y}");
        }
    }

    #[test]
    fn the_intervals_cover_the_true_setting_about_as_often_as_one_sigma_claims() {
        // Noisy design and targets drawn about the truth with their stated
        // tolerance: the chi2 + 1 region's projection is a 68 % interval.
        let (lambda, l) = (0.83, 0.062);
        let trials = 120;
        let mut covered = [0usize; 2];
        let mut rng = generator("targets");
        for trial in 0..trials {
            let draws: Vec<f64> = (0..5).map(|_| normal(&mut rng)).collect();
            let v0s = [0.12, 0.16, 0.2, 0.25, 0.3];
            let cal = calibration(
                |v0| {
                    let i = v0s.iter().position(|&x| x == v0).unwrap();
                    (ln_tau(v0, lambda, l) + 0.05 * draws[i]).exp()
                },
                0.05,
            );
            let fit = fit(&cal, &measure(&cal, 0.02, &format!("design {trial}"))).unwrap();
            for (k, (f, truth)) in fit.knobs.iter().zip([lambda, l]).enumerate() {
                covered[k] += usize::from(f.lo <= truth && truth <= f.hi);
            }
        }
        for c in covered {
            let rate = c as f64 / trials as f64;
            assert!(
                (0.55..=0.85).contains(&rate),
                "coverage {rate} of a 68 % interval"
            );
        }
    }

    #[test]
    fn a_target_the_family_cannot_reach_shows_in_chi2_per_dof() {
        // The curve's shape changed: tau(0.12) three times what any
        // setting gives together with the others.
        let (lambda, l) = (0.83, 0.062);
        let cal = calibration(
            |v0| ln_tau(v0, lambda, l).exp() * if v0 == 0.12 { 3.0 } else { 1.0 },
            0.05,
        );
        let fit = fit(&cal, &measure(&cal, 0.0, "exact")).unwrap();
        assert!(fit.chi2_per_dof.unwrap() > 5.0, "{fit:?}");
    }

    #[test]
    fn bounds_are_left_out_of_the_surface_and_counted() {
        let cal = calibration(|v0| ln_tau(v0, 0.83, 0.062).exp(), 0.05);
        let mut measured = measure(&cal, 0.0, "exact");
        measured[0][15].bound = true;
        let fit = fit(&cal, &measured).unwrap();
        assert_eq!(fit.bounds_left_out, 1);
        assert!(fit.chi2 < 1e-3);
    }
}
