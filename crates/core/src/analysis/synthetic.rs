//! Synthetic finite-size-scaling tables of known answer, and the study of
//! the collapse estimator on them: bias, spread, and how often the reported
//! 1- and 2-sigma intervals cover the truth.
//!
//! A data set is `Q(N, v0) = Q_inf(v0) f(N / xi(v0)^2)` on a grid of sizes,
//! with Gaussian noise of a stated relative size. With `seeds = 0` each point
//! carries its true error and the errors come from the parametric bootstrap
//! ([`collapse::collapse`]); with `seeds = S` each point is the mean of `S`
//! seed values, its error their standard error, and the errors come from a
//! bootstrap over seeds with a full refit (as the service does).

use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use super::bootstrap::{generator, normal, resample, std_dev};
use super::collapse::{self, Collapse, CollapseError, CurvePoint, COLLAPSE_RESAMPLES};

/// The master curves of the study: three of the estimator's family, one not.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// `u / (1 + u)`: rising like chi4.
    Saturating,
    /// `u^2 / (1 + u^2)`: a sharper rise.
    Sharp,
    /// `(1 + 1/u)^(1/2)`: falling like tau of small systems.
    Falling,
    /// `1 - exp(-u)`: an exponential approach to the plateau, in no
    /// member of the estimator's family.
    Exponential,
    /// `1 + 2 / (1 + u)`: falling from a finite level, as tau of a small
    /// system that is large but finite.
    BoundedFalling,
    /// `1 + 4 / (1 + u^2)`: falling from a finite level through a sharper
    /// crossover.
    SharpBoundedFalling,
    /// `1 - exp(-u^0.6)`: a stretched-exponential approach to the plateau,
    /// in no member of the family either.
    Stretched,
    /// `0.2 + 0.8 u^2 / (1 + u^2)`: a logistic in `ln u`, rising from a
    /// finite level.
    Logistic,
}

impl Shape {
    pub const ALL: [Shape; 8] = [
        Shape::Saturating,
        Shape::Sharp,
        Shape::Falling,
        Shape::Exponential,
        Shape::BoundedFalling,
        Shape::SharpBoundedFalling,
        Shape::Stretched,
        Shape::Logistic,
    ];

    pub fn f(self, u: f64) -> f64 {
        match self {
            Shape::Saturating => u / (1.0 + u),
            Shape::Sharp => u * u / (1.0 + u * u),
            Shape::Falling => (1.0 + 1.0 / u).sqrt(),
            Shape::Exponential => 1.0 - (-u).exp(),
            Shape::BoundedFalling => 1.0 + 2.0 / (1.0 + u),
            Shape::SharpBoundedFalling => 1.0 + 4.0 / (1.0 + u * u),
            Shape::Stretched => 1.0 - (-u.powf(0.6)).exp(),
            Shape::Logistic => 0.2 + 0.8 * u * u / (1.0 + u * u),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Shape::Saturating => "saturating",
            Shape::Sharp => "sharp",
            Shape::Falling => "falling",
            Shape::Exponential => "exponential",
            Shape::BoundedFalling => "bounded_falling",
            Shape::SharpBoundedFalling => "sharp_bounded_falling",
            Shape::Stretched => "stretched",
            Shape::Logistic => "logistic",
        }
    }
}

/// What a synthetic campaign looks like.
#[derive(Clone, Debug, PartialEq)]
pub struct Design {
    pub shape: Shape,
    /// Ascending; the last is the reference.
    pub v0: Vec<f64>,
    pub xi: Vec<f64>,
    pub plateau: Vec<f64>,
    pub sizes: Vec<usize>,
    /// Relative error of each point.
    pub noise: f64,
    /// Seeds per state point; 0: points with stated errors.
    pub seeds: usize,
}

/// The sizes of the study: `count` square numbers from 36 to 1296, about
/// evenly spaced in log N.
pub fn sizes(count: usize) -> Vec<usize> {
    let (lo, hi) = (6f64, 36f64);
    let mut out: Vec<usize> = (0..count)
        .map(|i| {
            let side = lo * (hi / lo).powf(i as f64 / (count.max(2) - 1) as f64);
            let side = side.round() as usize;
            side * side
        })
        .collect();
    out.dedup();
    out
}

impl Design {
    /// Six v0 whose lengths span a factor 4.4 (xi^2 from 20 to 400, inside
    /// the sizes), plateaus growing as v0 falls.
    pub fn standard(shape: Shape, noise: f64, n_sizes: usize, seeds: usize) -> Design {
        Design {
            shape,
            v0: vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8],
            xi: vec![20.0, 15.0, 11.0, 8.0, 6.0, 4.5],
            plateau: vec![40.0, 25.0, 15.0, 9.0, 6.0, 4.0],
            sizes: sizes(n_sizes),
            noise,
            seeds,
        }
    }

    /// Three lengths a factor 5 apart on six sizes: each curve's range of
    /// `N / xi^2` barely reaches its neighbours'.
    pub fn barely_overlapping(noise: f64) -> Design {
        Design {
            v0: vec![0.3, 0.55, 0.8],
            xi: vec![60.0, 12.0, 2.5],
            plateau: vec![40.0, 12.0, 4.0],
            ..Design::standard(Shape::Saturating, noise, 6, 0)
        }
    }

    fn truth(&self, i: usize, n: usize) -> f64 {
        self.plateau[i] * self.shape.f(n as f64 / (self.xi[i] * self.xi[i]))
    }

    /// The true xi ratios to the reference.
    pub fn xi_ratios(&self) -> Vec<f64> {
        let reference = self.xi[self.xi.len() - 1];
        self.xi.iter().map(|x| x / reference).collect()
    }
}

/// One synthetic data set: the points and, with seeds, each point's values.
#[derive(Clone, Debug)]
pub struct DataSet {
    pub points: Vec<CurvePoint>,
    pub seed_values: Vec<Vec<f64>>,
}

pub fn generate(design: &Design, rng: &mut Xoshiro256PlusPlus) -> DataSet {
    let mut points = Vec::new();
    let mut seed_values = Vec::new();
    for (i, &v0) in design.v0.iter().enumerate() {
        for &n in &design.sizes {
            let value = design.truth(i, n);
            if design.seeds == 0 {
                points.push(CurvePoint {
                    v0,
                    n,
                    value: value * (1.0 + design.noise * normal(rng)),
                    error: design.noise * value,
                });
                continue;
            }
            // Seeds scattered so that their mean has the stated noise.
            let s = design.seeds as f64;
            let values: Vec<f64> = (0..design.seeds)
                .map(|_| value * (1.0 + design.noise * s.sqrt() * normal(rng)))
                .collect();
            let mean = values.iter().sum::<f64>() / s;
            let error = std_dev(&values).unwrap_or(0.0) / s.sqrt();
            points.push(CurvePoint {
                v0,
                n,
                value: mean,
                error,
            });
            seed_values.push(values);
        }
    }
    DataSet {
        points,
        seed_values,
    }
}

/// The estimator on one data set, with its errors as the design says.
pub fn analyse(design: &Design, data: &DataSet, label: &str) -> Result<Collapse, CollapseError> {
    if design.seeds == 0 {
        return collapse::collapse(&data.points, None, label);
    }
    let mut rng = generator(label);
    let means: Vec<Vec<f64>> = (0..COLLAPSE_RESAMPLES)
        .map(|_| {
            data.seed_values
                .iter()
                .map(|values| {
                    let picks = resample(&mut rng, values.len());
                    picks.iter().map(|&k| values[k]).sum::<f64>() / values.len() as f64
                })
                .collect()
        })
        .collect();
    collapse::with_replicas(&data.points, None, COLLAPSE_RESAMPLES, |r, k| means[r][k]).0
}

/// How one estimated quantity did over many data sets.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Coverage {
    /// Mean of (estimate - truth) / truth.
    pub bias: f64,
    /// Standard deviation of the estimates / truth.
    pub spread: f64,
    /// Mean reported error / truth.
    pub reported: f64,
    /// Mean |bias| over the mean reported error, worst of the curves.
    pub worst_bias_in_errors: f64,
    /// Fraction of estimates within 1 and 2 reported errors of the truth.
    pub cover_1sigma: f64,
    pub cover_2sigma: f64,
}

/// One row of the study.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StudyRow {
    pub shape: Shape,
    pub noise: f64,
    pub sizes: usize,
    pub seeds: usize,
    pub sets: usize,
    /// Data sets the estimator fitted.
    pub fitted: usize,
    /// Data sets whose collapse carries a flag of its own (misfit, little
    /// overlap, large S, large error scale).
    pub flagged: usize,
    /// Mean Houdayer–Hartmann S.
    pub mean_quality: f64,
    pub xi: Coverage,
    pub plateau: Coverage,
}

/// Coverage of `estimates[set][curve] = (value, error)` against `truth[curve]`.
fn coverage(estimates: &[Vec<(f64, f64)>], truth: &[f64]) -> Coverage {
    let curves = truth.len();
    let mut c = Coverage::default();
    let mut counted = 0usize;
    for (k, &t) in truth.iter().enumerate() {
        let values: Vec<(f64, f64)> = estimates.iter().map(|e| e[k]).collect();
        let n = values.len() as f64;
        if n == 0.0 {
            continue;
        }
        let mean = values.iter().map(|v| v.0).sum::<f64>() / n;
        let reported = values.iter().map(|v| v.1).sum::<f64>() / n;
        let estimates_only: Vec<f64> = values.iter().map(|v| v.0).collect();
        c.bias += (mean - t) / t;
        c.spread += std_dev(&estimates_only).unwrap_or(0.0) / t;
        c.reported += reported / t;
        c.worst_bias_in_errors = c
            .worst_bias_in_errors
            .max((mean - t).abs() / reported.max(1e-300));
        for &(v, e) in &values {
            let off = (v - t).abs();
            c.cover_1sigma += (off <= e) as u8 as f64;
            c.cover_2sigma += (off <= 2.0 * e) as u8 as f64;
            counted += 1;
        }
    }
    let curves = curves.max(1) as f64;
    c.bias /= curves;
    c.spread /= curves;
    c.reported /= curves;
    c.cover_1sigma /= counted.max(1) as f64;
    c.cover_2sigma /= counted.max(1) as f64;
    c
}

/// The estimator on `sets` data sets of `design`.
pub fn study(design: &Design, sets: usize, label: &str) -> StudyRow {
    let mut rng = generator(label);
    let ratios = design.xi_ratios();
    let m = design.v0.len();
    let (mut xi, mut plateau) = (Vec::new(), Vec::new());
    let (mut flagged, mut quality) = (0, 0.0);
    for set in 0..sets {
        let data = generate(design, &mut rng);
        let Ok(c) = analyse(design, &data, &format!("{label}:{set}")) else {
            continue;
        };
        let (Some(xs), Some(ps)) = (
            (0..m - 1)
                .map(|i| Some((c.points[i].xi, c.points[i].xi_err?)))
                .collect::<Option<Vec<_>>>(),
            (0..m)
                .map(|i| Some((c.points[i].plateau, c.points[i].plateau_err?)))
                .collect::<Option<Vec<_>>>(),
        ) else {
            continue;
        };
        // The collapse's own flags (a curve's extrapolated plateau is not
        // counted: it is the design, not the estimator).
        if !c.flags.is_empty() {
            flagged += 1;
        }
        quality += c.quality;
        xi.push(xs);
        plateau.push(ps);
    }
    let fitted = xi.len();
    StudyRow {
        shape: design.shape,
        noise: design.noise,
        sizes: design.sizes.len(),
        seeds: design.seeds,
        sets,
        fitted,
        flagged,
        mean_quality: quality / fitted.max(1) as f64,
        // The reference's ratio is 1 by definition: only the others count.
        xi: coverage(&xi, &ratios[..m - 1]),
        plateau: coverage(&plateau, &design.plateau),
    }
}
