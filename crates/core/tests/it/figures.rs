//! The figures: the numbers behind each come out exactly on synthetic rows
//! of known answer, and every figure draws with no state point or one.

use avmfss_core::analysis::beta::BetaRegime;
use avmfss_core::analysis::campaign::{CampaignAnalysis, JobSample, Key};
use avmfss_core::analysis::flags::Flags;
use avmfss_core::analysis::p0::{AnalysisSettings, FitRow, LengthRow, Quantity};
use avmfss_core::analysis::powerlaw::FitPoint;
use avmfss_core::analysis::state_point::StatePointRow;
use avmfss_core::figures::data;
use avmfss_core::figures::{figure, FIGURES};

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
        v_g_err: None,
        source: "N = 400".into(),
        window: String::new(),
        points,
        dropped: Vec::new(),
        flags: Flags::default(),
        flag_codes: Default::default(),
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

fn summary(v0: f64, n: usize, tau: f64) -> StatePointRow {
    StatePointRow {
        p0: 3.8,
        v0,
        n,
        seeds: 4,
        tau: Some(tau),
        tau_err: Some(0.05 * tau),
        t_peak: Some(0.7 * tau),
        chi4_peak: Some(1.0),
        ..StatePointRow::default()
    }
}

#[test]
fn the_angell_axis_puts_v_g_at_one_and_the_arrhenius_line_ends_at_a_thousand() {
    let rows: Vec<StatePointRow> = [(0.5, 10.0), (0.4, 100.0), (0.3, 1000.0)]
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
    let rows: Vec<StatePointRow> = [10.0, 30.0, 100.0, 300.0]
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
    let mut spec = avmfss_core::job::JobSpec::new(16, 0.7, 3.9, 1);
    spec.run.t_equil = 1.0;
    spec.run.t_run = 50.0;
    spec.observe.structure_factor = true;
    let result = avmfss_core::job::run_job(&spec).unwrap();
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
    for drawn in ["fs", "msd", "structure", "chi4", "tau"] {
        assert!(
            figure(&one, drawn).unwrap().point_count() > 0,
            "{drawn} empty with one state point"
        );
    }
    // Times are in 1/(mu a0): the time axes say at which moduli.
    let moduli = format!("[1/(mu a0), lambda_A = lambda_P = {}]", spec.model.lambda_a);
    assert_eq!(spec.model.lambda_a, spec.model.lambda_p);
    for (name, time_axis) in [("tau", "y"), ("fs", "x"), ("t_peak", "x")] {
        let Some(avmfss_core::figures::Drawing::Plot(plot)) = figure(&one, name) else {
            panic!("{name} is a plot");
        };
        let label = if time_axis == "x" {
            &plot.x_label
        } else {
            &plot.y_label
        };
        assert!(label.ends_with(&moduli), "{name}: {label}");
    }
    // Against N, one N is no figure: it says so instead of a lone column.
    for against_n in ["chi4_peak", "tau_n"] {
        let Some(avmfss_core::figures::Drawing::Plot(plot)) = figure(&one, against_n) else {
            panic!("{against_n} is a plot");
        };
        assert_eq!(plot.point_count(), 0, "{against_n}");
        assert!(
            plot.missing.starts_with("one system size only (N = "),
            "{against_n}: {}",
            plot.missing
        );
    }
    assert!(figure(&one, "no_such").is_none());
    // A collapse figure that cannot be drawn says why in the analysis's
    // own words, not a generic rule.
    let pa = one.p0_analyses().next().expect("a p0 analysis");
    for (name, c) in [
        ("collapse_d", &pa.chi4_collapse),
        ("collapse_s", &pa.tau_collapse),
    ] {
        let why = c.as_ref().expect_err("one state point collapses nothing");
        let Some(avmfss_core::figures::Drawing::Plot(plot)) = figure(&one, name) else {
            panic!("{name} is a plot");
        };
        assert_eq!(plot.missing, format!("no collapse: {why}"), "{name}");
        assert!(plot.render().contains("a collapse needs"), "{name}");
    }
}

/// A campaign whose jobs failed with none finished says so on every
/// figure, not "no finished job yet".
#[test]
fn every_figure_of_a_campaign_whose_jobs_all_failed_says_so() {
    use avmfss_core::analysis::campaign::FailedSeed;
    let mut a = CampaignAnalysis::new(AnalysisSettings::default());
    a.set_failures((0..3).map(|seed| FailedSeed {
        key: Key::new(3.8, 0.4, 64),
        seed,
        error: "a cell's area went negative".into(),
    }));
    for f in FIGURES {
        let svg = figure(&a, f.name).unwrap().render();
        assert!(
            svg.contains("no job has finished, and 3 failed (at 1 state points)"),
            "{}: {svg}",
            f.name
        );
        // Every figure, the monolayer's too, has a title and its caption.
        let desc = format!(
            "<desc>{}",
            f.caption
                .replace('&', "&amp;")
                .replace('<', "&lt;")
                .replace('>', "&gt;")
        );
        assert!(
            svg.contains("<title>") && svg.contains(&desc),
            "{}: {svg}",
            f.name
        );
    }
    // With nothing failed and nothing done, it is "not yet".
    let empty = CampaignAnalysis::new(AnalysisSettings::default());
    assert!(figure(&empty, "tau")
        .unwrap()
        .render()
        .contains("no finished job yet"));
}

#[test]
fn the_monolayer_shows_the_slowest_state_point_of_each_n() {
    // Two N; at N = 64 the slower of two known taus wins, at N = 100 a
    // state point without tau loses to the smaller v0.
    let rows = vec![
        summary(0.3, 64, 50.0),
        summary(0.5, 64, 500.0),
        summary(0.4, 100, 80.0),
        StatePointRow {
            tau: None,
            ..summary(0.2, 100, 0.0)
        },
    ];
    let keys: Vec<Key> = [(0.3, 64), (0.5, 64), (0.4, 100), (0.2, 100)]
        .iter()
        .map(|&(v0, n)| Key::new(3.8, v0, n))
        .collect();
    let chosen = data::slowest_per_n(keys.iter().enumerate().map(|(i, k)| (k, i)), &rows);
    let picked: Vec<(usize, usize)> = chosen.iter().map(|(k, i)| (k.n, *i)).collect();
    assert_eq!(picked, vec![(64, 1), (100, 3)]);
    // Whatever the order the snapshots come in.
    let reversed = data::slowest_per_n(keys.iter().enumerate().rev().map(|(i, k)| (k, i)), &rows);
    let again: Vec<(usize, usize)> = reversed.iter().map(|(k, i)| (k.n, *i)).collect();
    assert_eq!(again, picked);
}

#[test]
fn chi4_against_n_and_across_p0_use_the_v0_they_can_compare() {
    let at = |p0: f64, v0: f64, n: usize| StatePointRow {
        p0,
        ..summary(v0, n, 10.0)
    };
    let rows = vec![
        at(3.8, 0.2, 64),
        at(3.8, 0.3, 64),
        at(3.8, 0.3, 100),
        at(3.8, 0.5, 64),
        at(3.8, 0.5, 100),
        at(3.9, 0.3, 64),
        at(3.9, 0.5, 64),
    ];
    // 0.2 is at one N only: 0.3 is the smallest v0 at two N.
    assert_eq!(data::v0_at_several_n(&rows, 3.8), Some(0.3));
    assert_eq!(data::v0_at_several_n(&rows, 3.9), None);
    // 0.2 is missing at p0 = 3.9: 0.3 is the smallest v0 both have.
    assert_eq!(data::v0_shared_by_every_p0(&rows), Some(0.3));
    assert_eq!(data::v0_shared_by_every_p0(&rows[..2]), Some(0.2));
    assert_eq!(
        data::v0_shared_by_every_p0(&[at(3.8, 0.2, 64), at(3.9, 0.3, 64)]),
        None
    );
}

fn length(v0: f64, chi4_inf: Option<f64>, tau_inf: Option<f64>) -> LengthRow {
    LengthRow {
        p0: 3.8,
        v0,
        xi_d: None,
        xi_d_err: None,
        chi4_inf,
        chi4_inf_err: None,
        xi_s: None,
        xi_s_err: None,
        tau_inf,
        tau_inf_err: None,
        xi_ratio: None,
        xi_ratio_err: None,
        xi_ratio_lo: None,
        xi_ratio_hi: None,
        reference_v0: None,
        collapse_quality: None,
        collapse_quality_s: None,
        flags: Default::default(),
        flag_codes: Default::default(),
    }
}

#[test]
fn the_finite_size_ratios_divide_by_their_own_v0_s_infinite_values() {
    let rows = vec![
        StatePointRow {
            chi4_peak: Some(4.0),
            ..summary(0.3, 64, 30.0)
        },
        StatePointRow {
            chi4_peak: Some(6.0),
            ..summary(0.3, 100, 40.0)
        },
        StatePointRow {
            chi4_peak: Some(2.0),
            ..summary(0.5, 64, 5.0)
        },
    ];
    let lengths = vec![
        length(0.3, Some(8.0), Some(50.0)),
        length(0.5, Some(4.0), None),
    ];
    let points = data::finite_size_ratios(&rows, &lengths, 3.8);
    // 0.5 has no tau_inf: no point.
    assert_eq!(points, vec![(0.5, 0.6, None), (0.75, 0.8, None)]);
    assert!(data::finite_size_ratios(&rows, &lengths, 3.9).is_empty());
}

/// xi_s against xi_d: a v0 whose xi_d has no error, or one as large as
/// itself, or whose row carries a fault, is drawn apart and has no weight
/// on the line; the reference v0 (1 and 1 by definition) stays.
#[test]
fn undetermined_lengths_are_left_out_of_the_xi_s_xi_d_line() {
    let with = |v0: f64, d: (f64, Option<f64>), s: (f64, Option<f64>)| LengthRow {
        xi_d: Some(d.0),
        xi_d_err: d.1,
        xi_s: Some(s.0),
        xi_s_err: s.1,
        reference_v0: Some(0.4),
        ..length(v0, None, None)
    };
    let rows = vec![
        with(0.4, (1.0, None), (1.0, None)),
        with(0.3, (2.0, Some(0.2)), (1.4, Some(0.1))),
        with(0.25, (3.3, Some(2.7)), (2.0, Some(0.1))),
        with(0.22, (3.0, Some(3.5)), (2.2, Some(0.1))),
        with(0.2, (4.0, None), (2.5, Some(0.1))),
        length(0.18, None, None),
        // Determined lengths from a collapse with a fault: drawn apart too.
        LengthRow {
            flags: {
                let mut f = Flags::default();
                f.push(
                    avmfss_core::analysis::flags::FlagKind::MasterOff,
                    "chi4 collapse: S = 4.2",
                );
                f
            },
            ..with(0.35, (1.5, Some(0.1)), (1.2, Some(0.1)))
        },
    ];
    let (good, doubtful) = data::xi_s_against_xi_d(&rows);
    assert_eq!(
        good,
        vec![
            (1.0, 1.0, None),
            (2.0, 1.4, Some(0.1)),
            (3.3, 2.0, Some(0.1))
        ]
    );
    assert_eq!(
        doubtful,
        vec![
            (3.0, 2.2, Some(0.1)),
            (4.0, 2.5, Some(0.1)),
            (1.5, 1.2, Some(0.1))
        ]
    );
}

fn regime(plateau: f64) -> BetaRegime {
    BetaRegime {
        plateau,
        t_plateau: 10.0,
        a: 0.3,
        early_amplitude: 0.1,
        b: 0.5,
        late_amplitude: 0.1,
        lambda_from_a: None,
        lambda_from_b: 0.7,
        gamma_mct: 2.0,
    }
}

#[test]
fn the_beta_figure_draws_the_slowest_v0_that_has_a_regime() {
    let beta = vec![
        (0.5, Some(regime(0.5))),
        (0.2, None),
        (0.3, Some(regime(0.3))),
        (0.4, Some(regime(0.4))),
    ];
    let (v0, b) = data::slowest_beta(&beta).unwrap();
    assert_eq!((v0, b.plateau), (0.3, 0.3));
    assert!(data::slowest_beta(&[(0.2, None)]).is_none());
}

#[test]
fn vc_has_one_curve_per_source_with_every_fixed_n_together() {
    let with = |p0: f64, source: &str, vc: f64| FitRow {
        p0,
        source: source.into(),
        ..exact_fit(Quantity::Tau, vc, 1.0, 1.0)
    };
    let fits = vec![
        with(3.85, "collapse plateau", 0.15),
        with(3.8, "collapse plateau", 0.17),
        with(3.8, "N = 256", 0.18),
        with(3.85, "N = 400", 0.16),
        FitRow {
            vc: None,
            ..with(3.9, "N = 400", 0.0)
        },
        exact_fit(Quantity::Chi4Peak, 0.1, 1.0, 1.0),
    ];
    let curves = data::vc_by_source(&fits);
    let names: Vec<&str> = curves.iter().map(|c| c.0.as_str()).collect();
    assert_eq!(names, ["collapse plateau", "fixed N"]);
    let xy = |i: usize| -> Vec<(f64, f64)> { curves[i].1.iter().map(|p| (p.0, p.1)).collect() };
    assert_eq!(xy(0), [(3.8, 0.17), (3.85, 0.15)]);
    assert_eq!(xy(1), [(3.8, 0.18), (3.85, 0.16)]);
}

/// `fits.csv` is the fits table with its points counted and its dropped
/// points as text: every field of a fit row is a column, in the same order,
/// so a field added to one and not the other fails here.
#[test]
fn the_fits_csv_has_a_column_for_every_field_of_a_fit_row() {
    let row = exact_fit(Quantity::Tau, 0.2, 1.0, 1.5);
    let json = serde_json::to_value(&row).unwrap();
    let fields: Vec<&str> = json
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    let csv = avmfss_core::report::to_csv(&[avmfss_core::report::FitCsvRow::from(&row)]).unwrap();
    let text = String::from_utf8(csv).unwrap();
    let columns: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let mut sorted_fields = fields.clone();
    sorted_fields.sort_unstable();
    let mut sorted_columns = columns.clone();
    sorted_columns.sort_unstable();
    assert_eq!(sorted_columns, sorted_fields, "fits.csv against FitRow");
}
