//! The beta regime of mode-coupling theory around the plateau of Fs:
//!
//! ```text
//! early:  Fs = f + A t^(-a)
//! late:   Fs = f - B t^(b)
//! Gamma(1-a)^2 / Gamma(1-2a) = lambda = Gamma(1+b)^2 / Gamma(1+2b)
//! gamma_MCT = 1/(2a) + 1/(2b)
//! ```
//!
//! The plateau is looked for where `|dFs/d ln t|` is smallest between
//! Fs = 0.95 and Fs = 0.3, and counts as a plateau only if the slope there is
//! under a third of the steepest slope of that range. Each side is then a
//! straight line in log-log (`ln |Fs - f|` against `ln t`) through the points
//! between 0.02 and 0.25 from the plateau (closer in, the crossover of the
//! two power laws bends both lines), and `f` itself is the value (within 0.05 of
//! Fs at the flattest point) that makes both sides straightest.

use serde::Serialize;
use statrs::function::gamma::gamma;

use super::linefit::line;

/// The beta regime of Fs around its plateau.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct BetaRegime {
    pub plateau: f64,
    pub t_plateau: f64,
    /// Before the plateau `Fs = f + A t^-a`: `a` and `A`.
    pub a: f64,
    pub early_amplitude: f64,
    /// After it `Fs = f - B t^b`: `b` and `B`.
    pub b: f64,
    pub late_amplitude: f64,
    /// `Gamma(1-a)^2 / Gamma(1-2a)` (needs a < 1/2).
    pub lambda_from_a: Option<f64>,
    /// `Gamma(1+b)^2 / Gamma(1+2b)`.
    pub lambda_from_b: f64,
    /// `1/(2a) + 1/(2b)`, to compare with the fitted gamma of tau.
    pub gamma_mct: f64,
}

/// Both sides of a plateau, `f + A t^-a` before it and `f - B t^b` after.
#[derive(Clone, Copy)]
struct Sides {
    a: f64,
    early_amplitude: f64,
    b: f64,
    late_amplitude: f64,
    /// The two lines' mean squared residuals, summed.
    residual: f64,
}

/// The lags between Fs = 0.95 and 0.3 (`ln t`, Fs), `|dFs/d ln t|` at
/// each inner one (`slopes[k - 1]` is lag `k`'s), and the index among them
/// of the flattest point if it is a plateau: its slope under a third of the
/// steepest of that range.
type Flattest = (Vec<f64>, Vec<f64>, Vec<f64>, usize);

fn flattest(t: &[f64], fs: &[f64]) -> Option<Flattest> {
    let idx: Vec<usize> = (0..t.len())
        .filter(|&i| t[i] > 0.0 && fs[i].is_finite() && fs[i] < 0.95 && fs[i] > 0.3)
        .collect();
    if idx.len() < 7 {
        return None;
    }
    let ln_t: Vec<f64> = idx.iter().map(|&i| t[i].ln()).collect();
    let f: Vec<f64> = idx.iter().map(|&i| fs[i]).collect();
    let slopes: Vec<f64> = (1..idx.len() - 1)
        .map(|k| ((f[k + 1] - f[k - 1]) / (ln_t[k + 1] - ln_t[k - 1])).abs())
        .collect();
    let (k_min, &s_min) = slopes
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let s_max = slopes.iter().copied().fold(0.0, f64::max);
    (s_min <= s_max / 3.0).then_some((ln_t, f, slopes, k_min + 1))
}

/// The plateau of a two-step Fs: `(t, Fs)` at its flattest point between
/// Fs = 0.95 and 0.3, or `None` where Fs falls in one step. A two-step
/// decay is steeper on both sides of its plateau: the flattest point must
/// have a slope at least three times its own before it (the first step)
/// and after it (the alpha decay). A one-step decay is flattest at the
/// window's edge, just below 0.95, with nothing steeper before it.
pub fn plateau(t: &[f64], fs: &[f64]) -> Option<(f64, f64)> {
    let (ln_t, f, slopes, k) = flattest(t, fs)?;
    let own = slopes[k - 1];
    let before = slopes[..k - 1].iter().copied().fold(0.0, f64::max);
    let after = slopes[k..].iter().copied().fold(0.0, f64::max);
    (before >= 3.0 * own && after >= 3.0 * own).then(|| (ln_t[k].exp(), f[k]))
}

/// The beta-regime exponents, or `None` where the data show no plateau or
/// too few points on either side of it.
pub fn beta_regime(t: &[f64], fs: &[f64]) -> Option<BetaRegime> {
    let (ln_t, f, _, k_p) = flattest(t, fs)?;
    let idx_len = f.len();
    // The two log-log lines for a plateau value `f`, if each side has
    // three points.
    let sides = |f_plateau: f64| -> Option<Sides> {
        let side = |ks: &mut dyn Iterator<Item = usize>, above: bool| -> Option<(f64, f64, f64)> {
            let (mut xs, mut ys) = (Vec::new(), Vec::new());
            for k in ks {
                let d = if above {
                    f[k] - f_plateau
                } else {
                    f_plateau - f[k]
                };
                if d > 0.02 && d < 0.25 {
                    xs.push(ln_t[k]);
                    ys.push(d.ln());
                }
            }
            if xs.len() < 3 {
                return None;
            }
            let fit = line(&xs, &ys);
            Some((fit.slope, fit.intercept.exp(), fit.chi2 / xs.len() as f64))
        };
        let (early, big_a, r_early) = side(&mut (0..k_p), true)?;
        let (late, big_b, r_late) = side(&mut (k_p + 1..idx_len), false)?;
        Some(Sides {
            a: -early,
            early_amplitude: big_a,
            b: late,
            late_amplitude: big_b,
            residual: r_early + r_late,
        })
    };
    let mut best: Option<(f64, Sides)> = None;
    for g in 0..=100 {
        let candidate = f[k_p] - 0.05 + 0.1 * g as f64 / 100.0;
        if let Some(fit) = sides(candidate) {
            // Mode-coupling theory's range: 0 < a < 1/2 and 0 < b <= 1 (a
            // "plateau" outside it is a bend of some other curve).
            let in_range = fit.a > 0.0 && fit.a < 0.5 && fit.b > 0.0 && fit.b <= 1.0;
            if in_range && best.is_none_or(|x| fit.residual < x.1.residual) {
                best = Some((candidate, fit));
            }
        }
    }
    let (
        plateau,
        Sides {
            a,
            early_amplitude,
            b,
            late_amplitude,
            ..
        },
    ) = best?;
    Some(BetaRegime {
        plateau,
        t_plateau: ln_t[k_p].exp(),
        a,
        early_amplitude,
        b,
        late_amplitude,
        lambda_from_a: (a < 0.5).then(|| gamma(1.0 - a).powi(2) / gamma(1.0 - 2.0 * a)),
        lambda_from_b: gamma(1.0 + b).powi(2) / gamma(1.0 + 2.0 * b),
        gamma_mct: 1.0 / (2.0 * a) + 1.0 / (2.0 * b),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-step Fs has its plateau found at the level between the steps;
    /// one-step decays (exponential, stretched, compressed) have none.
    #[test]
    fn only_a_two_step_decay_has_a_plateau() {
        let t: Vec<f64> = (0..=60)
            .map(|i| 0.1 * 10f64.powf(i as f64 / 10.0))
            .collect();
        let two_step: Vec<f64> = t
            .iter()
            .map(|&x| 0.45 * (-x / 0.5).exp() + 0.55 * (-(x / 2000.0).powf(0.8)).exp())
            .collect();
        let (_, level) = plateau(&t, &two_step).expect("a plateau between the steps");
        assert!((level - 0.55).abs() < 0.03, "plateau at {level}");
        for beta in [0.7, 1.0, 1.5, 2.0] {
            let one: Vec<f64> = t.iter().map(|&x| (-(x / 237.0).powf(beta)).exp()).collect();
            assert_eq!(plateau(&t, &one), None, "stretching {beta}");
        }
    }
}
