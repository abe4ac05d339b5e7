//! Random numbers that are bitwise reproducible on every machine.
//!
//! The generator is Xoshiro256++ from `rand`'s family. Gaussian draws use
//! Marsaglia's polar method with `libm`'s logarithm (a pure-Rust
//! implementation), not the platform's libm, so that the same seed gives the
//! same bits on any operating system.

use rand_xoshiro::rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// One stream of uniform and Gaussian variates.
#[derive(Clone, Debug)]
pub struct RandomStream {
    rng: Xoshiro256PlusPlus,
    /// The polar method yields Gaussians in pairs; the second waits here.
    spare_normal: Option<f64>,
}

impl RandomStream {
    fn from_rng(rng: Xoshiro256PlusPlus) -> Self {
        RandomStream {
            rng,
            spare_normal: None,
        }
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform integer in `0..n` (multiply-shift; bias below 2^-64 · n).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.rng.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// A standard normal variate.
    #[inline]
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let factor = (-2.0 * libm::log(s) / s).sqrt();
                self.spare_normal = Some(v * factor);
                return u * factor;
            }
        }
    }
}

/// The two independent streams of one job, both derived from its seed.
///
/// `structure` draws the initial points and the cell types, `noise` the
/// polarities and all noise of the dynamics. Keeping them apart means a seed
/// names one initial tessellation, whatever the dynamics asks for.
pub struct JobStreams {
    pub structure: RandomStream,
    pub noise: RandomStream,
}

impl JobStreams {
    pub fn from_seed(seed: u64) -> Self {
        let structure = Xoshiro256PlusPlus::seed_from_u64(seed);
        // `jump` advances by 2^128 draws: the streams never overlap.
        let mut noise = structure.clone();
        noise.jump();
        JobStreams {
            structure: RandomStream::from_rng(structure),
            noise: RandomStream::from_rng(noise),
        }
    }
}
