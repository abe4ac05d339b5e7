//! The core of avmfss: what a job is and how it runs, what a campaign asks
//! for, the analysis of its results, its figures, the plan of its cost and
//! the decisions of its precision targets. No async and no SQL: the service
//! stores, schedules and serves these values, the command line prints them.
//!
//! - [`job`]: a job's specification, identity, run, checks and checkpoints;
//! - [`campaign`]: a campaign's specification and its expansion into jobs;
//! - [`analysis`]: per state point, per p0, the collapses and lengths;
//! - [`figures`]: the study's figures as SVG;
//! - [`report`]: the tables as CSV and JSON, and the files of a run;
//! - [`plan`]: the cost model and a campaign's predicted cost;
//! - [`targets`]: which seeds and extensions the precision targets ask for;
//! - [`study`]: what accuracy costs (time step, integrator, conventions);
//! - [`sim`]: the simulator, re-exported.

#![deny(unsafe_code)]

pub use avmfss_sim as sim;

pub mod analysis;
pub mod campaign;
pub mod figures;
pub mod job;
pub mod num;
pub mod plan;
pub mod report;
pub mod study;
pub mod targets;
