//! From stored job results to what a physicist publishes (physics.md §3–4).
//! Pure functions and values: no I/O, no clock, no async.
//!
//! - [`statepoint`]: Fs, chi4 and MSD pooled over seeds; tau, the chi4 peak,
//!   D_s and D_eff, with bootstrap errors over seeds.
//! - [`collapse`]: finite-size-scaling collapses for xi_d and xi_s.
//! - [`powerlaw`]: the mode-coupling power laws in `v0^2 - vc^2`.
//! - [`beta`]: the beta-regime exponents around the plateau of Fs.
//! - [`campaign`]: all of it for a campaign, refreshed one result at a time.

pub mod beta;
pub mod bootstrap;
pub mod campaign;
pub mod collapse;
pub mod powerlaw;
pub mod statepoint;
