//! The analysis against synthetic data with known answers.

use avmfss_core::analysis::beta::beta_regime;
use avmfss_core::analysis::bootstrap::{generator, normal};
use avmfss_core::analysis::campaign::{CampaignAnalysis, JobSample};
use avmfss_core::analysis::state_point::{chi4_peak, pooled_curves, relaxation_time};
use avmfss_core::job::{run_job, JobSpec};
use avmfss_core::sim::observe::LagSums;

fn log_grid(from: f64, to: f64, per_decade: usize) -> Vec<f64> {
    let decades = (to / from).log10();
    let n = (decades * per_decade as f64).round() as usize;
    (0..=n)
        .map(|i| from * 10f64.powf(i as f64 / per_decade as f64))
        .collect()
}

#[test]
fn tau_is_interpolated_in_log_t_and_flagged_when_not_reached() {
    let mut t = vec![0.0];
    t.extend(log_grid(0.1, 1000.0, 10));
    let tau0 = 37.0;
    let fs: Vec<f64> = t.iter().map(|t| (-t / tau0).exp()).collect();
    let (tau, lower) = relaxation_time(&t, &fs, 0.3).unwrap();
    let exact = tau0 * (1.0 / 0.3f64).ln();
    assert!(!lower);
    assert!((tau - exact).abs() / exact < 0.01, "tau {tau} vs {exact}");
    // On a grid where the crossing falls exactly between two lags, the
    // log-t interpolation is exact for a power law.
    let t2 = vec![0.0, 1.0, 10.0];
    let fs2 = vec![1.0, 0.5, 0.1];
    let (tau2, _) = relaxation_time(&t2, &fs2, 0.3).unwrap();
    assert!((tau2 - 10f64.powf(0.5)).abs() < 1e-12);
    // Never below 0.3: the longest lag, flagged.
    let slow: Vec<f64> = t.iter().map(|t| (-t / 1e5).exp()).collect();
    let (bound, lower) = relaxation_time(&t, &slow, 0.3).unwrap();
    assert!(lower);
    assert_eq!(bound, 1000.0);
}

#[test]
fn chi4_peak_refinement_recovers_a_parabola_in_log_t() {
    let t: Vec<f64> = log_grid(0.1, 1000.0, 10);
    let (peak, t_star, width) = (12.5, 47.0f64, 0.8);
    let chi4: Vec<f64> = t
        .iter()
        .map(|t| peak - width * (t.ln() - t_star.ln()).powi(2))
        .collect();
    let (p, tp, edge) = chi4_peak(&t, &chi4).unwrap();
    assert!(!edge);
    assert!((p - peak).abs() < 1e-9, "{p}");
    assert!((tp - t_star).abs() / t_star < 1e-9, "{tp}");
    // A maximum at the last lag is flagged.
    let rising: Vec<f64> = t.iter().map(|t| t.ln()).collect();
    assert!(chi4_peak(&t, &rising).unwrap().2);
}

#[test]
fn chi4_estimator_matches_the_variance_of_per_sample_values() {
    let mut rng = generator("chi4-test");
    let n_alpha = 50;
    let samples: Vec<Vec<f64>> = (0..3)
        .map(|lag| {
            (0..40)
                .map(|_| 0.8 - 0.2 * lag as f64 + 0.05 * normal(&mut rng))
                .collect()
        })
        .collect();
    let mut sums = LagSums::zeros(3);
    for (l, values) in samples.iter().enumerate() {
        for v in values {
            sums.n[l] += 1;
            sums.sum_fs[l] += v;
            sums.sum_fs2[l] += v * v;
        }
    }
    let pooled = pooled_curves(&sums, n_alpha);
    let (fs, chi4) = (pooled.fs, pooled.chi4);
    for (l, values) in samples.iter().enumerate() {
        let m = values.iter().sum::<f64>() / values.len() as f64;
        let var = values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / values.len() as f64;
        assert!((fs[l] - m).abs() < 1e-12);
        assert!(
            (chi4[l] - n_alpha as f64 * var).abs() < 1e-9,
            "lag {l}: {} vs {}",
            chi4[l],
            n_alpha as f64 * var
        );
    }
}

#[test]
fn beta_regime_exponents_of_a_synthetic_two_step_curve() {
    // The critical decay of MCT: Fs = f + c t^-a - c' t^b, with the two
    // terms crossing at t* = 10; early times see the first, late the second.
    let (f, a, b) = (0.6f64, 0.3, 0.55);
    let t = log_grid(1e-3, 1e8, 10);
    let c = 0.005 * 10f64.powf(a);
    let c_late = 0.005 / 10f64.powf(b);
    let fs: Vec<f64> = t
        .iter()
        .map(|&t| (f + c * t.powf(-a) - c_late * t.powf(b)).clamp(0.0, 1.0))
        .collect();
    let beta = beta_regime(&t, &fs).expect("a plateau");
    assert!((beta.a - a).abs() < 0.15 * a, "a {}", beta.a);
    assert!((beta.b - b).abs() < 0.15 * b, "b {}", beta.b);
    assert!((beta.plateau - f).abs() < 0.03, "plateau {}", beta.plateau);
    assert!(beta.lambda_from_a.is_some());
    // The fitted laws, with their amplitudes, follow the curve where each
    // term is 0.05 away from the plateau.
    let exact = |t: f64| f + c * t.powf(-a) - c_late * t.powf(b);
    let t_early = (c / 0.05).powf(1.0 / a);
    let early = beta.plateau + beta.early_amplitude * t_early.powf(-beta.a);
    assert!(
        (early - exact(t_early)).abs() < 0.01,
        "early {early} at {t_early}"
    );
    let t_late = (0.05 / c_late).powf(1.0 / b);
    let late = beta.plateau - beta.late_amplitude * t_late.powf(beta.b);
    assert!(
        (late - exact(t_late)).abs() < 0.01,
        "late {late} at {t_late}"
    );
    // A single exponential has no plateau.
    let simple: Vec<f64> = t.iter().map(|t| (-t / 5.0).exp()).collect();
    assert!(beta_regime(&t, &simple).is_none());
}

#[test]
fn incremental_refresh_equals_a_recomputation_from_scratch() {
    let mut samples = Vec::new();
    for p0 in [3.8, 3.9] {
        for v0 in [0.4, 0.7] {
            for n in [16, 36] {
                for seed in 0..3 {
                    let mut spec = JobSpec::new(n, v0, p0, seed);
                    spec.run.t_equil = 2.0;
                    spec.run.t_run = 20.0;
                    spec.observe.t_lag_max = Some(10.0);
                    spec.observe.origin_interval = 1.0;
                    samples.push(JobSample::from(&run_job(&spec).unwrap()));
                }
            }
        }
    }
    let scratch = CampaignAnalysis::from_samples(Default::default(), samples.clone());
    // Arrival order scrambled, as results come from many workers.
    let mut incremental = CampaignAnalysis::new(Default::default());
    let mut order: Vec<usize> = (0..samples.len()).collect();
    order.reverse();
    order.rotate_left(5);
    for i in order {
        incremental.add(samples[i].clone());
    }
    assert_eq!(incremental.statepoints(), scratch.statepoints());
    assert_eq!(incremental.lengths(), scratch.lengths());
    assert_eq!(incremental.fits(), scratch.fits());
    assert_eq!(scratch.statepoints().len(), 8);
    assert!(scratch
        .statepoints()
        .iter()
        .all(|s| s.seeds == 3 && s.tau_err.is_some()));
}
