//! Levenberg–Marquardt for small, box-bounded weighted least squares.
//!
//! The problems here (a collapse: about a dozen parameters, a few dozen
//! points) are small, so the normal equations are formed and solved by
//! Cholesky (`nalgebra`) at every step. Bounds are kept by clamping the
//! step, which is enough for bounds that only stop a parameter that the data
//! do not constrain from running away (the caller flags a parameter that
//! ends on its bound).

use nalgebra::{DMatrix, DVector};

/// A least-squares problem: residuals already divided by their errors.
pub trait Residuals {
    /// The number of residuals.
    fn residual_count(&self) -> usize;
    /// Fills `r` (length [`residual_count`](Self::residual_count)) and, when
    /// given, the Jacobian `dr/dp` (one row per residual, one column per
    /// parameter).
    fn eval(&self, p: &[f64], r: &mut [f64], jacobian: Option<&mut DMatrix<f64>>);
}

/// The answer of a minimisation.
#[derive(Clone, Debug)]
pub struct Minimum {
    pub params: Vec<f64>,
    /// The sum of squared residuals at `params`.
    pub chi2: f64,
}

/// Iterations before giving up on convergence (the last point is returned).
const MAX_ITERATIONS: usize = 300;

fn chi2(r: &[f64]) -> f64 {
    r.iter().map(|x| x * x).sum()
}

/// Minimises the sum of squared residuals within `[lower, upper]`
/// (element-wise): from each start for at most `scout` iterations, then on
/// from the lowest to convergence, so that a start in a valley far above
/// the best is not followed down its whole length.
pub fn minimise_from<P: Residuals>(
    problem: &P,
    starts: &[Vec<f64>],
    lower: &[f64],
    upper: &[f64],
    scout: usize,
) -> Minimum {
    let best = starts
        .iter()
        .map(|s| minimise_for(problem, s, lower, upper, scout))
        .min_by(|a, b| a.chi2.total_cmp(&b.chi2))
        .expect("at least one start");
    minimise_for(problem, &best.params, lower, upper, MAX_ITERATIONS)
}

fn minimise_for<P: Residuals>(
    problem: &P,
    start: &[f64],
    lower: &[f64],
    upper: &[f64],
    iterations: usize,
) -> Minimum {
    let k = start.len();
    let m = problem.residual_count();
    let clamp = |p: &mut [f64]| {
        for i in 0..k {
            p[i] = p[i].clamp(lower[i], upper[i]);
        }
    };
    let mut p = start.to_vec();
    clamp(&mut p);
    let mut r = vec![0.0; m];
    let mut jac = DMatrix::zeros(m, k);
    problem.eval(&p, &mut r, Some(&mut jac));
    let mut cost = chi2(&r);
    if !cost.is_finite() {
        return Minimum {
            params: p,
            chi2: f64::INFINITY,
        };
    }
    let mut lambda = 1e-3;
    let mut trial = vec![0.0; k];
    let mut r_trial = vec![0.0; m];
    for _ in 0..iterations {
        let jt = jac.transpose();
        let normal = &jt * &jac;
        let gradient = &jt * DVector::from_column_slice(&r);
        let mut improved = false;
        // Raise the damping until a step lowers the cost.
        while lambda < 1e12 {
            let mut damped = normal.clone();
            for i in 0..k {
                // Marquardt's scaling, floored so a column of zeros (a
                // parameter without influence) still gets a finite step.
                damped[(i, i)] += lambda * normal[(i, i)].max(1e-12);
            }
            let Some(cholesky) = damped.clone().cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let mut step = cholesky.solve(&(-&gradient));
            // A parameter on its bound that the step pushes further out is
            // held there and the others solved for without it: clamping
            // alone leaves a step that mostly moves the held one, and the
            // fit crawls along the bound.
            let held: Vec<usize> = (0..k)
                .filter(|&i| {
                    (p[i] <= lower[i] && step[i] < 0.0) || (p[i] >= upper[i] && step[i] > 0.0)
                })
                .collect();
            if !held.is_empty() {
                let mut reduced = damped.clone();
                let mut g = -&gradient;
                for &i in &held {
                    reduced.row_mut(i).fill(0.0);
                    reduced.column_mut(i).fill(0.0);
                    reduced[(i, i)] = 1.0;
                    g[i] = 0.0;
                }
                match reduced.cholesky() {
                    Some(c) => step = c.solve(&g),
                    None => {
                        lambda *= 10.0;
                        continue;
                    }
                }
            }
            for i in 0..k {
                trial[i] = p[i] + step[i];
            }
            clamp(&mut trial);
            problem.eval(&trial, &mut r_trial, None);
            let c = chi2(&r_trial);
            if c.is_finite() && c < cost {
                let moved = (0..k).any(|i| (trial[i] - p[i]).abs() > 1e-12 * (1.0 + p[i].abs()));
                let relative = (cost - c) / cost.max(1e-300);
                p.copy_from_slice(&trial);
                cost = c;
                lambda = (lambda / 3.0).max(1e-12);
                improved = moved && relative > 1e-10 && cost > 1e-28;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
        problem.eval(&p, &mut r, Some(&mut jac));
    }
    Minimum {
        params: p,
        chi2: cost,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y = a exp(-b x) through exact data.
    struct Decay {
        x: Vec<f64>,
        y: Vec<f64>,
    }

    impl Residuals for Decay {
        fn residual_count(&self) -> usize {
            self.x.len()
        }
        fn eval(&self, p: &[f64], r: &mut [f64], jacobian: Option<&mut DMatrix<f64>>) {
            for (i, (&x, &y)) in self.x.iter().zip(&self.y).enumerate() {
                r[i] = p[0] * (-p[1] * x).exp() - y;
            }
            if let Some(j) = jacobian {
                for (i, &x) in self.x.iter().enumerate() {
                    j[(i, 0)] = (-p[1] * x).exp();
                    j[(i, 1)] = -p[0] * x * (-p[1] * x).exp();
                }
            }
        }
    }

    #[test]
    fn recovers_exact_parameters_and_respects_bounds() {
        let x: Vec<f64> = (0..10).map(|i| i as f64 * 0.3).collect();
        let y = x.iter().map(|x| 2.5 * (-0.7 * x).exp()).collect();
        let problem = Decay { x, y };
        let m = minimise_from(&problem, &[vec![1.0, 0.1]], &[0.0, 0.0], &[10.0, 10.0], 5);
        assert!((m.params[0] - 2.5).abs() < 1e-8, "{:?}", m.params);
        assert!((m.params[1] - 0.7).abs() < 1e-8, "{:?}", m.params);
        // With b held below its true value, the fit ends on the bound.
        let m = minimise_from(&problem, &[vec![1.0, 0.1]], &[0.0, 0.0], &[10.0, 0.5], 5);
        assert_eq!(m.params[1], 0.5);
    }
}
