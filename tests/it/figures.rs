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
        let points = data::distance_points(&fit);
        assert_eq!(points.len(), 5);
        let measured = data::log_log_slope(&points).unwrap();
        assert!((measured - slope).abs() < 1e-9, "{quantity:?}: {measured}");
        // The drawn law passes through every point (against v0^2 - vc^2,
        // and against v0^2 it is the same curve shifted).
        let line = data::log_log_slope(&data::power_law_line(&fit, true)).unwrap();
        assert!((line - slope).abs() < 1e-9, "{quantity:?} line: {line}");
        let shifted = data::power_law_line(&fit, false);
        for ((x, y, _), (d, y2, _)) in shifted.iter().zip(data::power_law_line(&fit, true)) {
            assert!((x - 0.0625 - d).abs() < 1e-12 && (y - y2).abs() < 1e-12 * y.abs());
        }
    }
    // No fit, no points: the figure says what is missing instead.
    let mut none = exact_fit(Quantity::Tau, 0.25, 3.0, 1.7);
    none.vc = None;
    assert!(data::distance_points(&none).is_empty());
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
    let line = data::arrhenius_line(10.0);
    assert_eq!((line[0].0, line[0].1), (0.0, 10.0));
    let end = line.last().unwrap();
    assert!((end.0 - 1.0).abs() < 1e-12 && (end.1 - 1e3).abs() < 1e-9);
    // Straight in log tau: the midpoint is the geometric mean.
    assert!((line[10].1 - (10.0f64 * 1e3).sqrt()).abs() < 1e-9);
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
