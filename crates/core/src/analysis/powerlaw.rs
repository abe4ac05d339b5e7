//! Mode-coupling power laws in `v0^2` (docs/model.md §4):
//!
//! ```text
//! Q = A (v0^2 - vc^2)^p
//! ```
//!
//! with `p = -gamma` for tau, `-delta` for chi4_peak, `-nu` for xi_d and
//! `+gamma'` for D_eff. The fit is in log space, `ln Q = ln A + p ln(v0^2 - vc^2)`,
//! weighted by the relative errors: for a given `vc^2` it is a weighted
//! straight line (closed form), and `vc^2` is profiled over `[0, min v0^2)`
//! (a grid, then golden-section refinement).
//!
//! Errors come from refits of resampled data (the service's seed
//! resamples, or in [`fit`] a parametric bootstrap about the fitted line),
//! scaled by `sqrt(chi2 / dof)` when that exceeds 1; a fit whose `chi2`
//! says the power law does not describe its points, or whose `vc` sits on a
//! bound, is flagged.

use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF};

use super::bootstrap::{generator, redraw, std_dev};
use super::flags::{FlagKind, Flags};
use super::linefit::{weighted_line, Line};

/// Resamples of the parametric power-law bootstrap.
pub const FIT_RESAMPLES: usize = 200;

/// Below this p-value of `chi2`, the power law does not describe the points.
pub const MIN_P_VALUE: f64 = 0.01;

/// One point: `error` is the 1-sigma error of `value`, positive (a point
/// without an error is left out by the caller).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, utoipa::ToSchema)]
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
    /// Points less the three parameters.
    pub dof: usize,
    /// `chi2 / dof` (none without degrees of freedom).
    pub chi2_dof: Option<f64>,
    /// The errors were multiplied by this, `sqrt(chi2 / dof)`, when above 1.
    pub error_scale: f64,
    /// The resampled refits the errors come from.
    pub resamples: usize,
    pub points: Vec<FitPoint>,
    pub flags: Flags,
}

#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FitError {
    #[error("{have} points for {need} parameters: not enough to fit")]
    TooFewPoints { have: usize, need: usize },
    #[error("values and errors must be positive and finite to be fitted in log space")]
    BadValue,
    #[error("{0} distinct v0: a power law in v0 needs at least three")]
    TooFewV0(usize),
}

/// One fit without errors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    pub vc2: f64,
    pub ln_amplitude: f64,
    pub exponent: f64,
    pub chi2: f64,
    /// `vc^2` ended at 0 or at the top of its range.
    pub vc_on_bound: Option<VcBound>,
}

/// A vc^2 within this fraction of the smallest v0^2 (vc within 0.05 % of
/// the smallest v0) is on that bound. The search stops short of it, where
/// `ln(v0^2 - vc^2)` diverges, so a fit that wants the bound ends a hair
/// below it (vc = 0.21999748 for a smallest v0 of 0.22) rather than on it.
pub const VC_NEAR_SMALLEST_V0: f64 = 1e-3;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VcBound {
    Zero,
    SmallestV0,
}

/// The best `(vc^2, ln A, p, chi2)` for log values `ly` with weights `w`.
fn profile(v2: &[f64], ly: &[f64], w: &[f64]) -> Estimate {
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
        let chi2 = at(vc2).chi2;
        if chi2 < best.1 {
            best = (vc2, chi2);
        }
    }
    // Golden-section search in the grid cells around the best node.
    let h = top / grid as f64;
    let (mut a, mut b) = ((best.0 - h).max(0.0), (best.0 + h).min(top));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..60 {
        let c = b - phi * (b - a);
        let d = a + phi * (b - a);
        if at(c).chi2 < at(d).chi2 {
            b = d;
        } else {
            a = c;
        }
    }
    let refined = 0.5 * (a + b);
    let vc2 = if at(refined).chi2 <= best.1 {
        refined
    } else {
        best.0
    };
    let Line {
        intercept: ln_a,
        slope: p,
        chi2,
    } = at(vc2);
    let vc_on_bound = if vc2 <= h * 1e-3 {
        Some(VcBound::Zero)
    } else if vc2 >= upper * (1.0 - VC_NEAR_SMALLEST_V0) {
        Some(VcBound::SmallestV0)
    } else {
        None
    };
    Estimate {
        vc2,
        ln_amplitude: ln_a,
        exponent: p,
        chi2,
        vc_on_bound,
    }
}

fn check(points: &[FitPoint]) -> Result<(), FitError> {
    if points.len() < 3 {
        return Err(FitError::TooFewPoints {
            have: points.len(),
            need: 3,
        });
    }
    let ok = |p: &FitPoint| {
        p.value > 0.0 && p.value.is_finite() && p.v0 > 0.0 && p.error > 0.0 && p.error.is_finite()
    };
    if !points.iter().all(ok) {
        return Err(FitError::BadValue);
    }
    let mut v0s: Vec<f64> = points.iter().map(|p| p.v0).collect();
    v0s.sort_by(f64::total_cmp);
    v0s.dedup();
    if v0s.len() < 3 {
        return Err(FitError::TooFewV0(v0s.len()));
    }
    Ok(())
}

/// The weighted fit of `Q = A (v0^2 - vc^2)^p`, without errors.
pub fn estimate(points: &[FitPoint]) -> Result<Estimate, FitError> {
    check(points)?;
    let v2: Vec<f64> = points.iter().map(|p| p.v0 * p.v0).collect();
    let ly: Vec<f64> = points.iter().map(|p| p.value.ln()).collect();
    let w: Vec<f64> = points.iter().map(|p| (p.value / p.error).powi(2)).collect();
    Ok(profile(&v2, &ly, &w))
}

/// The fit at `central` with errors from the spread of `replicas` (refits
/// of resampled data), scaled and flagged as the module says.
pub fn summarise(points: &[FitPoint], central: &Estimate, replicas: &[Estimate]) -> PowerLaw {
    let dof = points.len().saturating_sub(3);
    let chi2_dof = (dof > 0).then(|| central.chi2 / dof as f64);
    let error_scale = chi2_dof.map_or(1.0, |c| c.sqrt().max(1.0));
    let mut flags = Flags::default();
    match central.vc_on_bound {
        Some(VcBound::Zero) => flags.push(FlagKind::OnBound, "vc^2 on its bound 0"),
        Some(VcBound::SmallestV0) => {
            flags.push(FlagKind::OnBound, "vc on its bound: the smallest v0")
        }
        None => {}
    }
    if dof == 0 {
        flags.push(
            FlagKind::NoDof,
            "no degrees of freedom: the points cannot test the power law",
        );
    } else {
        let p = 1.0 - ChiSquared::new(dof as f64).map_or(0.0, |d| d.cdf(central.chi2));
        if p < MIN_P_VALUE {
            flags.push(
                FlagKind::BadFit,
                format!(
                    "the power law does not describe the points: chi2/dof = {:.1} (p = {p:.1e})",
                    central.chi2 / dof as f64
                ),
            );
        }
    }
    if error_scale >= super::collapse::NOTABLE_SCALE {
        flags.push(
            FlagKind::ErrorsScaled,
            format!("errors scaled by sqrt(chi2/dof) = {error_scale:.2}"),
        );
    }
    let spread = |f: &dyn Fn(&Estimate) -> f64| {
        let values: Vec<f64> = replicas.iter().map(f).collect();
        std_dev(&values).map(|e| e * error_scale)
    };
    PowerLaw {
        vc: central.vc2.sqrt(),
        vc_err: spread(&|e| e.vc2.sqrt()),
        exponent: central.exponent,
        exponent_err: spread(&|e| e.exponent),
        amplitude: central.ln_amplitude.exp(),
        amplitude_err: spread(&|e| e.ln_amplitude.exp()),
        chi2: central.chi2,
        dof,
        chi2_dof,
        error_scale,
        resamples: replicas.len(),
        points: points.to_vec(),
        flags,
    }
}

/// Fits `Q = A (v0^2 - vc^2)^p` with errors from a parametric bootstrap
/// about the fitted curve; `label` seeds the bootstrap.
pub fn fit(points: &[FitPoint], label: &str) -> Result<PowerLaw, FitError> {
    let central = estimate(points)?;
    let mut rng = generator(label);
    let replicas: Vec<Estimate> = (0..FIT_RESAMPLES)
        .filter_map(|_| {
            let redrawn: Vec<FitPoint> = points
                .iter()
                .map(|p| {
                    let fitted = (central.ln_amplitude
                        + central.exponent * (p.v0 * p.v0 - central.vc2).ln())
                    .exp();
                    let relative = p.error / p.value;
                    let value = redraw(&mut rng, fitted, relative);
                    // The same relative error: the weights stay those of the data.
                    FitPoint {
                        value,
                        error: relative * value,
                        ..*p
                    }
                })
                .collect();
            estimate(&redrawn).ok()
        })
        .collect();
    Ok(summarise(points, &central, &replicas))
}

/// The `v0` where `A (v0^2 - vc^2)^p` equals `target`; needs `p != 0`.
fn v0_where(vc2: f64, amplitude: f64, exponent: f64, target: f64) -> Option<f64> {
    if exponent == 0.0 {
        return None;
    }
    let v2 = vc2 + (target / amplitude).powf(1.0 / exponent);
    (v2 > 0.0 && v2.is_finite()).then(|| v2.sqrt())
}

impl PowerLaw {
    /// The `v0` where the fitted value equals `target` (for tau = 10^3: the
    /// Angell-plot reference `v_g`); needs `p != 0`.
    pub fn v0_where(&self, target: f64) -> Option<f64> {
        v0_where(self.vc * self.vc, self.amplitude, self.exponent, target)
    }
}

impl Estimate {
    /// [`PowerLaw::v0_where`] of one refit.
    pub fn v0_where(&self, target: f64) -> Option<f64> {
        v0_where(self.vc2, self.ln_amplitude.exp(), self.exponent, target)
    }
}
