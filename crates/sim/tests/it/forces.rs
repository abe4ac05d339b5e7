//! Analytic forces against finite differences of the energy.

use avmfss_sim::Elasticity;

use crate::support::{finite_difference_forces, forces_of, max_relative_difference, simulation};

/// Central differences with h = 1e-6 have a truncation error ~h^2 |H'''| and a
/// round-off error ~eps |H| / h; both sit well below 1e-6 of the largest force.
const H: f64 = 1e-6;
const TOLERANCE: f64 = 1e-6;

#[test]
fn analytic_forces_match_finite_differences_on_relaxed_meshes() {
    for (n, p0, seed) in [(16, 3.6, 1), (64, 3.78, 2), (100, 3.9, 3), (256, 4.1, 4)] {
        let sim = simulation(n, p0, 0.0, seed, 5.0);
        let elasticity = Elasticity::default();
        let analytic = forces_of(sim.mesh(), &elasticity);
        let numeric = finite_difference_forces(sim.mesh(), &elasticity, H);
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
    let analytic = forces_of(sim.mesh(), &elasticity);
    let numeric = finite_difference_forces(sim.mesh(), &elasticity, H);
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
    let analytic = forces_of(sim.mesh(), &elasticity);
    let numeric = finite_difference_forces(sim.mesh(), &elasticity, H);
    let err = max_relative_difference(&analytic, &numeric);
    assert!(
        err < TOLERANCE,
        "relative force error {err:.2e} with line tension"
    );
    let without = forces_of(sim.mesh(), &Elasticity::default());
    assert!(
        max_relative_difference(&analytic, &without) > 1e-3,
        "the line tension must change the forces"
    );
}

/// The force kernel checks that every cell has a positive area each time
/// it runs (so a cell crushed between the run's invariant checks stops the
/// run at once): a cell mirrored through a line is inverted, and the error
/// names the lowest-numbered cell a direct measurement finds inverted, on
/// one thread and on three.
#[test]
fn the_kernel_refuses_an_inverted_cell_and_names_it() {
    use avmfss_sim::forces::{elastic_forces_on, ForceScratch};
    use avmfss_sim::team::Team;
    use avmfss_sim::{Invariant, SimError};

    let sim = simulation(1024, 3.8, 0.0, 7, 2.0);
    let elasticity = Elasticity::default();
    let targets = elasticity.effective_target_perimeters(sim.mesh());
    for victim in [0, 500, 1023] {
        let mut mesh = sim.mesh().clone();
        let mut local = Vec::new();
        let (area, _, centroid) = mesh.cell_geometry(victim, &mut local);
        assert!(area > 0.0);
        for &v in &mesh.cells[victim].clone() {
            let d = mesh.torus.delta(centroid, mesh.positions[v as usize]);
            mesh.positions[v as usize] = mesh
                .torus
                .wrap_point([centroid[0] - d[0], centroid[1] + d[1]]);
        }
        let inverted: Vec<usize> = (0..mesh.cell_count())
            .filter(|&c| mesh.cell_geometry(c, &mut local).0 <= 0.0)
            .collect();
        assert!(inverted.contains(&victim), "{inverted:?}");
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut forces = vec![[0.0; 2]; mesh.vertex_count()];
            let result = pool.install(|| {
                Team::with(threads, |team| {
                    elastic_forces_on(
                        &mesh,
                        &elasticity,
                        &targets,
                        &mut forces,
                        &mut ForceScratch::default(),
                        team,
                    )
                })
            });
            match result {
                Err(SimError::Invariant {
                    invariant: Invariant::PositiveArea,
                    cell: Some(c),
                    detail,
                    ..
                }) => {
                    assert_eq!(c, inverted[0], "{threads} threads");
                    // The kernel's own area (its sums run along the chained
                    // edges, so the last bits may differ from a direct one).
                    let area = mesh.cell_geometry(c, &mut local).0;
                    let reported: f64 = detail
                        .strip_prefix("its area is ")
                        .and_then(|a| a.parse().ok())
                        .unwrap_or_else(|| panic!("{detail}"));
                    assert!((reported - area).abs() <= 1e-12 * area.abs(), "{detail}");
                }
                other => panic!("cell {victim}, {threads} threads: {other:?}"),
            }
        }
    }
    // A corner that is not a number makes its cells' areas NaN: reported
    // as the finite invariant, in the lowest-numbered of its cells.
    let mut mesh = sim.mesh().clone();
    mesh.positions[10] = [f64::NAN, 1.0];
    let first = (0..mesh.cell_count())
        .find(|&c| mesh.cells[c].contains(&10))
        .unwrap();
    let mut forces = vec![[0.0; 2]; mesh.vertex_count()];
    match elastic_forces_on(
        &mesh,
        &elasticity,
        &targets,
        &mut forces,
        &mut ForceScratch::default(),
        Team::SOLO,
    ) {
        Err(SimError::Invariant {
            invariant: Invariant::Finite,
            cell: Some(c),
            ..
        }) => assert_eq!(c, first),
        other => panic!("a NaN corner: {other:?}"),
    }
    // The mesh as it was passes.
    let mut forces = vec![[0.0; 2]; sim.mesh().vertex_count()];
    elastic_forces_on(
        sim.mesh(),
        &elasticity,
        &targets,
        &mut forces,
        &mut ForceScratch::default(),
        Team::SOLO,
    )
    .unwrap();
}
