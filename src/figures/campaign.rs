//! The figures of a campaign, from its analysis.

use crate::analysis::campaign::CampaignAnalysis;
use crate::analysis::p0::Quantity;

use super::svg::{Plot, Series};

/// Every figure: (name, what it shows).
pub const FIGURES: [(&str, &str); 7] = [
    ("fs", "Fs(t) per v0 and N"),
    ("chi4", "chi4(t) per v0 and N"),
    ("tau", "tau against v0^2 with the fitted power law"),
    ("chi4_peak", "chi4 peak against N"),
    (
        "collapse_d",
        "collapse of chi4_peak: the dynamic length xi_d",
    ),
    ("collapse_s", "collapse of tau: the static length xi_s"),
    ("lengths", "xi_d and xi_s against v0^2"),
];

fn several_p0(a: &CampaignAnalysis) -> bool {
    a.p0_analyses().count() > 1
}

fn prefix(a: &CampaignAnalysis, p0: f64) -> String {
    if several_p0(a) {
        format!("p0={p0} ")
    } else {
        String::new()
    }
}

/// The figure called `name`, or `None` for an unknown name.
pub fn figure(a: &CampaignAnalysis, name: &str) -> Option<Plot> {
    let rows = a.statepoints();
    let mut plot = Plot::default();
    match name {
        "fs" | "chi4" => {
            let is_fs = name == "fs";
            plot.title = if is_fs {
                "Self-intermediate scattering function".into()
            } else {
                "Four-point susceptibility".into()
            };
            plot.x_label = "lag t (1 / (lambda_A mu a0))".into();
            plot.y_label = if is_fs {
                "Fs(k = 4.5, t)".into()
            } else {
                "chi4(t)".into()
            };
            plot.x_log = true;
            for s in &rows {
                let key = crate::analysis::campaign::Key::new(s.p0, s.v0, s.n);
                let Some(c) = a.curves(&key) else { continue };
                let (values, errors) = if is_fs {
                    (&c.fs, &c.fs_err)
                } else {
                    (&c.chi4, &c.chi4_err)
                };
                plot.series.push(Series {
                    label: format!("{}v0={} N={}", prefix(a, s.p0), s.v0, s.n),
                    points: (0..c.t.len())
                        .filter(|&i| c.t[i] > 0.0 && values[i].is_finite())
                        .map(|i| (c.t[i], values[i], errors[i]))
                        .collect(),
                    connect: true,
                    fit_line: false,
                });
            }
        }
        "tau" => {
            plot.title = "Relaxation time (Fs = 0.3)".into();
            plot.x_label = "v0^2".into();
            plot.y_label = "tau".into();
            plot.y_log = true;
            let mut sizes: Vec<(f64, usize)> = rows.iter().map(|s| (s.p0, s.n)).collect();
            sizes.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
            sizes.dedup();
            for (p0, n) in sizes {
                plot.series.push(Series {
                    label: format!("{}N={n}", prefix(a, p0)),
                    points: rows
                        .iter()
                        .filter(|s| s.p0 == p0 && s.n == n && !s.tau_is_lower_bound)
                        .filter_map(|s| Some((s.v0 * s.v0, s.tau?, s.tau_err)))
                        .collect(),
                    connect: false,
                    fit_line: false,
                });
            }
            for f in a.fits().iter().filter(|f| f.quantity == Quantity::Tau) {
                let (Some(vc), Some(amp), Some(gamma)) = (f.vc, f.amplitude, f.exponent) else {
                    continue;
                };
                let hi = f.points.iter().map(|p| p.v0 * p.v0).fold(0.0, f64::max);
                let lo = f
                    .points
                    .iter()
                    .map(|p| p.v0 * p.v0)
                    .fold(f64::INFINITY, f64::min);
                let points = (0..=60)
                    .map(|i| lo + (hi - lo) * i as f64 / 60.0)
                    .filter(|&v2| v2 > vc * vc)
                    .map(|v2| (v2, amp * (v2 - vc * vc).powf(-gamma), None))
                    .collect();
                plot.series.push(Series {
                    label: format!("{}fit gamma={gamma:.2}", prefix(a, f.p0)),
                    points,
                    connect: true,
                    fit_line: true,
                });
            }
        }
        "chi4_peak" => {
            plot.title = "Peak of chi4 against system size".into();
            plot.x_label = "N (cells)".into();
            plot.y_label = "chi4 peak".into();
            plot.x_log = true;
            plot.y_log = true;
            let mut states: Vec<(f64, f64)> = rows.iter().map(|s| (s.p0, s.v0)).collect();
            states.dedup();
            for (p0, v0) in states {
                plot.series.push(Series {
                    label: format!("{}v0={v0}", prefix(a, p0)),
                    points: rows
                        .iter()
                        .filter(|s| s.p0 == p0 && s.v0 == v0 && !s.chi4_peak_at_edge)
                        .filter_map(|s| Some((s.n as f64, s.chi4_peak?, s.chi4_peak_err)))
                        .collect(),
                    connect: true,
                    fit_line: false,
                });
            }
        }
        "collapse_d" | "collapse_s" => {
            let dynamic = name == "collapse_d";
            plot.title = if dynamic {
                "Collapse of chi4 peak: N / xi_d^2".into()
            } else {
                "Collapse of tau: N / xi_s^2".into()
            };
            plot.x_label = if dynamic {
                "N / xi_d^2".into()
            } else {
                "N / xi_s^2".into()
            };
            plot.y_label = if dynamic {
                "chi4_peak / chi4_inf".into()
            } else {
                "tau / tau_inf".into()
            };
            plot.x_log = true;
            plot.y_log = true;
            for p in a.p0_analyses() {
                let c = if dynamic {
                    &p.chi4_collapse
                } else {
                    &p.tau_collapse
                };
                let Ok(c) = c else { continue };
                let mut v0s: Vec<f64> = c.scaled.iter().map(|s| s.v0).collect();
                v0s.dedup();
                for v0 in v0s {
                    plot.series.push(Series {
                        label: format!("{}v0={v0}", prefix(a, p.p0)),
                        points: c
                            .scaled
                            .iter()
                            .filter(|s| s.v0 == v0)
                            .map(|s| (s.x, s.y, Some(s.y_err)))
                            .collect(),
                        connect: false,
                        fit_line: false,
                    });
                }
            }
        }
        "lengths" => {
            plot.title = "Length scales from the collapses".into();
            plot.x_label = "v0^2".into();
            plot.y_label = "xi / xi(reference v0)".into();
            plot.y_log = true;
            for p0 in a.p0_analyses().map(|p| p.p0) {
                let lengths: Vec<_> = a.lengths().into_iter().filter(|l| l.p0 == p0).collect();
                plot.series.push(Series {
                    label: format!("{}xi_d", prefix(a, p0)),
                    points: lengths
                        .iter()
                        .filter_map(|l| Some((l.v0 * l.v0, l.xi_d?, l.xi_d_err)))
                        .collect(),
                    connect: true,
                    fit_line: false,
                });
                plot.series.push(Series {
                    label: format!("{}xi_s", prefix(a, p0)),
                    points: lengths
                        .iter()
                        .filter_map(|l| Some((l.v0 * l.v0, l.xi_s?, l.xi_s_err)))
                        .collect(),
                    connect: true,
                    fit_line: false,
                });
            }
        }
        _ => return None,
    }
    Some(plot)
}
