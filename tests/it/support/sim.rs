//! Shared set-up for the tests that use the simulator: the simulator
//! crate's own (one file, compiled into both test binaries), and the
//! documented table columns.

// The simulator's tests use all of it; these use only some.
#[allow(dead_code)]
#[path = "../../../crates/sim/tests/it/support.rs"]
mod shared;
pub use shared::{finite_difference_forces, max_relative_difference, simulation};

/// The documented columns of the state-point table (docs/guide.md, GET .../statepoints).
pub const STATEPOINT_COLUMNS: [&str; 14] = [
    "p0",
    "v0",
    "N",
    "seeds",
    "seeds_failed",
    "tau",
    "tau_err",
    "tau_is_lower_bound",
    "chi4_peak",
    "chi4_peak_err",
    "t_peak",
    "d_eff",
    "d_eff_err",
    "shape_index",
];
