//! The step's fast paths against what they replace: the rotational noise
//! in distribution, one trajectory on several threads bit for bit, and a
//! state point's tau and chi4 peak against those the per-cell force loop
//! measured (the stored tables of `docs/paper-small`), with other seeds.

use avmfss::analysis::campaign::{CampaignAnalysis, JobSample};
use avmfss::job::{run_job, JobResult, JobSpec};
use rayon::prelude::*;

use crate::helpers::simulation;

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
    let dt = sim.dynamics.dt;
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
    let strip = |mut r: JobResult| {
        r.wall_seconds = 0.0;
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
    // docs/paper-small/statepoints.csv: p0 = 3.85, v0 = 0.7, N = 64, seeds
    // 0..6 run before the flat kernel (same spec: t_run = 1000, t_lag_max =
    // 1000).
    let table = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/paper-small/statepoints.csv"),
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
