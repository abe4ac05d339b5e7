//! avmfss: finite-size-scaling campaigns of the active vertex model.
//!
//! `sim` holds the simulator (pure computation); `meshfile` the JSON form
//! of a mesh used by the command line; `bench` the step benchmark; `cli`
//! the subcommands that `src/main.rs` dispatches to.

// Denied everywhere but `sim::team`, whose three unsafe lines lend a
// pass's closure to spinning threads (see the SAFETY comments there).
#![deny(unsafe_code)]

pub mod analysis;
pub mod api;
pub mod bench;
pub mod bench_api;
pub mod campaign;
pub mod cli;
pub mod collapse_study;
pub mod events;
pub mod figures;
pub mod job;
pub mod live;
pub mod meshfile;
pub mod offline;
pub mod plan;
pub mod protocol;
pub mod queue;
pub mod remote;
pub mod report;
pub mod runner;
pub mod sensitivity;
pub mod server;
pub mod sim;
pub mod store;
pub mod study;
pub mod targets;
