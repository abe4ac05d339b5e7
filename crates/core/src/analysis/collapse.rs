//! Finite-size-scaling collapse (docs/model.md §4):
//!
//! ```text
//! Q(N, v0) / Q_inf(v0) = f(N / xi(v0)^2)
//! ```
//!
//! for one `p0`, with one master curve `f` for all `v0`.
//!
//! **The estimator** is a joint weighted least-squares fit of every point to
//! one smooth master curve, in the weights of the errors of `ln Q`:
//!
//! ```text
//! ln Q(N, v0) = ln Q_inf(v0) + ln f(N / xi(v0)^2),
//! ln f(u) = -(alpha / beta) [softplus(-beta ln(u / u0)) - softplus(-beta ln(u / u1))]
//! ```
//!
//! ([`MasterCurve`]). Read from large `u` down: `f` is 1 above the upper
//! crossover `u0`, so `Q_inf` is the N -> infinity limit itself; between
//! `u1` and `u0` it goes as `(u / u0)^alpha`, rising (alpha > 0, like chi4)
//! or falling (alpha < 0, like tau of small systems); below the lower
//! crossover `u1` it levels off at `(u1 / u0)^alpha`; `beta` sets how sharp
//! both crossovers are. That covers what the two quantities do: chi4 of a
//! system smaller than its length grows with N, as a power law or from a
//! finite value; tau of a small system is larger than tau_inf but finite,
//! so `tau / tau_inf` falls from a level to 1; either approaches its
//! plateau as a power law of `u` (an exponential approach is followed to
//! about 2 % by a sharp crossover: see the study in docs/accuracy.md). With `u1
//! -> 0` the curve is `(1 + (u0 / u)^beta)^(-alpha / beta)`, unbounded at
//! small `u`.
//!
//! The unknowns are `ln xi` and `ln Q_inf` per curve and `(alpha, ln beta,
//! ln u0)`, and `ln ln(u0 / u1)` when the points leave a degree of freedom
//! for it; the cost is smooth in all of them, so Levenberg–Marquardt
//! ([`super::lm`]) converges. It is started from several points (one read
//! off each curve's local slope at its largest N, others with evenly
//! spaced lengths), first without the lower crossover, then with it, from
//! that answer and from the same starts with a level as far from the
//! plateau as the curves change (these only where the first misses the
//! points). The curve without a lower crossover is the limit of the one
//! with it, so the second stage can only improve on the first; it is kept
//! where it lowers chi2 by more than 3.84, what one more unknown gives by
//! chance 5 % of the time.
//!
//! `xi` is fixed only up to one overall constant: it is pinned at the
//! **reference v0**, where `xi = 1`: the largest v0 whose curve changes over
//! N beyond three errors (a curve flat on its plateau pins nothing), unless
//! the caller names another so that `xi_d` and `xi_s` share it.
//!
//! **The check** is Houdayer and Hartmann's `S` (Phys. Rev. B 70, 014418,
//! 2004) at the answer, in `x = ln(N / xi^2)`, `y = ln(Q / Q_inf)`: each
//! point against a weighted straight line through the points of the other
//! curves that bracket it. It is model-free, so a master curve that the
//! family describes badly shows there, and it is reported with the number
//! of points it compared. It is not minimised: it jumps wherever a point
//! changes brackets.
//!
//! **Errors** come from refits of resampled data, each from the normal start
//! (never from the optimum): the caller's resamples (the service resamples
//! seeds) or, in [`collapse`], a parametric bootstrap about the fitted
//! curve. Each is the refits' standard deviation within five robust sigmas
//! of their median, or half their 16-84 % interval where that is wider: one
//! far refit does not widen it, refits split between valleys of the cost
//! (master curves of other shapes that fit nearly as well) do, and the
//! length says so. A resample that lost a point is left out. When `chi2 / dof > 1` they are
//! scaled by `sqrt(chi2 / dof)`, and the collapse says so.

use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF};

use super::bootstrap::{central_half_width, far_replicas, generator, redraw, robust_std_dev};
use super::flags::{FlagKind, Flags};
use super::lm::{minimise_from, Residuals};
use nalgebra::DMatrix;

/// Resamples of the parametric collapse bootstrap.
pub const COLLAPSE_RESAMPLES: usize = 100;

/// Below this fraction of points compared by `S`, the curves barely overlap.
pub const MIN_OVERLAP: f64 = 0.3;

/// Above this `S`, the curves do not fall on one master curve.
pub const MAX_QUALITY: f64 = 3.0;

/// An error scale from this on is flagged (below, it is only reported in
/// `error_scale`: half of all good fits have chi2/dof > 1).
pub const NOTABLE_SCALE: f64 = 1.5;

/// Iterations each start of a fit is followed before only the best goes on.
const SCOUT_ITERATIONS: usize = 60;

/// The drop in chi2 a lower crossover must bring to be kept: the 95th
/// percentile of chi2 with one degree of freedom.
const LEVEL_CHI2_DROP: f64 = 3.84;

/// The closest the two crossovers of the master curve may come, in `ln u`.
const MIN_GAP: f64 = 0.05;

/// A curve whose largest N is further than this from its plateau (as a
/// factor) has its plateau extrapolated by the master curve.
const PLATEAU_REACHED: f64 = 1.25;

/// One measured point. `error` is its 1-sigma error; it must be positive:
/// a point without an error (one seed) is left out by the caller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CurvePoint {
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub value: f64,
    pub error: f64,
}

/// The master curve: in `z = ln(u / u0)`,
///
/// ```text
/// ln f = -(alpha / beta) [softplus(-beta z) - softplus(-beta (z + ln(u0 / u1)))]
/// ```
///
/// a power law `u^alpha` between a lower crossover `u1` and the upper one
/// `u0`, a level `(u1 / u0)^alpha` below `u1`, and 1 above `u0`. Without
/// `u1` (`None`, the limit `u1 -> 0`) it is `(1 + (u0 / u)^beta)^(-alpha /
/// beta)`, which rises or falls without bound at small `u`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MasterCurve {
    pub alpha: f64,
    pub beta: f64,
    pub u0: f64,
    pub u1: Option<f64>,
}

/// `ln(1 + e^t)` without overflow.
fn softplus(t: f64) -> f64 {
    if t > 0.0 {
        t + (-t).exp().ln_1p()
    } else {
        t.exp().ln_1p()
    }
}

/// Whether `chi2` on `dof` degrees of freedom is beyond what chance gives
/// with probability `p`.
fn misses(chi2: f64, dof: usize, p: f64) -> bool {
    dof > 0 && ChiSquared::new(dof as f64).is_ok_and(|d| 1.0 - d.cdf(chi2) < p)
}

/// The logistic function, `d softplus(t) / dt`.
fn logistic(t: f64) -> f64 {
    1.0 / (1.0 + (-t).exp())
}

impl MasterCurve {
    /// `ln f` at `ln u`.
    pub fn ln_f(&self, ln_u: f64) -> f64 {
        let upper = softplus(-self.beta * (ln_u - self.u0.ln()));
        let lower = self
            .u1
            .map_or(0.0, |u1| softplus(-self.beta * (ln_u - u1.ln())));
        -(self.alpha / self.beta) * (upper - lower)
    }

    /// `f` as `u -> 0`: `(u1 / u0)^alpha`, or `None` without a lower
    /// crossover (then `f` tends to 0 or grows without bound).
    pub fn small_u_level(&self) -> Option<f64> {
        self.u1.map(|u1| (u1 / self.u0).powf(self.alpha))
    }
}

/// The fitted length and plateau of one `v0`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Length {
    pub v0: f64,
    pub xi: f64,
    pub xi_err: Option<f64>,
    pub plateau: f64,
    pub plateau_err: Option<f64>,
    pub flags: Flags,
}

/// A point on the master curve after scaling.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scaled {
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    /// `N / xi^2`
    pub x: f64,
    /// `Q / Q_inf`
    pub y: f64,
    pub y_err: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Collapse {
    pub reference_v0: f64,
    pub master: MasterCurve,
    /// The weighted sum of squared residuals about the master curve.
    pub chi2: f64,
    pub dof: usize,
    /// Houdayer–Hartmann `S` at the answer (about 1 within the errors).
    pub quality: f64,
    /// Points that `S` compared with another curve.
    pub compared: usize,
    /// `compared` over all points.
    pub overlap: f64,
    /// The resampled refits the errors come from.
    pub resamples: usize,
    /// Errors were multiplied by `sqrt(chi2 / dof)` (> 1).
    pub error_scale: f64,
    pub points: Vec<Length>,
    pub scaled: Vec<Scaled>,
    pub flags: Flags,
}

/// Why a collapse was not attempted.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CollapseError {
    #[error("a collapse needs at least two v0 values with at least two N each; have {0}")]
    TooFewCurves(usize),
    #[error("{have} points for {need} parameters: a collapse of {curves} curves needs at least {need_points} points")]
    TooFewPoints {
        have: usize,
        need: usize,
        curves: usize,
        need_points: usize,
    },
    #[error("values and errors must be positive and finite (v0 = {v0}, N = {n})")]
    BadValue { v0: f64, n: usize },
    #[error("the reference v0 = {0} has fewer than two N")]
    NoReference(f64),
}

/// One `v0`'s points, sorted by N, in logs.
#[derive(Clone, Debug)]
struct Curve {
    v0: f64,
    n: Vec<usize>,
    /// `ln N`
    x: Vec<f64>,
    /// `ln Q`
    y: Vec<f64>,
    /// The errors of `ln Q` (relative errors of `Q`).
    s: Vec<f64>,
}

/// The parameters: `ln xi` of every curve but the reference, `ln Q_inf` of
/// every curve, then `alpha`, `ln beta`, `ln u0` and `ln ln(u0 / u1)`, the
/// last held (and not used) when the master curve has no lower crossover.
#[derive(Clone, Copy)]
struct Layout {
    curves: usize,
    reference: usize,
    /// Whether the master curve has its lower crossover `u1`.
    bounded: bool,
}

impl Layout {
    /// The number of parameters, held ones included.
    fn len(&self) -> usize {
        2 * self.curves + 3
    }
    fn xi_index(&self, i: usize) -> Option<usize> {
        match i.cmp(&self.reference) {
            std::cmp::Ordering::Less => Some(i),
            std::cmp::Ordering::Equal => None,
            std::cmp::Ordering::Greater => Some(i - 1),
        }
    }
    fn ln_xi(&self, p: &[f64], i: usize) -> f64 {
        self.xi_index(i).map_or(0.0, |k| p[k])
    }
    fn plateau_index(&self, i: usize) -> usize {
        self.curves - 1 + i
    }
    fn alpha(&self) -> usize {
        2 * self.curves - 1
    }
    fn ln_beta(&self) -> usize {
        2 * self.curves
    }
    fn ln_u0(&self) -> usize {
        2 * self.curves + 1
    }
    fn ln_gap(&self) -> usize {
        2 * self.curves + 2
    }
    fn master(&self, p: &[f64]) -> MasterCurve {
        let u0 = p[self.ln_u0()].exp();
        MasterCurve {
            alpha: p[self.alpha()],
            beta: p[self.ln_beta()].exp(),
            u0,
            u1: self.bounded.then(|| u0 * (-p[self.ln_gap()].exp()).exp()),
        }
    }
}

struct Problem<'a> {
    curves: &'a [Curve],
    layout: Layout,
    points: usize,
}

impl Residuals for Problem<'_> {
    fn residual_count(&self) -> usize {
        self.points
    }

    fn eval(&self, p: &[f64], r: &mut [f64], mut jacobian: Option<&mut DMatrix<f64>>) {
        let l = self.layout;
        let alpha = p[l.alpha()];
        let beta = p[l.ln_beta()].exp();
        let ln_u0 = p[l.ln_u0()];
        let gap = p[l.ln_gap()].exp();
        if let Some(j) = jacobian.as_deref_mut() {
            j.fill(0.0);
        }
        let mut row = 0;
        for (i, c) in self.curves.iter().enumerate() {
            let ln_xi = l.ln_xi(p, i);
            let b = p[l.plateau_index(i)];
            for k in 0..c.x.len() {
                let z = c.x[k] - 2.0 * ln_xi - ln_u0;
                let t = -beta * z;
                // The lower crossover's term, z2 = ln(u / u1).
                let z2 = z + gap;
                let t2 = -beta * z2;
                let (sp2, sigma2) = if l.bounded {
                    (softplus(t2), logistic(t2))
                } else {
                    (0.0, 0.0)
                };
                let d = softplus(t) - sp2;
                let model = b - (alpha / beta) * d;
                r[row] = (model - c.y[k]) / c.s[k];
                if let Some(j) = jacobian.as_deref_mut() {
                    let inv = 1.0 / c.s[k];
                    let sigma = logistic(t);
                    let d_dz = alpha * (sigma - sigma2);
                    if let Some(ix) = l.xi_index(i) {
                        j[(row, ix)] = -2.0 * d_dz * inv;
                    }
                    j[(row, l.plateau_index(i))] = inv;
                    j[(row, l.alpha())] = -d / beta * inv;
                    j[(row, l.ln_beta())] =
                        ((alpha / beta) * d + alpha * (sigma * z - sigma2 * z2)) * inv;
                    j[(row, l.ln_u0())] = -d_dz * inv;
                    j[(row, l.ln_gap())] = -alpha * sigma2 * gap * inv;
                }
                row += 1;
            }
        }
    }
}

/// One fit: the lengths and plateaus (in logs) of each curve, by `v0`.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    pub reference_v0: f64,
    pub v0: Vec<f64>,
    pub ln_xi: Vec<f64>,
    pub ln_plateau: Vec<f64>,
    /// Whether each `ln xi` ended on its bound (the data do not fix it).
    pub xi_on_bound: Vec<bool>,
    pub master: MasterCurve,
    pub chi2: f64,
    pub dof: usize,
    /// Too few points for the full master curve: `beta` held at 1.
    pub beta_fixed: bool,
    /// The master-curve parameters that ended on a bound of their range.
    pub master_on_bound: Vec<&'static str>,
    /// The reference curve does not change over N beyond its errors.
    pub reference_flat: bool,
}

impl Estimate {
    /// `(xi, plateau)` of the curve of `v0`, if it was fitted.
    pub fn at(&self, v0: f64) -> Option<(f64, f64)> {
        let i = self.v0.iter().position(|&v| v == v0)?;
        Some((self.ln_xi[i].exp(), self.ln_plateau[i].exp()))
    }
}

/// The curves of the points (v0 ascending), and the v0 left out for having
/// a single N.
fn curves_of(points: &[CurvePoint]) -> Result<(Vec<Curve>, Vec<f64>), CollapseError> {
    let mut v0s: Vec<f64> = points.iter().map(|p| p.v0).collect();
    v0s.sort_by(f64::total_cmp);
    v0s.dedup();
    let mut curves = Vec::new();
    let mut single = Vec::new();
    for v0 in v0s {
        let mut pts: Vec<&CurvePoint> = points.iter().filter(|p| p.v0 == v0).collect();
        pts.sort_by_key(|p| p.n);
        for p in &pts {
            let ok = p.value > 0.0
                && p.value.is_finite()
                && p.error > 0.0
                && p.error.is_finite()
                && p.n > 0;
            if !ok {
                return Err(CollapseError::BadValue { v0, n: p.n });
            }
        }
        if pts.len() < 2 {
            single.push(v0);
            continue;
        }
        curves.push(Curve {
            v0,
            n: pts.iter().map(|p| p.n).collect(),
            x: pts.iter().map(|p| (p.n as f64).ln()).collect(),
            y: pts.iter().map(|p| p.value.ln()).collect(),
            s: pts.iter().map(|p| p.error / p.value).collect(),
        });
    }
    if curves.len() < 2 {
        return Err(CollapseError::TooFewCurves(curves.len()));
    }
    Ok((curves, single))
}

/// The box the parameters stay in, wide enough never to bind on data that
/// fix them.
fn bounds(curves: &[Curve], layout: Layout) -> (Vec<f64>, Vec<f64>) {
    let xs = curves.iter().flat_map(|c| c.x.iter().copied());
    let (x_lo, x_hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let ys = curves.iter().flat_map(|c| c.y.iter().copied());
    let (y_lo, y_hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    let xi_range = 0.5 * (x_hi - x_lo) + 2.0;
    let mut lower = vec![0.0; layout.len()];
    let mut upper = vec![0.0; layout.len()];
    for i in 0..layout.curves {
        if let Some(k) = layout.xi_index(i) {
            lower[k] = -xi_range;
            upper[k] = xi_range;
        }
        let k = layout.plateau_index(i);
        lower[k] = y_lo - 10.0;
        upper[k] = y_hi + 10.0;
    }
    lower[layout.alpha()] = -20.0;
    upper[layout.alpha()] = 20.0;
    lower[layout.ln_beta()] = 0.25f64.ln();
    upper[layout.ln_beta()] = 20f64.ln();
    lower[layout.ln_u0()] = x_lo - 2.0 * xi_range - 3.0;
    upper[layout.ln_u0()] = x_hi + 2.0 * xi_range + 3.0;
    if layout.bounded {
        // From two crossovers nearly on top of each other to a lower one
        // further below the upper than the data reach.
        lower[layout.ln_gap()] = MIN_GAP.ln();
        upper[layout.ln_gap()] = (x_hi - x_lo + 4.0 * xi_range + 6.0).ln();
    }
    (lower, upper)
}

/// The starting points: one read off the curves' local slopes, and a few
/// with evenly spaced lengths.
fn starts(curves: &[Curve], layout: Layout) -> Vec<Vec<f64>> {
    let rising = curves
        .iter()
        .map(|c| c.y[c.y.len() - 1] - c.y[0])
        .sum::<f64>()
        >= 0.0;
    let sign = if rising { 1.0 } else { -1.0 };
    let steepest = curves
        .iter()
        .flat_map(|c| {
            (1..c.x.len()).map(move |k| sign * (c.y[k] - c.y[k - 1]) / (c.x[k] - c.x[k - 1]))
        })
        .fold(0.0, f64::max);
    let alpha = sign * (1.2 * steepest).max(0.2);
    let master = MasterCurve {
        alpha,
        beta: 1.0,
        u0: 1.0,
        u1: None,
    };
    let r = layout.reference;

    // From the slopes: for beta = 1 the local slope of ln f is
    // alpha / (1 + u / u0), which places each curve's largest N on the
    // master curve.
    let z_of = |c: &Curve| {
        let k = c.x.len() - 1;
        let slope = (c.y[k] - c.y[k - 1]) / (c.x[k] - c.x[k - 1]);
        let ratio = slope / alpha;
        if ratio <= 0.05 {
            3.0
        } else if ratio >= 0.95 {
            -3.0
        } else {
            (1.0 / ratio - 1.0).ln()
        }
    };
    let z: Vec<f64> = curves.iter().map(z_of).collect();
    let last = |c: &Curve| c.x[c.x.len() - 1];
    let ln_u0 = last(&curves[r]) - z[r];
    let mut from_slopes = vec![0.0; layout.len()];
    for (i, c) in curves.iter().enumerate() {
        if let Some(k) = layout.xi_index(i) {
            from_slopes[k] = 0.5 * (last(c) - ln_u0 - z[i]);
        }
        from_slopes[layout.plateau_index(i)] = c.y[c.y.len() - 1] - master.ln_f(z[i]);
    }
    from_slopes[layout.alpha()] = alpha;
    from_slopes[layout.ln_beta()] = 0.0;
    from_slopes[layout.ln_u0()] = ln_u0;

    let mut all = vec![from_slopes];
    // Evenly spaced: the curves' lengths grow by a fixed factor per step
    // away from the reference, their plateaus at their extreme values.
    for spacing in [0.0, 0.3, 0.7] {
        let mut p = vec![0.0; layout.len()];
        for (i, c) in curves.iter().enumerate() {
            if let Some(k) = layout.xi_index(i) {
                p[k] = spacing * (r as f64 - i as f64);
            }
            let extreme = if rising {
                c.y.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            } else {
                c.y.iter().copied().fold(f64::INFINITY, f64::min)
            };
            p[layout.plateau_index(i)] = extreme;
        }
        p[layout.alpha()] = alpha;
        p[layout.ln_beta()] = 0.0;
        // The reference's largest N one unit of ln u past the crossover.
        p[layout.ln_u0()] = last(&curves[r]) - 1.0;
        all.push(p);
    }
    all
}

/// The parameters of `start` (a fit without the lower crossover) with that
/// crossover placed `gap` below the upper one in `ln u`.
fn with_gap(start: &[f64], layout: Layout, gap: f64) -> Vec<f64> {
    let mut p = start.to_vec();
    p[layout.ln_gap()] = gap.ln();
    p
}

fn fit_curves(curves: &[Curve], reference: usize, fixed_beta: bool, free_gap: bool) -> Estimate {
    let unbounded = Layout {
        curves: curves.len(),
        reference,
        bounded: false,
    };
    let points = curves.iter().map(|c| c.x.len()).sum();
    let fit = |layout: Layout, starts: &[Vec<f64>]| {
        let problem = Problem {
            curves,
            layout,
            points,
        };
        let (mut lower, mut upper) = bounds(curves, layout);
        if fixed_beta {
            lower[layout.ln_beta()] = 0.0;
            upper[layout.ln_beta()] = 0.0;
        }
        let best = minimise_from(&problem, starts, &lower, &upper, SCOUT_ITERATIONS);
        (layout, best, lower, upper)
    };
    // The same starts serve both stages: the layouts differ only in
    // whether the lower crossover's slot is used.
    let normal_starts = starts(curves, unbounded);
    let mut chosen = fit(unbounded, &normal_starts);
    if free_gap {
        // The lower crossover is started from the best curve without one,
        // placed at, below and above the smallest scaled size: the fit can
        // then only improve on it, and keeps it where the data show no
        // level.
        let bounded = Layout {
            bounded: true,
            ..unbounded
        };
        let p = &chosen.1.params;
        let smallest = curves
            .iter()
            .enumerate()
            .map(|(i, c)| c.x[0] - 2.0 * unbounded.ln_xi(p, i) - p[unbounded.ln_u0()])
            .fold(f64::INFINITY, f64::min);
        let depth = (-smallest).max(1.0);
        let mut gap_starts: Vec<Vec<f64>> = [0.5, 1.0, 2.0]
            .iter()
            .map(|k| with_gap(p, bounded, k * depth))
            .collect();
        // And from the normal starts, with a level as far from the plateau
        // as the curves change: the best curve without a level can sit in
        // another valley (a steep fall mimicking a level).
        // Only where the curve without a level misses the points is one
        // looked for from scratch too.
        let dof = points - (unbounded.len() - 1 - fixed_beta as usize);
        if misses(chosen.1.chi2, dof, 0.05) {
            let change = curves
                .iter()
                .map(|c| (c.y[0] - c.y[c.y.len() - 1]).abs())
                .fold(0.0, f64::max);
            for start in &normal_starts {
                let alpha = start[bounded.alpha()].abs();
                let gap = (change / alpha).max(MIN_GAP);
                for k in [1.0, 2.0] {
                    gap_starts.push(with_gap(start, bounded, k * gap));
                }
            }
        }
        let with_level = fit(bounded, &gap_starts);
        // The level is one more unknown: it is kept only for the drop in
        // chi2 that one would give by chance 5 % of the time.
        if with_level.1.chi2 < chosen.1.chi2 - LEVEL_CHI2_DROP {
            chosen = with_level;
        }
    }
    let (layout, best, lower, upper) = chosen;
    let p = &best.params;
    let on_bound = |k: usize| (p[k] - lower[k]).abs() < 1e-6 || (p[k] - upper[k]).abs() < 1e-6;
    let ln_xi: Vec<f64> = (0..curves.len()).map(|i| layout.ln_xi(p, i)).collect();
    let xi_on_bound = (0..curves.len())
        .map(|i| layout.xi_index(i).is_some_and(on_bound))
        .collect();
    let mut master_on_bound: Vec<&'static str> = [
        (layout.alpha(), "alpha"),
        (layout.ln_beta(), "beta"),
        (layout.ln_u0(), "u0"),
    ]
    .iter()
    .filter(|(k, _)| !(fixed_beta && *k == layout.ln_beta()) && on_bound(*k))
    .map(|(_, name)| *name)
    .collect();
    // A lower crossover further down than the data reach is the curve
    // without one: only the other end of its range says the data miss it.
    if layout.bounded && (p[layout.ln_gap()] - lower[layout.ln_gap()]).abs() < 1e-6 {
        master_on_bound.push("u1");
    }
    let free = layout.len() - 1 + layout.bounded as usize - fixed_beta as usize;
    Estimate {
        master_on_bound,
        reference_v0: curves[reference].v0,
        v0: curves.iter().map(|c| c.v0).collect(),
        ln_xi,
        ln_plateau: (0..curves.len())
            .map(|i| p[layout.plateau_index(i)])
            .collect(),
        xi_on_bound,
        master: layout.master(p),
        chi2: best.chi2,
        dof: points - free,
        beta_fixed: fixed_beta,
        reference_flat: is_flat(&curves[reference]),
    }
}

/// A curve that does not change over its sizes by more than three of its
/// errors: it pins no length (it sits on its plateau).
fn is_flat(c: &Curve) -> bool {
    let (lo, hi) =
        c.y.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
                (a.min(*y), b.max(*y))
            });
    let s = c.s.iter().copied().fold(0.0, f64::max);
    hi - lo < 3.0 * s
}

/// The v0 whose curves can pin the lengths: at least two N, and a change
/// over N beyond three errors. Ascending.
pub fn informative_v0s(points: &[CurvePoint]) -> Vec<f64> {
    curves_of(points)
        .map(|(curves, _)| {
            curves
                .iter()
                .filter(|c| !is_flat(c))
                .map(|c| c.v0)
                .collect()
        })
        .unwrap_or_default()
}

fn prepare(
    points: &[CurvePoint],
    reference_v0: Option<f64>,
) -> Result<(Vec<Curve>, Vec<f64>, usize, bool), CollapseError> {
    let (curves, single) = curves_of(points)?;
    // By default the largest v0 that changes with N: the most fluid curves
    // sit on their plateau and would pin nothing.
    let reference = match reference_v0 {
        None => curves
            .iter()
            .rposition(|c| !is_flat(c))
            .unwrap_or(curves.len() - 1),
        Some(v0) => curves
            .iter()
            .position(|c| c.v0 == v0)
            .ok_or(CollapseError::NoReference(v0))?,
    };
    let have: usize = curves.iter().map(|c| c.x.len()).sum();
    let full = 2 * curves.len() + 2;
    // One point short of the full master curve: its sharpness is fixed.
    let fixed_beta = have <= full;
    if have < full {
        return Err(CollapseError::TooFewPoints {
            have,
            need: full - 1,
            curves: curves.len(),
            need_points: full,
        });
    }
    Ok((curves, single, reference, fixed_beta))
}

/// The least-squares collapse of `points` (one p0), pinned at
/// `reference_v0` (default: the largest v0). No errors: see [`summarise`].
pub fn estimate(
    points: &[CurvePoint],
    reference_v0: Option<f64>,
) -> Result<Estimate, CollapseError> {
    let (curves, _, reference, fixed_beta) = prepare(points, reference_v0)?;
    let have: usize = curves.iter().map(|c| c.x.len()).sum();
    // The lower crossover only where a degree of freedom is left with it.
    let free_gap = have >= 2 * curves.len() + 4;
    Ok(fit_curves(&curves, reference, fixed_beta, free_gap))
}

/// Houdayer–Hartmann `S` of scaled curves `(x, y, dy)`, each sorted by x;
/// with the number of points that had neighbours on other curves.
fn houdayer_hartmann(curves: &[Vec<(f64, f64, f64)>]) -> (f64, usize) {
    let mut total = 0.0;
    let mut terms = 0;
    for (i, curve) in curves.iter().enumerate() {
        for &(x, y, dy) in curve {
            // Points of the other curves that bracket x.
            let (mut k, mut kx, mut ky, mut kxx, mut kxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
            let mut count = 0;
            for (other_index, other) in curves.iter().enumerate() {
                if other_index == i {
                    continue;
                }
                if let Some(l) = (0..other.len().saturating_sub(1))
                    .find(|&l| other[l].0 <= x && x <= other[l + 1].0)
                {
                    for &(xo, yo, dyo) in &other[l..l + 2] {
                        let w = 1.0 / (dyo * dyo);
                        k += w;
                        kx += w * xo;
                        ky += w * yo;
                        kxx += w * xo * xo;
                        kxy += w * xo * yo;
                        count += 1;
                    }
                }
            }
            if count < 2 {
                continue;
            }
            let delta = k * kxx - kx * kx;
            if delta.abs() < 1e-300 {
                continue;
            }
            let predicted = (kxx * ky - kx * kxy + x * (k * kxy - kx * ky)) / delta;
            let variance = (kxx - 2.0 * x * kx + x * x * k) / delta;
            total += (y - predicted).powi(2) / (dy * dy + variance.max(0.0));
            terms += 1;
        }
    }
    if terms == 0 {
        (f64::INFINITY, 0)
    } else {
        (total / terms as f64, terms)
    }
}

/// The 1-sigma spread of refits: their standard deviation within five
/// robust sigmas of their median, so that a few far refits do not widen it,
/// or half their 16-84 % interval where that is wider (the refits split
/// between valleys of the cost, and the trimmed spread would hide it).
fn spread(values: &[f64]) -> Option<f64> {
    let trimmed = robust_std_dev(values)?;
    Some(central_half_width(values).map_or(trimmed, |h| h.max(trimmed)))
}

/// The collapse at `central`, with errors from the spread of `replicas`
/// (refits of resampled data, each from the normal start), and its flags.
pub fn summarise(
    points: &[CurvePoint],
    central: &Estimate,
    replicas: &[Estimate],
) -> Result<Collapse, CollapseError> {
    let (curves, single, _, _) = prepare(points, Some(central.reference_v0))?;
    let (mut flags, error_scale, model_misses) = fit_flags(central, &single);

    let mut scaled_curves = Vec::new();
    let mut scaled = Vec::new();
    let mut lengths = Vec::new();
    for (i, c) in curves.iter().enumerate() {
        scaled_curves.push(scaled_curve(
            c,
            central.ln_xi[i],
            central.ln_plateau[i],
            &mut scaled,
        ));
        lengths.push(length(c, i, central, replicas, error_scale));
    }
    let (quality, compared) = houdayer_hartmann(&scaled_curves);
    let total = scaled.len();
    let overlap = compared as f64 / total as f64;
    overlap_flags(
        &mut flags,
        (quality, compared),
        total,
        overlap,
        model_misses,
    );
    Ok(Collapse {
        reference_v0: central.reference_v0,
        master: central.master,
        chi2: central.chi2,
        dof: central.dof,
        quality,
        compared,
        overlap,
        resamples: replicas.len(),
        error_scale,
        points: lengths,
        scaled,
        flags,
    })
}

/// The flags of the fit at `central` (`single`: the v0 left out with a
/// single N), the scale of its errors, and whether the master curve misses
/// the points.
fn fit_flags(central: &Estimate, single: &[f64]) -> (Flags, f64, bool) {
    let mut flags = Flags::default();
    if central.beta_fixed {
        flags.push(
            FlagKind::Simplified,
            "beta held at 1: one point short of the full master curve",
        );
    }
    if !central.master_on_bound.is_empty() {
        flags.push(
            FlagKind::OnBound,
            format!(
                "master curve {} on the bound of its range: the data do not fix its shape",
                central.master_on_bound.join(", ")
            ),
        );
    }
    if central.reference_flat {
        flags.push(
            FlagKind::PoorlyFixed,
            format!(
                "the reference v0 = {} is flat within its errors: every xi is poorly fixed",
                central.reference_v0
            ),
        );
    }
    for v0 in single {
        flags.push(
            FlagKind::LeftOut,
            format!("v0 = {v0}: a single N, left out"),
        );
    }
    let mut model_misses = false;
    let error_scale = if central.dof > 0 {
        (central.chi2 / central.dof as f64).sqrt().max(1.0)
    } else {
        1.0
    };
    if central.dof > 0 {
        model_misses = misses(central.chi2, central.dof, 1e-3);
        if model_misses {
            flags.push(
                FlagKind::BadFit,
                format!(
                    "the master curve misses the points: chi2/dof = {:.1} for {} dof",
                    central.chi2 / central.dof as f64,
                    central.dof
                ),
            );
        }
    }
    if error_scale >= NOTABLE_SCALE {
        flags.push(
            FlagKind::ErrorsScaled,
            format!("errors scaled by sqrt(chi2/dof) = {error_scale:.2}"),
        );
    }
    (flags, error_scale, model_misses)
}

/// Curve `c` scaled by its `ln_xi` and `ln_plateau`, as `(x, y, dy)` in
/// logs sorted by x; its points, unlogged, pushed to `scaled` in N's order.
fn scaled_curve(
    c: &Curve,
    ln_xi: f64,
    ln_plateau: f64,
    scaled: &mut Vec<Scaled>,
) -> Vec<(f64, f64, f64)> {
    let mut curve: Vec<(f64, f64, f64)> = (0..c.x.len())
        .map(|k| (c.x[k] - 2.0 * ln_xi, c.y[k] - ln_plateau, c.s[k]))
        .collect();
    for (k, &(x, y, s)) in curve.iter().enumerate() {
        scaled.push(Scaled {
            v0: c.v0,
            n: c.n[k],
            x: x.exp(),
            y: y.exp(),
            y_err: y.exp() * s,
        });
    }
    curve.sort_by(|a, b| a.0.total_cmp(&b.0));
    curve
}

/// The length and plateau of curve `c` (the `i`th), their errors from the
/// refits' spread scaled by `error_scale`, and their flags.
fn length(
    c: &Curve,
    i: usize,
    central: &Estimate,
    replicas: &[Estimate],
    error_scale: f64,
) -> Length {
    let (ln_xi, ln_plateau) = (central.ln_xi[i], central.ln_plateau[i]);
    let xis: Vec<f64> = replicas
        .iter()
        .filter_map(|r| r.at(c.v0))
        .map(|x| x.0)
        .collect();
    let plateaus: Vec<f64> = replicas
        .iter()
        .filter_map(|r| r.at(c.v0))
        .map(|x| x.1)
        .collect();
    let mut length_flags = Flags::default();
    let reach = central.master.ln_f(c.x[c.x.len() - 1] - 2.0 * ln_xi).exp();
    if reach.max(1.0 / reach) > PLATEAU_REACHED {
        length_flags.push(
            FlagKind::Extrapolated,
            format!("plateau extrapolated: the largest N is at {reach:.2} of it"),
        );
    }
    if central.xi_on_bound[i] {
        length_flags.push(
            FlagKind::OnBound,
            "xi on the bound of its search: the data do not fix it",
        );
    }
    let is_reference = c.v0 == central.reference_v0;
    for (what, values) in [("xi", &xis), ("plateau", &plateaus)] {
        let far = far_replicas(values);
        if far * 10 > values.len() {
            length_flags.push(
                FlagKind::Resampling,
                format!(
                    "{what}: {far} of {} refits lie far from the rest (another valley of the fit)",
                    values.len()
                ),
            );
        }
    }
    Length {
        v0: c.v0,
        xi: ln_xi.exp(),
        xi_err: if is_reference {
            Some(0.0)
        } else if central.xi_on_bound[i] {
            // The search's edge, not the data, stopped it.
            None
        } else {
            spread(&xis).map(|e| e * error_scale)
        },
        plateau: ln_plateau.exp(),
        plateau_err: spread(&plateaus).map(|e| e * error_scale),
        flags: length_flags,
    }
}

/// The flags of the curves' overlap: `compared` of `total` points within
/// another curve's range, and their Houdayer–Hartmann `quality`.
fn overlap_flags(
    flags: &mut Flags,
    (quality, compared): (f64, usize),
    total: usize,
    overlap: f64,
    model_misses: bool,
) {
    if overlap < MIN_OVERLAP {
        flags.push(
            FlagKind::SparseSizes,
            format!(
                "little overlap: {compared} of {total} points lie within another curve's range"
            ),
        );
    }
    if compared > 0 && quality > MAX_QUALITY {
        // S compares each point with a straight line through two points of
        // another curve: on sparse sizes a strongly curved master curve
        // alone lifts it. Say which of the two it is.
        if model_misses {
            flags.push(
                FlagKind::MasterOff,
                format!("S = {quality:.1}: the curves do not fall on one master curve"),
            );
        } else {
            flags.push(FlagKind::SparseSizes, format!(
                "S = {quality:.1} while the master curve fits: the sizes are too sparse for S's straight-line comparison"
            ));
        }
    }
}

/// The collapse of `points` pinned at `reference_v0`, with errors from
/// refits of resampled data: `replica(r, k)` is the value of `points[k]` in
/// resample `r` (NaN or non-positive: missing there, and that resample is
/// left out, as in the power-law fits). Each resample keeps the data's
/// relative errors as weights and is refitted from the normal start.
/// Returns the refits too (`None` where one failed or was left out), for
/// numbers derived from several collapses at once.
pub fn with_replicas(
    points: &[CurvePoint],
    reference_v0: Option<f64>,
    resamples: usize,
    replica: impl Fn(usize, usize) -> f64,
) -> (Result<Collapse, CollapseError>, Vec<Option<Estimate>>) {
    let central = match estimate(points, reference_v0) {
        Ok(c) => c,
        Err(e) => return (Err(e), Vec::new()),
    };
    let refits: Vec<Option<Estimate>> = (0..resamples)
        .map(|r| {
            let resampled: Vec<CurvePoint> = points
                .iter()
                .enumerate()
                .filter_map(|(k, p)| {
                    let value = replica(r, k);
                    (value > 0.0 && value.is_finite()).then(|| CurvePoint {
                        value,
                        error: p.error / p.value * value,
                        ..*p
                    })
                })
                .collect();
            // A resample that lost a point is a different fit: it is left
            // out, as the power-law fits leave theirs.
            (resampled.len() == points.len())
                .then(|| estimate(&resampled, Some(central.reference_v0)).ok())
                .flatten()
        })
        .collect();
    let fitted: Vec<Estimate> = refits.iter().flatten().cloned().collect();
    let mut summary = summarise(points, &central, &fitted);
    if let Ok(c) = summary.as_mut() {
        let lost = resamples - fitted.len();
        if lost * 10 > resamples {
            c.flags.push(FlagKind::Resampling, format!(
                "errors from {} of {resamples} resamples: the others lost a point (a lower-bound tau, a chi4 peak at the edge) or failed",
                fitted.len()
            ));
        }
    }
    (summary, refits)
}

/// Collapses the points of one `p0` with errors from a parametric bootstrap:
/// data redrawn about the fitted curve within their errors, each refitted
/// from the normal start. `label` seeds the bootstrap.
pub fn collapse(
    points: &[CurvePoint],
    reference_v0: Option<f64>,
    label: &str,
) -> Result<Collapse, CollapseError> {
    let central = estimate(points, reference_v0)?;
    let fitted: Vec<f64> = points
        .iter()
        .map(|p| {
            central.at(p.v0).map_or(f64::NAN, |(xi, plateau)| {
                plateau * central.master.ln_f((p.n as f64).ln() - 2.0 * xi.ln()).exp()
            })
        })
        .collect();
    let mut rng = generator(label);
    let draws: Vec<Vec<f64>> = (0..COLLAPSE_RESAMPLES)
        .map(|_| {
            points
                .iter()
                .zip(&fitted)
                .map(|(p, &f)| redraw(&mut rng, f, p.error / p.value))
                .collect()
        })
        .collect();
    with_replicas(
        points,
        Some(central.reference_v0),
        COLLAPSE_RESAMPLES,
        |r, k| draws[r][k],
    )
    .0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let curves = vec![
            Curve {
                v0: 0.3,
                n: vec![36, 100, 400],
                x: vec![36f64.ln(), 100f64.ln(), 400f64.ln()],
                y: vec![0.5, 1.1, 1.4],
                s: vec![0.02, 0.03, 0.05],
            },
            Curve {
                v0: 0.5,
                n: vec![36, 144],
                x: vec![36f64.ln(), 144f64.ln()],
                y: vec![0.9, 1.0],
                s: vec![0.02, 0.04],
            },
        ];
        let layout = Layout {
            curves: 2,
            reference: 1,
            bounded: true,
        };
        let problem = Problem {
            curves: &curves,
            layout,
            points: 5,
        };
        // The lower crossover (gap e^0.4) close enough to the points to
        // matter in every derivative.
        let p = vec![0.7, 1.3, 1.1, 0.9, 0.2, 2.5, 0.4];
        let mut r = vec![0.0; 5];
        let mut j = DMatrix::zeros(5, 7);
        problem.eval(&p, &mut r, Some(&mut j));
        for k in 0..7 {
            let h = 1e-6;
            let (mut up, mut down) = (p.clone(), p.clone());
            up[k] += h;
            down[k] -= h;
            let (mut ru, mut rd) = (vec![0.0; 5], vec![0.0; 5]);
            problem.eval(&up, &mut ru, None);
            problem.eval(&down, &mut rd, None);
            for row in 0..5 {
                let fd = (ru[row] - rd[row]) / (2.0 * h);
                assert!(
                    (fd - j[(row, k)]).abs() < 1e-5 * (1.0 + fd.abs()),
                    "d r{row} / d p{k}: {} vs {fd}",
                    j[(row, k)]
                );
            }
        }
    }

    #[test]
    fn the_lower_crossover_levels_the_curve_off_and_its_limit_is_the_unbounded_curve() {
        let unbounded = MasterCurve {
            alpha: -0.5,
            beta: 1.5,
            u0: 20.0,
            u1: None,
        };
        for ln_u in [-6.0, 0.0, 2.0, 3.0, 8.0] {
            let u: f64 = f64::exp(ln_u);
            let closed = (1.0 + (20.0 / u).powf(1.5)).powf(0.5 / 1.5);
            assert!((unbounded.ln_f(ln_u).exp() / closed - 1.0).abs() < 1e-12);
            let far = MasterCurve {
                u1: Some(1e-9),
                ..unbounded
            };
            assert!((far.ln_f(ln_u) - unbounded.ln_f(ln_u)).abs() < 1e-9);
        }
        let bounded = MasterCurve {
            u1: Some(2.0),
            ..unbounded
        };
        let level = bounded.small_u_level().unwrap();
        assert!((level - 10f64.powf(0.5)).abs() < 1e-12);
        assert!((bounded.ln_f(-30.0).exp() / level - 1.0).abs() < 1e-9);
        assert!(bounded.ln_f(30.0).abs() < 1e-12);
    }

    #[test]
    fn a_resample_that_lost_a_point_is_left_out_of_the_errors() {
        let master = MasterCurve {
            alpha: 1.0,
            beta: 1.0,
            u0: 1.0,
            u1: None,
        };
        let mut points = Vec::new();
        for (v0, xi, plateau) in [(0.3, 3.0, 8.0), (0.5, 2.0, 5.0), (0.7, 1.0, 3.0)] {
            for n in [4usize, 9, 16, 36] {
                let u = n as f64 / (xi * xi);
                let value = plateau * master.ln_f(f64::ln(u)).exp();
                points.push(CurvePoint {
                    v0,
                    n,
                    value,
                    error: 0.02 * value,
                });
            }
        }
        // Every odd resample has no value for the first point.
        let (c, refits) = with_replicas(&points, None, 10, |r, k| {
            if k == 0 && r % 2 == 1 {
                f64::NAN
            } else {
                points[k].value * (1.0 + 0.01 * ((r * 7 + k * 3) % 5) as f64 - 0.02)
            }
        });
        let c = c.unwrap();
        assert_eq!(c.resamples, 5);
        assert!(c.flags.has("errors from 5 of 10 resamples"), "{}", c.flags);
        assert!(refits.iter().skip(1).step_by(2).all(Option::is_none));
        assert!(refits.iter().step_by(2).all(Option::is_some));
    }

    #[test]
    fn softplus_is_stable_at_both_ends() {
        assert_eq!(softplus(-800.0), 0.0);
        assert_eq!(softplus(800.0), 800.0);
        assert!((softplus(0.0) - 2f64.ln()).abs() < 1e-15);
    }
}
