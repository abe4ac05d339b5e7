//! The one straight-line least-squares fit every estimator here uses.

/// A fitted line `y = intercept + slope u`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line {
    pub intercept: f64,
    pub slope: f64,
    /// `sum w (y - line)^2`.
    pub chi2: f64,
}

/// The weighted straight line through `(u, y)` with weights `w`; equal
/// weights give ordinary least squares.
pub fn weighted_line(u: &[f64], y: &[f64], w: &[f64]) -> Line {
    let k: f64 = w.iter().sum();
    let ku: f64 = w.iter().zip(u).map(|(w, u)| w * u).sum();
    let ky: f64 = w.iter().zip(y).map(|(w, y)| w * y).sum();
    // Centred sums: the plain formula loses digits when u sits far from 0
    // (lags of 10^3 and more).
    let (mu, my) = (ku / k, ky / k);
    let suu: f64 = w.iter().zip(u).map(|(w, u)| w * (u - mu).powi(2)).sum();
    let suy: f64 = w
        .iter()
        .zip(u)
        .zip(y)
        .map(|((w, u), y)| w * (u - mu) * (y - my))
        .sum();
    let slope = suy / suu;
    let intercept = my - slope * mu;
    let chi2 = w
        .iter()
        .zip(u)
        .zip(y)
        .map(|((w, u), y)| w * (y - intercept - slope * u).powi(2))
        .sum();
    Line {
        intercept,
        slope,
        chi2,
    }
}

/// [`weighted_line`] with every weight 1.
pub fn line(u: &[f64], y: &[f64]) -> Line {
    weighted_line(u, y, &vec![1.0; u.len()])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_exact_line_comes_back_exactly_with_zero_chi2() {
        let u = [1000.0, 1001.0, 1003.0, 1010.0];
        let y: Vec<f64> = u.iter().map(|u| 2.5 - 0.75 * u).collect();
        let fit = weighted_line(&u, &y, &[1.0, 4.0, 0.5, 2.0]);
        assert!((fit.slope + 0.75).abs() < 1e-12, "{fit:?}");
        assert!((fit.intercept - 2.5).abs() < 1e-9, "{fit:?}");
        assert!(fit.chi2 < 1e-18, "{fit:?}");
    }

    #[test]
    fn weights_pull_the_line_towards_the_trusted_points() {
        // Two points on y = 0 and one off it: a light weight on the outlier
        // leaves the line near y = 0; a heavy one pins the line to it, and
        // the slope is then the best through (2, 3): 9/5 by hand.
        let u = [0.0, 1.0, 2.0];
        let y = [0.0, 0.0, 3.0];
        let light = weighted_line(&u, &y, &[1.0, 1.0, 1e-9]);
        let heavy = weighted_line(&u, &y, &[1.0, 1.0, 1e6]);
        assert!(light.slope.abs() < 1e-5, "{light:?}");
        assert!((heavy.slope - 1.8).abs() < 1e-5, "{heavy:?}");
        // Equal weights: ordinary least squares, slope 1.5 by hand.
        assert!((line(&u, &y).slope - 1.5).abs() < 1e-12);
    }
}
