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
