//! The integration tests: one binary, a module per area.

mod accuracy;
mod browser;
mod checkpoint;
mod cli;
mod docs;
mod fixture_db;
mod hardening;
mod http_policy;
mod layers;
mod leases;
mod observables;
mod openapi;
mod run;
mod service;
mod sim_kernel;
mod snapshot;
mod support;
mod tables;
mod targets;
mod workers;
