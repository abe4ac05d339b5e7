//! The figures of a campaign, from its analysis (docs/model.md §3–4). Each
//! has a stable name and a caption, and draws something with one state
//! point or none: a figure without data says what it is missing.

use crate::analysis::campaign::{CampaignAnalysis, Key};
use crate::analysis::collapse::Collapse;
use crate::analysis::p0::{FitRow, Quantity};
use crate::analysis::state_point::{Curves, StatePointRow};

use super::data::{self, Points};
use super::monolayer::{self, Colour, Panel};
use super::svg::{Plot, Series};

/// One figure: its name (in URLs and file names), its caption, the part
/// of the study it belongs to, and how it is drawn.
pub struct Figure {
    pub name: &'static str,
    pub caption: &'static str,
    pub section: Section,
    draw: Draw,
}

impl Figure {
    /// Whether the figure compares the p0 values with one another (so a
    /// view of one p0 does not apply to it).
    pub fn compares_p0(&self) -> bool {
        matches!(self.name, "vc" | "chi4_p0")
    }
}

/// The parts of a study, in the order a campaign's page shows them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Section {
    Curves,
    Relaxation,
    Heterogeneity,
    Monolayer,
}

impl Section {
    pub const ALL: [Section; 4] = [
        Section::Curves,
        Section::Relaxation,
        Section::Heterogeneity,
        Section::Monolayer,
    ];

    /// A stable name, for the page's anchors.
    pub fn name(self) -> &'static str {
        match self {
            Section::Curves => "curves",
            Section::Relaxation => "relaxation",
            Section::Heterogeneity => "heterogeneity",
            Section::Monolayer => "monolayer",
        }
    }

    pub fn title(self) -> &'static str {
        match self {
            Section::Curves => "The curves: Fs, MSD, S(k), chi4",
            Section::Relaxation => "Relaxation and mode-coupling fits",
            Section::Heterogeneity => "Heterogeneity and finite-size scaling",
            Section::Monolayer => "The monolayer",
        }
    }
}

/// How a figure is drawn: a plot of the tables, or the monolayer.
enum Draw {
    Plot(fn(&CampaignAnalysis) -> Plot),
    Cells(Colour),
}

/// A drawn figure.
pub enum Drawing {
    Plot(Plot),
    Cells { svg: String, cells: usize },
}

impl Drawing {
    pub fn render(&self) -> String {
        match self {
            Drawing::Plot(p) => p.render(),
            Drawing::Cells { svg, .. } => svg.clone(),
        }
    }

    /// Data points drawn (cells, for the monolayer).
    pub fn point_count(&self) -> usize {
        match self {
            Drawing::Plot(p) => p.point_count(),
            Drawing::Cells { cells, .. } => *cells,
        }
    }
}

/// Every figure, in the order of the study.
pub const FIGURES: &[Figure] = &[
    Figure { name: "fs", caption: "Fs(k, t) for every v0 at one N per p0 (that of the fixed-size fits: [analysis] fit_n, else the largest N measured at every v0)", section: Section::Curves, draw: Draw::Plot(fs) },
    Figure { name: "msd", caption: "mean squared displacement against t at the same N, with the ballistic (t^2) and diffusive (t) slopes drawn faintly", section: Section::Curves, draw: Draw::Plot(msd) },
    Figure { name: "structure", caption: "the static structure factor S(k) of all cell centres against |k| (shells of 2 pi / L) for every v0 at the same N, when the jobs measured it (observe.structure_factor); its first peak k_max is in the state-point table beside the Fs wave number", section: Section::Curves, draw: Draw::Plot(structure) },
    Figure { name: "chi4", caption: "chi4(t) for every v0 at the N of the fixed-size fits", section: Section::Curves, draw: Draw::Plot(chi4) },
    Figure { name: "chi4_n", caption: "chi4(t) for every N at the slowest v0 measured at several N: the finite-size effect", section: Section::Curves, draw: Draw::Plot(chi4_n) },
    Figure { name: "chi4_p0", caption: "chi4(t) at one v0 (the slowest every p0 has) for every p0, at the N of each p0's fixed-size fits", section: Section::Curves, draw: Draw::Plot(chi4_p0) },
    Figure { name: "tau", caption: "tau against v0^2 for every p0 and N, with each fitted power law A (v0^2 - vc^2)^-gamma", section: Section::Relaxation, draw: Draw::Plot(tau) },
    Figure { name: "master", caption: "the master plot: tau against v0^2 - vc^2 on log axes for every p0 and source (collapse plateau, fixed N), each with its own vc: slope -gamma", section: Section::Relaxation, draw: Draw::Plot(master) },
    Figure { name: "vc", caption: "the critical speed vc of the tau fits against p0, with errors", section: Section::Relaxation, draw: Draw::Plot(vc) },
    Figure { name: "d_eff", caption: "D_eff against v0^2 - vc^2 with its power law (gamma'), beside 1/tau at the same N, both against vc of that N's tau fit: where they part, Stokes-Einstein breaks down", section: Section::Relaxation, draw: Draw::Plot(d_eff) },
    Figure { name: "angell", caption: "the Angell plot: tau against v_g^2 / v0^2 (v_g: the fitted tau is 10^3) at the N of the fixed-size fits, with the Arrhenius line (straight in log tau) through the fastest point and tau = 10^3 at v_g; v_g marked when extrapolated beyond the largest tau fitted", section: Section::Relaxation, draw: Draw::Plot(angell) },
    Figure { name: "t_peak", caption: "the time of the chi4 peak against tau, with the fitted t_peak = c tau", section: Section::Relaxation, draw: Draw::Plot(t_peak) },
    Figure { name: "chi4_power", caption: "chi4 peak against v0^2 - vc^2 (vc of the tau fit from the same source, so one v0 sits at one x in every figure) with its power law (delta, fitted with its own vc)", section: Section::Heterogeneity, draw: Draw::Plot(chi4_power) },
    Figure { name: "chi4_peak", caption: "chi4 peak against N per v0", section: Section::Heterogeneity, draw: Draw::Plot(chi4_peak) },
    Figure { name: "collapse_d", caption: "collapse of the chi4 peak: chi4_peak / chi4_inf against N / xi_d^2; inset: xi_d against v0^2 - vc^2 with its power law (slope nu; also drawn alone as xi_d_power)", section: Section::Heterogeneity, draw: Draw::Plot(collapse_d) },
    Figure { name: "xi_d_power", caption: "xi_d against v0^2 - vc^2 (vc of the collapse-plateau tau fit) with its power law (nu, fitted with its own vc)", section: Section::Heterogeneity, draw: Draw::Plot(xi_d_power) },
    Figure { name: "xi_tau", caption: "xi_d against tau_inf (both from the collapses) on log axes: slope 1/z", section: Section::Heterogeneity, draw: Draw::Plot(xi_tau) },
    Figure { name: "tau_n", caption: "tau against N per v0", section: Section::Heterogeneity, draw: Draw::Plot(tau_n) },
    Figure { name: "collapse_s", caption: "collapse of tau: tau / tau_inf against N / xi_s^2", section: Section::Heterogeneity, draw: Draw::Plot(collapse_s) },
    Figure { name: "tau_chi4", caption: "tau / tau_inf against chi4_peak / chi4_inf, state point by state point", section: Section::Heterogeneity, draw: Draw::Plot(tau_chi4) },
    Figure { name: "lengths", caption: "xi_d and xi_s against v0^2 (both 1 at the reference v0)", section: Section::Heterogeneity, draw: Draw::Plot(lengths) },
    Figure { name: "xi_s_xi_d", caption: "xi_s against xi_d with the line through the origin fitted to the points (weighted by xi_s's errors)", section: Section::Heterogeneity, draw: Draw::Plot(xi_s_xi_d) },
    Figure { name: "beta", caption: "Fs around its plateau at the slowest state point (largest N), with the plateau f, the early law f + A t^-a and the late law f - B t^b drawn; a, b and the Gamma-function check (lambda from a against lambda from b) in the legend", section: Section::Relaxation, draw: Draw::Plot(beta) },
    Figure { name: "monolayer", caption: "the monolayer at the end of the run, at the slowest state point of each N (largest tau), each cell coloured by its displacement over the snapshot's lag less the mean: the mobile regions whose size is xi_d", section: Section::Monolayer, draw: Draw::Cells(Colour::Displacement) },
    Figure { name: "monolayer_shape", caption: "the same monolayers coloured by each cell's shape index p / sqrt(a)", section: Section::Monolayer, draw: Draw::Cells(Colour::ShapeIndex) },
];

/// The figure called `name`, or `None` for an unknown name.
pub fn figure(a: &CampaignAnalysis, name: &str) -> Option<Drawing> {
    let f = FIGURES.iter().find(|f| f.name == name)?;
    let nothing = nothing_finished(a);
    Some(match f.draw {
        Draw::Plot(draw) => {
            let mut plot = draw(a);
            plot.caption = f.caption.to_string();
            let at = moduli(a);
            for label in [&mut plot.x_label, &mut plot.y_label] {
                *label = label.replace(TIME_UNIT, &format!("[1/(mu a0){at}]"));
            }
            if let Some(why) = &nothing {
                plot.missing = why.clone();
            } else if plot.missing.is_empty() {
                plot.missing = "no finished job yet".into();
            }
            Drawing::Plot(plot)
        }
        Draw::Cells(colour) => {
            let panels = slowest_snapshots(a);
            let cells = panels.iter().map(|p| p.snapshot.cells.len()).sum();
            let title = match colour {
                Colour::Displacement => "The monolayer: displacements",
                Colour::ShapeIndex => "The monolayer: shape index",
            };
            let svg = monolayer::render(
                title,
                f.caption,
                &panels,
                colour,
                nothing
                    .as_deref()
                    .unwrap_or("no snapshot: set observe.snapshot = true in the campaign"),
            );
            Drawing::Cells { svg, cells }
        }
    })
}

/// Why no figure can have data, when no state point has a finished seed:
/// jobs failed and none finished (said on every figure, not "not yet"; the
/// analysis does not know whether others are still queued), or none has
/// finished yet.
fn nothing_finished(a: &CampaignAnalysis) -> Option<String> {
    let rows = a.statepoints();
    if rows.iter().any(|s| s.seeds > 0) {
        return None;
    }
    let failed: usize = rows.iter().map(|s| s.seeds_failed).sum();
    Some(if failed > 0 {
        format!(
            "no job has finished, and {failed} failed (at {} state points): the jobs table has their errors",
            rows.iter().filter(|s| s.seeds_failed > 0).count()
        )
    } else {
        "no finished job yet".into()
    })
}

/// Per N, the snapshot of the slowest state point.
fn slowest_snapshots(a: &CampaignAnalysis) -> Vec<Panel<'_>> {
    data::slowest_per_n(a.snapshots(), &a.statepoints())
        .into_iter()
        .map(|(k, s)| Panel {
            label: format!("p0={} v0={} N={} lag={}", k.p0.0, k.v0.0, k.n, s.lag),
            snapshot: s,
        })
        .collect()
}

/// The N the fixed-size fits of `p0` use, else the largest N of the p0.
fn one_n(a: &CampaignAnalysis, rows: &[StatePointRow], p0: f64) -> Option<usize> {
    a.p0_analyses()
        .find(|pa| pa.p0 == p0)
        .and_then(|pa| pa.fixed_n)
        .or_else(|| rows.iter().filter(|s| s.p0 == p0).map(|s| s.n).max())
}

fn prefix(a: &CampaignAnalysis, p0: f64) -> String {
    if a.p0_analyses().count() > 1 {
        format!("p0={p0} ")
    } else {
        String::new()
    }
}

fn points(label: String, points: Points) -> Series {
    Series {
        label,
        points,
        connect: false,
        fit_line: false,
    }
}

fn curve(label: String, points: Points) -> Series {
    Series {
        connect: true,
        ..self::points(label, points)
    }
}

fn line(label: String, points: Points) -> Series {
    Series {
        fit_line: true,
        ..self::points(label, points)
    }
}

fn plot(title: &str, x: &str, y: &str, x_log: bool, y_log: bool, missing: &str) -> Plot {
    Plot {
        title: title.into(),
        x_label: x.into(),
        y_label: y.into(),
        x_log,
        y_log,
        missing: missing.into(),
        ..Plot::default()
    }
}

/// The time axes, in the model's unit of time; [`figure`] adds the moduli
/// the times are at.
const TIME_UNIT: &str = "[1/(mu a0)]";
const LAG: &str = "lag t [1/(mu a0)]";
const TAU: &str = "tau [1/(mu a0)]";

/// The moduli of the results, as a time axis names them after its unit:
/// `, lambda_A = lambda_P = 1.25`, `, lambda_A = 1, lambda_P = 0.8`, or
/// with several pairs `, lambda_A, lambda_P = (1, 1), (0.5, 0.5)`.
fn moduli(a: &CampaignAnalysis) -> String {
    match a.moduli()[..] {
        [] => String::new(),
        [(l_a, l_p)] if l_a == l_p => format!(", lambda_A = lambda_P = {l_a}"),
        [(l_a, l_p)] => format!(", lambda_A = {l_a}, lambda_P = {l_p}"),
        ref pairs => {
            let listed: Vec<String> = pairs.iter().map(|(a, p)| format!("({a}, {p})")).collect();
            format!(", lambda_A, lambda_P = {}", listed.join(", "))
        }
    }
}

/// Which curve of a state point to draw: values and errors per lag.
type LagPick = fn(&Curves) -> (&[f64], &[Option<f64>]);

/// Which number of a state point to draw, with its error.
type ValuePick = fn(&StatePointRow) -> Option<(f64, Option<f64>)>;

/// Lags closer than this factor to the one drawn before them are left out:
/// on a log axis they would draw one marker on another (the grid's last
/// lag, `t_lag_max`, can follow the one before it closely).
const MIN_LAG_RATIO: f64 = 1.01;

/// One curve of a state point against the lag. The longest lag is always
/// drawn (a chi4 peak there is what a flag points at): it takes the place
/// of the lag before it when the two are too close.
fn lag_curve(c: &Curves, values: &[f64], errors: &[Option<f64>]) -> Points {
    let lags: Vec<usize> = (0..c.t.len())
        .filter(|&i| c.t[i] > 0.0 && values[i].is_finite())
        .collect();
    let mut points: Points = Vec::new();
    for (k, &i) in lags.iter().enumerate() {
        let point = (c.t[i], values[i], errors[i]);
        match points.last_mut() {
            Some(p) if c.t[i] < p.0 * MIN_LAG_RATIO => {
                if k + 1 == lags.len() {
                    *p = point;
                }
            }
            _ => points.push(point),
        }
    }
    points
}

fn curves_at<'a>(a: &'a CampaignAnalysis, s: &StatePointRow) -> Option<&'a Curves> {
    a.curves(&Key::new(s.p0, s.v0, s.n))
}

/// Fs, chi4 or the MSD for every v0 at the largest complete N of each p0.
fn per_v0(a: &CampaignAnalysis, plot: &mut Plot, pick: LagPick) {
    let rows = a.statepoints();
    for p0 in data::p0s(&rows) {
        let Some(n) = one_n(a, &rows, p0) else {
            continue;
        };
        for s in rows.iter().filter(|s| s.p0 == p0 && s.n == n) {
            let Some(c) = curves_at(a, s) else { continue };
            let (values, errors) = pick(c);
            plot.series.push(curve(
                format!("{}v0={} N={n}", prefix(a, p0), s.v0),
                lag_curve(c, values, errors),
            ));
        }
    }
}

fn fs(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Self-intermediate scattering function",
        LAG,
        "Fs(k, t)",
        true,
        false,
        "",
    );
    per_v0(a, &mut p, |c| (&c.fs, &c.fs_err));
    p
}

fn structure(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Static structure factor",
        "|k|",
        "S(k)",
        false,
        false,
        "no S(k): set observe.structure_factor = true in the campaign",
    );
    let rows = a.statepoints();
    for p0 in data::p0s(&rows) {
        let Some(n) = one_n(a, &rows, p0) else {
            continue;
        };
        for s in rows.iter().filter(|s| s.p0 == p0 && s.n == n) {
            let Some(c) = curves_at(a, s).filter(|c| !c.structure.is_empty()) else {
                continue;
            };
            let points = c
                .structure_k
                .iter()
                .zip(&c.structure)
                .map(|(&k, &v)| (k, v, None))
                .collect();
            p.series
                .push(curve(format!("{}v0={} N={n}", prefix(a, p0), s.v0), points));
        }
    }
    p
}

fn msd(a: &CampaignAnalysis) -> Plot {
    let mut p = plot("Mean squared displacement", LAG, "MSD", true, true, "");
    per_v0(a, &mut p, |c| (&c.msd, &c.msd_err));
    // Guides through the first drawn point: t^2 and t.
    let first = p
        .series
        .iter()
        .flat_map(|s| s.points.first().copied())
        .find(|q| q.1 > 0.0);
    let last_t = p
        .series
        .iter()
        .flat_map(|s| s.points.last().map(|q| q.0))
        .fold(0.0, f64::max);
    if let Some((t0, m0, _)) = first {
        for (label, slope) in [("ballistic t^2", 2.0), ("diffusive t", 1.0)] {
            p.series.push(line(
                label.into(),
                vec![
                    (t0, m0, None),
                    (last_t, m0 * (last_t / t0).powf(slope), None),
                ],
            ));
        }
    }
    p
}

fn chi4(a: &CampaignAnalysis) -> Plot {
    let mut p = plot("Four-point susceptibility", LAG, "chi4(t)", true, false, "");
    per_v0(a, &mut p, |c| (&c.chi4, &c.chi4_err));
    p
}

fn chi4_n(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "chi4(t) against system size",
        LAG,
        "chi4(t)",
        true,
        false,
        "needs one v0 measured at two N or more",
    );
    let rows = a.statepoints();
    for p0 in data::p0s(&rows) {
        let Some(v0) = data::v0_at_several_n(&rows, p0) else {
            continue;
        };
        for s in rows.iter().filter(|s| s.p0 == p0 && s.v0 == v0) {
            let Some(c) = curves_at(a, s) else { continue };
            p.series.push(curve(
                format!("{}v0={v0} N={}", prefix(a, p0), s.n),
                lag_curve(c, &c.chi4, &c.chi4_err),
            ));
        }
    }
    p
}

fn chi4_p0(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "chi4(t) across p0",
        LAG,
        "chi4(t)",
        true,
        false,
        "needs a v0 that every p0 has",
    );
    let rows = a.statepoints();
    let Some(v0) = data::v0_shared_by_every_p0(&rows) else {
        return p;
    };
    for p0 in data::p0s(&rows) {
        let Some(n) = one_n(a, &rows, p0) else {
            continue;
        };
        let Some(s) = rows.iter().find(|s| s.p0 == p0 && s.v0 == v0 && s.n == n) else {
            continue;
        };
        let Some(c) = curves_at(a, s) else { continue };
        p.series.push(curve(
            format!("p0={p0} v0={v0} N={n}"),
            lag_curve(c, &c.chi4, &c.chi4_err),
        ));
    }
    p
}

fn tau(a: &CampaignAnalysis) -> Plot {
    let mut p = plot("Relaxation time (Fs = 0.3)", "v0^2", TAU, false, true, "");
    let rows = a.statepoints();
    let mut sizes: Vec<(f64, usize)> = rows.iter().map(|s| (s.p0, s.n)).collect();
    sizes.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    sizes.dedup();
    for (p0, n) in sizes {
        p.series.push(points(
            format!("{}N={n}", prefix(a, p0)),
            rows.iter()
                .filter(|s| s.p0 == p0 && s.n == n && !s.tau_is_lower_bound)
                .filter_map(|s| Some((s.v0 * s.v0, s.tau?, s.tau_err)))
                .collect(),
        ));
    }
    let fits = a.fits();
    let mut drawn = Vec::new();
    for f in data::fits_of(&fits, Quantity::Tau) {
        if let Some(gamma) = f.exponent {
            p.series.push(line(
                format!(
                    "{}fit {} gamma={gamma:.2}{}",
                    prefix(a, f.p0),
                    f.source,
                    doubt(f)
                ),
                data::power_law_line(f, None),
            ));
            drawn.push(f);
        }
    }
    p.flag = fits_flag(a, &drawn);
    p
}

/// What a fit's line says of its doubts in a legend: `(undetermined)`
/// where its exponent has no error, `(flagged)` where it carries a fault.
fn doubt(f: &FitRow) -> &'static str {
    if f.exponent_err.is_none() {
        " (undetermined)"
    } else if f.flags.has_fault() {
        " (flagged)"
    } else {
        ""
    }
}

/// The figure's red line for the drawn fits with a fault: each fit's
/// faults by code (the fits table says why).
fn fits_flag(a: &CampaignAnalysis, drawn: &[&FitRow]) -> String {
    let flagged: Vec<String> = drawn
        .iter()
        .filter(|f| f.flags.has_fault())
        .map(|f| {
            let faults: Vec<&str> = f
                .flags
                .codes()
                .0
                .into_iter()
                .filter(|k| k.is_fault())
                .map(|k| k.code())
                .collect();
            format!(
                "{}{} ({}): {}",
                prefix(a, f.p0),
                f.exponent_name,
                f.source,
                faults.join(" ")
            )
        })
        .collect();
    if flagged.is_empty() {
        String::new()
    } else {
        format!("flagged: {} (the fits table says why)", flagged.join("; "))
    }
}

/// A quantity's fit points against `v0^2 - vc^2` and its fitted law, per p0.
/// A quantity's fit points against `v0^2 - vc^2` (vc of the matching tau
/// fit, [`data::axis_vc`]) and its fitted law, per p0 and source.
fn against_distance(a: &CampaignAnalysis, p: &mut Plot, quantity: Quantity) {
    let (name, _) = quantity.exponent();
    let fits = a.fits();
    let mut drawn = Vec::new();
    for f in data::fits_of(&fits, quantity) {
        let (Some(exponent), Some(vc)) = (f.exponent, data::axis_vc(&fits, f.p0, &f.source)) else {
            continue;
        };
        let pre = prefix(a, f.p0);
        p.series.push(points(
            format!("{pre}{} ({})", quantity.name(), f.source),
            data::distance_points(f, vc),
        ));
        p.series.push(line(
            format!("{pre}{name}={exponent:.2}{}", doubt(f)),
            data::power_law_line(f, Some(vc)),
        ));
        drawn.push(f);
    }
    p.flag = fits_flag(a, &drawn);
}

fn master(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Master plot of tau",
        "v0^2 - vc^2",
        TAU,
        true,
        true,
        "needs a power-law fit of tau (three v0 or more with errors)",
    );
    against_distance(a, &mut p, Quantity::Tau);
    p
}

fn vc(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Critical speed against p0",
        "p0",
        "vc",
        false,
        false,
        "needs a power-law fit of tau",
    );
    let fits = a.fits();
    for (source, points) in data::vc_by_source(&fits) {
        p.series.push(curve(format!("vc (tau, {source})"), points));
    }
    // Each p0's vc is its tau fit's: the figure says which of them are in
    // doubt, as the fits table does.
    let drawn: Vec<&FitRow> = data::fits_of(&fits, Quantity::Tau)
        .filter(|f| f.vc.is_some())
        .collect();
    p.flag = fits_flag(a, &drawn);
    let undetermined: Vec<String> = drawn
        .iter()
        .filter(|f| f.vc_err.is_none())
        .map(|f| format!("p0={} ({})", f.p0, f.source))
        .collect();
    if !undetermined.is_empty() {
        let line = format!("undetermined (no error): {}", undetermined.join(", "));
        p.flag = if p.flag.is_empty() {
            line
        } else {
            format!("{}; {line}", p.flag)
        };
    }
    p
}

fn d_eff(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "D_eff and 1/tau against the distance to vc",
        "v0^2 - vc^2",
        "D_eff, 1/tau",
        true,
        true,
        "needs power-law fits of D_eff and tau",
    );
    against_distance(a, &mut p, Quantity::DEff);
    // 1/tau at the same N as D_eff (the fixed-size fits), on the same axis.
    let fits = a.fits();
    for f in data::fits_of(&fits, Quantity::Tau).filter(|f| f.source.starts_with("N = ")) {
        let Some(vc) = data::axis_vc(&fits, f.p0, &f.source) else {
            continue;
        };
        let inverse: Points = data::distance_points(f, vc)
            .into_iter()
            .map(|(x, t, e)| (x, 1.0 / t, e.map(|e| e / (t * t))))
            .collect();
        p.series.push(points(
            format!("{}1/tau ({})", prefix(a, f.p0), f.source),
            inverse,
        ));
    }
    p
}

fn angell(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Angell plot",
        "v_g^2 / v0^2",
        TAU,
        false,
        true,
        "needs a power-law fit of tau at one N (its v_g, where the fitted tau is 10^3)",
    );
    let rows = a.statepoints();
    // The fixed-size fit: its v_g and the measured tau are at the same N.
    let mut fastest: Option<(f64, f64)> = None;
    let fits = a.fits();
    let mut drawn = Vec::new();
    for f in data::fits_of(&fits, Quantity::Tau).filter(|f| f.source.starts_with("N = ")) {
        let (Some(v_g), Some(n)) = (f.v_g, one_n(a, &rows, f.p0)) else {
            continue;
        };
        let pts = data::angell_points(&rows, f.p0, n, v_g);
        for q in &pts {
            if fastest.is_none_or(|(_, t)| q.1 < t) {
                fastest = Some((q.0, q.1));
            }
        }
        let extrapolated = if f.flags.to_string().contains("v_g extrapolated") {
            " (extrapolated)"
        } else {
            ""
        };
        let v_g = match f.v_g_err {
            Some(e) => format!("{v_g:.3}±{e:.3}"),
            None => format!("{v_g:.3} (undetermined)"),
        };
        p.series.push(points(
            format!("{}N={n} v_g={v_g}{extrapolated}", prefix(a, f.p0)),
            pts,
        ));
        drawn.push(f);
    }
    p.flag = fits_flag(a, &drawn);
    if let Some((x, tau)) = fastest.filter(|f| f.0 < 1.0) {
        p.series
            .push(line("Arrhenius".into(), data::arrhenius_line(x, tau)));
    }
    p
}

fn t_peak(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Time of the chi4 peak against tau",
        TAU,
        "t_peak [1/(mu a0)]",
        true,
        true,
        "needs tau and a chi4 peak inside the lags",
    );
    let rows = a.statepoints();
    let (pts, c) = data::t_peak_against_tau(&rows);
    let (lo, hi) = pts.iter().fold((f64::INFINITY, 0.0f64), |(l, h), q| {
        (l.min(q.0), h.max(q.0))
    });
    p.series.push(points("state points".into(), pts));
    if let Some(c) = c {
        p.series.push(line(
            format!("t_peak = {c:.2} tau"),
            vec![(lo, c * lo, None), (hi, c * hi, None)],
        ));
    }
    p
}

fn chi4_power(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "chi4 peak against the distance to vc",
        "v0^2 - vc^2",
        "chi4 peak",
        true,
        true,
        "needs a power-law fit of the chi4 peak",
    );
    against_distance(a, &mut p, Quantity::Chi4Peak);
    p
}

/// A quantity against N, one curve per (p0, v0).
fn against_n(a: &CampaignAnalysis, p: &mut Plot, pick: ValuePick) {
    let rows = a.statepoints();
    let mut sizes: Vec<usize> = rows.iter().map(|s| s.n).collect();
    sizes.sort_unstable();
    sizes.dedup();
    if let [n] = sizes[..] {
        p.missing = format!("one system size only (N = {n}): this figure needs two N or more");
        return;
    }
    let mut states: Vec<(f64, f64)> = rows.iter().map(|s| (s.p0, s.v0)).collect();
    states.dedup();
    for (p0, v0) in states {
        p.series.push(curve(
            format!("{}v0={v0}", prefix(a, p0)),
            rows.iter()
                .filter(|s| s.p0 == p0 && s.v0 == v0)
                .filter_map(|s| pick(s).map(|(y, e)| (s.n as f64, y, e)))
                .collect(),
        ));
    }
}

fn chi4_peak(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Peak of chi4 against system size",
        "N (cells)",
        "chi4 peak",
        true,
        true,
        "",
    );
    against_n(a, &mut p, |s| {
        (!s.chi4_peak_at_edge)
            .then_some(())
            .and(s.chi4_peak.map(|v| (v, s.chi4_peak_err)))
    });
    p
}

fn tau_n(a: &CampaignAnalysis) -> Plot {
    let mut p = plot("tau against system size", "N (cells)", TAU, true, true, "");
    against_n(a, &mut p, |s| {
        (!s.tau_is_lower_bound)
            .then_some(())
            .and(s.tau.map(|v| (v, s.tau_err)))
    });
    p
}

fn collapse(a: &CampaignAnalysis, dynamic: bool) -> Plot {
    let mut p = if dynamic {
        plot(
            "Collapse of chi4 peak: N / xi_d^2",
            "N / xi_d^2",
            "chi4_peak / chi4_inf",
            true,
            true,
            "needs a collapse: two v0 or more, each at two N or more, with errors",
        )
    } else {
        plot(
            "Collapse of tau: N / xi_s^2",
            "N / xi_s^2",
            "tau / tau_inf",
            true,
            true,
            "needs a collapse: two v0 or more, each at two N or more, with errors",
        )
    };
    // Why each p0 has no collapse, in the analysis's words: shown in place
    // of the data when no p0 has one.
    let mut why = Vec::new();
    let mut flagged = Vec::new();
    for pa in a.p0_analyses() {
        let c = if dynamic {
            &pa.chi4_collapse
        } else {
            &pa.tau_collapse
        };
        let c = match c {
            Ok(c) => c,
            Err(e) => {
                why.push(format!("{}no collapse: {e}", prefix(a, pa.p0)));
                continue;
            }
        };
        let mut v0s: Vec<f64> = c.scaled.iter().map(|s| s.v0).collect();
        v0s.dedup();
        for v0 in v0s {
            p.series.push(points(
                format!("{}v0={v0}", prefix(a, pa.p0)),
                c.scaled
                    .iter()
                    .filter(|s| s.v0 == v0)
                    .map(|s| (s.x, s.y, Some(s.y_err)))
                    .collect(),
            ));
        }
        p.series.push(line(
            format!("{}master curve", prefix(a, pa.p0)),
            master_curve(c),
        ));
        if !c.flags.is_empty() {
            flagged.push(format!("{}{}", prefix(a, pa.p0), c.flags.codes()));
        }
    }
    if !flagged.is_empty() {
        p.flag = format!(
            "flagged: {} (the lengths table says why)",
            flagged.join("; ")
        );
    }
    if p.series.is_empty() && !why.is_empty() {
        p.missing = why.join("; ");
    }
    p
}

/// Points along the fitted master curve across the scaled points' range,
/// evenly spaced in `log x`.
fn master_curve(c: &Collapse) -> Points {
    const STEPS: usize = 60;
    let xs = c.scaled.iter().map(|s| s.x).filter(|x| *x > 0.0);
    let (lo, hi) = xs.fold((f64::INFINITY, 0.0f64), |(lo, hi), x| {
        (lo.min(x), hi.max(x))
    });
    if !lo.is_finite() || lo >= hi {
        return Vec::new();
    }
    (0..=STEPS)
        .map(|k| {
            let ln_x = lo.ln() + (hi / lo).ln() * k as f64 / STEPS as f64;
            (ln_x.exp(), c.master.ln_f(ln_x).exp(), None)
        })
        .collect()
}

/// The dynamic collapse, with the power law of xi_d (slope nu) as its
/// inset, as the study draws it.
fn collapse_d(a: &CampaignAnalysis) -> Plot {
    let mut inset = xi_d_power(a);
    inset.title = "xi_d against v0^2 - vc^2".into();
    inset.missing = "no power law of xi_d yet".into();
    Plot {
        inset: Some(Box::new(inset)),
        ..collapse(a, true)
    }
}

fn collapse_s(a: &CampaignAnalysis) -> Plot {
    collapse(a, false)
}

fn xi_d_power(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Dynamic length against the distance to vc",
        "v0^2 - vc^2",
        "xi_d",
        true,
        true,
        "needs a power-law fit of xi_d (three lengths or more)",
    );
    against_distance(a, &mut p, Quantity::XiD);
    p
}

fn xi_tau(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Dynamic length against relaxation time",
        "tau_inf [1/(mu a0)]",
        "xi_d",
        true,
        true,
        "needs lengths and tau_inf from the collapses",
    );
    let mut flagged = Vec::new();
    for pa in a.p0_analyses() {
        let pts: Points = pa
            .lengths
            .iter()
            .filter_map(|l| Some((l.tau_inf?, l.xi_d?, l.xi_d_err)))
            .collect();
        let label = match (pa.z.z, pa.z.z_err) {
            (Some(z), Some(_)) => format!("{}z={z:.2}", prefix(a, pa.p0)),
            (Some(z), None) => format!("{}z={z:.2} (undetermined)", prefix(a, pa.p0)),
            (None, _) => format!("{}xi_d", prefix(a, pa.p0)),
        };
        p.series.push(points(label, pts));
        if pa.z.flags.has_fault() {
            flagged.push(format!("{}z: {}", prefix(a, pa.p0), pa.z.flags.codes()));
        }
    }
    if !flagged.is_empty() {
        p.flag = format!("flagged: {} (the mct table says why)", flagged.join("; "));
    }
    p
}

fn tau_chi4(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Static against dynamic finite-size effect",
        "chi4_peak / chi4_inf",
        "tau / tau_inf",
        true,
        true,
        "needs both collapses",
    );
    let rows = a.statepoints();
    for pa in a.p0_analyses() {
        let pts = data::finite_size_ratios(&rows, &pa.lengths, pa.p0);
        p.series
            .push(points(format!("{}state points", prefix(a, pa.p0)), pts));
    }
    p
}

fn lengths(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Length scales from the collapses",
        "v0^2",
        "xi / xi(reference v0)",
        false,
        true,
        "needs both collapses",
    );
    for pa in a.p0_analyses() {
        let pre = prefix(a, pa.p0);
        p.series.push(curve(
            format!("{pre}xi_d"),
            pa.lengths
                .iter()
                .filter_map(|l| Some((l.v0 * l.v0, l.xi_d?, l.xi_d_err)))
                .collect(),
        ));
        p.series.push(curve(
            format!("{pre}xi_s"),
            pa.lengths
                .iter()
                .filter_map(|l| Some((l.v0 * l.v0, l.xi_s?, l.xi_s_err)))
                .collect(),
        ));
    }
    p
}

fn xi_s_xi_d(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "Static against dynamic length",
        "xi_d",
        "xi_s",
        false,
        false,
        "needs both collapses",
    );
    let mut flagged = Vec::new();
    for pa in a.p0_analyses() {
        let pre = prefix(a, pa.p0);
        let (good, doubtful) = data::xi_s_against_xi_d(&pa.lengths);
        // Weighted by xi_s's errors; the reference v0 (both lengths 1 by
        // construction, error 0) carries no information and is left out.
        let slope = data::slope_through_origin(&good);
        let top = good.iter().map(|q| q.0).fold(0.0, f64::max);
        if !doubtful.is_empty() {
            flagged.push(format!(
                "{pre}{} of {} v0 undetermined, left out of the line",
                doubtful.len(),
                good.len() + doubtful.len()
            ));
            p.series
                .push(points(format!("{pre}undetermined lengths"), doubtful));
        }
        p.series.push(points(format!("{pre}lengths"), good));
        if let Some(r) = slope.filter(|_| top > 0.0) {
            p.series.push(line(
                format!("{pre}xi_s = {r:.2} xi_d"),
                vec![(0.0, 0.0, None), (top, r * top, None)],
            ));
        }
    }
    if !flagged.is_empty() {
        p.flag = format!(
            "flagged: {} (the lengths table says why)",
            flagged.join("; ")
        );
    }
    p
}

fn beta(a: &CampaignAnalysis) -> Plot {
    let mut p = plot(
        "The beta regime",
        LAG,
        "Fs(k, t)",
        true,
        false,
        "needs a plateau in Fs with points on both sides",
    );
    let rows = a.statepoints();
    for pa in a.p0_analyses() {
        // The slowest v0 with a beta regime, at its largest N.
        let Some((v0, b)) = data::slowest_beta(&pa.beta) else {
            continue;
        };
        let Some(s) = rows
            .iter()
            .filter(|s| s.p0 == pa.p0 && s.v0 == v0)
            .max_by_key(|s| s.n)
        else {
            continue;
        };
        let Some(c) = curves_at(a, s) else { continue };
        let pre = prefix(a, pa.p0);
        let lambda = match b.lambda_from_a {
            Some(la) => format!(" lambda {la:.2}/{:.2}", b.lambda_from_b),
            None => String::new(),
        };
        p.series.push(curve(
            format!("{pre}v0={v0} N={} a={:.2} b={:.2}{lambda}", s.n, b.a, b.b),
            lag_curve(c, &c.fs, &c.fs_err),
        ));
        let (t_lo, t_hi) = (
            c.t.iter()
                .copied()
                .find(|t| *t > 0.0)
                .unwrap_or(b.t_plateau),
            c.t.last().copied().unwrap_or(b.t_plateau),
        );
        p.series.push(line(
            format!("{pre}plateau f={:.3}", b.plateau),
            vec![(t_lo, b.plateau, None), (t_hi, b.plateau, None)],
        ));
        // The two laws, each over the decade on its side of the plateau.
        let tp = b.t_plateau;
        let early = |t: f64| b.plateau + b.early_amplitude * t.powf(-b.a);
        let late = |t: f64| b.plateau - b.late_amplitude * t.powf(b.b);
        p.series.push(line(
            format!("{pre}f + A t^-a"),
            law_points((tp / 10.0).max(t_lo), tp, &early),
        ));
        p.series.push(line(
            format!("{pre}f - B t^b"),
            law_points(tp, (tp * 10.0).min(t_hi), &late),
        ));
    }
    p
}

/// A law sampled evenly in log t over `[from, to]`, where it lies in (0, 1).
fn law_points(from: f64, to: f64, law: &dyn Fn(f64) -> f64) -> Points {
    data::log_space(from, to, 30)
        .map(|t| (t, law(t), None))
        .filter(|q| q.1 > 0.0 && q.1 < 1.0)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::collapse::{MasterCurve, Scaled};

    #[test]
    fn a_lag_within_one_percent_of_the_one_before_is_not_drawn_again() {
        let mut t: Vec<f64> = (0..200).map(f64::from).collect();
        t.extend([199.5, 200.0]);
        let values: Vec<f64> = t.iter().map(|t| (-t / 50.0).exp()).collect();
        let none = vec![None; t.len()];
        let c = Curves {
            fs: values.clone(),
            fs_err: none.clone(),
            chi4: values.clone(),
            chi4_err: none.clone(),
            msd: values.clone(),
            msd_err: none,
            t,
            structure_k: Vec::new(),
            structure: Vec::new(),
        };
        let errors = vec![None; values.len()];
        let drawn = lag_curve(&c, &values, &errors);
        assert_eq!(drawn.first().unwrap().0, 1.0, "lag 0 is off a log axis");
        for w in drawn.windows(2) {
            assert!(w[1].0 >= 1.01 * w[0].0, "{} then {}", w[0].0, w[1].0);
        }
        // 199.5 and 200 are within 1 % of 199: one marker for the three,
        // at the longest lag.
        assert_eq!(drawn.last().unwrap().0, 200.0);
        assert!(!drawn.iter().any(|p| p.0 == 199.0 || p.0 == 199.5));
        // Below 100 every lag is more than 1 % from the one before.
        assert_eq!(drawn.iter().filter(|p| p.0 < 100.0).count(), 99);
    }

    #[test]
    fn the_master_curve_is_drawn_through_its_own_values_across_the_points() {
        let master = MasterCurve {
            alpha: 0.8,
            beta: 2.0,
            u0: 3.0,
            u1: Some(0.2),
        };
        let scaled: Vec<Scaled> = [0.05, 0.4, 2.0, 9.0, 40.0]
            .iter()
            .map(|&x| Scaled {
                v0: 0.5,
                n: 64,
                x,
                y: master.ln_f(f64::ln(x)).exp(),
                y_err: 0.01,
            })
            .collect();
        let c = Collapse {
            reference_v0: 0.5,
            master,
            chi2: 0.0,
            dof: 1,
            quality: 1.0,
            compared: 5,
            overlap: 1.0,
            resamples: 10,
            error_scale: 1.0,
            points: Vec::new(),
            scaled: scaled.clone(),
            flags: Default::default(),
        };
        let line = master_curve(&c);
        assert_eq!(line.len(), 61);
        assert!((line[0].0 - 0.05).abs() < 1e-12 && (line[60].0 - 40.0).abs() < 1e-9);
        // The ends are the outer points themselves; between, the curve
        // runs from the level below u1 up to 1 above u0.
        assert!((line[0].1 - scaled[0].y).abs() < 1e-12);
        assert!((line[60].1 - scaled[4].y).abs() < 1e-9);
        assert!(line.windows(2).all(|w| w[1].1 >= w[0].1), "alpha > 0 rises");
        assert!(line[60].1 > 0.95 && line[0].1 < (0.2f64 / 3.0).powf(0.8) * 1.1);
    }
}
