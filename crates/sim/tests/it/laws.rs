//! Conservation laws, monotone energy and determinism.

use avmfss_sim::forces::energy;
use avmfss_sim::{
    initial_mesh, Dynamics, Elasticity, Integrator, Invariant, JobStreams, SimError, Simulation,
};

use crate::support::simulation;

#[test]
fn energy_never_increases_without_activity() {
    for integrator in [Integrator::Euler, Integrator::Heun] {
        let mut streams = JobStreams::from_seed(5);
        let mesh = initial_mesh(100, 3.7, &mut streams).unwrap();
        let dynamics = Dynamics {
            v0: 0.0,
            temperature: 0.0,
            dt: 0.002,
            integrator,
            ..Dynamics::default()
        };
        let mut sim = Simulation::new(mesh, dynamics, streams.noise).unwrap();
        let elasticity = Elasticity::default();
        let mut local = Vec::new();
        let mut previous = energy(sim.mesh(), &elasticity, &mut local);
        let start = previous;
        let mut steps_compared = 0;
        for _ in 0..3000 {
            let t1_before = sim.t1_count;
            sim.run_steps(1).unwrap();
            let now = energy(sim.mesh(), &elasticity, &mut local);
            // A T1 moves two vertices by hand; only steps without one are pure descent.
            if sim.t1_count == t1_before {
                assert!(
                    now <= previous + 1e-12 * previous.abs(),
                    "{integrator:?}: energy rose from {previous} to {now} at step {}",
                    sim.steps
                );
                steps_compared += 1;
            }
            previous = now;
        }
        assert!(
            steps_compared > 2900,
            "too many steps with T1s to test descent"
        );
        assert!(
            previous < 0.5 * start,
            "{integrator:?}: relaxation barely lowered the energy: {start} -> {previous}"
        );
    }
}

#[test]
fn area_sum_degree_and_sides_hold_through_a_t1_storm() {
    // p0 = 4.2 is deep in the fluid; v0 = 0.5 drives constant rearrangement.
    // (At v0 = 1 the active force can outrun the area restoring force of a
    // squeezed cell, which then collapses: that is a positive-area error, see
    // `a_collapsing_cell_is_reported_not_hidden`.)
    let mut sim = simulation(1024, 4.2, 0.5, 3, 0.0);
    for _ in 0..90 {
        sim.run_steps(50).unwrap();
        sim.check().expect("invariants hold through the storm");
    }
    assert!(
        sim.t1_count > 2000,
        "only {} T1s: not a storm",
        sim.t1_count
    );
    assert!(
        sim.area_sum_rel_error_max < 1e-12,
        "area sum error {}",
        sim.area_sum_rel_error_max
    );
    let mut seen = vec![0; sim.mesh().vertex_count()];
    for cell in &sim.mesh().cells {
        assert!(cell.len() >= 3);
        for &v in cell {
            seen[v as usize] += 1;
        }
    }
    assert!(seen.iter().all(|&k| k == 3), "a vertex lost degree 3");
}

#[test]
fn polarities_stay_unit_vectors() {
    let sim = simulation(64, 3.8, 0.5, 9, 100.0);
    for n in &sim.polarity {
        let norm = (n[0] * n[0] + n[1] * n[1]).sqrt();
        assert!(
            (norm - 1.0).abs() < 1e-12,
            "polarity norm drifted to {norm}"
        );
    }
}

/// The bits of a trajectory's final state.
fn fingerprint(sim: &Simulation) -> Vec<u64> {
    let mut bits: Vec<u64> = sim
        .mesh()
        .positions
        .iter()
        .flat_map(|p| [p[0].to_bits(), p[1].to_bits()])
        .collect();
    bits.extend(
        sim.polarity
            .iter()
            .flat_map(|p| [p[0].to_bits(), p[1].to_bits()]),
    );
    bits.extend(
        sim.mesh()
            .cells
            .iter()
            .flat_map(|c| c.iter().map(|&v| v as u64)),
    );
    bits.push(sim.t1_count);
    bits
}

fn trajectory(seed: u64, integrator: Integrator) -> Vec<u64> {
    let mut streams = JobStreams::from_seed(seed);
    let mesh = initial_mesh(100, 3.85, &mut streams).unwrap();
    let dynamics = Dynamics {
        v0: 0.5,
        temperature: 0.01,
        integrator,
        ..Dynamics::default()
    };
    let mut sim = Simulation::new(mesh, dynamics, streams.noise).unwrap();
    sim.advance(20.0).unwrap();
    fingerprint(&sim)
}

#[test]
fn trajectories_are_bitwise_deterministic_across_runs_and_threads() {
    let cases: Vec<(u64, Integrator)> = (0..4)
        .map(|s| {
            (
                s,
                if s % 2 == 0 {
                    Integrator::Euler
                } else {
                    Integrator::Heun
                },
            )
        })
        .collect();
    let sequential: Vec<Vec<u64>> = cases.iter().map(|&(s, i)| trajectory(s, i)).collect();
    let again: Vec<Vec<u64>> = cases.iter().map(|&(s, i)| trajectory(s, i)).collect();
    assert_eq!(sequential, again, "two sequential runs differ");
    // The same jobs on four threads at once, in reverse order.
    let threaded: Vec<Vec<u64>> = std::thread::scope(|scope| {
        let handles: Vec<_> = cases
            .iter()
            .rev()
            .map(|&(s, i)| scope.spawn(move || trajectory(s, i)))
            .collect();
        let mut out: Vec<Vec<u64>> = handles.into_iter().map(|h| h.join().unwrap()).collect();
        out.reverse();
        out
    });
    assert_eq!(
        sequential, threaded,
        "threaded runs differ from sequential ones"
    );
    assert_ne!(
        sequential[0], sequential[2],
        "different seeds must give different trajectories"
    );
}

#[test]
fn a_collapsing_cell_is_reported_not_hidden() {
    // At p0 = 4.2 and v0 = 1 some cell is crushed within t = 50 for about a
    // third of the seeds at N = 256 (the same at dt = 0.0025: it is the
    // model, not the step). Every run must either keep all invariants or stop
    // with the positive-area error that names the time and the cell.
    let mut collapsed = 0;
    for seed in 0..6 {
        let mut sim = simulation(256, 4.2, 1.0, seed, 0.0);
        match sim.advance(50.0) {
            Ok(()) => assert!(sim.t1_count > 1000),
            Err(SimError::Invariant {
                invariant: Invariant::PositiveArea,
                cell: Some(_),
                time,
                ..
            }) => {
                assert!(time > 0.0 && time <= 50.0);
                collapsed += 1;
            }
            Err(other) => panic!("seed {seed}: unexpected error {other}"),
        }
    }
    assert!(
        collapsed < 6,
        "every seed collapsed: that is no longer a rare event"
    );
}

/// A relaxed initial state: lower energy than the raw Voronoi mesh it came
/// from, every invariant kept, the same topology numbering and types; and
/// relaxing again from it gains next to nothing (it is a minimum).
#[test]
fn a_relaxed_initial_state_sits_lower_and_keeps_every_invariant() {
    use avmfss_sim::initial::{relax, RELAX_TIME_MAX};
    for (n, p0, lambda) in [(64, 3.7, 1.0), (100, 3.78, 0.5), (64, 3.9, 1.0)] {
        let mut streams = JobStreams::from_seed(11);
        let raw = initial_mesh(n, p0, &mut streams).unwrap();
        let dynamics = Dynamics {
            elasticity: Elasticity {
                lambda_a: lambda,
                lambda_p: lambda,
                ..Elasticity::default()
            },
            v0: 0.3,
            ..Dynamics::default()
        };
        let mut local = Vec::new();
        let before = energy(&raw, &dynamics.elasticity, &mut local);
        let (relaxed, report) = relax(raw.clone(), &dynamics).unwrap();
        let after = energy(&relaxed, &dynamics.elasticity, &mut local);
        assert_eq!(report.energy_before, before);
        assert!((report.energy_after - after).abs() <= 1e-12 * before);
        assert!(
            after < 0.9 * before,
            "N = {n}, p0 = {p0}: energy {before} -> {after}"
        );
        println!(
            "N = {n}, p0 = {p0}: relaxed for t = {} with {} T1s, energy {before} -> {after}",
            report.time, report.t1_count
        );
        assert!(report.time > 0.0 && report.time <= RELAX_TIME_MAX);
        relaxed.check_invariants(report.time, 0).unwrap();
        assert_eq!(relaxed.cell_type, raw.cell_type);
        let (_, again) = relax(relaxed, &dynamics).unwrap();
        assert!(
            again.energy_before - again.energy_after <= 1e-3 * (before - after),
            "a second relaxation gains {} of {}",
            again.energy_before - again.energy_after,
            before - after
        );
    }
}
