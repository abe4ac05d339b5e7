//! The snapshot observable: the monolayer at the end of a run, costing
//! nothing (and changing nothing) when it is not asked for.

use avmfss::campaign::{expand, parse_json, Limits};
use avmfss::job::identity::job_hash;
use avmfss::job::{run_job, JobSpec};

fn spec(snapshot: bool) -> JobSpec {
    let mut spec = JobSpec::new(64, 0.6, 3.85, 5);
    spec.run.t_equil = 2.0;
    spec.run.t_run = 30.0;
    spec.observe.snapshot = snapshot;
    spec
}

#[test]
fn a_snapshot_tiles_the_box_and_leaves_the_trajectory_alone() {
    let plain = run_job(&spec(false)).unwrap();
    assert!(plain.snapshot.is_none());
    let with = run_job(&spec(true)).unwrap();
    // The same trajectory: every sum and counter equal, bit for bit.
    assert_eq!(with.sum_fs, plain.sum_fs);
    assert_eq!(with.sum_msd, plain.sum_msd);
    assert_eq!((with.t1_count, with.steps), (plain.t1_count, plain.steps));
    let s = with.snapshot.as_ref().expect("asked for");
    assert_eq!(s.cells.len(), 64);
    assert!((s.box_length - 8.0).abs() < 1e-12);
    // The default lag is the job's own tau: the first lag where its Fs has
    // fallen to 0.3 (this fluid state point gets there well inside t_run).
    let fs = |j: usize| with.sum_fs[j] / with.n[j] as f64;
    let first = (1..with.lags.len())
        .find(|&j| fs(j) <= 0.3)
        .expect("Fs decays");
    assert!(with.lags[first] < 30.0);
    assert!(
        (s.lag - with.lags[first]).abs() < 1e-9,
        "{} {:?}",
        s.lag,
        with.lags
    );
    assert_eq!(with.spec.observe.snapshot_lag, None);
    // The polygons tile the box: their areas sum to L^2 (a confluent sheet).
    let area: f64 = s
        .cells
        .iter()
        .map(|c| {
            let p = &c.polygon;
            (0..p.len())
                .map(|k| {
                    let (a, b) = (p[k], p[(k + 1) % p.len()]);
                    a[0] * b[1] - a[1] * b[0]
                })
                .sum::<f64>()
                / 2.0
        })
        .sum();
    assert!((area - 64.0).abs() < 1e-9, "{area}");
    // Displacements relative to the mean: non-negative, and cells did move.
    let d: Vec<f64> = s.cells.iter().map(|c| c.displacement.unwrap()).collect();
    assert!(d.iter().all(|x| x.is_finite() && *x >= 0.0));
    assert!(d.iter().sum::<f64>() / 64.0 > 0.05, "{d:?}");
    assert!(s
        .cells
        .iter()
        .all(|c| c.shape_index >= 2.0 * std::f64::consts::PI.sqrt()));
    with.check(&job_hash(&with.spec)).unwrap();
}

#[test]
fn a_short_lag_moves_cells_less_than_a_long_one() {
    let mut short = spec(true);
    short.observe.snapshot_lag = Some(1.0);
    let short = run_job(&short).unwrap();
    let mut long = spec(true);
    long.observe.snapshot_lag = Some(30.0);
    let long = run_job(&long).unwrap();
    let mean = |r: &avmfss::job::JobResult| {
        let s = r.snapshot.as_ref().unwrap();
        assert!(s.cells.iter().all(|c| c.displacement.is_some()));
        s.cells
            .iter()
            .map(|c| c.displacement.unwrap().powi(2))
            .sum::<f64>()
            / s.cells.len() as f64
    };
    // At this activity the motion is diffusive beyond t ~ 1: the squared
    // displacement grows with the lag.
    assert!(
        mean(&long) > 3.0 * mean(&short),
        "{} {}",
        mean(&long),
        mean(&short)
    );
    assert!((short.snapshot.as_ref().unwrap().lag - 1.0).abs() < 1e-9);
}

#[test]
fn the_default_lag_is_the_job_s_tau_or_t_lag_max_when_fs_stays_high() {
    // Asked for explicitly, the lag the default chose gives the same
    // snapshot: one pass keeps every candidate lag.
    let default = run_job(&spec(true)).unwrap();
    let chosen = default.snapshot.as_ref().unwrap();
    let mut explicit = spec(true);
    explicit.observe.snapshot_lag = Some(chosen.lag);
    let explicit = run_job(&explicit).unwrap();
    let explicit = explicit.snapshot.as_ref().unwrap();
    assert_eq!(explicit.lag, chosen.lag);
    // Equal but for rounding: there the motion is summed from the lag on,
    // here from t_lag_max on less the motion up to the lag.
    for (a, b) in explicit.cells.iter().zip(&chosen.cells) {
        assert_eq!(a.polygon, b.polygon);
        let (a, b) = (a.displacement.unwrap(), b.displacement.unwrap());
        assert!((a - b).abs() < 1e-12, "{a} {b}");
    }
    // A solid that barely moves: Fs stays near 1, the lag is t_lag_max.
    let mut solid = spec(true);
    solid.v0 = 0.01;
    solid.p0 = 3.5;
    let solid = run_job(&solid).unwrap();
    assert!(solid.sum_fs.last().unwrap() / *solid.n.last().unwrap() as f64 > 0.9);
    assert!((solid.snapshot.as_ref().unwrap().lag - 30.0).abs() < 1e-9);
    // Without Fs measured, the default is t_lag_max too.
    let mut blind = spec(true);
    blind.observables = vec![avmfss::job::Observable::Msd];
    let blind = run_job(&blind).unwrap();
    assert!((blind.snapshot.as_ref().unwrap().lag - 30.0).abs() < 1e-9);
}

#[test]
fn a_result_must_hold_the_snapshot_its_spec_asks_for() {
    let mut result = run_job(&spec(true)).unwrap();
    let hash = job_hash(&result.spec);
    let mut missing = result.clone();
    missing.snapshot = None;
    assert_eq!(missing.check(&hash).unwrap_err().field, "snapshot");
    // The lag must be the one the spec and the result's own Fs imply.
    let mut moved = result.clone();
    moved.snapshot.as_mut().unwrap().lag = 30.0;
    assert_eq!(moved.check(&hash).unwrap_err().field, "snapshot.lag");
    result.snapshot.as_mut().unwrap().cells.pop();
    assert_eq!(result.check(&hash).unwrap_err().field, "snapshot.cells");
    let mut plain = run_job(&spec(false)).unwrap();
    plain.snapshot = snapshot_of(&spec(true));
    assert_eq!(
        plain.check(&job_hash(&plain.spec)).unwrap_err().field,
        "snapshot"
    );
}

fn snapshot_of(spec: &JobSpec) -> Option<avmfss::sim::snapshot::Snapshot> {
    run_job(spec).unwrap().snapshot
}

#[test]
fn snapshot_lag_needs_a_snapshot_and_a_lag_within_the_run() {
    let mut s = spec(false);
    s.observe.snapshot_lag = Some(5.0);
    assert_eq!(s.validate().unwrap_err().field, "snapshot_lag");
    let mut s = spec(true);
    s.observe.snapshot_lag = Some(31.0);
    assert_eq!(s.validate().unwrap_err().field, "snapshot_lag");
    // A campaign asks for it in [observe]; jobs without it keep their identity.
    let with = parse_json(
        br#"{"name": "s", "grid": {"p0": [3.8], "v0": [0.5], "N": [16], "seeds": 1},
             "observe": {"snapshot": true}}"#,
    )
    .unwrap();
    let without =
        parse_json(br#"{"name": "s", "grid": {"p0": [3.8], "v0": [0.5], "N": [16], "seeds": 1}}"#)
            .unwrap();
    let (a, b) = (
        expand(&with, &Limits::default()).unwrap(),
        expand(&without, &Limits::default()).unwrap(),
    );
    assert!(a[0].spec.observe.snapshot);
    assert_eq!(a[0].spec.observe.snapshot_lag, None);
    assert_ne!(a[0].hash, b[0].hash);
    let text = serde_json::to_string(&b[0].spec).unwrap();
    assert!(!text.contains("snapshot"), "{text}");
}

#[test]
fn the_largest_snapshot_allowed_fits_a_pilot_s_result_body() {
    let result = run_job(&spec(true)).unwrap();
    let bytes = serde_json::to_vec(&result.snapshot).unwrap().len();
    let per_cell = bytes as f64 / 64.0;
    // Larger meshes have longer coordinates at most by a digit or two.
    let largest = avmfss::job::MAX_SNAPSHOT_CELLS as f64 * per_cell * 1.25;
    assert!(
        largest < avmfss::api::RESULT_BODY_LIMIT as f64,
        "{per_cell} bytes a cell"
    );
    let mut over = spec(true);
    over.n = avmfss::job::MAX_SNAPSHOT_CELLS + 2;
    assert_eq!(over.validate().unwrap_err().field, "snapshot");
    over.observe.snapshot = false;
    over.validate().unwrap();
}

#[test]
fn the_tracker_follows_the_centroids_measured_directly_whether_or_not_a_sample_came_first() {
    use avmfss::sim::snapshot::DisplacementTracker;
    let mut sim = crate::support::sim::simulation(256, 3.85, 0.5, 3, 1.0);
    let mut local = Vec::new();
    let centroids = |sim: &avmfss::sim::Simulation, local: &mut Vec<[f64; 2]>| -> Vec<[f64; 2]> {
        (0..sim.mesh().cell_count())
            .map(|c| sim.mesh().cell_geometry(c, local).2)
            .collect()
    };
    let mut last = centroids(&sim, &mut local);
    let mut moved = vec![[0.0; 2]; last.len()];
    let mut tracker = DisplacementTracker::start(&mut sim).unwrap();
    tracker.mark(0);
    for look in 0..40 {
        sim.run_steps(25).unwrap();
        if look % 3 == 0 {
            // A sample's shapes first: the tracker must see the same ones.
            sim.cell_shapes().unwrap();
        }
        tracker.observe(&mut sim).unwrap();
        let now = centroids(&sim, &mut local);
        for c in 0..now.len() {
            let d = sim.mesh().torus.delta(last[c], now[c]);
            moved[c] = [moved[c][0] + d[0], moved[c][1] + d[1]];
        }
        last = now;
    }
    let n = moved.len() as f64;
    let mean = moved
        .iter()
        .fold([0.0, 0.0], |m, d| [m[0] + d[0] / n, m[1] + d[1] / n]);
    let direct: Vec<f64> = moved
        .iter()
        .map(|d| ((d[0] - mean[0]).powi(2) + (d[1] - mean[1]).powi(2)).sqrt())
        .collect();
    let tracked = tracker.displacements_since(0).unwrap();
    // The cells moved (well past rounding), and the two agree to rounding.
    assert!(direct.iter().sum::<f64>() / n > 0.1, "{direct:?}");
    for (a, b) in tracked.iter().zip(&direct) {
        assert!((a - b).abs() < 1e-9, "{a} against {b}");
    }
}
