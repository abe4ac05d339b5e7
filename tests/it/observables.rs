//! Observables of a trajectory: the estimator, lag 0, unwrapping, merging.

use avmfss::job::{run_job, JobSpec};
use avmfss::sim::geometry::Vec2;
use avmfss::sim::observe::{Centre, Displacement, Drift, LagSums, Sampler, SamplingPlan};
use avmfss::sim::{CellType, Mesh};

use crate::support::sim::simulation;

fn plan(lags: Vec<u64>, samples_per_origin: u64) -> SamplingPlan {
    SamplingPlan {
        steps_per_sample: 10,
        samples_per_origin,
        lags,
        wave_number: 4.5,
        displacement: Displacement::Plain,
        centre: Centre::Centroid,
        drift: Drift::Subtracted,
        fs: true,
        msd: true,
        shape: true,
        structure_every: 0,
    }
}

fn centroids(mesh: &Mesh) -> Vec<Vec2> {
    let mut local = Vec::new();
    (0..mesh.cell_count())
        .map(|c| mesh.cell_geometry(c, &mut local).2)
        .collect()
}

/// The test's own tracking: unwrapped centroids by minimum-image increments.
struct Track {
    last: Vec<Vec2>,
    unwrapped: Vec<Vec2>,
}

impl Track {
    fn new(mesh: &Mesh) -> Self {
        let c = centroids(mesh);
        Track {
            unwrapped: c.clone(),
            last: c,
        }
    }
    fn update(&mut self, mesh: &Mesh) {
        for (i, c) in centroids(mesh).into_iter().enumerate() {
            let d = mesh.torus.delta(self.last[i], c);
            self.unwrapped[i][0] += d[0];
            self.unwrapped[i][1] += d[1];
            self.last[i] = c;
        }
    }
}

fn minus_mean(p: &[Vec2]) -> Vec<Vec2> {
    let n = p.len() as f64;
    let (mx, my) = p
        .iter()
        .fold((0.0, 0.0), |(x, y), q| (x + q[0] / n, y + q[1] / n));
    p.iter().map(|q| [q[0] - mx, q[1] - my]).collect()
}

#[test]
fn j0_estimator_equals_the_average_over_360_directions() {
    let mut sim = simulation(100, 3.9, 1.0, 8, 5.0);
    let mut sampler = Sampler::new(plan(vec![0, 30], 1000), &mut sim).unwrap();
    let mut track = Track::new(sim.mesh());
    let start = minus_mean(&track.unwrapped);
    for _ in 0..30 {
        sim.run_steps(10).unwrap();
        sampler.sample(&mut sim).unwrap();
        track.update(sim.mesh());
    }
    let end = minus_mean(&track.unwrapped);
    let obs = sampler.finish();
    assert_eq!(obs.sums.n, vec![1, 1]);
    let k = 4.5;
    let alpha: Vec<usize> = (0..100)
        .filter(|&c| sim.mesh().cell_type[c] == CellType::Alpha)
        .collect();
    let mut direct = 0.0;
    let mut largest = 0.0_f64;
    for &c in &alpha {
        let d = [end[c][0] - start[c][0], end[c][1] - start[c][1]];
        largest = largest.max(d[0].hypot(d[1]));
        let mut sum = 0.0;
        for j in 0..360 {
            let phi = (j as f64).to_radians();
            sum += (k * (d[0] * phi.cos() + d[1] * phi.sin())).cos();
        }
        direct += sum / 360.0;
    }
    direct /= alpha.len() as f64;
    assert!(
        largest * k > 1.0,
        "displacements too small to test the estimator: {largest}"
    );
    assert!(
        (obs.sums.sum_fs[1] - direct).abs() < 1e-6,
        "J0: {} vs directions: {direct}",
        obs.sums.sum_fs[1]
    );
}

#[test]
fn lag_zero_is_exact_and_activity_relaxes_fs() {
    let spec: JobSpec = serde_json::from_value(serde_json::json!({
        "N": 64, "v0": 0.7, "p0": 3.9, "seed": 2, "t_equil": 10.0, "t_run": 60.0,
        "t_lag_max": 30.0, "origin_interval": 5.0
    }))
    .unwrap();
    let r = run_job(&spec).unwrap();
    assert_eq!(r.lags[0], 0.0);
    assert_eq!(r.sum_fs[0], r.n[0] as f64, "Fs = 1 at lag 0");
    assert_eq!(r.sum_msd[0], 0.0, "MSD = 0 at lag 0");
    let fs: Vec<f64> = r
        .sum_fs
        .iter()
        .zip(&r.n)
        .map(|(s, &n)| s / n as f64)
        .collect();
    let msd: Vec<f64> = r
        .sum_msd
        .iter()
        .zip(&r.n)
        .map(|(s, &n)| s / n as f64)
        .collect();
    assert!(
        *fs.last().unwrap() < 0.3,
        "Fs should decay at high activity: {fs:?}"
    );
    // Past tau the cells have moved most of a cell size (unit mean area).
    assert!(msd.last().unwrap() > &0.5, "MSD should grow: {msd:?}");
    // Monotone on the log grid, up to the noise of a small system.
    assert!(fs.windows(2).all(|w| w[1] < w[0] + 0.05), "{fs:?}");
    assert!(msd.windows(2).all(|w| w[1] > w[0] * 0.9), "{msd:?}");
    let shape = r.mean_shape_index.unwrap();
    assert!(shape > 3.72 && shape < 4.5, "shape index {shape}");
}

#[test]
fn drift_across_the_box_changes_nothing_after_centre_of_mass_removal() {
    // Two copies of one trajectory; one is shifted by 0.37 L in x and
    // 0.21 L in y after every step, so each cell crosses the box edges
    // dozens of times. Unwrapping and the centre-of-mass removal must make
    // the two measurements the same.
    let mut still = simulation(64, 3.8, 0.3, 4, 2.0);
    let mut moved = still.clone();
    let side = still.mesh().torus.side();
    let mut a = Sampler::new(plan(vec![0, 1, 5, 20, 60], 5), &mut still).unwrap();
    let mut b = Sampler::new(plan(vec![0, 1, 5, 20, 60], 5), &mut moved).unwrap();
    for _ in 0..120 {
        still.run_steps(10).unwrap();
        moved.run_steps(10).unwrap();
        let torus = moved.mesh().torus;
        for p in moved.mesh_mut().positions.iter_mut() {
            *p = torus.wrap_point([p[0] + 0.37 * side, p[1] + 0.21 * side]);
        }
        a.sample(&mut still).unwrap();
        b.sample(&mut moved).unwrap();
    }
    let (a, b) = (a.finish().sums, b.finish().sums);
    assert_eq!(a.n, b.n);
    for l in 0..a.n.len() {
        assert!(
            (a.sum_msd[l] - b.sum_msd[l]).abs() <= 1e-9 * (1.0 + a.sum_msd[l]),
            "lag {l}: {a:?} {b:?}"
        );
        assert!((a.sum_fs[l] - b.sum_fs[l]).abs() <= 1e-9 * a.n[l] as f64);
    }
    assert!(a.sum_msd[4] > 0.0);
}

#[test]
fn a_uniform_drift_alone_gives_zero_msd() {
    let mut sim = simulation(36, 3.8, 0.0, 6, 1.0);
    let side = sim.mesh().torus.side();
    let mut sampler = Sampler::new(plan(vec![0, 3, 10, 40], 2), &mut sim).unwrap();
    for _ in 0..50 {
        let torus = sim.mesh().torus;
        for p in sim.mesh_mut().positions.iter_mut() {
            *p = torus.wrap_point([p[0] + 0.45 * side, p[1] - 0.3 * side]);
        }
        sampler.sample(&mut sim).unwrap();
    }
    let sums = sampler.finish().sums;
    assert!(sums.n[3] > 0);
    for l in 0..sums.n.len() {
        assert!(
            sums.sum_msd[l].abs() < 1e-20 * (1.0 + side * side),
            "lag {l}: MSD {}",
            sums.sum_msd[l]
        );
        assert!((sums.sum_fs[l] - sums.n[l] as f64).abs() < 1e-12);
    }
}

#[test]
fn cage_relative_displacements_remove_a_collective_translation() {
    // In plain mode a drift of part of the system shows up as MSD; relative
    // to the cage the displacement of a cell moving with its neighbours is 0.
    let mut sim = simulation(64, 3.8, 0.0, 12, 1.0);
    let mut p = plan(vec![0, 10], 100);
    p.displacement = Displacement::CageRelative;
    let mut cage = Sampler::new(p.clone(), &mut sim).unwrap();
    p.displacement = Displacement::Plain;
    let mut plain = Sampler::new(p, &mut sim).unwrap();
    // A shear flow along x, smooth in y: neighbours move alike.
    let side = sim.mesh().torus.side();
    for _ in 0..10 {
        let torus = sim.mesh().torus;
        for q in sim.mesh_mut().positions.iter_mut() {
            let shift = 0.01 * (2.0 * std::f64::consts::PI * q[1] / side).sin();
            *q = torus.wrap_point([q[0] + shift, q[1]]);
        }
        cage.sample(&mut sim).unwrap();
        plain.sample(&mut sim).unwrap();
    }
    let (cage, plain) = (cage.finish().sums, plain.finish().sums);
    assert!(
        plain.sum_msd[1] > 1e-3,
        "the shear should move cells: {}",
        plain.sum_msd[1]
    );
    assert!(
        cage.sum_msd[1] < 0.05 * plain.sum_msd[1],
        "cage {} vs plain {}",
        cage.sum_msd[1],
        plain.sum_msd[1]
    );
}

fn sums(r: &avmfss::job::JobResult) -> LagSums {
    LagSums {
        n: r.n.clone(),
        sum_fs: r.sum_fs.clone(),
        sum_fs2: r.sum_fs2.clone(),
        sum_msd: r.sum_msd.clone(),
    }
}

#[test]
fn results_of_two_seeds_merge_by_addition_in_either_order() {
    let spec = |seed| -> JobSpec {
        serde_json::from_value(serde_json::json!({
            "N": 64, "v0": 0.5, "p0": 3.85, "seed": seed, "t_equil": 5.0, "t_run": 20.0,
            "t_lag_max": 10.0, "origin_interval": 2.0
        }))
        .unwrap()
    };
    let (a, b) = (run_job(&spec(1)).unwrap(), run_job(&spec(2)).unwrap());
    assert_eq!(a.lags, b.lags);
    let mut ab = sums(&a);
    ab.add(&sums(&b));
    let mut ba = sums(&b);
    ba.add(&sums(&a));
    assert_eq!(ab, ba, "addition of two jobs is order independent");
    for l in 0..ab.n.len() {
        assert_eq!(ab.n[l], a.n[l] + b.n[l]);
        assert_eq!(ab.sum_fs2[l], a.sum_fs2[l] + b.sum_fs2[l]);
    }
    assert_ne!(a.sum_fs, b.sum_fs, "different seeds must differ");
}

#[test]
fn job_results_are_bitwise_deterministic_but_for_wall_time() {
    let spec: JobSpec = serde_json::from_value(serde_json::json!({
        "N": 64, "v0": 0.4, "p0": 3.8, "seed": 3, "t_equil": 5.0, "t_run": 20.0,
        "t_lag_max": 10.0, "origin_interval": 1.0, "displacement": "cage_relative",
        "integrator": "heun", "temperature": 0.001
    }))
    .unwrap();
    let text = |r: avmfss::job::JobResult| {
        assert!(r.wall_seconds > 0.0 && r.cpu_seconds > 0.0);
        serde_json::to_string(&r.without_timings()).unwrap()
    };
    let first = text(run_job(&spec).unwrap());
    let second = text(run_job(&spec).unwrap());
    assert_eq!(first, second);
}

#[test]
fn a_job_that_asks_for_nothing_measures_nothing() {
    let spec: JobSpec = serde_json::from_value(serde_json::json!({
        "N": 64, "v0": 0.4, "p0": 3.8, "seed": 3, "t_equil": 5.0, "t_run": 20.0,
        "t_lag_max": 10.0, "observables": []
    }))
    .unwrap();
    let r = run_job(&spec).unwrap();
    assert!(r.lags.is_empty() && r.n.is_empty() && r.sum_fs.is_empty() && r.sum_msd.is_empty());
    assert_eq!(r.mean_shape_index, None);
    assert_eq!(r.steps, 2500, "the run still covers t_equil + t_run");
}

/// Two samplers on one active trajectory, the sheet's drift subtracted in
/// one and kept in the other: at every lag the MSDs differ by exactly the
/// squared mean displacement of the sheet, summed over the origins (the
/// centred displacements sum to zero), which the test tracks itself.
#[test]
fn kept_and_subtracted_drift_differ_exactly_by_the_mean_displacement() {
    let mut sim = simulation(64, 3.8, 0.5, 8, 2.0);
    let lags = vec![0, 1, 4, 15, 40];
    let (every, samples) = (5u64, 100u64);
    let kept_plan = SamplingPlan {
        drift: Drift::Kept,
        ..plan(lags.clone(), every)
    };
    let mut subtracted = Sampler::new(plan(lags.clone(), every), &mut sim).unwrap();
    let mut kept = Sampler::new(kept_plan, &mut sim).unwrap();
    let mut track = Track::new(sim.mesh());
    let mean = |t: &Track| {
        let n = t.unwrapped.len() as f64;
        t.unwrapped
            .iter()
            .fold([0.0, 0.0], |m, p| [m[0] + p[0] / n, m[1] + p[1] / n])
    };
    let mut means = vec![mean(&track)];
    for _ in 0..samples {
        sim.run_steps(10).unwrap();
        subtracted.sample(&mut sim).unwrap();
        kept.sample(&mut sim).unwrap();
        track.update(sim.mesh());
        means.push(mean(&track));
    }
    let (s, k) = (subtracted.finish().sums, kept.finish().sums);
    assert_eq!(s.n, k.n);
    let mut drifted = 0.0;
    for (l, &lag) in lags.iter().enumerate() {
        let squared: f64 = (0..=samples)
            .step_by(every as usize)
            .filter(|o| o + lag <= samples)
            .map(|o| {
                let (a, b) = (means[o as usize], means[(o + lag) as usize]);
                (b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)
            })
            .sum();
        let difference = k.sum_msd[l] - s.sum_msd[l];
        assert!(
            (difference - squared).abs() <= 1e-9 * (1.0 + k.sum_msd[l]),
            "lag {lag}: kept - subtracted = {difference}, sum |mean|^2 = {squared}"
        );
        drifted += squared;
    }
    assert!(drifted > 1e-4, "the sheet drifted: {drifted}");
}

/// A rigid translation of the sheet by `d` a sample, drift kept: the MSD at
/// lag `l` is `|l d|^2` and Fs is `J0(k |l d|)` exactly (to round-off).
#[test]
fn a_kept_drift_is_measured_as_motion() {
    let mut sim = simulation(36, 3.8, 0.0, 6, 1.0);
    let d = [0.05, -0.02];
    let lags = vec![0, 1, 3, 10];
    let mut sampler = Sampler::new(
        SamplingPlan {
            drift: Drift::Kept,
            ..plan(lags.clone(), 2)
        },
        &mut sim,
    )
    .unwrap();
    for _ in 0..30 {
        let torus = sim.mesh().torus;
        for p in sim.mesh_mut().positions.iter_mut() {
            *p = torus.wrap_point([p[0] + d[0], p[1] + d[1]]);
        }
        sampler.sample(&mut sim).unwrap();
    }
    let sums = sampler.finish().sums;
    for (l, &lag) in lags.iter().enumerate() {
        let r2 = (lag as f64).powi(2) * (d[0] * d[0] + d[1] * d[1]);
        let n = sums.n[l] as f64;
        assert!(n > 0.0);
        assert!(
            (sums.sum_msd[l] / n - r2).abs() < 1e-12,
            "lag {lag}: {} against {r2}",
            sums.sum_msd[l] / n
        );
        let fs = libm::j0(4.5 * r2.sqrt());
        assert!((sums.sum_fs[l] / n - fs).abs() < 1e-12);
    }
}

/// The vertex mean follows the cells as the centroid does: on a trajectory
/// it gives a different MSD (cells are not regular polygons), but the same
/// one under a rigid translation of the sheet (drift subtracted: zero).
#[test]
fn the_vertex_mean_is_a_centre_of_its_own() {
    let mut sim = simulation(64, 3.8, 0.5, 9, 2.0);
    let lags = vec![0, 2, 10];
    let vertex_plan = SamplingPlan {
        centre: Centre::VertexMean,
        ..plan(lags.clone(), 2)
    };
    let mut centroid = Sampler::new(plan(lags.clone(), 2), &mut sim).unwrap();
    let mut vertex = Sampler::new(vertex_plan, &mut sim).unwrap();
    for _ in 0..30 {
        sim.run_steps(10).unwrap();
        centroid.sample(&mut sim).unwrap();
        vertex.sample(&mut sim).unwrap();
    }
    let (c, v) = (centroid.finish().sums, vertex.finish().sums);
    assert_eq!(c.n, v.n);
    assert!(
        (c.sum_msd[2] - v.sum_msd[2]).abs() > 1e-9 * c.sum_msd[2],
        "two centres, two MSDs"
    );
    // Both follow the same cells: the same order of magnitude, and zero at
    // lag 0.
    let ratio = v.sum_msd[2] / c.sum_msd[2];
    assert!(
        (0.5..2.0).contains(&ratio),
        "vertex mean / centroid MSD {ratio}"
    );
    assert_eq!((c.sum_msd[0], v.sum_msd[0]), (0.0, 0.0));
}

/// S(k) alone: the job samples for it and returns nothing else; its result
/// passes the result check, with one snapshot at the first origin and the
/// rest thinned to about 50; the peak of a confluent sheet of unit-area
/// cells sits near the hexagonal 6.75.
#[test]
fn a_job_that_asks_for_the_structure_factor_alone_measures_it() {
    let spec: JobSpec = serde_json::from_value(serde_json::json!({
        "N": 100, "v0": 0.3, "p0": 3.8, "seed": 2, "t_equil": 5.0, "t_run": 200.0,
        "t_lag_max": 10.0, "origin_interval": 1.0, "observables": [], "structure_factor": true
    }))
    .unwrap();
    let r = run_job(&spec).unwrap();
    r.check(&avmfss::job::identity::job_hash(&spec.resolved()))
        .unwrap();
    assert!(r.lags.is_empty() && r.sum_fs.is_empty() && r.mean_shape_index.is_none());
    let s = r.structure.as_ref().expect("S(k) was asked for");
    // 200 origins thinned to every 4th: 51 snapshots.
    assert_eq!(s.samples, 51);
    let mean: Vec<f64> = s.sum_all.iter().map(|x| x / s.samples as f64).collect();
    let (k, peak) = avmfss::sim::structure::first_peak(&s.k, &mean, 2.0).unwrap();
    assert!((6.0..7.5).contains(&k), "first peak at {k}");
    assert!(peak > 1.5, "S(k_max) = {peak}");
    let without = run_job(&JobSpec {
        observe: avmfss::job::Observe {
            structure_factor: false,
            ..spec.observe.clone()
        },
        ..spec.clone()
    })
    .unwrap();
    assert!(without.structure.is_none());
    // The measurement does not touch the trajectory.
    assert_eq!(without.t1_count, r.t1_count);
}

/// A relaxed start is a different job with the same seed's cells: it runs,
/// passes the result check, and its trajectory is not the Voronoi start's.
#[test]
fn a_relaxed_start_runs_as_a_job() {
    let spec = |initial: &str| -> JobSpec {
        serde_json::from_value(serde_json::json!({
            "N": 64, "v0": 0.3, "p0": 3.8, "seed": 5, "t_equil": 2.0, "t_run": 20.0,
            "t_lag_max": 10.0, "initial": initial
        }))
        .unwrap()
    };
    let (voronoi, relaxed) = (spec("voronoi"), spec("relaxed"));
    let (a, b) = (run_job(&voronoi).unwrap(), run_job(&relaxed).unwrap());
    b.check(&avmfss::job::identity::job_hash(&relaxed.resolved()))
        .unwrap();
    assert_eq!(
        a.steps, b.steps,
        "the relaxation is not counted in the job's steps"
    );
    assert_ne!(a.sum_msd, b.sum_msd);
}
