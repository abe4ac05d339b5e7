//! Everything across the state points of one p0 (docs/model.md §4): the two
//! collapses (xi_d from chi4_peak, xi_s from tau), the mode-coupling power
//! laws, `z` and `xi_s / xi_d`.
//!
//! **Errors: one bootstrap over seeds with a full refit.** Every state point
//! carries the replicas of its seed bootstrap ([`Replicas`]); resample `r`
//! of every state point together is one resampled campaign, on which both
//! collapses are refitted from their normal start and then every power law,
//! `z` and the length ratio. The spread over resamples is each number's
//! error. The weights of every fit stay those of the full data.
//!
//! **What is left out, and why.** A state point with fewer than two seeds
//! has no error bar; a tau that is a lower bound or a chi4 peak at the
//! longest lag is not a value. Such points are left out of the collapses and
//! fits, and each row lists what it dropped with the reason; the same holds
//! for the fit window of the campaign's `[analysis]` section.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use super::beta::{beta_regime, BetaRegime};
use super::bootstrap::{central_interval, std_dev};
use super::collapse::{self, Collapse, CurvePoint, Estimate, COLLAPSE_RESAMPLES};
use super::flags::{FlagCodes, FlagKind, Flags};
use super::linefit::weighted_line;
use super::powerlaw::{self, FitPoint};
use super::state_point::{Curves, Replicas, StatePointRow};
use crate::num::Num;

/// The `[analysis]` section of a campaign: where the power laws are fitted.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AnalysisSettings {
    /// Fit the power laws only where tau is at least this (mode-coupling
    /// power laws hold near vc, not deep in the fluid).
    pub fit_tau_min: Option<f64>,
    /// Fit the power laws only at v0 up to this.
    pub fit_v0_max: Option<f64>,
    /// The N of the fixed-size fits [default: the largest N measured at
    /// every v0 of the p0].
    pub fit_n: Option<usize>,
}

impl AnalysisSettings {
    /// The window, as the fit rows print it.
    fn window(&self) -> String {
        let mut parts = Vec::new();
        if let Some(t) = self.fit_tau_min {
            parts.push(format!("tau >= {t}"));
        }
        if let Some(v) = self.fit_v0_max {
            parts.push(format!("v0 <= {v}"));
        }
        parts.join(", ")
    }
}

/// What a fit or table row is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    Tau,
    Chi4Peak,
    XiD,
    DEff,
}

impl Quantity {
    pub const ALL: [Quantity; 4] = [
        Quantity::Tau,
        Quantity::Chi4Peak,
        Quantity::XiD,
        Quantity::DEff,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Quantity::Tau => "tau",
            Quantity::Chi4Peak => "chi4_peak",
            Quantity::XiD => "xi_d",
            Quantity::DEff => "d_eff",
        }
    }

    pub fn parse(name: &str) -> Option<Quantity> {
        Quantity::ALL.into_iter().find(|q| q.name() == name)
    }

    /// The exponent's name and the sign that turns `p` of
    /// `(v0^2 - vc^2)^p` into it (docs/model.md §4).
    pub fn exponent(self) -> (&'static str, f64) {
        match self {
            Quantity::Tau => ("gamma", -1.0),
            Quantity::Chi4Peak => ("delta", -1.0),
            Quantity::XiD => ("nu", -1.0),
            Quantity::DEff => ("gamma_prime", 1.0),
        }
    }
}

/// A point left out of a fit or collapse.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Dropped {
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: Option<usize>,
    pub reason: String,
}

impl std::fmt::Display for Dropped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.n {
            Some(n) => write!(f, "v0 = {}, N = {n}: {}", self.v0, self.reason),
            None => write!(f, "v0 = {}: {}", self.v0, self.reason),
        }
    }
}

/// A length row: per `(p0, v0)`.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct LengthRow {
    pub p0: f64,
    pub v0: f64,
    pub xi_d: Option<f64>,
    pub xi_d_err: Option<f64>,
    pub chi4_inf: Option<f64>,
    pub chi4_inf_err: Option<f64>,
    pub xi_s: Option<f64>,
    pub xi_s_err: Option<f64>,
    pub tau_inf: Option<f64>,
    pub tau_inf_err: Option<f64>,
    /// `xi_s / xi_d`, both pinned to 1 at `reference_v0`.
    pub xi_ratio: Option<f64>,
    /// Half the central 68 % interval of the resampled ratios: a ratio has a
    /// long tail (a replica with `xi_d` near zero), which a standard
    /// deviation would let inflate the error.
    pub xi_ratio_err: Option<f64>,
    /// That interval's ends, the 16th and 84th percentiles.
    pub xi_ratio_lo: Option<f64>,
    pub xi_ratio_hi: Option<f64>,
    /// Where both lengths are 1.
    pub reference_v0: Option<f64>,
    /// Houdayer–Hartmann `S` of the chi4 collapse of this p0.
    pub collapse_quality: Option<f64>,
    /// `S` of the tau collapse of this p0.
    pub collapse_quality_s: Option<f64>,
    pub flags: Flags,
    /// The kinds of `flags`, as codes (set where the table is served).
    pub flag_codes: FlagCodes,
}

/// One power-law fit, or why there is none.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct FitRow {
    pub p0: f64,
    pub quantity: Quantity,
    /// gamma, delta, nu, gamma_prime.
    pub exponent_name: &'static str,
    /// The exponent as docs/model.md §4 names it (`-p` for the divergent ones).
    pub exponent: Option<f64>,
    pub exponent_err: Option<f64>,
    pub vc: Option<f64>,
    pub vc_err: Option<f64>,
    pub amplitude: Option<f64>,
    pub amplitude_err: Option<f64>,
    pub chi2: Option<f64>,
    pub dof: Option<usize>,
    pub chi2_dof: Option<f64>,
    /// The errors were multiplied by this (`sqrt(chi2/dof)` when above 1).
    pub error_scale: Option<f64>,
    /// The v0 where the fitted tau is 10^3 (tau only).
    pub v_g: Option<f64>,
    /// Its error: the spread of the refits' v_g, scaled as the others.
    pub v_g_err: Option<f64>,
    /// Where the values come from: `collapse plateau`, `N = 256`, `chi4 collapse`.
    pub source: String,
    /// The campaign's fit window (empty: every point).
    pub window: String,
    pub points: Vec<FitPoint>,
    pub dropped: Vec<Dropped>,
    pub flags: Flags,
    /// The kinds of `flags`, as codes (set where the table is served).
    pub flag_codes: FlagCodes,
    /// Why there is no fit, when there is none.
    pub note: Option<String>,
}

/// `z` of one p0 from `xi_d ~ tau_inf^(1/z)`.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct DynamicExponent {
    pub p0: f64,
    /// Null where there is no estimate; without `z_err` where the estimate
    /// is undetermined (see `flags`).
    pub z: Option<f64>,
    pub z_err: Option<f64>,
    pub points: usize,
    pub note: Option<String>,
    /// The faults of the collapses and lengths it is made from, and its own.
    pub flags: Flags,
    /// The kinds of `flags`, as codes (set where the table is served).
    pub flag_codes: FlagCodes,
}

/// Everything across the state points of one p0.
#[derive(Clone, Debug, PartialEq)]
pub struct P0Analysis {
    pub p0: f64,
    /// The N of the fixed-size fits: `[analysis] fit_n`, else the largest N
    /// measured at every v0 (the figures at one N use it too).
    pub fixed_n: Option<usize>,
    pub chi4_collapse: Result<Collapse, String>,
    pub tau_collapse: Result<Collapse, String>,
    pub lengths: Vec<LengthRow>,
    pub fits: Vec<FitRow>,
    pub z: DynamicExponent,
    /// The beta regime at the largest N of each v0.
    pub beta: Vec<(f64, Option<BetaRegime>)>,
}

/// One state point as this analysis reads it.
#[derive(Clone, Copy)]
pub struct StatePoint<'a> {
    pub summary: &'a StatePointRow,
    pub curves: &'a Curves,
    pub replicas: &'a Replicas,
}

/// The value and error of a measured quantity, or why it has none.
fn measured(s: &StatePointRow, q: Quantity) -> Result<(f64, f64), String> {
    if s.seeds < 2 {
        return Err("one seed: no error bar".into());
    }
    let (value, error) = match q {
        Quantity::Tau if s.tau_is_lower_bound => return Err("tau is a lower bound".into()),
        Quantity::Tau => (s.tau, s.tau_err),
        Quantity::Chi4Peak if s.chi4_peak_at_edge => {
            return Err("chi4 peaks at the longest lag".into())
        }
        Quantity::Chi4Peak => (s.chi4_peak, s.chi4_peak_err),
        Quantity::DEff => (s.d_eff, s.d_eff_err),
        Quantity::XiD => unreachable!("xi_d is not measured at a state point"),
    };
    let Some(value) = value.filter(|v| *v > 0.0 && v.is_finite()) else {
        return Err(match q {
            Quantity::DEff => "MSD not diffusive: no D_eff".into(),
            _ => format!("no {}", q.name()),
        });
    };
    match error {
        Some(e) if e > 0.0 && e.is_finite() => Ok((value, e)),
        _ => Err("no error bar".into()),
    }
}

fn replica(r: &Replicas, q: Quantity, k: usize) -> f64 {
    let values = match q {
        Quantity::Tau => &r.tau,
        Quantity::Chi4Peak => &r.chi4_peak,
        Quantity::DEff => &r.d_eff,
        Quantity::XiD => unreachable!("xi_d has no state-point replicas"),
    };
    values.get(k).copied().unwrap_or(f64::NAN)
}

fn usable(x: f64) -> Option<f64> {
    (x > 0.0 && x.is_finite()).then_some(x)
}

/// A collapse with the refits of every resample (`None` where a resample
/// could not be fitted).
struct CollapseRun {
    result: Result<Collapse, String>,
    replicas: Vec<Option<Estimate>>,
    /// The doubts of the state points it collapses.
    inputs: Flags,
}

impl CollapseRun {
    fn ok(&self) -> Option<&Collapse> {
        self.result.as_ref().ok()
    }
}

/// The state points a collapse of `q` uses (the others say why in their
/// own flags).
fn collapse_points(sps: &[StatePoint], q: Quantity) -> Vec<(usize, CurvePoint)> {
    sps.iter()
        .enumerate()
        .filter_map(|(k, sp)| {
            let s = sp.summary;
            let (value, error) = measured(s, q).ok()?;
            Some((
                k,
                CurvePoint {
                    v0: s.v0,
                    n: s.n,
                    value,
                    error,
                },
            ))
        })
        .collect()
}

/// The v0 with at least two usable N.
fn curve_v0s(used: &[(usize, CurvePoint)]) -> BTreeSet<Num> {
    let mut count: BTreeMap<Num, usize> = BTreeMap::new();
    for (_, p) in used {
        *count.entry(Num(p.v0)).or_default() += 1;
    }
    count
        .into_iter()
        .filter(|(_, c)| *c >= 2)
        .map(|(v, _)| v)
        .collect()
}

fn run_collapse(
    sps: &[StatePoint],
    used: &[(usize, CurvePoint)],
    q: Quantity,
    reference: Option<f64>,
    resamples: usize,
) -> CollapseRun {
    let points: Vec<CurvePoint> = used.iter().map(|(_, p)| *p).collect();
    let (result, replicas) = collapse::with_replicas(&points, reference, resamples, |r, k| {
        replica(sps[used[k].0].replicas, q, r)
    });
    // A state point's flags about another observable are not this one's.
    let own: Vec<(String, Flags)> = used
        .iter()
        .map(|(k, p)| {
            let flags = sps[*k]
                .summary
                .flags
                .retained(|f| !about_another_quantity(q, f.kind));
            (format!("v0 = {}, N = {}", p.v0, p.n), flags)
        })
        .collect();
    let mut inputs = Flags::default();
    inputs.extend_from_inputs(own.iter().map(|(what, f)| (what.clone(), f)));
    CollapseRun {
        result: result.map_err(|e| e.to_string()),
        replicas,
        inputs,
    }
}

/// Whether a state point's flag is about another observable than `q`
/// (tau's lower bound is no doubt on its chi4 peak, and the reverse).
fn about_another_quantity(q: Quantity, k: FlagKind) -> bool {
    match k {
        FlagKind::LowerBound => q != Quantity::Tau,
        FlagKind::PeakAtEdge | FlagKind::FewOrigins => q != Quantity::Chi4Peak,
        _ => false,
    }
}

/// The points of one power-law fit, with their values in every resample.
struct Series {
    source: String,
    points: Vec<FitPoint>,
    /// `[resample][point]`
    replicas: Vec<Vec<f64>>,
    dropped: Vec<Dropped>,
    note: Option<String>,
    /// The doubts of what every point is made from (the collapse's).
    common: Flags,
    /// Each point's own doubts, named, beside `points` (the window drops
    /// them with their points).
    point_flags: Vec<(String, Flags)>,
}

impl Series {
    fn new(source: String, resamples: usize) -> Self {
        Series {
            source,
            points: Vec::new(),
            replicas: vec![Vec::new(); resamples],
            dropped: Vec::new(),
            note: None,
            common: Flags::default(),
            point_flags: Vec::new(),
        }
    }

    /// The doubts of what the fit is made from: those of every point and
    /// those of each point still in it, one line per kind.
    fn inputs(&self) -> Flags {
        let mut inputs = self.common.clone();
        inputs.extend_from_inputs(self.point_flags.iter().map(|(what, f)| (what.clone(), f)));
        inputs
    }

    fn push(&mut self, point: FitPoint, flags: (String, Flags), replica: impl Fn(usize) -> f64) {
        self.points.push(point);
        self.point_flags.push(flags);
        for (r, values) in self.replicas.iter_mut().enumerate() {
            values.push(replica(r));
        }
    }

    fn drop(&mut self, v0: f64, n: Option<usize>, reason: impl Into<String>) {
        self.dropped.push(Dropped {
            v0,
            n,
            reason: reason.into(),
        });
    }

    /// Moves the points outside the campaign's window to `dropped`.
    fn window(&mut self, settings: &AnalysisSettings, tau_at: impl Fn(f64) -> Option<f64>) {
        let mut keep = Vec::new();
        for (k, p) in self.points.iter().enumerate() {
            let mut reason = None;
            if let Some(max) = settings.fit_v0_max {
                if p.v0 > max {
                    reason = Some(format!("outside the fit window: v0 > fit_v0_max = {max}"));
                }
            }
            if let (None, Some(min)) = (&reason, settings.fit_tau_min) {
                match tau_at(p.v0) {
                    Some(t) if t >= min => {}
                    Some(t) => {
                        reason = Some(format!(
                            "outside the fit window: tau = {t:.3} < fit_tau_min = {min}"
                        ))
                    }
                    None => {
                        reason = Some(
                            "outside the fit window: no tau to compare (none measured, or only a lower bound)"
                                .into(),
                        )
                    }
                }
            }
            match reason {
                Some(reason) => self.dropped.push(Dropped {
                    v0: p.v0,
                    n: None,
                    reason,
                }),
                None => keep.push(k),
            }
        }
        self.points = keep.iter().map(|&k| self.points[k]).collect();
        self.point_flags = keep.iter().map(|&k| self.point_flags[k].clone()).collect();
        for values in self.replicas.iter_mut() {
            *values = keep.iter().map(|&k| values[k]).collect();
        }
    }
}

fn fit_row(p0: f64, quantity: Quantity, settings: &AnalysisSettings, series: Series) -> FitRow {
    let (exponent_name, sign) = quantity.exponent();
    let inputs = series.inputs();
    let mut row = FitRow {
        p0,
        quantity,
        exponent_name,
        exponent: None,
        exponent_err: None,
        vc: None,
        vc_err: None,
        amplitude: None,
        amplitude_err: None,
        chi2: None,
        dof: None,
        chi2_dof: None,
        error_scale: None,
        v_g: None,
        v_g_err: None,
        source: series.source,
        window: settings.window(),
        points: series.points,
        dropped: series.dropped,
        flags: Flags::default(),
        flag_codes: FlagCodes::default(),
        note: series.note,
    };
    if row.note.is_some() {
        return row;
    }
    let central = match powerlaw::estimate(&row.points) {
        Ok(c) => c,
        Err(e) => {
            row.note = Some(e.to_string());
            return row;
        }
    };
    let replicas: Vec<powerlaw::Estimate> = series
        .replicas
        .iter()
        .filter_map(|values| {
            let resampled: Vec<FitPoint> = row
                .points
                .iter()
                .zip(values)
                .filter_map(|(p, &v)| {
                    let value = usable(v)?;
                    Some(FitPoint {
                        value,
                        error: p.error / p.value * value,
                        ..*p
                    })
                })
                .collect();
            // A resample that lost a point is a different fit: skip it.
            (resampled.len() == row.points.len())
                .then(|| powerlaw::estimate(&resampled).ok())
                .flatten()
        })
        .collect();
    let f = powerlaw::summarise(&row.points, &central, &replicas);
    row.exponent = Some(sign * f.exponent);
    row.exponent_err = f.exponent_err;
    row.vc = Some(f.vc);
    row.vc_err = f.vc_err;
    row.amplitude = Some(f.amplitude);
    row.amplitude_err = f.amplitude_err;
    row.chi2 = Some(f.chi2);
    row.dof = Some(f.dof);
    row.chi2_dof = f.chi2_dof;
    row.error_scale = Some(f.error_scale);
    row.v_g = (quantity == Quantity::Tau)
        .then(|| f.v0_where(1e3))
        .flatten();
    row.flags = f.flags;
    if row.v_g.is_some() {
        let v_gs: Vec<f64> = replicas.iter().filter_map(|e| e.v0_where(1e3)).collect();
        row.v_g_err = (v_gs.len() == replicas.len())
            .then(|| std_dev(&v_gs))
            .flatten()
            .map(|e| e * f.error_scale);
        if row.v_g_err.is_none() {
            row.flags.push(
                FlagKind::PoorlyFixed,
                format!(
                    "v_g has no error: {} of {} refits reach no tau of 10^3",
                    replicas.len() - v_gs.len(),
                    replicas.len()
                ),
            );
        }
    }
    let largest = row.points.iter().map(|p| p.value).fold(0.0, f64::max);
    if row.v_g.is_some() && largest < 1e3 {
        row.flags.push(
            FlagKind::Extrapolated,
            format!("v_g extrapolated: the largest tau fitted is {largest:.3e} < 10^3"),
        );
    }
    if !row.dropped.is_empty() {
        row.flags.push(
            FlagKind::LeftOut,
            format!("{} point(s) left out (see dropped)", row.dropped.len()),
        );
    }
    // What its points carry is the fit's too; a fault among them, or an
    // exponent its errors cannot tell from zero, leaves every number of
    // the row without an error.
    row.flags.extend_prefixed(&inputs, "");
    let exponent = row.exponent.expect("set above");
    if let Some(why) = undetermined(exponent, row.exponent_err, inputs.has_fault()) {
        row.exponent_err = None;
        row.vc_err = None;
        row.amplitude_err = None;
        row.v_g_err = None;
        row.flags
            .push(FlagKind::PoorlyFixed, format!("undetermined: {why}"));
    }
    row
}

/// The N of the fixed-size fits: the setting, else the largest N measured
/// at every v0.
fn fixed_n(sps: &[StatePoint], v0s: &[f64], settings: &AnalysisSettings) -> Option<usize> {
    if settings.fit_n.is_some() {
        return settings.fit_n;
    }
    let sizes: BTreeSet<usize> = sps.iter().map(|sp| sp.summary.n).collect();
    sizes.into_iter().rev().find(|&n| {
        v0s.iter().all(|&v0| {
            sps.iter()
                .any(|sp| sp.summary.v0 == v0 && sp.summary.n == n)
        })
    })
}

/// The state point at the largest N of each v0.
pub fn largest_n_per_v0<'a, T>(
    items: impl IntoIterator<Item = (f64, usize, &'a T)>,
) -> BTreeMap<Num, (usize, &'a T)> {
    let mut largest: BTreeMap<Num, (usize, &'a T)> = BTreeMap::new();
    for (v0, n, item) in items {
        let e = largest.entry(Num(v0)).or_insert((n, item));
        if n > e.0 {
            *e = (n, item);
        }
    }
    largest
}

fn fixed_n_series(
    sps: &[StatePoint],
    v0s: &[f64],
    n: Option<usize>,
    q: Quantity,
    resamples: usize,
) -> Series {
    let Some(n) = n else {
        let mut s = Series::new("fixed N".into(), resamples);
        s.note = Some("no N is measured at every v0: set [analysis] fit_n".into());
        return s;
    };
    let mut series = Series::new(format!("N = {n}"), resamples);
    for &v0 in v0s {
        let Some(sp) = sps
            .iter()
            .find(|sp| sp.summary.v0 == v0 && sp.summary.n == n)
        else {
            series.drop(v0, Some(n), "no state point at this N");
            continue;
        };
        match measured(sp.summary, q) {
            Ok((value, error)) => {
                // A state point's flags about another observable are not this fit's.
                let own = sp
                    .summary
                    .flags
                    .retained(|f| !about_another_quantity(q, f.kind));
                series.push(
                    FitPoint { v0, value, error },
                    (format!("v0 = {v0}, N = {n}"), own),
                    |r| replica(sp.replicas, q, r),
                );
            }
            Err(reason) => series.drop(v0, Some(n), reason),
        }
    }
    series
}

/// The plateaus (or, for xi, the lengths) of a collapse, per v0.
fn collapse_series(run: &CollapseRun, v0s: &[f64], lengths: bool, resamples: usize) -> Series {
    let source = if lengths {
        "chi4 collapse"
    } else {
        "collapse plateau"
    };
    let mut series = Series::new(source.into(), resamples);
    let c = match &run.result {
        Ok(c) => c,
        Err(e) => {
            series.note = Some(format!("no collapse: {e}"));
            return series;
        }
    };
    series.common = run.inputs.clone();
    series.common.extend_prefixed(&c.flags, "collapse: ");
    // A length's flags are about its xi or its plateau: each series takes
    // those of what it fits.
    let word = if lengths { "xi" } else { "plateau" };
    // The reference's xi is 1 by definition; in the fit of its power law it
    // weighs as much as the best-measured other length.
    let best_relative = c
        .points
        .iter()
        .filter(|l| l.v0 != c.reference_v0)
        .filter_map(|l| l.xi_err.map(|e| e / l.xi))
        .filter(|e| *e > 0.0)
        .fold(f64::INFINITY, f64::min);
    for &v0 in v0s {
        let Some(l) = c.points.iter().find(|l| l.v0 == v0) else {
            series.drop(v0, None, "not in the collapse (fewer than two usable N)");
            continue;
        };
        let (value, error) = if lengths {
            let relative = if v0 == c.reference_v0 {
                best_relative
            } else {
                l.xi_err.map_or(f64::NAN, |e| e / l.xi)
            };
            (l.xi, relative * l.xi)
        } else {
            (l.plateau, l.plateau_err.unwrap_or(f64::NAN))
        };
        if !(error > 0.0 && error.is_finite()) {
            series.drop(v0, None, "no error from the collapse bootstrap");
            continue;
        }
        let own = l.flags.retained(|f| f.text.starts_with(word));
        series.push(
            FitPoint { v0, value, error },
            (format!("{word} at v0 = {v0}"), own),
            |r| {
                run.replicas
                    .get(r)
                    .and_then(|e| e.as_ref())
                    .and_then(|e| e.at(v0))
                    .map_or(f64::NAN, |(xi, plateau)| if lengths { xi } else { plateau })
            },
        );
    }
    series
}

/// `z` from the weighted line of `ln xi_d` against `ln tau_inf`.
fn dynamic_exponent(p0: f64, d: &CollapseRun, s: &CollapseRun) -> DynamicExponent {
    let none = |note: &str| DynamicExponent {
        p0,
        z: None,
        z_err: None,
        points: 0,
        note: Some(note.into()),
        flags: Flags::default(),
        flag_codes: FlagCodes::default(),
    };
    let (Some(dc), Some(sc)) = (d.ok(), s.ok()) else {
        return none("needs both collapses");
    };
    if dc.reference_v0 != sc.reference_v0 {
        return none("the collapses have no common reference v0");
    }
    let v0s: Vec<f64> = dc
        .points
        .iter()
        .map(|l| l.v0)
        .filter(|v0| sc.points.iter().any(|t| t.v0 == *v0))
        .collect();
    if v0s.len() < 2 {
        return none("needs two v0 in both collapses");
    }
    let xi_series = collapse_series(d, &v0s, true, 0);
    let weights: Vec<f64> = xi_series
        .points
        .iter()
        .map(|p| (p.value / p.error).powi(2))
        .collect();
    let used: Vec<f64> = xi_series.points.iter().map(|p| p.v0).collect();
    if used.len() < 2 {
        return none("needs two lengths with errors");
    }
    let slope = |pairs: &[(f64, f64)]| {
        let u: Vec<f64> = pairs.iter().map(|p| p.0.ln()).collect();
        let y: Vec<f64> = pairs.iter().map(|p| p.1.ln()).collect();
        weighted_line(&u, &y, &weights).slope
    };
    let central: Vec<(f64, f64)> = used
        .iter()
        .map(|&v0| {
            let tau = sc
                .points
                .iter()
                .find(|t| t.v0 == v0)
                .map_or(f64::NAN, |t| t.plateau);
            let xi = dc
                .points
                .iter()
                .find(|l| l.v0 == v0)
                .map_or(f64::NAN, |l| l.xi);
            (tau, xi)
        })
        .collect();
    let zs: Vec<f64> = d
        .replicas
        .iter()
        .zip(&s.replicas)
        .filter_map(|(de, se)| {
            let (de, se) = (de.as_ref()?, se.as_ref()?);
            let pairs: Option<Vec<(f64, f64)>> = used
                .iter()
                .map(|&v0| Some((se.at(v0)?.1, de.at(v0)?.0)))
                .collect();
            Some(1.0 / slope(&pairs?))
        })
        .collect();
    // Its inputs' doubts are its own: the collapses' faults, and those of
    // the lengths it is a line through.
    let mut flags = Flags::default();
    for ((c, run), what) in [((dc, d), "chi4"), ((sc, s), "tau")] {
        flags.extend_prefixed(&run.inputs, &format!("{what} collapse: "));
        flags.extend_prefixed(&c.flags, &format!("{what} collapse: "));
        for l in c.points.iter().filter(|l| used.contains(&l.v0)) {
            flags.extend_prefixed(&l.flags, &format!("{what} collapse at v0 = {}: ", l.v0));
        }
    }
    let z = 1.0 / slope(&central);
    let mut z_err = central_interval(&zs).map(|(lo, hi)| 0.5 * (hi - lo));
    undetermined_exponent(z, &mut z_err, used.len(), &mut flags);
    DynamicExponent {
        p0,
        z: Some(z),
        z_err,
        points: used.len(),
        note: None,
        flags,
        flag_codes: FlagCodes::default(),
    }
}

/// `z`'s use of the one rule ([`undetermined`]): from two points it is a
/// line with no test of the power law (flagged, no degree of freedom), and
/// the faults already in `flags` are its inputs'.
pub fn undetermined_exponent(
    value: f64,
    error: &mut Option<f64>,
    points: usize,
    flags: &mut Flags,
) {
    let faulty_inputs = flags.has_fault();
    if points <= 2 {
        flags.push(
            FlagKind::NoDof,
            format!("from {points} points: a line through them, with no test of the power law"),
        );
    }
    if let Some(why) = undetermined(value, *error, faulty_inputs) {
        *error = None;
        flags.push(FlagKind::PoorlyFixed, format!("undetermined: {why}"));
    }
}

/// Whether a number's error pins it: there is one, and it is smaller than
/// the number (the rule of [`undetermined`], and of the lengths a ratio or
/// a figure is built from).
pub fn determined(value: f64, error: Option<f64>) -> bool {
    error.is_some_and(|e| e < value.abs())
}

/// The one rule for a derived exponent (z, and gamma, delta, nu, gamma' of
/// the fits): one that is not finite and positive, has no error, or whose
/// error is as large as itself, is undetermined; so is one built from
/// faulty inputs. It keeps its value and loses its error; this says why.
pub fn undetermined(value: f64, error: Option<f64>, faulty_inputs: bool) -> Option<String> {
    if !(value.is_finite() && value > 0.0) {
        Some(format!("{value:.3} is not a positive exponent"))
    } else if error.is_none_or(|e| e.is_nan()) {
        Some("it has no error".to_string())
    } else if !determined(value, error) {
        Some("its error is as large as itself".to_string())
    } else if faulty_inputs {
        Some("built from faulty inputs".to_string())
    } else {
        None
    }
}

fn length_rows(p0: f64, v0s: &[f64], d: &CollapseRun, s: &CollapseRun) -> Vec<LengthRow> {
    let common_reference = match (d.ok(), s.ok()) {
        (Some(a), Some(b)) if a.reference_v0 == b.reference_v0 => Some(a.reference_v0),
        _ => None,
    };
    v0s.iter()
        .map(|&v0| {
            let mut flags = Flags::default();
            let mut length = |run: &CollapseRun, name: &str, what: &str| match &run.result {
                Err(e) => {
                    flags.push(FlagKind::NoCollapse, format!("no {what} collapse: {e}"));
                    None
                }
                Ok(c) => {
                    flags.extend_prefixed(&c.flags, &format!("{what} collapse: "));
                    let l = c.points.iter().find(|l| l.v0 == v0).cloned();
                    match &l {
                        None => flags.push(
                            FlagKind::LeftOut,
                            format!("not in the {what} collapse (fewer than two usable N)"),
                        ),
                        Some(l) => {
                            flags.extend_prefixed(&l.flags, &format!("{name}: "));
                        }
                    }
                    l
                }
            };
            let dl = length(d, "xi_d", "chi4");
            let sl = length(s, "xi_s", "tau");
            let (xi_ratio, interval) = match (&dl, &sl, common_reference) {
                (Some(dl), Some(sl), Some(_)) => {
                    let ratios: Vec<f64> = d
                        .replicas
                        .iter()
                        .zip(&s.replicas)
                        .filter_map(|(de, se)| {
                            Some(se.as_ref()?.at(v0)?.0 / de.as_ref()?.at(v0)?.0)
                        })
                        .collect();
                    // A ratio of an undetermined length (no error, or
                    // one as large as itself) is undetermined too.
                    let pinned = |l: &collapse::Length| determined(l.xi, l.xi_err);
                    // So is one from a collapse with a fault (or faulty
                    // state points): the rule of `undetermined`.
                    let faulty = [d, s].iter().any(|run| {
                        run.inputs.has_fault() || run.ok().is_some_and(|c| c.flags.has_fault())
                    });
                    let interval = if Some(v0) == common_reference {
                        Some((1.0, 1.0))
                    } else if !(pinned(dl) && pinned(sl)) {
                        flags.push(
                            FlagKind::PoorlyFixed,
                            "xi_s / xi_d: undetermined, built from an undetermined length",
                        );
                        None
                    } else if faulty {
                        flags.push(
                            FlagKind::PoorlyFixed,
                            "xi_s / xi_d: undetermined, built from a collapse with a fault",
                        );
                        None
                    } else {
                        central_interval(&ratios)
                    };
                    (Some(sl.xi / dl.xi), interval)
                }
                (Some(_), Some(_), None) => {
                    flags.push(
                        FlagKind::NoRatio,
                        "xi_s / xi_d: the collapses have no common reference v0",
                    );
                    (None, None)
                }
                _ => (None, None),
            };
            LengthRow {
                p0,
                v0,
                xi_d: dl.as_ref().map(|l| l.xi),
                xi_d_err: dl.as_ref().and_then(|l| l.xi_err),
                chi4_inf: dl.as_ref().map(|l| l.plateau),
                chi4_inf_err: dl.as_ref().and_then(|l| l.plateau_err),
                xi_s: sl.as_ref().map(|l| l.xi),
                xi_s_err: sl.as_ref().and_then(|l| l.xi_err),
                tau_inf: sl.as_ref().map(|l| l.plateau),
                tau_inf_err: sl.as_ref().and_then(|l| l.plateau_err),
                xi_ratio,
                xi_ratio_err: interval.map(|(lo, hi)| 0.5 * (hi - lo)),
                xi_ratio_lo: interval.map(|i| i.0),
                xi_ratio_hi: interval.map(|i| i.1),
                reference_v0: common_reference
                    .or_else(|| d.ok().map(|c| c.reference_v0))
                    .or_else(|| s.ok().map(|c| c.reference_v0)),
                collapse_quality: d.ok().map(|c| c.quality),
                collapse_quality_s: s.ok().map(|c| c.quality),
                flags,
                flag_codes: FlagCodes::default(),
            }
        })
        .collect()
}

/// The analysis of one p0 from its state points.
pub fn analyse_p0(p0: f64, settings: &AnalysisSettings, sps: &[StatePoint]) -> P0Analysis {
    let mut v0s: Vec<f64> = sps.iter().map(|sp| sp.summary.v0).collect();
    v0s.sort_by(f64::total_cmp);
    v0s.dedup();
    let resamples = sps
        .iter()
        .filter(|sp| !sp.replicas.tau.is_empty())
        .map(|sp| sp.replicas.tau.len())
        .min()
        .unwrap_or(0)
        .min(COLLAPSE_RESAMPLES);

    let chi4_used = collapse_points(sps, Quantity::Chi4Peak);
    let tau_used = collapse_points(sps, Quantity::Tau);
    // Both collapses pinned at the same v0 when they can be, so that
    // xi_s / xi_d means something: the largest v0 that both can use.
    // Of those, prefer curves that change with N: a flat one pins nothing.
    let informative = |used: &[(usize, CurvePoint)]| -> BTreeSet<Num> {
        let points: Vec<CurvePoint> = used.iter().map(|(_, p)| *p).collect();
        collapse::informative_v0s(&points)
            .into_iter()
            .map(Num)
            .collect()
    };
    let reference = informative(&chi4_used)
        .intersection(&informative(&tau_used))
        .last()
        .or(curve_v0s(&chi4_used)
            .intersection(&curve_v0s(&tau_used))
            .last())
        .map(|v| v.0);
    let d = run_collapse(sps, &chi4_used, Quantity::Chi4Peak, reference, resamples);
    let s = run_collapse(sps, &tau_used, Quantity::Tau, reference, resamples);

    let n = fixed_n(sps, &v0s, settings);
    // A tau that is a lower bound is not a value to hold against the
    // window's fit_tau_min.
    let tau_value = |sp: &StatePoint| sp.summary.tau.filter(|_| !sp.summary.tau_is_lower_bound);
    let tau_at_n = |v0: f64| {
        sps.iter()
            .find(|sp| Some(sp.summary.n) == n && sp.summary.v0 == v0)
            .and_then(tau_value)
    };
    let largest = largest_n_per_v0(sps.iter().map(|sp| (sp.summary.v0, sp.summary.n, sp)));
    let tau_inf = |v0: f64| {
        s.ok()
            .and_then(|c| c.points.iter().find(|l| l.v0 == v0))
            .map(|l| l.plateau)
            .or_else(|| largest.get(&Num(v0)).and_then(|(_, sp)| tau_value(sp)))
    };

    let mut fits = Vec::new();
    for (q, run) in [(Quantity::Tau, &s), (Quantity::Chi4Peak, &d)] {
        let mut plateau = collapse_series(run, &v0s, false, resamples);
        plateau.window(settings, tau_inf);
        fits.push(fit_row(p0, q, settings, plateau));
        let mut fixed = fixed_n_series(sps, &v0s, n, q, resamples);
        fixed.window(settings, tau_at_n);
        fits.push(fit_row(p0, q, settings, fixed));
    }
    let mut xi = collapse_series(&d, &v0s, true, resamples);
    xi.window(settings, tau_inf);
    fits.push(fit_row(p0, Quantity::XiD, settings, xi));
    let mut d_eff = fixed_n_series(sps, &v0s, n, Quantity::DEff, resamples);
    d_eff.window(settings, tau_at_n);
    fits.push(fit_row(p0, Quantity::DEff, settings, d_eff));

    let beta = largest
        .iter()
        .map(|(v0, (_, sp))| (v0.0, beta_regime(&sp.curves.t, &sp.curves.fs)))
        .collect();
    P0Analysis {
        p0,
        fixed_n: n,
        lengths: length_rows(p0, &v0s, &d, &s),
        z: dynamic_exponent(p0, &d, &s),
        chi4_collapse: d.result,
        tau_collapse: s.result,
        fits,
        beta,
    }
}
