//! Mode-coupling power laws in `v0^2` (physics.md §4):
//!
//! ```text
//! Q = A (v0^2 - vc^2)^p
//! ```
//!
//! with `p = -gamma` for tau, `-delta` for chi4_peak, `-nu` for xi_d and
//! `+gamma'` for D_eff. The fit is in log space, `ln Q = ln A + p ln(v0^2 - vc^2)`,
//! weighted by the relative errors: for a given `vc^2` it is a weighted
//! straight line (closed form), and `vc^2` is profiled over `[0, min v0^2)`
//! (a grid, then golden-section refinement). Errors come from a parametric
//! bootstrap on the points' errors.

use serde::Serialize;

use super::bootstrap::{generator, normal, std_dev};

/// Resamples of the power-law bootstrap.
pub const FIT_RESAMPLES: usize = 200;

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FitPoint {
    pub v0: f64,
    pub value: f64,
    pub error: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PowerLaw {
    pub vc: f64,
    pub vc_err: Option<f64>,
    /// The exponent `p` of `(v0^2 - vc^2)^p`.
    pub exponent: f64,
    pub exponent_err: Option<f64>,
    pub amplitude: f64,
    pub amplitude_err: Option<f64>,
    /// Weighted sum of squared residuals in log space.
    pub chi2: f64,
    pub points: Vec<FitPoint>,
}

#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FitError {
    #[error("{have} points for {need} parameters: not enough to fit")]
    TooFewPoints { have: usize, need: usize },
    #[error("values must be positive and finite to be fitted in log space")]
    BadValue,
}

/// `(ln A, p, chi2)` of the weighted line through `(u, y)` with weights `w`.
fn weighted_line(u: &[f64], y: &[f64], w: &[f64]) -> (f64, f64, f64) {
    let k: f64 = w.iter().sum();
    let ku: f64 = w.iter().zip(u).map(|(w, u)| w * u).sum();
    let ky: f64 = w.iter().zip(y).map(|(w, y)| w * y).sum();
    let kuu: f64 = w.iter().zip(u).map(|(w, u)| w * u * u).sum();
    let kuy: f64 = w.iter().zip(u).zip(y).map(|((w, u), y)| w * u * y).sum();
    let delta = k * kuu - ku * ku;
    let slope = (k * kuy - ku * ky) / delta;
    let intercept = (ky - slope * ku) / k;
    let chi2 = w
        .iter()
        .zip(u)
        .zip(y)
        .map(|((w, u), y)| w * (y - intercept - slope * u).powi(2))
        .sum();
    (intercept, slope, chi2)
}

/// The best `(vc^2, ln A, p, chi2)` for log values `ly` with weights `w`.
fn profile(v2: &[f64], ly: &[f64], w: &[f64]) -> (f64, f64, f64, f64) {
    let upper = v2.iter().copied().fold(f64::INFINITY, f64::min);
    let at = |vc2: f64| {
        let u: Vec<f64> = v2.iter().map(|x| (x - vc2).ln()).collect();
        weighted_line(&u, ly, w)
    };
    // vc^2 stops short of min v0^2, where ln(v0^2 - vc^2) diverges.
    let top = upper * (1.0 - 1e-6);
    let grid = 200;
    let mut best = (0.0, f64::INFINITY);
    for g in 0..=grid {
        let vc2 = top * g as f64 / grid as f64;
        let chi2 = at(vc2).2;
        if chi2 < best.1 {
            best = (vc2, chi2);
        }
    }
    // Golden-section search in the grid cell around the best node.
    let h = top / grid as f64;
    let (mut a, mut b) = ((best.0 - h).max(0.0), (best.0 + h).min(top));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..60 {
        let c = b - phi * (b - a);
        let d = a + phi * (b - a);
        if at(c).2 < at(d).2 {
            b = d;
        } else {
            a = c;
        }
    }
    let vc2 = 0.5 * (a + b);
    let (ln_a, p, chi2) = at(vc2);
    if chi2 <= best.1 {
        (vc2, ln_a, p, chi2)
    } else {
        let (ln_a, p, chi2) = at(best.0);
        (best.0, ln_a, p, chi2)
    }
}

/// Fits `Q = A (v0^2 - vc^2)^p`; `label` seeds the bootstrap.
pub fn fit(points: &[FitPoint], label: &str) -> Result<PowerLaw, FitError> {
    if points.len() < 3 {
        return Err(FitError::TooFewPoints {
            have: points.len(),
            need: 3,
        });
    }
    if points
        .iter()
        .any(|p| !(p.value > 0.0 && p.value.is_finite() && p.v0 > 0.0 && p.error.is_finite()))
    {
        return Err(FitError::BadValue);
    }
    let v2: Vec<f64> = points.iter().map(|p| p.v0 * p.v0).collect();
    let ly: Vec<f64> = points.iter().map(|p| p.value.ln()).collect();
    // Weights from relative errors, floored at 0.1% so no point dominates.
    let sigma: Vec<f64> = points
        .iter()
        .map(|p| (p.error / p.value).max(1e-3))
        .collect();
    let w: Vec<f64> = sigma.iter().map(|s| 1.0 / (s * s)).collect();
    let (vc2, ln_a, p, chi2) = profile(&v2, &ly, &w);

    let mut rng = generator(label);
    let (mut vcs, mut ps, mut amps) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..FIT_RESAMPLES {
        let redrawn: Vec<f64> = ly
            .iter()
            .zip(&sigma)
            .map(|(y, s)| y + s * normal(&mut rng))
            .collect();
        let (b_vc2, b_ln_a, b_p, _) = profile(&v2, &redrawn, &w);
        vcs.push(b_vc2.sqrt());
        ps.push(b_p);
        amps.push(b_ln_a.exp());
    }
    Ok(PowerLaw {
        vc: vc2.sqrt(),
        vc_err: std_dev(&vcs),
        exponent: p,
        exponent_err: std_dev(&ps),
        amplitude: ln_a.exp(),
        amplitude_err: std_dev(&amps),
        chi2,
        points: points.to_vec(),
    })
}

impl PowerLaw {
    /// The `v0` where the fitted value equals `target` (for tau = 10^3: the
    /// Angell-plot reference `v_g`); needs `p != 0`.
    pub fn v0_where(&self, target: f64) -> Option<f64> {
        if self.exponent == 0.0 {
            return None;
        }
        let x = (target / self.amplitude).powf(1.0 / self.exponent);
        let v2 = self.vc * self.vc + x;
        (v2 > 0.0 && v2.is_finite()).then(|| v2.sqrt())
    }
}

/// `z` from `xi ~ tau^(1/z)`: the slope of `ln xi` against `ln tau`,
/// weighted by the errors of `ln xi`; `(z, z_err)`.
pub fn dynamic_exponent(
    tau: &[f64],
    xi: &[f64],
    xi_err: &[f64],
    label: &str,
) -> Result<(f64, Option<f64>), FitError> {
    if tau.len() < 2 {
        return Err(FitError::TooFewPoints {
            have: tau.len(),
            need: 2,
        });
    }
    if tau.iter().chain(xi).any(|x| !(*x > 0.0 && x.is_finite())) {
        return Err(FitError::BadValue);
    }
    let u: Vec<f64> = tau.iter().map(|t| t.ln()).collect();
    let y: Vec<f64> = xi.iter().map(|x| x.ln()).collect();
    let sigma: Vec<f64> = xi
        .iter()
        .zip(xi_err)
        .map(|(x, e)| (e / x).max(1e-3))
        .collect();
    let w: Vec<f64> = sigma.iter().map(|s| 1.0 / (s * s)).collect();
    let (_, slope, _) = weighted_line(&u, &y, &w);
    let mut rng = generator(label);
    let mut zs = Vec::new();
    for _ in 0..FIT_RESAMPLES {
        let redrawn: Vec<f64> = y
            .iter()
            .zip(&sigma)
            .map(|(y, s)| y + s * normal(&mut rng))
            .collect();
        zs.push(1.0 / weighted_line(&u, &redrawn, &w).1);
    }
    Ok((1.0 / slope, std_dev(&zs)))
}
