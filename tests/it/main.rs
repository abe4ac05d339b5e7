//! The integration tests: one binary, a module per area.

mod accuracy;
mod analysis;
mod browser;
mod campaign_spec;
mod cli;
mod estimators;
mod figures;
mod hardening;
mod helpers;
mod http_policy;
mod job_spec;
mod layers;
mod leases;
mod observables;
mod openapi;
mod p0_analysis;
mod run;
mod server;
mod service;
mod sim_forces;
mod sim_hard_cases;
mod sim_laws;
mod sim_t1;
mod snapshot;
mod tables;
mod workers;
