//! The hard-case suite: each case is named, each must keep every invariant
//! or (for the unstable time step) fail with an error that says what broke.

use avmfss_sim::voronoi::periodic_voronoi;
use avmfss_sim::{
    box_side, initial_mesh, mesh::binary_mixture, Dynamics, Invariant, JobStreams, Mesh, SimError,
    Simulation,
};

fn run_case(n: usize, p0: f64, v0: f64, duration: f64) -> Result<Simulation, SimError> {
    let mut streams = JobStreams::from_seed(n as u64 + (p0 * 100.0) as u64);
    let mesh = initial_mesh(n, p0, &mut streams)?;
    let dynamics = Dynamics {
        v0,
        ..Dynamics::default()
    };
    let mut sim = Simulation::new(mesh, dynamics, streams.noise)?;
    sim.advance(duration)?;
    Ok(sim)
}

/// Every case keeps every invariant at every step, except where a cell may
/// be crushed (the force kernel checks the areas each time it runs), and
/// the run must then stop with the positive-area invariant, naming the
/// cell. That is `v0 = 1` at `p0 >= 3.9`, beyond the activity bound jobs
/// keep (`v0 <= 0.7 sqrt(lambda_a)`): activity flattens a cell at any time,
/// at N = 2500 a tenth to a third of the seeds within t = 3. Slow activity
/// crushes nothing at any p0: the small cells of a raw random tessellation
/// that collapsed in the first tenths of a time unit at p0 >= 3.9 are gone
/// with the Lloyd steps of the initial mesh.
#[test]
fn hard_cases_grid_of_shape_activity_and_size() {
    for p0 in [3.5, 3.9, 4.2] {
        for v0 in [0.02, 1.0] {
            for (n, duration) in [(16, 200.0), (2500, 3.0)] {
                let name = format!("p0={p0} v0={v0} N={n}");
                let steps = (duration / 0.01_f64).round() as u64;
                match run_case(n, p0, v0, duration) {
                    Ok(sim) => {
                        assert!(
                            sim.area_sum_rel_error_max < 1e-9,
                            "{name}: area sum error {}",
                            sim.area_sum_rel_error_max
                        );
                        assert_eq!(sim.steps, steps, "{name}");
                    }
                    Err(SimError::Invariant {
                        invariant: Invariant::PositiveArea,
                        step,
                        cell: Some(c),
                        ..
                    }) if p0 >= 3.9 && v0 >= 1.0 => {
                        assert!(step <= steps && c < n, "{name}: step {step}, cell {c}");
                    }
                    Err(e) => panic!("{name}: {e}"),
                }
            }
        }
    }
}

#[test]
fn hard_case_nearly_degenerate_square_lattice() {
    // A square lattice is cocircular everywhere: each Voronoi vertex would
    // have degree 4. A 1e-7 jitter splits them into pairs 1e-7 apart; the
    // first steps must flip those edges and carry on.
    let n = 64;
    let side = box_side(n);
    let mut streams = JobStreams::from_seed(99);
    let points: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let (x, y) = ((i % 8) as f64 + 0.5, (i / 8) as f64 + 0.5);
            [
                x + 1e-7 * (streams.structure.uniform() - 0.5),
                y + 1e-7 * (streams.structure.uniform() - 0.5),
            ]
        })
        .collect();
    let (vertices, cells) =
        periodic_voronoi(&points, side).expect("tessellation of a jittered lattice");
    let types = binary_mixture(n, &mut streams.structure);
    let mesh = Mesh::new(side, vertices, cells, types, 3.8).expect("a valid tiling");
    let shortest = mesh
        .cells
        .iter()
        .flat_map(|vs| (0..vs.len()).map(move |k| (vs[k], vs[(k + 1) % vs.len()])))
        .map(|(a, b)| {
            let d = mesh
                .torus
                .delta(mesh.positions[a as usize], mesh.positions[b as usize]);
            d[0].hypot(d[1])
        })
        .fold(f64::INFINITY, f64::min);
    assert!(
        shortest < 1e-5,
        "the lattice should give near-zero edges, shortest {shortest}"
    );
    let dynamics = Dynamics {
        v0: 0.1,
        ..Dynamics::default()
    };
    let mut sim = Simulation::new(mesh, dynamics, streams.noise).unwrap();
    sim.advance(20.0).expect("the degenerate start relaxes");
    assert!(
        sim.t1_count >= 32,
        "tiny edges must flip: {} T1s",
        sim.t1_count
    );
}

#[test]
fn hard_case_a_million_steps_at_n64() {
    let mut streams = JobStreams::from_seed(64);
    let mesh = initial_mesh(64, 3.9, &mut streams).unwrap();
    let dynamics = Dynamics {
        v0: 0.5,
        ..Dynamics::default()
    };
    let mut sim = Simulation::new(mesh, dynamics, streams.noise).unwrap();
    sim.run_steps(1_000_000)
        .expect("a long run keeps every invariant");
    assert_eq!(sim.steps, 1_000_000);
    assert!((sim.time - 10_000.0).abs() < 1e-9);
    assert!(sim.t1_count > 1000, "{} T1s", sim.t1_count);
    assert!(sim.area_sum_rel_error_max < 1e-9);
}

#[test]
fn hard_case_a_time_step_beyond_the_stable_one_is_refused_before_any_step() {
    use avmfss_sim::dynamics::MAX_STABLE_DT;
    let mut streams = JobStreams::from_seed(5);
    let mesh = initial_mesh(100, 3.78, &mut streams).unwrap();
    for (dt, lambda) in [
        (0.5, 1.0),
        (MAX_STABLE_DT * 1.01, 1.0),
        (MAX_STABLE_DT, 2.0),
    ] {
        let mut dynamics = Dynamics {
            v0: 0.1,
            dt,
            ..Dynamics::default()
        };
        dynamics.elasticity.lambda_p = lambda;
        let err = Simulation::new(mesh.clone(), dynamics, streams.noise.clone())
            .err()
            .unwrap_or_else(|| panic!("dt = {dt} at lambda_p = {lambda} was accepted"));
        let text = err.to_string();
        assert!(text.starts_with("dt: must be at most 0.04"), "{text}");
    }
}

/// At the largest time step validation accepts, the grid that found the
/// bound runs without a failure (at 0.05, 5 of these 60 runs fail).
#[test]
fn hard_case_the_largest_accepted_time_step_runs_across_the_grid() {
    use avmfss_sim::dynamics::MAX_STABLE_DT;
    use rayon::prelude::*;
    let mut cases = Vec::new();
    for p0 in [3.6, 3.7, 3.8, 4.0, 4.2] {
        for v0 in [0.0, 0.5, 1.0] {
            for seed in 1..=4u64 {
                cases.push((p0, v0, seed));
            }
        }
    }
    let failed: Vec<String> = cases
        .par_iter()
        .filter_map(|&(p0, v0, seed)| {
            let mut streams = JobStreams::from_seed(seed);
            let mesh = initial_mesh(64, p0, &mut streams).unwrap();
            let dynamics = Dynamics {
                v0,
                dt: MAX_STABLE_DT,
                ..Dynamics::default()
            };
            let mut sim = Simulation::new(mesh, dynamics, streams.noise).unwrap();
            sim.run_steps(700)
                .err()
                .map(|e| format!("p0 = {p0}, v0 = {v0}, seed {seed}: {e}"))
        })
        .collect();
    assert!(failed.is_empty(), "{failed:#?}");
}

/// Every seed gives a valid initial mesh at the smallest sizes, where a
/// random tessellation breaks an invariant most often (N = 16, seed 357 did),
/// and the same seed always gives the same mesh.
#[test]
fn every_seed_builds_a_valid_initial_mesh() {
    use rayon::prelude::*;
    for n in [16, 36, 64] {
        let failed: Vec<u64> = (0..10_000u64)
            .into_par_iter()
            .filter(|&seed| initial_mesh(n, 3.8, &mut JobStreams::from_seed(seed)).is_err())
            .collect();
        assert!(failed.is_empty(), "N = {n}: seeds {failed:?} failed");
    }
    let a = initial_mesh(16, 3.8, &mut JobStreams::from_seed(357)).unwrap();
    let b = initial_mesh(16, 3.8, &mut JobStreams::from_seed(357)).unwrap();
    assert_eq!(a.positions, b.positions);
}

/// At the largest T1 threshold validation allows (its default new edge the
/// longest allowed) an active run keeps every invariant.
#[test]
fn hard_case_the_largest_t1_threshold_runs() {
    use avmfss_sim::dynamics::MAX_T1_THRESHOLD;
    use avmfss_sim::t1::T1Rule;
    for seed in 0..4 {
        let mut streams = JobStreams::from_seed(seed);
        let mesh = initial_mesh(64, 3.8, &mut streams).unwrap();
        let dynamics = Dynamics {
            v0: 0.5,
            t1: T1Rule::with_new_length(MAX_T1_THRESHOLD, None),
            ..Dynamics::default()
        };
        dynamics.validate().unwrap();
        let mut sim = Simulation::new(mesh, dynamics, streams.noise).unwrap();
        sim.advance(100.0)
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert!(sim.t1_count > 0, "seed {seed}: no T1s");
        assert!(sim.area_sum_rel_error_max < 1e-9);
    }
}
