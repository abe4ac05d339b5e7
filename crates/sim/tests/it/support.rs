//! Shared set-up for the simulator tests: a relaxed simulation, the
//! kernel's forces and their finite-difference check. The service's tests
//! use it too (`tests/it/support/sim.rs` includes this file).

use avmfss_sim::forces::{elastic_forces, energy, ForceScratch};
use avmfss_sim::geometry::Vec2;
use avmfss_sim::{initial_mesh, Dynamics, Elasticity, JobStreams, Mesh, Simulation};

/// A simulation of `n` cells at `p0` and `v0`, after `relax` time units.
pub fn simulation(n: usize, p0: f64, v0: f64, seed: u64, relax: f64) -> Simulation {
    let mut streams = JobStreams::from_seed(seed);
    let mesh = initial_mesh(n, p0, &mut streams).expect("initial mesh");
    let dynamics = Dynamics {
        v0,
        ..Dynamics::default()
    };
    let mut sim = Simulation::new(mesh, dynamics, streams.noise).expect("valid dynamics");
    sim.advance(relax).expect("relaxation keeps the invariants");
    sim
}

pub fn forces_of(mesh: &Mesh, elasticity: &Elasticity) -> Vec<Vec2> {
    let mut forces = vec![[0.0; 2]; mesh.vertex_count()];
    let targets = elasticity.effective_target_perimeters(mesh);
    elastic_forces(
        mesh,
        elasticity,
        &targets,
        &mut forces,
        &mut ForceScratch::default(),
    )
    .expect("every cell has a positive area");
    forces
}

/// Central finite differences of `H` with respect to every vertex coordinate.
pub fn finite_difference_forces(mesh: &Mesh, elasticity: &Elasticity, h: f64) -> Vec<Vec2> {
    let mut probe = mesh.clone();
    let mut local = Vec::new();
    let mut out = vec![[0.0; 2]; mesh.vertex_count()];
    for (v, force) in out.iter_mut().enumerate() {
        for (axis, component) in force.iter_mut().enumerate() {
            let x = mesh.positions[v][axis];
            probe.positions[v][axis] = x + h;
            let up = energy(&probe, elasticity, &mut local);
            probe.positions[v][axis] = x - h;
            let down = energy(&probe, elasticity, &mut local);
            probe.positions[v][axis] = x;
            *component = -(up - down) / (2.0 * h);
        }
    }
    out
}

/// The largest difference between two force fields, relative to the largest force.
pub fn max_relative_difference(a: &[Vec2], b: &[Vec2]) -> f64 {
    let scale = a
        .iter()
        .flat_map(|f| f.iter())
        .fold(0.0_f64, |m, x| m.max(x.abs()));
    let diff = a
        .iter()
        .zip(b)
        .flat_map(|(p, q)| [(p[0] - q[0]).abs(), (p[1] - q[1]).abs()])
        .fold(0.0_f64, f64::max);
    diff / scale
}
