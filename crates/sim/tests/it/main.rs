//! The simulator's tests: physics laws (finite-difference forces, monotone
//! energy without activity, conserved sums), the T1 rule, and the hard
//! cases of the mesh and the step. `cargo test -p avmfss-sim` runs them
//! on their own.

mod forces;
mod hard_cases;
mod laws;
mod support;
mod t1;
