//! The numbers behind the figures, from the tables alone: pure functions
//! tested on synthetic rows of known answer (`crates/core/tests/it/figures.rs`).

use crate::analysis::beta::BetaRegime;
use crate::analysis::campaign::Key;
use crate::analysis::linefit::weighted_line;
use crate::analysis::p0::{determined, FitRow, LengthRow, Quantity};
use crate::analysis::state_point::StatePointRow;

/// `(x, y, error of y)`, as the renderer takes them.
pub type Points = Vec<(f64, f64, Option<f64>)>;

/// The fit's `vc`, amplitude and raw power `p` of `A (v0^2 - vc^2)^p`, if
/// it has them.
pub fn power_law(fit: &FitRow) -> Option<(f64, f64, f64)> {
    let sign = fit.quantity.exponent().1;
    Some((fit.vc?, fit.amplitude?, sign * fit.exponent?))
}

/// The points of a power-law fit against the distance to the transition,
/// `v0^2 - vc^2`, with `vc` that of the axis (one vc per figure: tau's, see
/// [`axis_vc`]); with the fit's own vc the law is a straight line on log axes.
pub fn distance_points(fit: &FitRow, vc: f64) -> Points {
    fit.points
        .iter()
        .map(|p| (p.v0 * p.v0 - vc * vc, p.value, Some(p.error)))
        .filter(|p| p.0 > 0.0)
        .collect()
}

/// The fitted law drawn over the fit's points: against `v0^2` or, with
/// `axis = Some(vc)`, against `v0^2 - vc^2` for that axis' vc.
pub fn power_law_line(fit: &FitRow, axis: Option<f64>) -> Points {
    let Some((vc, amplitude, p)) = power_law(fit) else {
        return Vec::new();
    };
    let x: Vec<f64> = fit.points.iter().map(|p| p.v0 * p.v0 - vc * vc).collect();
    let (lo, hi) = x
        .iter()
        .filter(|x| **x > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    if !lo.is_finite() {
        return Vec::new();
    }
    // Evenly in log: the line is straight on the log axes it is drawn on.
    log_space(lo, hi, 40)
        .map(|d| {
            let v2 = d + vc * vc;
            let x = axis.map_or(v2, |a| v2 - a * a);
            (x, amplitude * d.powf(p), None)
        })
        .filter(|q| axis.is_none() || q.0 > 0.0)
        .collect()
}

/// The vc of a figure's distance axis for a fit of `p0` from `source`: that
/// of the tau fit from the same source, else of the tau fit from the
/// collapse plateau, else of any tau fit of the p0. One vc per p0 and
/// source, so that tau, chi4, xi_d and D_eff of one v0 sit at one x.
pub fn axis_vc(fits: &[FitRow], p0: f64, source: &str) -> Option<f64> {
    let taus: Vec<&FitRow> = fits_of(fits, Quantity::Tau)
        .filter(|f| f.p0 == p0 && f.vc.is_some())
        .collect();
    taus.iter()
        .find(|f| f.source == source)
        .or_else(|| taus.iter().find(|f| f.source == "collapse plateau"))
        .or(taus.first())
        .and_then(|f| f.vc)
}

/// The slope of `y = r x` through the origin, weighted by the errors of `y`
/// (points without an error, or with a zero one, are left out).
pub fn slope_through_origin(points: &Points) -> Option<f64> {
    through_origin(
        points
            .iter()
            .filter_map(|&(x, y, e)| e.filter(|e| *e > 0.0).map(|e| (x, y, 1.0 / (e * e)))),
    )
}

/// Weighted least squares of `y = r x` over `(x, y, weight)`.
fn through_origin(points: impl Iterator<Item = (f64, f64, f64)>) -> Option<f64> {
    let (sxy, sxx) = points.fold((0.0, 0.0), |(sxy, sxx), (x, y, w)| {
        (sxy + w * x * y, sxx + w * x * x)
    });
    (sxx > 0.0).then(|| sxy / sxx)
}

/// `n + 1` values from `from` to `to`, evenly spaced in log: a curve drawn
/// through them is smooth on log axes.
pub fn log_space(from: f64, to: f64, n: usize) -> impl Iterator<Item = f64> {
    (0..=n).map(move |i| from * (to / from).powf(i as f64 / n as f64))
}

/// The Angell plot's points: `tau` against `v_g^2 / v0^2`, where `v_g` is
/// the `v0` at which the fitted `tau` is 10^3.
pub fn angell_points(rows: &[StatePointRow], p0: f64, n: usize, v_g: f64) -> Points {
    rows.iter()
        .filter(|s| s.p0 == p0 && s.n == n && !s.tau_is_lower_bound && s.v0 > 0.0)
        .filter_map(|s| Some((v_g * v_g / (s.v0 * s.v0), s.tau?, s.tau_err)))
        .collect()
}

/// The Arrhenius reference of the Angell plot: the straight line in
/// `log tau` through the fastest point `(x_f, tau_f)` and `(1, 10^3)`, drawn
/// from `x = 0`.
pub fn arrhenius_line(x_f: f64, tau_f: f64) -> Points {
    let slope = (1e3f64.ln() - tau_f.ln()) / (1.0 - x_f);
    (0..=20)
        .map(|i| {
            let x = i as f64 / 20.0;
            (x, (tau_f.ln() + slope * (x - x_f)).exp(), None)
        })
        .collect()
}

/// `t_peak` against `tau` and the slope `c` of `t_peak = c tau`: least
/// squares through the origin (a line with an intercept would not be the
/// proportionality the figure tests), unweighted, as t_peak has no error.
pub fn t_peak_against_tau(rows: &[StatePointRow]) -> (Points, Option<f64>) {
    let points: Points = rows
        .iter()
        .filter(|s| !s.tau_is_lower_bound && !s.chi4_peak_at_edge)
        .filter_map(|s| Some((s.tau?, s.t_peak?, None)))
        .collect();
    if points.len() < 2 {
        return (points, None);
    }
    let pairs = points.iter().map(|p| (p.0, p.1, 1.0));
    let c = through_origin(pairs);
    (points, c)
}

/// The slope of `ln y` against `ln x` over points, weighted by their
/// relative errors (1 where a point has none): the exponent a log-log
/// figure shows.
pub fn log_log_slope(points: &Points) -> Option<f64> {
    let usable: Vec<&(f64, f64, Option<f64>)> =
        points.iter().filter(|p| p.0 > 0.0 && p.1 > 0.0).collect();
    if usable.len() < 2 {
        return None;
    }
    let u: Vec<f64> = usable.iter().map(|p| p.0.ln()).collect();
    let y: Vec<f64> = usable.iter().map(|p| p.1.ln()).collect();
    let w: Vec<f64> = usable
        .iter()
        .map(|p| match p.2 {
            Some(e) if e > 0.0 => (p.1 / e).powi(2),
            _ => 1.0,
        })
        .collect();
    Some(weighted_line(&u, &y, &w).slope)
}

/// The fits of one quantity, per p0.
pub fn fits_of(fits: &[FitRow], quantity: Quantity) -> impl Iterator<Item = &FitRow> {
    fits.iter().filter(move |f| f.quantity == quantity)
}

/// The p0s of the rows, in order.
pub fn p0s(rows: &[StatePointRow]) -> Vec<f64> {
    let mut p0s: Vec<f64> = rows.iter().map(|s| s.p0).collect();
    p0s.sort_by(f64::total_cmp);
    p0s.dedup();
    p0s
}

/// Per N (in order), the item of the slowest state point among `items`:
/// the largest tau, or the smallest v0 where a tau is unknown.
pub fn slowest_per_n<'a, T>(
    items: impl IntoIterator<Item = (&'a Key, T)>,
    rows: &[StatePointRow],
) -> Vec<(&'a Key, T)> {
    let tau_of = |k: &Key| {
        rows.iter()
            .find(|s| s.p0 == k.p0.0 && s.v0 == k.v0.0 && s.n == k.n)
            .and_then(|s| s.tau)
    };
    let slower = |a: &Key, b: &Key| match (tau_of(a), tau_of(b)) {
        (Some(t), Some(u)) => t > u,
        _ => a.v0.0 < b.v0.0,
    };
    let mut best: std::collections::BTreeMap<usize, (&'a Key, T)> = Default::default();
    for (key, item) in items {
        match best.get(&key.n) {
            Some((held, _)) if !slower(key, held) => {}
            _ => {
                best.insert(key.n, (key, item));
            }
        }
    }
    best.into_values().collect()
}

/// The smallest v0 of `p0` measured at two N or more (the one `chi4(t)`
/// against N is drawn at).
pub fn v0_at_several_n(rows: &[StatePointRow], p0: f64) -> Option<f64> {
    let mut v0s: Vec<f64> = rows.iter().filter(|s| s.p0 == p0).map(|s| s.v0).collect();
    v0s.sort_by(f64::total_cmp);
    v0s.dedup();
    let several = |v0: f64| rows.iter().filter(|s| s.p0 == p0 && s.v0 == v0).count() > 1;
    v0s.into_iter().find(|&v| several(v))
}

/// The smallest v0 that every p0 of the rows has (the one `chi4(t)` across
/// p0 is drawn at).
pub fn v0_shared_by_every_p0(rows: &[StatePointRow]) -> Option<f64> {
    let p0s = p0s(rows);
    let mut v0s: Vec<f64> = rows.iter().map(|s| s.v0).collect();
    v0s.sort_by(f64::total_cmp);
    v0s.dedup();
    v0s.into_iter().find(|&v0| {
        p0s.iter()
            .all(|&p0| rows.iter().any(|s| s.p0 == p0 && s.v0 == v0))
    })
}

/// The finite-size effects of `p0`'s state points against each other:
/// `(chi4_peak / chi4_inf, tau / tau_inf)`, each over its own collapse's
/// infinite-size value at that v0.
pub fn finite_size_ratios(rows: &[StatePointRow], lengths: &[LengthRow], p0: f64) -> Points {
    lengths
        .iter()
        .filter(|l| l.p0 == p0)
        .flat_map(|l| {
            rows.iter()
                .filter(move |s| s.p0 == p0 && s.v0 == l.v0)
                .filter_map(move |s| Some((s.chi4_peak? / l.chi4_inf?, s.tau? / l.tau_inf?, None)))
        })
        .collect()
}

/// The beta regime drawn: that of the slowest (smallest) v0 that has one,
/// from `(v0, regime)` pairs in any order.
pub fn slowest_beta(beta: &[(f64, Option<BetaRegime>)]) -> Option<(f64, &BetaRegime)> {
    beta.iter()
        .filter_map(|(v0, b)| Some((*v0, b.as_ref()?)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

/// vc against p0, one curve per source of the tau fits (`collapse plateau`,
/// and every `N = ...` together as `fixed N`), sources in order.
pub fn vc_by_source(fits: &[FitRow]) -> Vec<(String, Points)> {
    let source_of = |f: &FitRow| {
        if f.source.starts_with("N = ") {
            "fixed N".to_string()
        } else {
            f.source.clone()
        }
    };
    let mut curves: std::collections::BTreeMap<String, Points> = Default::default();
    for f in fits_of(fits, Quantity::Tau) {
        let Some(vc) = f.vc else { continue };
        curves
            .entry(source_of(f))
            .or_default()
            .push((f.p0, vc, f.vc_err));
    }
    for points in curves.values_mut() {
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    curves.into_iter().collect()
}

/// The points `(xi_d, xi_s, xi_s_err)` of the lengths figure, split: those
/// both of whose lengths are determined (or pinned at the reference v0),
/// and those where either has no error or one as large as itself, or whose
/// row carries a fault (a collapse's), which are drawn apart and carry no
/// weight on the line.
pub fn xi_s_against_xi_d(rows: &[LengthRow]) -> (Points, Points) {
    let (mut good, mut doubtful) = (Vec::new(), Vec::new());
    for l in rows {
        let (Some(d), Some(s)) = (l.xi_d, l.xi_s) else {
            continue;
        };
        let reference = l.reference_v0 == Some(l.v0);
        if reference
            || (determined(d, l.xi_d_err) && determined(s, l.xi_s_err) && !l.flags.has_fault())
        {
            good.push((d, s, l.xi_s_err));
        } else {
            doubtful.push((d, s, l.xi_s_err));
        }
    }
    (good, doubtful)
}
