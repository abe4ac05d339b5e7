//! The figures: the numbers behind each come out exactly on synthetic rows
//! of known answer, and every figure draws with no state point or one.

use avmfss::analysis::campaign::{CampaignAnalysis, JobSample};
use avmfss::analysis::flags::Flags;
use avmfss::analysis::p0::{AnalysisSettings, FitRow, Quantity};
use avmfss::analysis::powerlaw::FitPoint;
use avmfss::analysis::statepoint::Summary;
use avmfss::figures::data;
use avmfss::figures::{figure, FIGURES};

/// A fit row of `quantity` whose points lie exactly on its law.
fn exact_fit(quantity: Quantity, vc: f64, amplitude: f64, exponent: f64) -> FitRow {
    let p = quantity.exponent().1 * exponent;
    let points = [0.3, 0.35, 0.4, 0.5, 0.7]
        .iter()
        .map(|&v0: &f64| {
            let value = amplitude * (v0 * v0 - vc * vc).powf(p);
            FitPoint {
                v0,
                value,
                error: 0.05 * value,
            }
        })
        .collect();
    FitRow {
        p0: 3.8,
        quantity,
        exponent_name: quantity.exponent().0,
        exponent: Some(exponent),
        exponent_err: Some(0.1),
        vc: Some(vc),
        vc_err: Some(0.01),
        amplitude: Some(amplitude),
        amplitude_err: None,
        chi2: Some(0.0),
        dof: Some(2),
        chi2_dof: Some(0.0),
        error_scale: None,
        v_g: None,
        source: "N = 400".into(),
        window: String::new(),
        points,
        dropped: Vec::new(),
        flags: Flags::default(),
        note: None,
    }
}

#[test]
fn the_master_plot_slope_is_the_fitted_exponent_for_every_quantity() {
    for (quantity, exponent, slope) in [
        (Quantity::Tau, 1.7, -1.7),
        (Quantity::Chi4Peak, 0.9, -0.9),
        (Quantity::XiD, 0.6, -0.6),
        (Quantity::DEff, 1.2, 1.2),
    ] {
        let fit = exact_fit(quantity, 0.25, 3.0, exponent);
        let points = data::distance_points(&fit, 0.25);
        assert_eq!(points.len(), 5);
        let measured = data::log_log_slope(&points).unwrap();
        assert!((measured - slope).abs() < 1e-9, "{quantity:?}: {measured}");
        // The drawn law passes through every point (against v0^2 - vc^2,
        // and against v0^2 it is the same curve shifted).
        let line = data::log_log_slope(&data::power_law_line(&fit, Some(0.25))).unwrap();
        assert!((line - slope).abs() < 1e-9, "{quantity:?} line: {line}");
        let shifted = data::power_law_line(&fit, None);
        for ((x, y, _), (d, y2, _)) in shifted.iter().zip(data::power_law_line(&fit, Some(0.25))) {
            assert!((x - 0.0625 - d).abs() < 1e-12 && (y - y2).abs() < 1e-12 * y.abs());
        }
    }
    // Another quantity's fit on tau's axis: its points sit at tau's
    // distance (one v0, one x), its own law still passes through them.
    let tau = exact_fit(Quantity::Tau, 0.25, 3.0, 1.7);
    let mut chi4 = exact_fit(Quantity::Chi4Peak, 0.2, 1.0, 0.5);
    chi4.source = tau.source.clone();
    let fits = vec![tau, chi4.clone()];
    let vc = data::axis_vc(&fits, 3.8, &chi4.source).unwrap();
    assert_eq!(vc, 0.25);
    let pts = data::distance_points(&chi4, vc);
    assert!((pts[0].0 - (0.09 - 0.0625)).abs() < 1e-12);
    let law = data::power_law_line(&chi4, Some(vc));
    let at = |x: f64| 1.0 * (x + 0.0625 - 0.04f64).powf(-0.5);
    for (x, y, _) in &law {
        assert!((y - at(*x)).abs() < 1e-9 * y, "{x} {y}");
    }
}

fn summary(v0: f64, n: usize, tau: f64) -> Summary {
    Summary {
        p0: 3.8,
        v0,
        n,
        seeds: 4,
        tau: Some(tau),
        tau_err: Some(0.05 * tau),
        t_peak: Some(0.7 * tau),
        chi4_peak: Some(1.0),
        ..Summary::default()
    }
}

#[test]
fn the_angell_axis_puts_v_g_at_one_and_the_arrhenius_line_ends_at_a_thousand() {
    let rows: Vec<Summary> = [(0.5, 10.0), (0.4, 100.0), (0.3, 1000.0)]
        .iter()
        .map(|&(v0, tau)| summary(v0, 400, tau))
        .collect();
    let points = data::angell_points(&rows, 3.8, 400, 0.3);
    let xs: Vec<f64> = points.iter().map(|p| p.0).collect();
    assert!((xs[2] - 1.0).abs() < 1e-12, "{xs:?}");
    assert!((xs[0] - 0.36).abs() < 1e-12, "{xs:?}");
    // Through the fastest point (x = 0.36, tau = 10) and (1, 10^3),
    // straight in log tau.
    let line = data::arrhenius_line(0.36, 10.0);
    let end = line.last().unwrap();
    assert!((end.0 - 1.0).abs() < 1e-12 && (end.1 - 1e3).abs() < 1e-9);
    let slope = (1e3f64.ln() - 10f64.ln()) / 0.64;
    for (x, y, _) in &line {
        assert!((y.ln() - (10f64.ln() + slope * (x - 0.36))).abs() < 1e-9);
    }
}

#[test]
fn the_line_through_the_origin_is_weighted_by_the_errors() {
    // Three points on y = 2x with small errors and an outlier with a large
    // one: the slope stays near 2; without errors a point is left out.
    let pts = vec![
        (1.0, 2.0, Some(0.01)),
        (2.0, 4.0, Some(0.01)),
        (3.0, 6.0, Some(0.01)),
        (1.0, 10.0, Some(100.0)),
        (5.0, 50.0, None),
    ];
    let r = data::slope_through_origin(&pts).unwrap();
    assert!((r - 2.0).abs() < 1e-6, "{r}");
    assert_eq!(data::slope_through_origin(&vec![(1.0, 1.0, None)]), None);
}

#[test]
fn t_peak_is_proportional_to_tau_with_the_slope_recovered() {
    let rows: Vec<Summary> = [10.0, 30.0, 100.0, 300.0]
        .iter()
        .map(|&tau| summary(0.4, 100, tau))
        .collect();
    let (points, c) = data::t_peak_against_tau(&rows);
    assert_eq!(points.len(), 4);
    assert!((c.unwrap() - 0.7).abs() < 1e-12);
    // A lower-bound tau is not a point.
    let mut bounded = rows.clone();
    bounded[0].tau_is_lower_bound = true;
    assert_eq!(data::t_peak_against_tau(&bounded).0.len(), 3);
}

#[test]
fn every_figure_draws_with_no_state_point_and_with_one() {
    let empty = CampaignAnalysis::new(AnalysisSettings::default());
    // Fluid enough that Fs falls below 0.3 within the run (tau is measured).
    let mut spec = avmfss::job::JobSpec::new(16, 1.0, 3.9, 1);
    spec.run.t_equil = 1.0;
    spec.run.t_run = 50.0;
    let result = avmfss::job::run_job(&spec).unwrap();
    let mut one = CampaignAnalysis::new(AnalysisSettings::default());
    one.add(JobSample::from(&result));
    let mut names = std::collections::BTreeSet::new();
    for f in FIGURES {
        assert!(names.insert(f.name), "{} twice", f.name);
        assert!(!f.caption.is_empty());
        let plot = figure(&empty, f.name).unwrap();
        let svg = plot.render();
        assert!(
            svg.starts_with("<svg") && svg.ends_with("</svg>"),
            "{}",
            f.name
        );
        assert_eq!(plot.point_count(), 0, "{}", f.name);
        assert!(
            svg.contains(r#"class="missing""#),
            "{}: says nothing is missing",
            f.name
        );
        // One state point: data where one point is enough, else the reason.
        let plot = figure(&one, f.name).unwrap();
        let svg = plot.render();
        assert!(
            plot.point_count() > 0 || svg.contains(r#"class="missing""#),
            "{}: neither data nor a reason",
            f.name
        );
    }
    for drawn in ["fs", "msd", "chi4", "tau", "chi4_peak", "tau_n"] {
        assert!(
            figure(&one, drawn).unwrap().point_count() > 0,
            "{drawn} empty with one state point"
        );
    }
    assert!(figure(&one, "no_such").is_none());
}
