//! The rotation of a polarity by a small random angle, without a general
//! `sincos`.
//!
//! The angle of one step is Gaussian with deviation `sqrt(2 D_r dt)`, 0.14
//! at the defaults, so it is almost always below [`SMALL`]. There the
//! Taylor series of sine and cosine, cut where the next term is below
//! 1e-19, give both to the last bit or so with a dozen multiplications
//! and additions; IEEE 754 rounds each of them the same on every machine
//! (no fused multiply-add is asked for), so the result is reproducible
//! bit for bit. Larger angles go to `libm`'s (pure Rust) `sincos`.

/// The largest angle the series takes: its first omitted terms,
/// `x^17 / 17!` and `x^18 / 18!`, are below 2e-20 there.
pub const SMALL: f64 = 0.5;

/// `1 / (2k + 1)!` with alternating signs, `k = 1..=7`.
const SIN: [f64; 7] = [
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
];

/// `1 / (2k)!` with alternating signs, `k = 1..=8`.
const COS: [f64; 8] = [
    -1.0 / 2.0,
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
];

/// `(sin x, cos x)`.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() > SMALL {
        return libm::sincos(x);
    }
    let x2 = x * x;
    let s = SIN.iter().rev().fold(0.0, |acc, &c| c + x2 * acc);
    let c = COS.iter().rev().fold(0.0, |acc, &k| k + x2 * acc);
    (x + x * (x2 * s), 1.0 + x2 * c)
}

/// Rotates each polarity by its angle in `angles`.
pub fn rotate_all(polarity: &mut [[f64; 2]], angles: &[f64]) {
    for (n, &a) in polarity.iter_mut().zip(angles) {
        let (sin, cos) = sin_cos(a);
        *n = [cos * n[0] - sin * n[1], sin * n[0] + cos * n[1]];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Units in the last place between two numbers of one sign.
    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn the_series_agrees_with_libm_to_a_unit_in_the_last_place() {
        let mut worst = (0, 0);
        for i in -5000..=5000 {
            let x = SMALL * i as f64 / 5000.0;
            let (s, c) = sin_cos(x);
            let (ls, lc) = libm::sincos(x);
            if x != 0.0 {
                worst.0 = worst.0.max(ulps(s, ls));
            }
            worst.1 = worst.1.max(ulps(c, lc));
        }
        assert!(worst.0 <= 1 && worst.1 <= 1, "{worst:?}");
        // Beyond the bound, and at zero, exactly libm.
        assert_eq!(sin_cos(0.7), libm::sincos(0.7));
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
    }

    #[test]
    fn a_rotation_keeps_unit_length() {
        let mut n = vec![[1.0, 0.0]; 3];
        rotate_all(&mut n, &[0.1, -0.49, 2.0]);
        for v in n {
            assert!((v[0].hypot(v[1]) - 1.0).abs() < 1e-15);
        }
    }
}
