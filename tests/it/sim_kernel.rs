//! The step's fast paths against what they replace: the rotational noise
//! in distribution, one trajectory on several threads bit for bit (and
//! the team of threads it runs on, when its members cannot start or panic), and a
//! state point's tau and chi4 peak against those the per-cell force loop
//! measured (a row of the paper-small table it wrote, kept in
//! `tests/fixtures`), with other seeds.

use avmfss::analysis::campaign::{CampaignAnalysis, JobSample};
use avmfss::job::{run_job, JobResult, JobSpec};
use avmfss::sim::forces::{elastic_forces_finding_short_edges, ForceScratch};
use avmfss::sim::t1::{apply_t1s, T1Rule, T1Scratch};
use avmfss::sim::team::Team;
use avmfss::sim::{initial_mesh, JobStreams};
use rayon::prelude::*;

use crate::support::sim::simulation;

/// The angle by which each polarity turned between two states.
fn turns(before: &[[f64; 2]], after: &[[f64; 2]]) -> Vec<f64> {
    before
        .iter()
        .zip(after)
        .map(|(a, b)| (a[0] * b[1] - a[1] * b[0]).atan2(a[0] * b[0] + a[1] * b[1]))
        .collect()
}

#[test]
fn rotational_noise_has_the_moments_and_the_autocorrelation_of_diffusion() {
    // D_r = 1, dt = 0.01: each step's angle is N(0, 2 D_r dt).
    let mut sim = simulation(1024, 3.85, 0.3, 5, 1.0);
    let dt = sim.dynamics().dt;
    let (mut m2, mut m4, mut m1, mut count) = (0.0, 0.0, 0.0, 0.0);
    let start = sim.polarity.clone();
    let mut lagged = Vec::new();
    for step in 1..=200u64 {
        let before = sim.polarity.clone();
        sim.run_steps(1).unwrap();
        for a in turns(&before, &sim.polarity) {
            m1 += a;
            m2 += a * a;
            m4 += a.powi(4);
            count += 1.0;
        }
        if [10, 50, 100, 200].contains(&step) {
            // <cos(theta(t) - theta(0))> = exp(-D_r t).
            let c: f64 = turns(&start, &sim.polarity)
                .iter()
                .map(|a| a.cos())
                .sum::<f64>()
                / 1024.0;
            lagged.push((step as f64 * dt, c));
        }
    }
    let var = m2 / count;
    let expected = 2.0 * dt;
    // 204 800 draws: the variance to 0.3 %, the kurtosis to 0.5 %.
    assert!((m1 / count).abs() < 4.0 * (expected / count).sqrt());
    assert!((var / expected - 1.0).abs() < 0.015, "{var}");
    let kurtosis = m4 / count / (var * var);
    assert!((kurtosis - 3.0).abs() < 0.05, "{kurtosis}");
    for (t, c) in lagged {
        // One sample of 1024 cells: the spread of cos is at most 0.71.
        let sigma = 0.71 / 1024f64.sqrt();
        assert!((c - (-t).exp()).abs() < 4.0 * sigma, "t = {t}: {c}");
    }
}

#[test]
fn one_trajectory_on_several_threads_is_the_same_bit_for_bit() {
    let mut spec = JobSpec::new(400, 0.5, 3.8, 3);
    spec.model.temperature = 0.01;
    spec.run.t_equil = 2.0;
    spec.run.t_run = 10.0;
    let strip = |r: JobResult| {
        let mut r = r.without_timings();
        r.spec.run.threads = 1;
        r
    };
    for integrator in [
        avmfss::sim::Integrator::Euler,
        avmfss::sim::Integrator::Heun,
    ] {
        spec.run.integrator = integrator;
        let one = strip(run_job(&spec).unwrap());
        assert!(one.t1_count > 0, "the run should have T1s");
        for threads in [2, 3] {
            let mut s = spec.clone();
            s.run.threads = threads;
            assert_eq!(
                strip(run_job(&s).unwrap()),
                one,
                "{integrator:?}, {threads} threads"
            );
        }
    }
}

#[test]
fn the_kernels_cell_shapes_are_the_polygons_measured_directly() {
    // A fluid run, so that T1s have patched the kernel's topology and
    // cells straddle the box's edges; N = 1024, so that with 3 threads the
    // cell pass is split into chunks.
    let mut sim = simulation(1024, 3.85, 0.5, 9, 20.0);
    assert!(sim.t1_count > 0);
    for threads in [1, 3] {
        let mut d = *sim.dynamics();
        d.threads = threads;
        sim.set_dynamics(d).unwrap();
        let (mesh, shapes) = sim.cell_shapes().unwrap();
        assert_eq!(shapes.len(), mesh.cell_count());
        let side = mesh.torus.side();
        let mut local = Vec::new();
        let mut straddling = 0;
        for (c, shape) in shapes.iter().enumerate() {
            let (area, perimeter, centroid) = mesh.cell_geometry(c, &mut local);
            assert!((shape.area - area).abs() < 1e-12 * area, "cell {c}");
            assert!((shape.perimeter - perimeter).abs() < 1e-12 * perimeter);
            let d = mesh.torus.delta(centroid, shape.centroid);
            assert!(d[0].hypot(d[1]) < 1e-12 * side, "cell {c}: {d:?}");
            assert!((0.0..side).contains(&shape.centroid[0]));
            assert!((0.0..side).contains(&shape.centroid[1]));
            let x0 = mesh.positions[mesh.cells[c][0] as usize][0];
            straddling += local.iter().any(|p| !(0.0..side).contains(&(x0 + p[0]))) as usize;
        }
        assert!(straddling > 0, "some cell should cross the box's edge");
    }
}

/// Runs `stretches` of `steps`, each after `before` (a sample, a change).
fn stretches(
    sim: &mut avmfss::sim::Simulation,
    before: impl Fn(&mut avmfss::sim::Simulation),
) -> u64 {
    let t1_before = sim.t1_count;
    for _ in 0..40 {
        before(sim);
        sim.run_steps(5).unwrap();
    }
    sim.t1_count - t1_before
}

#[test]
fn a_sample_changes_no_bit_of_the_trajectory_even_if_the_state_is_changed_after_it() {
    use avmfss::sim::{Integrator, Simulation};
    // A shear, which changes the forces (a translation would not).
    let shear = |sim: &mut Simulation| {
        let torus = sim.mesh().torus;
        let k = std::f64::consts::TAU / torus.side();
        for p in sim.mesh_mut().positions.iter_mut() {
            *p = torus.wrap_point([p[0] + 1e-3 * (k * p[1]).sin(), p[1]]);
        }
    };
    let stiffer = |sim: &mut Simulation| {
        let mut d = *sim.dynamics();
        d.elasticity.lambda_p *= 1.01;
        sim.set_dynamics(d).unwrap();
    };
    let sample = |sim: &mut Simulation| {
        sim.cell_shapes().unwrap();
    };
    // Euler on one thread; Heun with thermal noise on a team, at a size
    // whose passes split. A high T1 threshold puts T1s in the reused steps.
    for (n, integrator, temperature, threads) in [
        (256, Integrator::Euler, 0.0, 1),
        (1024, Integrator::Heun, 0.01, 2),
    ] {
        let mut start = simulation(n, 3.85, 0.5, 4, 2.0);
        let mut d = *start.dynamics();
        (d.integrator, d.temperature, d.threads) = (integrator, temperature, threads);
        d.t1 = avmfss::sim::T1Rule::with_threshold(0.05);
        start.set_dynamics(d).unwrap();
        let label = format!("{integrator:?}, {threads} threads");

        let (mut plain, mut sampled) = (start.clone(), start.clone());
        let t1s = stretches(&mut plain, |_| {});
        assert!(t1s > 10, "{label}: too few T1s in the stretches ({t1s})");
        assert_eq!(stretches(&mut sampled, sample), t1s, "{label}");
        assert_eq!(sampled.mesh().positions, plain.mesh().positions, "{label}");
        assert_eq!(sampled.polarity, plain.polarity, "{label}");

        // A change after the sample: the kept output must not be used.
        for (what, change) in [
            ("shear", &shear as &dyn Fn(&mut Simulation)),
            ("lambda_p", &stiffer),
        ] {
            let (mut changed, mut changed_sampled) = (start.clone(), start.clone());
            stretches(&mut changed, change);
            stretches(&mut changed_sampled, |sim| {
                sample(sim);
                change(sim);
            });
            assert_eq!(
                changed_sampled.mesh().positions,
                changed.mesh().positions,
                "{label}, {what}"
            );
            assert_ne!(
                changed.mesh().positions,
                plain.mesh().positions,
                "{label}, {what}"
            );
        }
    }
}

/// A pass's result, computed by whoever claims each chunk.
fn squares_on(team: Team<'_>, len: usize) -> Vec<u64> {
    let mut out = vec![0u64; len];
    team.for_chunks(&mut out, |start, chunk| {
        for (k, x) in chunk.iter_mut().enumerate() {
            *x = ((start + k) as u64).pow(2);
        }
    });
    out
}

#[test]
fn a_team_whose_members_never_start_still_finishes_alone() {
    // A pool of one thread, busy with this very job: the members wait in
    // its queue until the job is over, and the job does every chunk.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let expected: Vec<u64> = (0..10_000u64).map(|i| i * i).collect();
    let (got, side_runs) = pool.install(|| {
        Team::with(4, |team| {
            let runs = std::sync::atomic::AtomicUsize::new(0);
            let got = team.beside(
                || {
                    runs.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                },
                || {
                    (0..20)
                        .map(|_| squares_on(team, 10_000))
                        .collect::<Vec<_>>()
                },
            );
            (got, runs.into_inner())
        })
    });
    assert!(got.iter().all(|g| *g == expected));
    assert_eq!(side_runs, 1, "the side task runs once");
}

#[test]
fn a_team_runs_the_side_task_once_whether_or_not_a_pass_takes_it() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    for threads in [1, 2, 3] {
        for passes in [0, 1, 3] {
            let (runs, got) = pool.install(|| {
                Team::with(threads, |team| {
                    let mut runs = 0;
                    let got = team.beside(
                        || runs += 1,
                        || {
                            (0..passes)
                                .map(|_| squares_on(team, 5_000))
                                .collect::<Vec<_>>()
                        },
                    );
                    (runs, got)
                })
            });
            assert_eq!(runs, 1, "{threads} threads, {passes} passes");
            assert!(got.iter().all(|g| *g == squares_on(Team::SOLO, 5_000)));
        }
    }
}

#[test]
fn a_panic_in_a_members_chunk_fails_the_job_not_the_process() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    for _ in 0..20 {
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.install(|| {
                Team::with(2, |team| {
                    let mut data = vec![0u8; 100_000];
                    team.for_chunks(&mut data, |start, chunk| {
                        // Every chunk but the first panics, so a member
                        // (when it starts) and the job's thread both do.
                        assert!(start == 0, "chunk at {start} breaks");
                        chunk.fill(1);
                    });
                })
            })
        }));
        assert!(outcome.is_err(), "the panic reaches the job's thread");
    }
    // The pool still works: nothing was left spinning on it.
    assert_eq!(pool.install(|| squares_on(Team::SOLO, 3)), vec![0, 1, 4]);
}

/// `f` on a team of two threads of a pool of its own.
fn on_a_team_of_two<R: Send>(f: impl FnOnce(Team<'_>) -> R + Send) -> R {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    pool.install(|| Team::with(2, f))
}

#[test]
fn a_members_panic_reaches_the_job_with_its_message_and_the_team_goes_on() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Instant;
    on_a_team_of_two(|team| {
        let job = std::thread::current().id();
        let member_ran = AtomicBool::new(false);
        let mut data = vec![0u8; 100_000];
        let deadline = Instant::now() + std::time::Duration::from_secs(20);
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            team.for_chunks(&mut data, |_, chunk| {
                if std::thread::current().id() != job {
                    member_ran.store(true, Ordering::Release);
                    panic!("a member's chunk broke");
                }
                // The job's thread waits (a while) for the member to
                // take a chunk, so that the member's panic is the one.
                while !member_ran.load(Ordering::Acquire) && Instant::now() < deadline {
                    std::hint::spin_loop();
                }
                chunk.fill(1);
            })
        }));
        let panic = outcome.expect_err("the member's panic fails the pass");
        assert!(
            member_ran.load(Ordering::Acquire),
            "the member never started"
        );
        assert_eq!(
            panic.downcast_ref::<&str>(),
            Some(&"a member's chunk broke")
        );
        // The team is whole after the caught panic.
        assert_eq!(squares_on(team, 5_000), squares_on(Team::SOLO, 5_000));
    });
}

#[test]
fn a_side_task_whose_main_panicked_is_never_run() {
    on_a_team_of_two(|team| {
        let mut runs = 0;
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            team.beside(|| runs += 1, || panic!("main broke before its pass"))
        }));
        assert!(outcome.is_err());
        // The next pass must not find the dead side task.
        assert_eq!(squares_on(team, 5_000), squares_on(Team::SOLO, 5_000));
        assert_eq!(runs, 0);
    });
}

/// tau and the chi4 peak of a state point, with their seed-bootstrap errors.
fn measured(seeds: std::ops::Range<u64>) -> (f64, f64, f64, f64) {
    let samples: Vec<JobSample> = seeds
        .into_par_iter()
        .map(|seed| {
            let mut spec = JobSpec::new(64, 0.7, 3.85, seed);
            spec.run.t_run = 1000.0;
            spec.observe.t_lag_max = Some(1000.0);
            JobSample::from(&run_job(&spec).unwrap())
        })
        .collect();
    let rows = CampaignAnalysis::from_samples(Default::default(), samples).statepoints();
    let r = &rows[0];
    (
        r.tau.unwrap(),
        r.tau_err.unwrap(),
        r.chi4_peak.unwrap(),
        r.chi4_peak_err.unwrap(),
    )
}

#[test]
fn tau_and_chi4_agree_with_the_previous_simulator_within_errors() {
    // The row p0 = 3.85, v0 = 0.7, N = 64 of the paper-small table of the
    // simulator before the flat kernel, seeds 0..6 (same spec: t_run = 1000,
    // t_lag_max = 1000).
    let table = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/statepoint-before-flat-kernel.csv"),
    )
    .unwrap();
    let old: Vec<f64> = table
        .lines()
        .find(|l| l.starts_with("3.85,0.7,64,"))
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap_or(f64::NAN))
        .collect();
    let (tau_old, tau_old_err, chi_old, chi_old_err) = (old[5], old[6], old[8], old[9]);
    // Independent seeds, 6..12.
    let (tau, tau_err, chi, chi_err) = measured(6..12);
    let z = |a: f64, ea: f64, b: f64, eb: f64| (a - b).abs() / (ea * ea + eb * eb).sqrt();
    assert!(
        z(tau, tau_err, tau_old, tau_old_err) < 3.5,
        "tau {tau} ± {tau_err} against {tau_old} ± {tau_old_err}"
    );
    assert!(
        z(chi, chi_err, chi_old, chi_old_err) < 3.5,
        "chi4 {chi} ± {chi_err} against {chi_old} ± {chi_old_err}"
    );
}

/// The mean gap between the numbers of neighbours, as a fraction of how many
/// there are (numbered at random it would be 1/3).
fn mean_gap(pairs: &[(usize, usize)], count: usize) -> f64 {
    let sum: usize = pairs.iter().map(|&(i, j)| i.abs_diff(j)).sum();
    sum as f64 / pairs.len() as f64 / count as f64
}

/// The initial cells are numbered along a Z-curve and their vertices as the
/// cells are walked, so that cells and vertices that touch lie near each
/// other in memory: the step reads from a few cache lines, not all over.
#[test]
fn touching_cells_and_vertices_have_nearby_numbers() {
    for seed in 0..3 {
        let n = 4096;
        let mesh = initial_mesh(n, 3.8, &mut JobStreams::from_seed(seed)).unwrap();
        let mut owners = vec![Vec::new(); mesh.positions.len()];
        let mut edges = Vec::new();
        for (c, vs) in mesh.cells.iter().enumerate() {
            for (k, &v) in vs.iter().enumerate() {
                owners[v as usize].push(c);
                edges.push((v as usize, vs[(k + 1) % vs.len()] as usize));
            }
        }
        let touching: Vec<(usize, usize)> = owners
            .iter()
            .flat_map(|cs| (0..3).map(move |k| (cs[k], cs[(k + 1) % 3])))
            .collect();
        let (cells, vertices) = (
            mean_gap(&touching, n),
            mean_gap(&edges, mesh.positions.len()),
        );
        assert!(cells < 0.05, "seed {seed}: cells' mean gap {cells} of N");
        assert!(
            vertices < 0.05,
            "seed {seed}: vertices' mean gap {vertices} of their count"
        );
    }
}

/// The edges shorter than `threshold` as (from, to, cell), each from the
/// cell in which it runs from its lower-numbered end, in cell order: what
/// a scan of the mesh gives, and the order the T1s are tried in.
fn short_edges_scanned(mesh: &avmfss::sim::Mesh, threshold: f64) -> Vec<(u32, u32, u32)> {
    let mut out = Vec::new();
    for (c, vs) in mesh.cells.iter().enumerate() {
        for (k, &a) in vs.iter().enumerate() {
            let b = vs[(k + 1) % vs.len()];
            let d = mesh
                .torus
                .delta(mesh.positions[a as usize], mesh.positions[b as usize]);
            if a < b && (d[0] * d[0] + d[1] * d[1]).sqrt() < threshold {
                out.push((a, b, c as u32));
            }
        }
    }
    out
}

#[test]
fn the_kernel_lists_the_short_edges_a_scan_of_the_mesh_finds_in_its_order() {
    // A fluid run, so that T1s have patched (renumbered) the kernel's
    // edges; thresholds from none short to a few hundred, on one thread
    // and on two (the edge pass split into chunks).
    let sim = simulation(1024, 3.85, 0.5, 9, 20.0);
    assert!(sim.t1_count > 0);
    let elasticity = sim.dynamics().elasticity;
    let target_perimeter = elasticity.effective_target_perimeters(sim.mesh());
    let mut scratch = ForceScratch::default();
    let mut forces = vec![[0.0; 2]; sim.mesh().vertex_count()];
    // Patch the kernel's topology with T1s, as a run does.
    let mut mesh = sim.mesh().clone();
    let mut found = Vec::new();
    elastic_forces_finding_short_edges(
        &mesh,
        &elasticity,
        &target_perimeter,
        &mut forces,
        &mut scratch,
        Team::SOLO,
        0.0,
        &mut found,
        None,
    )
    .unwrap();
    let rule = T1Rule::with_threshold(0.1);
    let mut t1 = T1Scratch::default();
    let flips = apply_t1s(&mut mesh, &rule, &mut t1, 0.0, 0).unwrap();
    assert!(flips.performed > 0);
    scratch
        .cells_changed(
            &mesh,
            &elasticity,
            &target_perimeter,
            &mut forces,
            t1.changed_cells(),
            Team::SOLO,
        )
        .unwrap();
    let mut listed = 0;
    for threshold in [0.0, 0.02, 0.1, 0.2, 0.3] {
        let expected = short_edges_scanned(&mesh, threshold);
        listed = listed.max(expected.len());
        for threads in [1, 2] {
            let mut short = Vec::new();
            let mut run = |team: Team<'_>| {
                elastic_forces_finding_short_edges(
                    &mesh,
                    &elasticity,
                    &target_perimeter,
                    &mut forces.clone(),
                    &mut scratch.clone(),
                    team,
                    threshold,
                    &mut short,
                    None,
                )
                .unwrap()
            };
            if threads == 1 {
                run(Team::SOLO)
            } else {
                on_a_team_of_two(run)
            }
            assert_eq!(short, expected, "threshold {threshold}, {threads} threads");
        }
    }
    assert!(
        listed > 100,
        "the longest threshold should list many edges, not {listed}"
    );
}
