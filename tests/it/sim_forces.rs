//! Analytic forces against finite differences of the energy.

use avmfss::sim::Elasticity;

use crate::helpers::{finite_difference_forces, forces_of, max_relative_difference, simulation};

/// Central differences with h = 1e-6 have a truncation error ~h^2 |H'''| and a
/// round-off error ~eps |H| / h; both sit well below 1e-6 of the largest force.
const H: f64 = 1e-6;
const TOLERANCE: f64 = 1e-6;

#[test]
fn analytic_forces_match_finite_differences_on_relaxed_meshes() {
    for (n, p0, seed) in [(16, 3.6, 1), (64, 3.78, 2), (100, 3.9, 3), (256, 4.1, 4)] {
        let sim = simulation(n, p0, 0.0, seed, 5.0);
        let elasticity = Elasticity::default();
        let analytic = forces_of(&sim.mesh, &elasticity);
        let numeric = finite_difference_forces(&sim.mesh, &elasticity, H);
        let err = max_relative_difference(&analytic, &numeric);
        assert!(
            err < TOLERANCE,
            "N = {n}, p0 = {p0}: relative force error {err:.2e}"
        );
    }
}

#[test]
fn analytic_forces_match_finite_differences_after_many_t1s() {
    // A fluid, very active system: hundreds of T1s reshape the topology.
    let sim = simulation(100, 4.0, 1.0, 7, 40.0);
    assert!(
        sim.t1_count > 200,
        "only {} T1s: the test must follow many",
        sim.t1_count
    );
    let elasticity = Elasticity {
        lambda_a: 1.3,
        lambda_p: 0.7,
        line_tension: 0.0,
    };
    let analytic = forces_of(&sim.mesh, &elasticity);
    let numeric = finite_difference_forces(&sim.mesh, &elasticity, H);
    let err = max_relative_difference(&analytic, &numeric);
    assert!(
        err < TOLERANCE,
        "relative force error {err:.2e} after {} T1s",
        sim.t1_count
    );
}

#[test]
fn line_tension_forces_match_finite_differences() {
    // The line tension is folded into the target perimeters; the energy keeps
    // it explicitly, so this checks the folding.
    let sim = simulation(64, 3.7, 0.0, 11, 2.0);
    let elasticity = Elasticity {
        lambda_a: 1.0,
        lambda_p: 1.0,
        line_tension: 0.3,
    };
    let analytic = forces_of(&sim.mesh, &elasticity);
    let numeric = finite_difference_forces(&sim.mesh, &elasticity, H);
    let err = max_relative_difference(&analytic, &numeric);
    assert!(
        err < TOLERANCE,
        "relative force error {err:.2e} with line tension"
    );
    let without = forces_of(&sim.mesh, &Elasticity::default());
    assert!(
        max_relative_difference(&analytic, &without) > 1e-3,
        "the line tension must change the forces"
    );
}
