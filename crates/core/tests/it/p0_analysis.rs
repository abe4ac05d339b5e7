//! The analysis across the state points of one p0: the seed bootstrap with
//! a full refit, the points it leaves out, the fit window, the two fit
//! conventions.

use avmfss_core::analysis::bootstrap::{generator, normal};
use avmfss_core::analysis::p0::{analyse_p0, AnalysisSettings, FitRow, Quantity, StatePoint};
use avmfss_core::analysis::state_point::{
    Curves, Replicas, SeedSample, StatePointData, StatePointRow,
};
use avmfss_core::sim::observe::LagSums;

/// A state point whose tau and chi4 peak are given, with `seeds` seeds and
/// bootstrap replicas drawn within `rel` relative errors.
#[allow(clippy::too_many_arguments)]
fn state_point(
    p0: f64,
    v0: f64,
    n: usize,
    tau: f64,
    chi4: f64,
    seeds: usize,
    rel: f64,
    rng: &mut rand_xoshiro::Xoshiro256PlusPlus,
) -> (StatePointRow, Curves, Replicas) {
    let noisy = |x: f64, rng: &mut _| x * (1.0 + rel * normal(rng));
    let (tau_m, chi4_m) = (noisy(tau, rng), noisy(chi4, rng));
    let has_errors = seeds >= 2;
    let replicas = if has_errors {
        Replicas {
            tau: (0..200).map(|_| noisy(tau_m, rng)).collect(),
            chi4_peak: (0..200).map(|_| noisy(chi4_m, rng)).collect(),
            d_eff: vec![f64::NAN; 200],
            fs_plateau: vec![f64::NAN; 200],
        }
    } else {
        Replicas::default()
    };
    let summary = StatePointRow {
        seeds_failed: 0,
        p0,
        v0,
        n,
        seeds,
        tau: Some(tau_m),
        tau_err: has_errors.then_some(rel * tau_m),
        tau_is_lower_bound: false,
        chi4_peak: Some(chi4_m),
        chi4_peak_err: has_errors.then_some(rel * chi4_m),
        t_peak: Some(tau_m),
        chi4_peak_at_edge: false,
        d_s: None,
        d_eff: None,
        d_eff_err: None,
        shape_index: None,
        shape_index_err: None,
        flags: Default::default(),
        ..StatePointRow::default()
    };
    let curves = Curves {
        t: vec![0.0, 1.0],
        fs: vec![1.0, 0.5],
        fs_err: vec![None, None],
        chi4: vec![0.0, 1.0],
        chi4_err: vec![None, None],
        msd: vec![0.0, 1.0],
        msd_err: vec![None, None],
        structure_k: Vec::new(),
        structure: Vec::new(),
    };
    (summary, curves, replicas)
}

/// tau_inf = A (v0^2 - vc^2)^-gamma, xi_d = 2 (v0^2 - vc^2)^-0.5, chi4 on
/// the master curve u / (1 + u) with plateau 3 xi^2, tau(N) on (1 + 1/u)^0.5
/// with xi_s = 1.5 xi_d.
const VC: f64 = 0.2;
const GAMMA: f64 = 1.5;
const AMP: f64 = 2.0;

fn campaign(one_seed_at: Option<(f64, usize)>) -> Vec<(StatePointRow, Curves, Replicas)> {
    let mut rng = generator("p0-campaign");
    let mut out = Vec::new();
    for &v0 in &[0.3, 0.35, 0.4, 0.5, 0.6, 0.8] {
        let x = v0 * v0 - VC * VC;
        let xi = 2.0 * x.powf(-0.5);
        let tau_inf = AMP * x.powf(-GAMMA);
        for &n in &[36usize, 64, 144, 256, 576, 1296] {
            let ud = n as f64 / (xi * xi);
            let us = n as f64 / (2.25 * xi * xi);
            let chi4 = 3.0 * xi * xi * ud / (1.0 + ud);
            let tau = tau_inf * (1.0 + 1.0 / us).sqrt();
            let seeds = if one_seed_at == Some((v0, n)) { 1 } else { 8 };
            out.push(state_point(3.8, v0, n, tau, chi4, seeds, 0.02, &mut rng));
        }
    }
    out
}

fn analyse(
    data: &[(StatePointRow, Curves, Replicas)],
    settings: &AnalysisSettings,
) -> avmfss_core::analysis::p0::P0Analysis {
    let sps: Vec<StatePoint> = data
        .iter()
        .map(|(summary, curves, replicas)| StatePoint {
            summary,
            curves,
            replicas,
        })
        .collect();
    analyse_p0(3.8, settings, &sps)
}

fn row<'a>(fits: &'a [FitRow], q: Quantity, source: &str) -> &'a FitRow {
    fits.iter()
        .find(|f| f.quantity == q && f.source.starts_with(source))
        .unwrap_or_else(|| panic!("no {q:?} fit from {source}: {fits:?}"))
}

#[test]
fn the_seed_bootstrap_refits_give_lengths_ratio_and_exponents_with_errors() {
    let data = campaign(None);
    let a = analyse(&data, &AnalysisSettings::default());
    let d = a.chi4_collapse.as_ref().expect("chi4 collapse");
    assert_eq!(d.reference_v0, 0.8);
    assert!(d.resamples >= 90, "refits: {}", d.resamples);
    let xi_ref = 2.0 * (0.64f64 - VC * VC).powf(-0.5);
    for l in &a.lengths {
        let truth = 2.0 * (l.v0 * l.v0 - VC * VC).powf(-0.5) / xi_ref;
        let (xi, err) = (l.xi_d.unwrap(), l.xi_d_err.unwrap());
        assert!(
            (xi - truth).abs() <= 4.0 * err + 1e-9,
            "v0 {}: xi_d {xi} ± {err} vs {truth}",
            l.v0
        );
        // Both lengths pinned at the same v0: the ratio is 1.5 with an error.
        let (ratio, ratio_err) = (l.xi_ratio.unwrap(), l.xi_ratio_err.unwrap());
        // The error is half the central 68 % interval of the resampled
        // ratios, which brackets the ratio.
        let (lo, hi) = (l.xi_ratio_lo.unwrap(), l.xi_ratio_hi.unwrap());
        assert!((0.5 * (hi - lo) - ratio_err).abs() < 1e-12);
        assert!(
            lo <= ratio + 2.0 * ratio_err && ratio - 2.0 * ratio_err <= hi,
            "v0 {}: {ratio} outside [{lo}, {hi}]",
            l.v0
        );
        assert_eq!(l.reference_v0, Some(0.8));
        if l.v0 != 0.8 {
            assert!(ratio_err > 0.0, "v0 {}: ratio error", l.v0);
        }
        assert!(
            (ratio - 1.0).abs() <= 4.0 * ratio_err + 1e-9,
            "v0 {}: xi_s/xi_d {ratio} ± {ratio_err} (both in units of the reference)",
            l.v0
        );
    }
    // gamma on the plateaus (N -> infinity), with its error from the refits.
    let tau_fit = row(&a.fits, Quantity::Tau, "collapse plateau");
    let (gamma, err) = (tau_fit.exponent.unwrap(), tau_fit.exponent_err.unwrap());
    assert!(err > 0.0 && err < 0.5, "gamma error {err}");
    assert!((gamma - GAMMA).abs() <= 4.0 * err, "gamma {gamma} ± {err}");
    // The fixed-N convention is there too, at the largest N of every v0.
    let fixed = row(&a.fits, Quantity::Tau, "N = 1296");
    assert!(fixed.exponent.is_some(), "{fixed:?}");
    let nu = row(&a.fits, Quantity::XiD, "chi4 collapse");
    let (nu_v, nu_err) = (nu.exponent.unwrap(), nu.exponent_err.unwrap());
    assert!((nu_v - 0.5).abs() <= 4.0 * nu_err, "nu {nu_v} ± {nu_err}");
    // xi_d ~ tau^(1/z): xi ~ x^-0.5, tau ~ x^-1.5, so z = 3.
    let (z, z_err) = (a.z.z.unwrap(), a.z.z_err.unwrap());
    assert!((z - 3.0).abs() <= 4.0 * z_err, "z {z} ± {z_err}");
}

#[test]
fn a_one_seed_state_point_is_left_out_with_its_reason() {
    let data = campaign(Some((0.4, 1296)));
    let a = analyse(&data, &AnalysisSettings::default());
    let fixed = row(&a.fits, Quantity::Tau, "N = 1296");
    let dropped = fixed
        .dropped
        .iter()
        .find(|d| d.v0 == 0.4)
        .unwrap_or_else(|| panic!("v0 = 0.4 must be dropped: {fixed:?}"));
    assert!(dropped.reason.contains("one seed"), "{dropped:?}");
    assert!(fixed.points.iter().all(|p| p.v0 != 0.4));
    assert!(fixed.flags.has("1 point(s) left out"), "{}", fixed.flags);
    // The collapse goes on without it; its error bars stay finite and sane.
    let d = a.chi4_collapse.as_ref().unwrap();
    assert_eq!(d.points.len(), 6);
    assert_eq!(
        d.scaled.iter().filter(|s| s.v0 == 0.4).count(),
        5,
        "the one-seed point is not in the collapse"
    );
    // And a state point's own row says so.
    let one = one_seed(vec![0.0, 0.1, 1.0, 10.0], 2.0, None);
    let (summary, _, replicas) = one.analyse();
    assert!(summary.tau_err.is_none());
    assert!(summary.flags.has("one seed"), "{}", summary.flags);
    assert!(replicas.tau.is_empty());
}

#[test]
fn the_fit_window_keeps_the_power_law_where_it_applies_and_lists_what_it_dropped() {
    // Far from vc (v0 = 1.2, 1.5) tau stops following the power law.
    let mut data = campaign(None);
    let mut rng = generator("fluid");
    for &v0 in &[1.2, 1.5] {
        for &n in &[36usize, 64, 144, 256, 576, 1296] {
            let tau = 0.5 + 0.1 / v0;
            let chi4 = 2.0 + 0.001 * n as f64;
            data.push(state_point(3.8, v0, n, tau, chi4, 8, 0.02, &mut rng));
        }
    }
    let all = analyse(&data, &AnalysisSettings::default());
    let wide = row(&all.fits, Quantity::Tau, "N = 1296");
    assert!(
        wide.flags.has("the power law does not describe"),
        "fitting deep in the fluid must be flagged: {wide:?}"
    );
    let settings = AnalysisSettings {
        fit_v0_max: Some(0.9),
        ..AnalysisSettings::default()
    };
    let windowed = analyse(&data, &settings);
    let fit = row(&windowed.fits, Quantity::Tau, "N = 1296");
    assert_eq!(fit.window, "v0 <= 0.9");
    assert_eq!(fit.points.len(), 6);
    assert_eq!(fit.dropped.len(), 2, "{:?}", fit.dropped);
    assert!(fit.dropped.iter().all(|d| d.reason.contains("fit_v0_max")));
    assert!(
        !fit.flags.has("the power law does not describe"),
        "{}",
        fit.flags
    );
    let vc = fit.vc.unwrap();
    let vc_err = fit.vc_err.unwrap();
    assert!(vc_err > 0.0 && (vc - VC).abs() < 0.1, "vc {vc} ± {vc_err}");
    // A window on tau drops the fast state points by their tau.
    let by_tau = AnalysisSettings {
        fit_tau_min: Some(5.0),
        ..AnalysisSettings::default()
    };
    let windowed = analyse(&data, &by_tau);
    let fit = row(&windowed.fits, Quantity::Tau, "N = 1296");
    assert!(
        fit.dropped
            .iter()
            .any(|d| d.reason.contains("fit_tau_min = 5")),
        "{:?}",
        fit.dropped
    );
    assert!(fit.points.iter().all(|p| p.v0 < 1.0));

    // A tau that is only a lower bound is not read as a value by the window:
    // the chi4 peak of that state point is left out, and says why.
    let mut bounded = data.clone();
    let slow = bounded
        .iter_mut()
        .find(|(s, _, _)| s.v0 == 0.3 && s.n == 1296)
        .unwrap();
    slow.0.tau_is_lower_bound = true;
    let windowed = analyse(&bounded, &by_tau);
    let chi4 = row(&windowed.fits, Quantity::Chi4Peak, "N = 1296");
    assert!(
        chi4.dropped
            .iter()
            .any(|d| d.v0 == 0.3 && d.reason.contains("only a lower bound")),
        "{:?}",
        chi4.dropped
    );
    assert!(chi4.points.iter().all(|p| p.v0 != 0.3));
}

/// One seed of a state point whose Fs is exp(-t / relaxation) at `lags`.
fn one_seed(lags: Vec<f64>, relaxation: f64, t_run: Option<f64>) -> StatePointData {
    let mut sums = LagSums::zeros(lags.len());
    for (l, &t) in lags.iter().enumerate() {
        let f: f64 = (-t / relaxation).exp();
        sums.n[l] = 10;
        sums.sum_fs[l] = 10.0 * f;
        sums.sum_fs2[l] = 10.0 * f * f + 0.01;
        sums.sum_msd[l] = 10.0 * t;
    }
    StatePointData {
        p0: 3.8,
        v0: 0.4,
        n: 100,
        n_alpha: 50,
        dr: 1.0,
        lags,
        t_run,
        seeds: vec![SeedSample {
            seed: 0,
            sums,
            shape_index: None,
            structure: None,
            rescued_steps: 0,
        }],
    }
}

#[test]
fn runs_short_for_their_tau_are_flagged() {
    // Fs = exp(-t / 10): tau (Fs = 0.3) = 10 ln(1/0.3) = 12.04.
    let point = |lag_max: f64, t_run: f64| {
        let lags: Vec<f64> = (0..=20).map(|i| lag_max * i as f64 / 20.0).collect();
        one_seed(lags, 10.0, Some(t_run)).analyse().0
    };
    let tau = 10.0 * (1.0f64 / 0.3).ln();
    // Long enough on both counts: 20 tau of run, 3 tau of lags.
    let fine = point(3.1 * tau, 20.5 * tau);
    assert!((fine.tau.unwrap() - tau).abs() < 0.5, "{:?}", fine.tau);
    assert!(
        !fine.flags.has("t_run < 20 tau") && !fine.flags.has("t_lag_max < 3 tau"),
        "{}",
        fine.flags
    );
    let short = point(2.0 * tau, 10.0 * tau);
    assert!(short.flags.has("t_run < 20 tau"), "{}", short.flags);
    assert!(short.flags.has("t_lag_max < 3 tau"), "{}", short.flags);
}

/// Doubt propagates into every fit, at either source: gamma, delta, nu and
/// gamma', with vc, the amplitude and v_g. A warning on an input is carried
/// and names the input, and the errors stay; a fault on an input leaves
/// every number of the row without an error and says why; a flag about
/// another observable of the same state point is not carried.
#[test]
fn every_fit_carries_the_doubts_of_its_inputs() {
    use avmfss_core::analysis::flags::FlagKind;
    let mut rng = generator("p0-d-eff");
    let mut clean = campaign(None);
    // D_eff = 0.5 (v0^2 - vc^2)^0.8, so that gamma' has a fit too.
    for (s, _, r) in &mut clean {
        let d = 0.5 * (s.v0 * s.v0 - VC * VC).powf(0.8);
        s.d_eff = Some(d);
        s.d_eff_err = Some(0.02 * d);
        r.d_eff = (0..200)
            .map(|_| d * (1.0 + 0.02 * normal(&mut rng)))
            .collect();
    }
    let rows = [
        (Quantity::Tau, "collapse plateau"),
        (Quantity::Tau, "N = 1296"),
        (Quantity::Chi4Peak, "collapse plateau"),
        (Quantity::Chi4Peak, "N = 1296"),
        (Quantity::XiD, "chi4 collapse"),
        (Quantity::DEff, "N = 1296"),
    ];
    let a = analyse(&clean, &AnalysisSettings::default());
    for (q, source) in rows {
        let f = row(&a.fits, q, source);
        assert!(f.exponent_err.is_some() && f.vc_err.is_some(), "{f:?}");
        assert!(!f.flags.has_kind(FlagKind::PoorlyFixed), "{}", f.flags);
    }
    let gamma_prime = row(&a.fits, Quantity::DEff, "N = 1296");
    let (g, e) = (
        gamma_prime.exponent.unwrap(),
        gamma_prime.exponent_err.unwrap(),
    );
    assert!((g - 0.8).abs() <= 4.0 * e, "gamma' {g} ± {e}");
    // v_g: tau_inf = 2 x^-1.5 is 10^3 at x = 0.002^(2/3).
    let tau = row(&a.fits, Quantity::Tau, "collapse plateau");
    let truth = (VC * VC + 0.002f64.powf(2.0 / 3.0)).sqrt();
    let (v_g, v_g_err) = (tau.v_g.unwrap(), tau.v_g_err.unwrap());
    assert!(
        v_g_err > 0.0 && (v_g - truth).abs() <= 4.0 * v_g_err,
        "v_g {v_g} ± {v_g_err} vs {truth}"
    );

    // A warning at one input: carried by every fit through it, naming it.
    let mut warned = clean.clone();
    let at = warned
        .iter_mut()
        .find(|(s, _, _)| s.v0 == 0.4 && s.n == 1296)
        .unwrap();
    at.0.flags.push(FlagKind::ShortRun, "t_run = 500 < 20 tau");
    let a = analyse(&warned, &AnalysisSettings::default());
    for (q, source) in rows {
        let f = row(&a.fits, q, source);
        assert!(
            f.flags.has("inputs: t_run < 20 tau (")
                && f.flags.to_string().contains("v0 = 0.4, N = 1296"),
            "{q:?} {source}: {}",
            f.flags
        );
        assert!(f.exponent_err.is_some(), "a warning keeps the error: {f:?}");
    }
    assert!(a.z.flags.has_kind(FlagKind::ShortRun), "z: {}", a.z.flags);

    // A point the fit window leaves out takes its doubts with it, and a
    // flag about chi4 (few origins) is not a tau fit's.
    let mut outside = clean.clone();
    for (s, _, _) in outside.iter_mut().filter(|(s, _, _)| s.n == 1296) {
        if s.v0 == 0.8 {
            s.flags
                .push(FlagKind::AllFailed, "a fault at the v0 the window drops");
        }
        s.flags
            .push(FlagKind::FewOrigins, "chi4 from 3 time origins per seed");
    }
    let window = AnalysisSettings {
        fit_v0_max: Some(0.7),
        ..AnalysisSettings::default()
    };
    let a = analyse(&outside, &window);
    let tau = row(&a.fits, Quantity::Tau, "N = 1296");
    assert!(tau.dropped.iter().any(|d| d.v0 == 0.8), "{tau:?}");
    assert!(tau.exponent_err.is_some(), "{}", tau.flags);
    assert!(!tau.flags.to_string().contains("v0 = 0.8"), "{}", tau.flags);
    assert!(!tau.flags.has_kind(FlagKind::FewOrigins), "{}", tau.flags);
    let chi4 = row(&a.fits, Quantity::Chi4Peak, "N = 1296");
    assert!(chi4.flags.has_kind(FlagKind::FewOrigins), "{}", chi4.flags);

    // A chi4 peak at the longest lag is a fault of the chi4 fits (the point
    // is left out of them), not of tau's.
    let mut edge = clean.clone();
    let at = edge
        .iter_mut()
        .find(|(s, _, _)| s.v0 == 0.4 && s.n == 1296)
        .unwrap();
    at.0.chi4_peak_at_edge = true;
    at.0.flags
        .push(FlagKind::PeakAtEdge, "chi4 peaks at the longest lag");
    let a = analyse(&edge, &AnalysisSettings::default());
    for source in ["collapse plateau", "N = 1296"] {
        let f = row(&a.fits, Quantity::Tau, source);
        assert!(!f.flags.has_kind(FlagKind::PeakAtEdge), "{}", f.flags);
        assert!(f.exponent_err.is_some(), "{f:?}");
    }
    let f = row(&a.fits, Quantity::Chi4Peak, "N = 1296");
    assert!(f.dropped.iter().any(|d| d.v0 == 0.4), "{f:?}");

    // A fault at one input (any kind a state point may carry; here one
    // pushed by hand): every fit through it is undetermined, so is z.
    let mut faulty = clean.clone();
    let at = faulty
        .iter_mut()
        .find(|(s, _, _)| s.v0 == 0.4 && s.n == 1296)
        .unwrap();
    at.0.flags
        .push(FlagKind::AllFailed, "every seed of a rerun failed");
    let a = analyse(&faulty, &AnalysisSettings::default());
    for (q, source) in rows {
        let f = row(&a.fits, q, source);
        assert!(f.exponent.is_some(), "the value is kept: {f:?}");
        assert!(
            f.exponent_err.is_none()
                && f.vc_err.is_none()
                && f.amplitude_err.is_none()
                && f.v_g_err.is_none(),
            "{q:?} {source}: {f:?}"
        );
        assert!(
            f.flags.has("undetermined: built from faulty inputs"),
            "{}",
            f.flags
        );
    }
    assert!(a.z.z_err.is_none(), "z: {:?}", a.z);
    // And so is xi_s / xi_d, at every v0 but the reference.
    for l in a.lengths.iter().filter(|l| l.reference_v0 != Some(l.v0)) {
        assert!(l.xi_ratio.is_some() && l.xi_ratio_err.is_none(), "{l:?}");
        assert!(
            l.flags
                .has("xi_s / xi_d: undetermined, built from a collapse with a fault"),
            "{}",
            l.flags
        );
    }
}

/// The rule itself: no error, an error as large as the value, a value that
/// is no positive exponent, and faulty inputs each give a reason.
#[test]
fn the_rule_for_an_undetermined_exponent() {
    use avmfss_core::analysis::p0::undetermined;
    assert_eq!(undetermined(1.5, Some(0.1), false), None);
    assert!(undetermined(1.5, None, false).unwrap().contains("no error"));
    assert!(undetermined(1.5, Some(1.5), false)
        .unwrap()
        .contains("as large"));
    assert!(undetermined(-0.3, Some(0.1), false)
        .unwrap()
        .contains("not a positive"));
    assert!(undetermined(f64::NAN, Some(0.1), false)
        .unwrap()
        .contains("not a positive"));
    assert!(undetermined(1.5, Some(0.1), true)
        .unwrap()
        .contains("faulty"));
}

/// chi4 from fewer than 10 time origins per seed at its peak is flagged
/// `few-origins` (a warning: the peak is there, but noisy); from 10 it is not.
#[test]
fn a_chi4_from_few_time_origins_is_flagged() {
    use avmfss_core::analysis::flags::FlagKind;
    let lags: Vec<f64> = (0..=30).map(|i| i as f64).collect();
    let point = |origins: u64| {
        let mut data = one_seed(lags.clone(), 10.0, Some(1000.0));
        let sums = &mut data.seeds[0].sums;
        for (l, &t) in lags.iter().enumerate() {
            let f: f64 = (-t / 10.0).exp();
            let n = origins as f64;
            sums.n[l] = origins;
            sums.sum_fs[l] = n * f;
            // A variance over origins that peaks at t = 12.
            sums.sum_fs2[l] = n * (f * f + 0.01 * (-((t - 12.0) / 4.0).powi(2)).exp());
        }
        data.analyse().0
    };
    let enough = point(10);
    assert!(
        enough.t_peak.is_some_and(|t| (t - 12.0).abs() <= 1.0),
        "{:?}",
        enough.t_peak
    );
    assert!(
        !enough.flags.has_kind(FlagKind::FewOrigins),
        "{}",
        enough.flags
    );
    let few = point(3);
    assert!(few.flags.has_kind(FlagKind::FewOrigins), "{}", few.flags);
    assert!(
        few.flags.has("chi4 from 3 time origins per seed"),
        "{}",
        few.flags
    );
}
