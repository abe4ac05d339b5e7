//! The tables and figures of a campaign as files: CSV and JSON tables, SVG
//! figures. Shared by the REST tables and `avmfss run`.

use std::path::Path;

use serde::Serialize;

use crate::analysis::campaign::{CampaignAnalysis, Key};
use crate::analysis::flags::Flag;
use crate::analysis::p0::FitRow;
use crate::analysis::state_point::{Curves, StatePointRow};
use crate::figures::{figure, FIGURES};

/// A number as a person reads it: `value ± error` with the digits the error
/// allows (the error to two significant digits, the value rounded to the
/// same place); `undetermined (…)` when the error is as large as the value,
/// so that the interval holds zero, or is not finite; the value to four
/// significant digits when it has no error; `– (missing)` when there is
/// none. Magnitudes outside 1e-4 … 1e6 are written with an exponent.
pub fn shown(value: Option<f64>, error: Option<f64>, missing: &str) -> String {
    let Some(v) = value.filter(|v| v.is_finite()) else {
        return format!("– ({missing})");
    };
    let plain = |x: f64| x == 0.0 || (1e-4..1e6).contains(&x.abs());
    // The place of the last digit kept: `significant` digits of `x`.
    let place = |x: f64, significant: i32| x.abs().log10().floor() as i32 - (significant - 1);
    let at = |x: f64, p: i32| {
        if p >= 0 {
            format!("{:.0}", (x / 10f64.powi(p)).round() * 10f64.powi(p))
        } else {
            format!("{x:.*}", (-p) as usize)
        }
    };
    match error {
        Some(e) if e > 0.0 => {
            if !e.is_finite() {
                return format!("undetermined ({v:.4e}, error not finite)");
            }
            // Two digits of the error, after rounding (9.96 is 10, not 10.0).
            let mut p = place(e, 2);
            let rounded = (e / 10f64.powi(p)).round() * 10f64.powi(p);
            p = place(rounded, 2);
            let both = if plain(v) && plain(e) {
                format!("{} ± {}", at(v, p), at(rounded, p))
            } else {
                format!("{v:.2e} ± {e:.1e}")
            };
            if e >= v.abs() {
                format!("undetermined ({both})")
            } else {
                both
            }
        }
        _ if v == 0.0 => "0".into(),
        _ if plain(v) => at(v, place(v, 4).min(0)),
        _ => format!("{v:.3e}"),
    }
}

/// Rows as CSV with a header line.
pub fn to_csv<T: Serialize>(rows: &[T]) -> Result<Vec<u8>, csv::Error> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for row in rows {
        writer.serialize(row)?;
    }
    writer.into_inner().map_err(|e| e.into_error().into())
}

/// A fit row for CSV: the points as a count, what was dropped as text.
#[derive(Serialize)]
pub struct FitCsvRow<'a> {
    pub p0: f64,
    pub quantity: &'a str,
    pub exponent_name: &'a str,
    pub exponent: Option<f64>,
    pub exponent_err: Option<f64>,
    pub vc: Option<f64>,
    pub vc_err: Option<f64>,
    pub amplitude: Option<f64>,
    pub amplitude_err: Option<f64>,
    pub chi2: Option<f64>,
    pub dof: Option<usize>,
    pub chi2_dof: Option<f64>,
    pub error_scale: Option<f64>,
    pub v_g: Option<f64>,
    pub v_g_err: Option<f64>,
    pub source: &'a str,
    pub window: &'a str,
    pub points: usize,
    pub dropped: String,
    pub flags: String,
    pub flag_codes: String,
    pub note: Option<&'a str>,
}

impl<'a> From<&'a FitRow> for FitCsvRow<'a> {
    fn from(r: &'a FitRow) -> Self {
        FitCsvRow {
            p0: r.p0,
            quantity: r.quantity.name(),
            exponent_name: r.exponent_name,
            exponent: r.exponent,
            exponent_err: r.exponent_err,
            vc: r.vc,
            vc_err: r.vc_err,
            amplitude: r.amplitude,
            amplitude_err: r.amplitude_err,
            chi2: r.chi2,
            dof: r.dof,
            chi2_dof: r.chi2_dof,
            error_scale: r.error_scale,
            v_g: r.v_g,
            v_g_err: r.v_g_err,
            source: &r.source,
            window: &r.window,
            points: r.points.len(),
            dropped: r
                .dropped
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join("; "),
            flags: r.flags.to_string(),
            flag_codes: r.flags.codes().to_string(),
            note: r.note.as_deref(),
        }
    }
}

/// One lag of a state point's curves: a row of the curves tables. The
/// state point is named only in a table that holds several (`curves.csv`).
#[derive(Serialize)]
pub struct CurveRow {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p0: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v0: Option<f64>,
    #[serde(rename = "N", skip_serializing_if = "Option::is_none")]
    pub n: Option<usize>,
    pub t: f64,
    pub fs: f64,
    pub fs_err: Option<f64>,
    pub chi4: f64,
    pub chi4_err: Option<f64>,
    pub msd: f64,
    pub msd_err: Option<f64>,
}

/// The rows of `c`, one per lag, naming the state point `at` if given.
pub fn lag_rows<'a>(c: &'a Curves, at: Option<&'a Key>) -> impl Iterator<Item = CurveRow> + 'a {
    (0..c.t.len()).map(move |l| CurveRow {
        p0: at.map(|k| k.p0.0),
        v0: at.map(|k| k.v0.0),
        n: at.map(|k| k.n),
        t: c.t[l],
        fs: c.fs[l],
        fs_err: c.fs_err[l],
        chi4: c.chi4[l],
        chi4_err: c.chi4_err[l],
        msd: c.msd[l],
        msd_err: c.msd_err[l],
    })
}

/// One flag of a campaign's tables: the row it belongs to (by the table's
/// key columns), its kind, and its sentence.
#[derive(Serialize, utoipa::ToSchema)]
pub struct FlagRow {
    /// `statepoints`, `lengths`, `fits` or `mct` (z's).
    pub table: &'static str,
    pub p0: f64,
    pub v0: Option<f64>,
    #[serde(rename = "N")]
    pub n: Option<usize>,
    /// The fits' quantity and source (`tau`, `collapse plateau`); `z` for
    /// the mct table's.
    pub quantity: Option<&'static str>,
    pub source: Option<String>,
    pub code: &'static str,
    pub label: &'static str,
    /// Whether the number should not be read as a result (else a warning).
    pub fault: bool,
    pub text: String,
}

/// Every flag of the state-point, lengths and fits tables, one row each,
/// in the tables' order.
pub fn flag_rows(analysis: &CampaignAnalysis) -> Vec<FlagRow> {
    let row = |table, p0, flag: &Flag| FlagRow {
        table,
        p0,
        v0: None,
        n: None,
        quantity: None,
        source: None,
        code: flag.kind.code(),
        label: flag.kind.label(),
        fault: flag.kind.is_fault(),
        text: flag.text.clone(),
    };
    let mut rows = Vec::new();
    for s in analysis.statepoints() {
        rows.extend(s.flags.flags().iter().map(|f| FlagRow {
            v0: Some(s.v0),
            n: Some(s.n),
            ..row("statepoints", s.p0, f)
        }));
    }
    for l in analysis.lengths() {
        rows.extend(l.flags.flags().iter().map(|f| FlagRow {
            v0: Some(l.v0),
            ..row("lengths", l.p0, f)
        }));
    }
    for fit in analysis.fits() {
        rows.extend(fit.flags.flags().iter().map(|f| FlagRow {
            quantity: Some(fit.quantity.name()),
            source: Some(fit.source.clone()),
            ..row("fits", fit.p0, f)
        }));
    }
    for m in analysis.mct() {
        rows.extend(m.z.flags.flags().iter().map(|f| FlagRow {
            quantity: Some("z"),
            ..row("mct", m.p0, f)
        }));
    }
    rows
}

/// Every state point's Fs, chi4 and MSD against the lag, with their
/// bootstrap errors, one row per lag (lags without samples left out).
fn curve_rows(analysis: &CampaignAnalysis, statepoints: &[StatePointRow]) -> Vec<CurveRow> {
    let mut rows = Vec::new();
    for s in statepoints {
        let key = Key::new(s.p0, s.v0, s.n);
        let Some(c) = analysis.curves(&key) else {
            continue;
        };
        rows.extend(lag_rows(c, Some(&key)).filter(|r| r.fs.is_finite() || r.msd.is_finite()));
    }
    rows
}

/// Writes `statepoints`, `lengths` and `fits` (CSV and JSON), `curves.csv`
/// (every state point's Fs, chi4 and MSD against the lag), `flags.csv` (every
/// flag of those tables and of z with its code, one per row), `mct.json` (z and
/// the beta regime per p0) and every figure (SVG) into `dir`; returns the
/// file names.
pub fn write_all(dir: &Path, analysis: &CampaignAnalysis) -> anyhow::Result<Vec<String>> {
    std::fs::create_dir_all(dir)?;
    let mut written = Vec::new();
    let mut put = |name: String, bytes: Vec<u8>| -> anyhow::Result<()> {
        std::fs::write(dir.join(&name), bytes)?;
        written.push(name);
        Ok(())
    };
    let statepoints = analysis.statepoints();
    put("statepoints.csv".into(), to_csv(&statepoints)?)?;
    put(
        "statepoints.json".into(),
        serde_json::to_vec_pretty(&statepoints)?,
    )?;
    put(
        "curves.csv".into(),
        to_csv(&curve_rows(analysis, &statepoints))?,
    )?;
    let lengths = analysis.lengths();
    put("lengths.csv".into(), to_csv(&lengths)?)?;
    put("lengths.json".into(), serde_json::to_vec_pretty(&lengths)?)?;
    let fits = analysis.fits();
    let fit_rows: Vec<FitCsvRow> = fits.iter().map(FitCsvRow::from).collect();
    put("fits.csv".into(), to_csv(&fit_rows)?)?;
    put("fits.json".into(), serde_json::to_vec_pretty(&fits)?)?;
    put("flags.csv".into(), to_csv(&flag_rows(analysis))?)?;
    put(
        "mct.json".into(),
        serde_json::to_vec_pretty(&analysis.mct())?,
    )?;
    for f in FIGURES {
        let name = f.name;
        if let Some(plot) = figure(analysis, name) {
            put(format!("{name}.svg"), plot.render().into_bytes())?;
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::shown;

    #[test]
    fn numbers_keep_the_digits_their_errors_allow() {
        assert_eq!(shown(Some(52.2211), Some(10.7), ""), "52 ± 11");
        assert_eq!(shown(Some(18.4705), Some(0.127), ""), "18.47 ± 0.13");
        assert_eq!(
            shown(Some(0.0123456), Some(0.00021), ""),
            "0.01235 ± 0.00021"
        );
        assert_eq!(shown(Some(1234.4), Some(250.0), ""), "1230 ± 250");
        assert_eq!(shown(Some(5234.0), Some(1234.0), ""), "5200 ± 1200");
        assert_eq!(shown(Some(2.5), Some(9.96e-3), ""), "2.500 ± 0.010");
        assert_eq!(shown(Some(1.23456), None, ""), "1.235");
        assert_eq!(shown(Some(123456.7), None, ""), "123457");
        assert_eq!(shown(Some(2.5e-7), Some(1e-8), ""), "2.50e-7 ± 1.0e-8");
        assert_eq!(shown(Some(0.0), Some(0.0), ""), "0");
        assert_eq!(
            shown(None, None, "MSD not diffusive"),
            "– (MSD not diffusive)"
        );
        assert_eq!(shown(Some(f64::NAN), Some(1.0), "no Fs"), "– (no Fs)");
    }

    #[test]
    fn a_value_within_its_error_of_zero_is_undetermined() {
        assert_eq!(
            shown(Some(0.0902), Some(4.1), ""),
            "undetermined (0.1 ± 4.1)"
        );
        assert_eq!(
            shown(Some(-2.0), Some(2.0), ""),
            "undetermined (-2.0 ± 2.0)"
        );
        assert_eq!(shown(Some(2.0), Some(1.99), ""), "2.0 ± 2.0");
        assert!(shown(Some(2.0), Some(f64::INFINITY), "").starts_with("undetermined"));
    }
}
