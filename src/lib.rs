//! avmfss: finite-size-scaling campaigns of the active vertex model.
//!
//! Three crates, one per layer:
//! - `avmfss-sim` (re-exported as [`sim`]): the simulator, values in and
//!   values out;
//! - `avmfss-core` (its modules re-exported here): jobs, campaigns, their
//!   analysis, figures, plans and the precision targets' decisions, with no
//!   async and no SQL;
//! - this crate: the service and the command line. [`store`] holds every
//!   SQL statement; [`service`] the queue, the live analysis, the events and
//!   the server that ties them together; [`api`] the REST routes and the
//!   dashboard; [`pilot`] the pilot processes that pull jobs over HTTP and
//!   their Slurm launcher; [`cli`] one module per subcommand, its arguments
//!   beside its body.

#![deny(unsafe_code)]

pub use avmfss_core::{analysis, campaign, figures, job, num, plan, report, sim, study, targets};

pub mod api;
pub mod cli;
pub mod pilot;
pub mod service;
pub mod store;
