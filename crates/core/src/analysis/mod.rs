//! From stored job results to what a physicist publishes (docs/model.md §3–4).
//! Pure functions and values: no I/O, no clock, no async.
//!
//! - [`state_point`]: Fs, chi4 and MSD pooled over seeds; tau, the chi4 peak,
//!   D_s and D_eff, with bootstrap errors over seeds.
//! - [`collapse`]: finite-size-scaling collapses for xi_d and xi_s.
//! - [`powerlaw`]: the mode-coupling power laws in `v0^2 - vc^2`.
//! - [`beta`]: the beta-regime exponents around the plateau of Fs.
//! - [`p0`]: across the state points of one p0, with the seed bootstrap
//!   refitted in full; the length and fit rows.
//! - [`campaign`]: all of it for a campaign, refreshed one result at a time.
//! - [`synthetic`]: synthetic tables of known answer, and the study of the
//!   collapse estimator's bias and coverage on them.
//! - [`linefit`], [`lm`], [`flags`], [`bootstrap`]: the straight-line fit,
//!   Levenberg–Marquardt, the reasons attached to numbers, seeded resampling.

pub mod beta;
pub mod bootstrap;
pub mod campaign;
pub mod collapse;
pub mod flags;
pub mod linefit;
pub mod lm;
pub mod p0;
pub mod powerlaw;
pub mod state_point;
pub mod synthetic;
