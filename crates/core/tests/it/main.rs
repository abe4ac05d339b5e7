//! The core's tests: job specs and their identity, campaign specs, the
//! analysis (state points, collapses, power laws, doubt) on data with a
//! known answer, the figures' numbers and the stability study. `cargo test
//! -p avmfss-core` runs them on their own.

mod analysis;
mod campaign_spec;
mod estimators;
mod figures;
mod identity;
mod job_spec;
mod p0_analysis;
mod stability;
mod targets;
