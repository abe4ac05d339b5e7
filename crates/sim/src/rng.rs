//! Random numbers that are bitwise reproducible on every machine.
//!
//! The generator is Xoshiro256++ from `rand`'s family. Gaussian draws are
//! `rand_distr`'s ziggurat, built without its `std_math` feature so that its
//! rare `exp`/`ln` calls go to `libm` (pure Rust) rather than the platform's
//! math library: the same seed gives the same bits on any operating system.

use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// One stream of uniform and Gaussian variates; its state serialises
/// exactly (a checkpoint continues it where it stopped).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct RandomStream {
    rng: Xoshiro256PlusPlus,
}

impl RandomStream {
    fn from_rng(rng: Xoshiro256PlusPlus) -> Self {
        RandomStream { rng }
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
        StandardNormal.sample(&mut self.rng)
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
