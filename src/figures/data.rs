//! The numbers behind the figures, from the tables alone: pure functions
//! tested on synthetic rows of known answer (`tests/it/figures.rs`).

use crate::analysis::linefit::weighted_line;
use crate::analysis::p0::{FitRow, Quantity};
use crate::analysis::statepoint::Summary;

/// `(x, y, error of y)`, as the renderer takes them.
pub type Points = Vec<(f64, f64, Option<f64>)>;

/// The fit's `vc`, amplitude and raw power `p` of `A (v0^2 - vc^2)^p`, if
/// it has them.
pub fn power_law(fit: &FitRow) -> Option<(f64, f64, f64)> {
    let sign = fit.quantity.exponent().1;
    Some((fit.vc?, fit.amplitude?, sign * fit.exponent?))
}

/// The points of a power-law fit against the distance to the transition,
/// `v0^2 - vc^2` (where the law is a straight line on log axes).
pub fn distance_points(fit: &FitRow) -> Points {
    let Some((vc, _, _)) = power_law(fit) else {
        return Vec::new();
    };
    fit.points
        .iter()
        .map(|p| (p.v0 * p.v0 - vc * vc, p.value, Some(p.error)))
        .filter(|p| p.0 > 0.0)
        .collect()
}

/// The fitted law drawn over the fit's points: against `v0^2` or, with
/// `distance`, against `v0^2 - vc^2`.
pub fn power_law_line(fit: &FitRow, distance: bool) -> Points {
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
    (0..=40)
        .map(|i| lo * (hi / lo).powf(i as f64 / 40.0))
        .map(|d| {
            let x = if distance { d } else { d + vc * vc };
            (x, amplitude * d.powf(p), None)
        })
        .collect()
}

/// The Angell plot's points: `tau` against `v_g^2 / v0^2`, where `v_g` is
/// the `v0` at which the fitted `tau` is 10^3.
pub fn angell_points(rows: &[Summary], p0: f64, n: usize, v_g: f64) -> Points {
    rows.iter()
        .filter(|s| s.p0 == p0 && s.n == n && !s.tau_is_lower_bound && s.v0 > 0.0)
        .filter_map(|s| Some((v_g * v_g / (s.v0 * s.v0), s.tau?, s.tau_err)))
        .collect()
}

/// The Arrhenius reference of the Angell plot: a straight line in `log tau`
/// from `(0, tau_0)` to `(1, 10^3)`.
pub fn arrhenius_line(tau_0: f64) -> Points {
    (0..=20)
        .map(|i| {
            let x = i as f64 / 20.0;
            (x, tau_0.powf(1.0 - x) * 1e3f64.powf(x), None)
        })
        .collect()
}

/// `t_peak` against `tau` and the slope `c` of `t_peak = c tau`: least
/// squares through the origin (a line with an intercept would not be the
/// proportionality the figure tests), unweighted, as t_peak has no error.
pub fn t_peak_against_tau(rows: &[Summary]) -> (Points, Option<f64>) {
    let points: Points = rows
        .iter()
        .filter(|s| !s.tau_is_lower_bound && !s.chi4_peak_at_edge)
        .filter_map(|s| Some((s.tau?, s.t_peak?, None)))
        .collect();
    if points.len() < 2 {
        return (points, None);
    }
    let sxy: f64 = points.iter().map(|p| p.0 * p.1).sum();
    let sxx: f64 = points.iter().map(|p| p.0 * p.0).sum();
    (points, Some(sxy / sxx))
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
pub fn p0s(rows: &[Summary]) -> Vec<f64> {
    let mut p0s: Vec<f64> = rows.iter().map(|s| s.p0).collect();
    p0s.sort_by(f64::total_cmp);
    p0s.dedup();
    p0s
}
