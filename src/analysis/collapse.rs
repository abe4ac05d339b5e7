//! Finite-size-scaling collapse (physics.md §4):
//!
//! ```text
//! Q(N, v0) / Q_inf(v0) = f(N / xi(v0)^2)
//! ```
//!
//! for one `p0`, with one master curve `f` for all `v0`. The unknowns per
//! `v0` are `xi` and the plateau `Q_inf`. Two constants are not fixed by a
//! collapse, so both are pinned at the **reference v0, the largest v0 of the
//! p0** (the most fluid state, with the shortest length): `xi_ref = 1`, so
//! every `xi` is in units of the reference's, and `Q_inf(ref)` is the
//! reference's value at its largest `N`, where its curve has reached the
//! plateau.
//!
//! The quality is Houdayer and Hartmann's `S` (Phys. Rev. B 70, 014418,
//! 2004), in log-log coordinates `x = ln(N / xi^2)`, `y = ln(Q / Q_inf)`:
//! each point against a weighted straight-line fit through the points of the
//! other curves that bracket it, weighted by both errors. It is minimised with
//! Nelder–Mead (`argmin`); errors come from a parametric bootstrap on the
//! points' errors, which for the service are themselves bootstrap errors over
//! seeds.

use argmin::core::{CostFunction, Error, Executor};
use argmin::solver::neldermead::NelderMead;
use serde::Serialize;

use super::bootstrap::{generator, normal, std_dev};

/// Resamples of the collapse bootstrap (each one a Nelder–Mead run).
pub const COLLAPSE_RESAMPLES: usize = 40;

/// One measured point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Point {
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub value: f64,
    pub error: f64,
}

/// The fitted length and plateau of one `v0`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Length {
    pub v0: f64,
    pub xi: f64,
    pub xi_err: Option<f64>,
    pub plateau: f64,
    pub plateau_err: Option<f64>,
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
    /// `S` at the optimum (about 1 for a collapse within the errors).
    pub quality: f64,
    pub points: Vec<Length>,
    pub scaled: Vec<Scaled>,
}

/// Why a collapse was not attempted.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CollapseError {
    #[error("a collapse needs at least two v0 values with at least two N each; have {0}")]
    TooFewCurves(usize),
    #[error("values must be positive and finite (v0 = {v0}, N = {n})")]
    BadValue { v0: f64, n: usize },
}

/// One `v0`'s points, sorted by N.
#[derive(Clone, Debug)]
struct Curve {
    v0: f64,
    ln_n: Vec<f64>,
    ln_q: Vec<f64>,
    /// Relative errors: the errors of `ln Q`.
    d_ln_q: Vec<f64>,
    n: Vec<usize>,
}

/// The cost: S for the parameters `[ln xi_i (i != ref)..., ln Qinf_i (i != ref)...]`.
struct Quality<'a> {
    curves: &'a [Curve],
    reference: usize,
    ref_ln_plateau: f64,
}

impl Quality<'_> {
    fn unpack(&self, p: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let m = self.curves.len();
        let mut ln_xi = vec![0.0; m];
        let mut ln_plateau = vec![self.ref_ln_plateau; m];
        let mut k = 0;
        for i in 0..m {
            if i != self.reference {
                ln_xi[i] = p[k];
                ln_plateau[i] = p[m - 1 + k];
                k += 1;
            }
        }
        (ln_xi, ln_plateau)
    }

    fn scaled(&self, p: &[f64]) -> Vec<Vec<(f64, f64, f64)>> {
        let (ln_xi, ln_plateau) = self.unpack(p);
        self.curves
            .iter()
            .enumerate()
            .map(|(i, c)| {
                (0..c.ln_n.len())
                    .map(|j| {
                        (
                            c.ln_n[j] - 2.0 * ln_xi[i],
                            c.ln_q[j] - ln_plateau[i],
                            c.d_ln_q[j],
                        )
                    })
                    .collect()
            })
            .collect()
    }
}

/// Houdayer–Hartmann `S` of scaled curves, each sorted by x; with the number
/// of points that had neighbours on other curves.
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

impl Quality<'_> {
    /// `S`, the number of points compared, and the number of points.
    fn evaluate(&self, p: &[f64]) -> (f64, usize, usize) {
        let mut scaled = self.scaled(p);
        for c in scaled.iter_mut() {
            c.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let (s, terms) = houdayer_hartmann(&scaled);
        (s, terms, scaled.iter().map(|c| c.len()).sum())
    }
}

impl CostFunction for Quality<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, p: &Self::Param) -> Result<f64, Error> {
        let (s, terms, points) = self.evaluate(p);
        // S averages over the points that have neighbours on other curves.
        // Curves pushed apart leave little to compare and a meaninglessly
        // small S, so the points without neighbours cost a little, and below
        // a quarter of the points compared a lot. (A large price for every
        // point without neighbours would bias the lengths to full overlap.)
        let needed = (points / 4).max(3);
        let penalty = if terms < needed {
            10.0 * (needed - terms) as f64
        } else {
            0.0
        };
        Ok(s + FIT_OVERLAP_PREFERENCE * (points - terms) as f64 / points as f64 + penalty)
    }
}

/// Weight of the fraction of points without neighbours in the fit.
const FIT_OVERLAP_PREFERENCE: f64 = 1.0;

/// How hard Nelder–Mead works: the fit itself, and each bootstrap refit
/// (which starts at the optimum and only has to follow the noise).
#[derive(Clone, Copy)]
struct Effort {
    rounds: usize,
    max_iters: u64,
}

const FIT: Effort = Effort {
    rounds: 3,
    max_iters: 3000,
};
const REFIT: Effort = Effort {
    rounds: 1,
    max_iters: 400,
};

fn minimise(problem: Quality<'_>, start: &[f64], effort: Effort) -> (Vec<f64>, f64) {
    if start.is_empty() {
        let cost = problem.cost(&Vec::new()).unwrap_or(f64::INFINITY);
        return (Vec::new(), cost);
    }
    let mut best = start.to_vec();
    let mut best_cost = f64::INFINITY;
    // Restarting from the optimum with a fresh simplex escapes the collapse
    // of the simplex that Nelder–Mead suffers in many dimensions.
    for round in 0..effort.rounds {
        let step = if round == 0 && effort.rounds > 1 {
            0.3
        } else {
            0.05
        };
        let mut simplex = vec![best.clone()];
        for k in 0..best.len() {
            let mut p = best.clone();
            p[k] += step;
            simplex.push(p);
        }
        let solver = match NelderMead::new(simplex).with_sd_tolerance(1e-10) {
            Ok(s) => s,
            Err(_) => break,
        };
        let problem_round = Quality {
            curves: problem.curves,
            reference: problem.reference,
            ref_ln_plateau: problem.ref_ln_plateau,
        };
        match Executor::new(problem_round, solver)
            .configure(|s| s.max_iters(effort.max_iters))
            .run()
        {
            Ok(result) => {
                if let Some(p) = result.state.best_param.clone() {
                    if result.state.best_cost <= best_cost {
                        best_cost = result.state.best_cost;
                        best = p;
                    }
                }
            }
            Err(_) => break,
        }
    }
    (best, best_cost)
}

fn curves_of(points: &[Point]) -> Result<Vec<Curve>, CollapseError> {
    let mut v0s: Vec<f64> = points.iter().map(|p| p.v0).collect();
    v0s.sort_by(f64::total_cmp);
    v0s.dedup();
    let mut curves = Vec::new();
    for v0 in v0s {
        let mut pts: Vec<&Point> = points.iter().filter(|p| p.v0 == v0).collect();
        pts.sort_by_key(|p| p.n);
        for p in &pts {
            if !(p.value > 0.0 && p.value.is_finite() && p.error.is_finite() && p.error >= 0.0) {
                return Err(CollapseError::BadValue { v0, n: p.n });
            }
        }
        if pts.len() < 2 {
            continue;
        }
        curves.push(Curve {
            v0,
            ln_n: pts.iter().map(|p| (p.n as f64).ln()).collect(),
            ln_q: pts.iter().map(|p| p.value.ln()).collect(),
            // A zero error would give a point infinite weight; floor at 0.1%.
            d_ln_q: pts.iter().map(|p| (p.error / p.value).max(1e-3)).collect(),
            n: pts.iter().map(|p| p.n).collect(),
        });
    }
    if curves.len() < 2 {
        return Err(CollapseError::TooFewCurves(curves.len()));
    }
    Ok(curves)
}

/// The starting point: curves placed one by one, from the reference towards
/// the smallest v0, each by a grid search over its `(ln xi, ln Q_inf)`
/// against the curves already placed (its neighbours in v0 carry the shape
/// of the master curve where the reference may show only its plateau).
/// Nelder–Mead from a blind start stops in the local minima that S has
/// wherever points enter or leave the brackets of other curves; from here it
/// only refines.
fn start(curves: &[Curve], reference: usize, ref_ln_plateau: f64) -> Vec<f64> {
    let m = curves.len();
    let mut ln_xi = vec![0.0; m];
    let mut ln_plateau = vec![ref_ln_plateau; m];
    let mut placed: Vec<Curve> = vec![shifted(&curves[reference], 0.0, ref_ln_plateau)];
    for i in (0..m).filter(|&i| i != reference).rev() {
        let c = &curves[i];
        // The plateau is where the curve heads as N grows: at or above the
        // largest value for a quantity growing with N (chi4), at or below the
        // smallest for one falling with N (tau of small systems).
        let top = c.ln_q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let bottom = c.ln_q.iter().copied().fold(f64::INFINITY, f64::min);
        let growing = c.ln_q.last() >= c.ln_q.first();
        let (low, span) = if growing {
            (top - 1.0, 2.5)
        } else {
            (bottom - 1.5, 2.5)
        };
        let steps = 25;
        let mut best = (0.0, top, f64::INFINITY);
        for gx in 0..=60 {
            let lx = -3.0 + 6.0 * gx as f64 / 60.0;
            for gp in 0..=steps {
                let lp = low + span * gp as f64 / steps as f64;
                let mut trial = placed.clone();
                trial.push(shifted(c, lx, lp));
                // The placed curves are already scaled: all parameters zero.
                let problem = Quality {
                    curves: &trial,
                    reference: 0,
                    ref_ln_plateau: 0.0,
                };
                let zeros = vec![0.0; 2 * (trial.len() - 1)];
                // Where only plateaus overlap, S cannot tell shifts apart;
                // for the start, prefer the placement that compares the most.
                let (s, terms, points) = problem.evaluate(&zeros);
                let cost = s + OVERLAP_PREFERENCE * (points - terms) as f64 / points as f64;
                if cost < best.2 {
                    best = (lx, lp, cost);
                }
            }
        }
        ln_xi[i] = best.0;
        ln_plateau[i] = best.1;
        placed.push(shifted(c, best.0, best.1));
    }
    let mut p: Vec<f64> = (0..m)
        .filter(|&i| i != reference)
        .map(|i| ln_xi[i])
        .collect();
    p.extend((0..m).filter(|&i| i != reference).map(|i| ln_plateau[i]));
    p
}

/// Weight of the fraction of points without neighbours in the start search.
const OVERLAP_PREFERENCE: f64 = 10.0;

/// A curve in scaled coordinates: `ln N - 2 ln xi` and `ln Q - ln Q_inf`.
fn shifted(c: &Curve, ln_xi: f64, ln_plateau: f64) -> Curve {
    let mut s = c.clone();
    for x in s.ln_n.iter_mut() {
        *x -= 2.0 * ln_xi;
    }
    for y in s.ln_q.iter_mut() {
        *y -= ln_plateau;
    }
    s
}

/// Collapses the points of one `p0`. `label` seeds the bootstrap.
pub fn collapse(points: &[Point], label: &str) -> Result<Collapse, CollapseError> {
    let curves = curves_of(points)?;
    let reference = curves.len() - 1;
    let ref_ln_plateau = *curves[reference].ln_q.last().expect("two points");
    let problem = Quality {
        curves: &curves,
        reference,
        ref_ln_plateau,
    };
    let (best, _) = minimise(problem, &start(&curves, reference, ref_ln_plateau), FIT);
    let quality_of = Quality {
        curves: &curves,
        reference,
        ref_ln_plateau,
    };
    let (ln_xi, ln_plateau) = quality_of.unpack(&best);
    let (quality, _, _) = quality_of.evaluate(&best);

    // Parametric bootstrap: redraw every point within its error.
    let mut rng = generator(label);
    let m = curves.len();
    let mut xi_samples: Vec<Vec<f64>> = vec![Vec::new(); m];
    let mut plateau_samples: Vec<Vec<f64>> = vec![Vec::new(); m];
    for _ in 0..COLLAPSE_RESAMPLES {
        let redrawn: Vec<Curve> = curves
            .iter()
            .map(|c| {
                let mut c = c.clone();
                for j in 0..c.ln_q.len() {
                    c.ln_q[j] += c.d_ln_q[j] * normal(&mut rng);
                }
                c
            })
            .collect();
        let ref_plateau = *redrawn[reference].ln_q.last().expect("two points");
        let problem = Quality {
            curves: &redrawn,
            reference,
            ref_ln_plateau: ref_plateau,
        };
        let (p, _) = minimise(problem, &best, REFIT);
        let unpack = Quality {
            curves: &redrawn,
            reference,
            ref_ln_plateau: ref_plateau,
        };
        let (x, q) = unpack.unpack(&p);
        for i in 0..m {
            xi_samples[i].push(x[i].exp());
            plateau_samples[i].push(q[i].exp());
        }
    }

    let mut scaled = Vec::new();
    for (i, c) in curves.iter().enumerate() {
        for j in 0..c.n.len() {
            scaled.push(Scaled {
                v0: c.v0,
                n: c.n[j],
                x: (c.ln_n[j] - 2.0 * ln_xi[i]).exp(),
                y: (c.ln_q[j] - ln_plateau[i]).exp(),
                y_err: (c.ln_q[j] - ln_plateau[i]).exp() * c.d_ln_q[j],
            });
        }
    }
    let points = curves
        .iter()
        .enumerate()
        .map(|(i, c)| Length {
            v0: c.v0,
            xi: ln_xi[i].exp(),
            xi_err: if i == reference {
                Some(0.0)
            } else {
                std_dev(&xi_samples[i])
            },
            plateau: ln_plateau[i].exp(),
            plateau_err: std_dev(&plateau_samples[i]),
        })
        .collect();
    Ok(Collapse {
        reference_v0: curves[reference].v0,
        quality,
        points,
        scaled,
    })
}
