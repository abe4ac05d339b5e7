//! Seeded resampling, so every table is reproducible.

use rand_xoshiro::rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Resamples per bootstrap estimate.
pub const RESAMPLES: usize = 200;

/// A generator for one bootstrap, seeded from what it is about (not from
/// the order in which things were computed).
pub fn generator(label: &str) -> Xoshiro256PlusPlus {
    // FNV-1a: a stable hash of the label.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in label.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    Xoshiro256PlusPlus::seed_from_u64(h)
}

/// `n` indices drawn with replacement from `0..n`.
pub fn resample(rng: &mut Xoshiro256PlusPlus, n: usize) -> Vec<usize> {
    (0..n)
        .map(|_| ((rng.next_u64() as u128 * n as u128) >> 64) as usize)
        .collect()
}

/// A standard normal variate (for parametric bootstraps).
pub fn normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
    use rand_distr::Distribution;
    rand_distr::StandardNormal.sample(rng)
}

/// A data point redrawn about its fitted value for a parametric bootstrap:
/// log-normally with the point's relative error, as the fits weigh it
/// (they work in logs), so a redrawn value stays positive.
pub fn redraw(rng: &mut Xoshiro256PlusPlus, fitted: f64, relative_error: f64) -> f64 {
    fitted * (relative_error * normal(rng)).exp()
}

/// The sample standard deviation of the finite values, or `None` with
/// fewer than two.
pub fn std_dev(values: &[f64]) -> Option<f64> {
    let finite: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.len() < 2 {
        return None;
    }
    let n = finite.len() as f64;
    let mean = finite.iter().sum::<f64>() / n;
    Some((finite.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt())
}

/// The 16th and 84th percentiles of the finite values (linear between
/// order statistics), or `None` with fewer than two: the 1-sigma interval
/// of a bootstrap that a few replicas far off (in another valley of a fit,
/// or near zero in a ratio) do not widen.
pub fn central_interval(values: &[f64]) -> Option<(f64, f64)> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < 2 {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let x = q * (v.len() - 1) as f64;
        let (i, f) = (x.floor() as usize, x.fract());
        v[i] + f * (v[(i + 1).min(v.len() - 1)] - v[i])
    };
    Some((at(0.16), at(0.84)))
}

/// Half the width of [`central_interval`]: a 1-sigma error that a few far
/// values do not widen (the standard deviation for normal ones).
pub fn central_half_width(values: &[f64]) -> Option<f64> {
    central_interval(values).map(|(lo, hi)| 0.5 * (hi - lo))
}

/// The standard deviation of the finite values within five robust sigmas
/// (1.4826 median absolute deviations) of their median: for normal
/// replicas the standard deviation itself, while the few refits that land
/// in another valley of a fit's cost do not widen it. `None` with fewer
/// than two.
pub fn robust_std_dev(values: &[f64]) -> Option<f64> {
    let (v, kept) = within_reach(values)?;
    std_dev(if kept.is_empty() { &v } else { &kept })
}

/// How many finite values lie beyond five robust sigmas of their median.
pub fn far_replicas(values: &[f64]) -> usize {
    within_reach(values).map_or(0, |(v, kept)| {
        if kept.is_empty() {
            0
        } else {
            v.len() - kept.len()
        }
    })
}

/// The finite values, and those within five robust sigmas of their median
/// (empty when the median absolute deviation is zero); `None` with fewer
/// than two.
fn within_reach(values: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < 2 {
        return None;
    }
    let median_of = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        0.5 * (v[(n - 1) / 2] + v[n / 2])
    };
    let median = median_of(&mut v);
    let mut deviations: Vec<f64> = v.iter().map(|x| (x - median).abs()).collect();
    let reach = 5.0 * 1.4826 * median_of(&mut deviations);
    let kept: Vec<f64> = if reach == 0.0 {
        Vec::new()
    } else {
        v.iter()
            .copied()
            .filter(|x| (x - median).abs() <= reach)
            .collect()
    };
    Some((v, kept))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_robust_spread_is_the_standard_deviation_without_the_far_replicas() {
        let mut rng = generator("robust");
        let normal_values: Vec<f64> = (0..200).map(|_| 1.0 + 0.1 * normal(&mut rng)).collect();
        assert_eq!(robust_std_dev(&normal_values), std_dev(&normal_values));
        let mut with_far = normal_values.clone();
        with_far.extend([40.0, -25.0, f64::NAN]);
        assert_eq!(robust_std_dev(&with_far), std_dev(&normal_values));
        assert!(std_dev(&with_far).unwrap() > 10.0 * robust_std_dev(&with_far).unwrap());
        assert_eq!(far_replicas(&with_far), 2);
        assert_eq!(far_replicas(&normal_values), 0);
        assert_eq!(robust_std_dev(&[1.0, 1.0, 1.0]), Some(0.0));
        assert_eq!(robust_std_dev(&[1.0]), None);
    }
}
