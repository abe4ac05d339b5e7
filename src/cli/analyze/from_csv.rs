//! `avmfss analyze`: collapses and power-law fits of a CSV table, without a
//! server. Rows are `p0,v0,N,value,error` (with that header; `N` may be left
//! out for `fit`, which then takes each (p0, v0) row as it is). A row whose
//! error is not positive (one seed) is left out, and said so.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use crate::analysis::collapse::{collapse, Collapse, CurvePoint};
use crate::analysis::p0::{largest_n_per_v0, Dropped, Quantity};
use crate::analysis::powerlaw::{fit, FitPoint};
use crate::num::Num;

#[derive(Debug, Deserialize)]
struct Row {
    p0: f64,
    v0: f64,
    #[serde(rename = "N", default)]
    n: Option<usize>,
    value: f64,
    error: f64,
}

fn read_rows(path: &Path, need_n: bool) -> Result<Vec<Row>> {
    // Spaces around a value are the writer's layout, not part of it.
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("reading {}", path.display()))?;
    let headers = reader.headers()?.clone();
    let mut wanted = vec!["p0", "v0", "value", "error"];
    if need_n {
        wanted.insert(2, "N");
    }
    for column in wanted {
        if !headers.iter().any(|h| h.trim() == column) {
            bail!(
                "{}: no column '{column}'; the header must be p0,v0,N,value,error",
                path.display()
            );
        }
    }
    let mut rows = Vec::new();
    // (p0, v0, N) by their bits, with the line that first gave them.
    let mut seen: std::collections::HashMap<(Num, Num, Option<usize>), u64> =
        std::collections::HashMap::new();
    for record in reader.records() {
        let record = record.with_context(|| format!("{}: a row", path.display()))?;
        // The file's own line number (blank lines are skipped, not rows).
        let line = record.position().map_or(0, |p| p.line());
        // A value that is not a number is named by its column and shown.
        let row: Row = record.deserialize(Some(&headers)).map_err(|e| {
            let field = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err.field(),
                _ => None,
            };
            let column =
                field.and_then(|k| Some((headers.get(k as usize)?, record.get(k as usize)?)));
            match column {
                Some((name, value)) => {
                    let kind = if name.trim() == "N" {
                        "a whole number of cells"
                    } else {
                        "a number"
                    };
                    anyhow::anyhow!(
                        "{}: line {line}, column '{}': '{value}' is not {kind}",
                        path.display(),
                        name.trim()
                    )
                }
                None => anyhow::anyhow!("{}: row {line}: {e}", path.display()),
            }
        })?;
        if need_n && row.n.is_none() {
            bail!(
                "{}: line {line}: N is empty; give every row its N",
                path.display()
            );
        }
        if !(row.value.is_finite() && row.error.is_finite()) {
            bail!(
                "{}: line {line}: value and error must be finite numbers, got {} and {}",
                path.display(),
                row.value,
                row.error
            );
        }
        if !(row.v0 > 0.0 && row.v0.is_finite() && row.p0.is_finite()) {
            bail!(
                "{}: line {line}: v0 must be a positive number and p0 finite, got v0 = {}, p0 = {}",
                path.display(),
                row.v0,
                row.p0
            );
        }
        let key = (Num(row.p0), Num(row.v0), row.n);
        if let Some(first) = seen.insert(key, line) {
            let n = row.n.map_or(String::new(), |n| format!(", N = {n}"));
            bail!(
                "{}: lines {first} and {line} are both p0 = {}, v0 = {}{n}; give each state point one row (average the seeds first)",
                path.display(),
                row.p0,
                row.v0
            );
        }
        rows.push(row);
    }
    Ok(rows)
}

/// What `analyze` prints: the JSON document, and the flags of its rows as
/// warnings for a person.
pub struct Analysis {
    pub json: serde_json::Value,
    pub warnings: Vec<String>,
}

/// Splits rows into points with an error and the ones left out.
fn with_errors(rows: Vec<Row>) -> (Vec<Row>, Vec<Dropped>) {
    let (mut kept, mut dropped) = (Vec::new(), Vec::new());
    for r in rows {
        if r.error > 0.0 && r.error.is_finite() {
            kept.push(r);
        } else {
            dropped.push(Dropped {
                v0: r.v0,
                n: r.n,
                reason: format!(
                    "p0 = {}: no error bar (error = {}), left out",
                    r.p0, r.error
                ),
            });
        }
    }
    (kept, dropped)
}

#[derive(Serialize)]
pub struct CollapseOut {
    pub p0: f64,
    pub quantity: String,
    #[serde(flatten)]
    pub collapse: Collapse,
}

/// One collapse per p0 of the table.
pub fn collapses(path: &Path, quantity: Quantity) -> Result<Analysis> {
    let (rows, dropped) = with_errors(read_rows(path, true)?);
    let mut warnings: Vec<String> = dropped.iter().map(|d| d.to_string()).collect();
    let mut by_p0: BTreeMap<Num, Vec<CurvePoint>> = BTreeMap::new();
    for r in rows {
        by_p0.entry(Num(r.p0)).or_default().push(CurvePoint {
            v0: r.v0,
            n: r.n.expect("checked column"),
            value: r.value,
            error: r.error,
        });
    }
    let mut out = Vec::new();
    for (p0, points) in by_p0 {
        let c = collapse(
            &points,
            None,
            &format!("collapse:{}:{}", p0.0, quantity.name()),
        )
        .with_context(|| format!("p0 = {}", p0.0))?;
        for f in c.flags.iter() {
            warnings.push(format!("p0 = {}: {f}", p0.0));
        }
        for l in &c.points {
            for f in l.flags.iter() {
                warnings.push(format!("p0 = {}, v0 = {}: {f}", p0.0, l.v0));
            }
        }
        out.push(CollapseOut {
            p0: p0.0,
            quantity: quantity.name().to_string(),
            collapse: c,
        });
    }
    if out.is_empty() {
        bail!(
            "{}: no rows with a positive error to collapse",
            path.display()
        );
    }
    Ok(Analysis {
        json: serde_json::json!({ "collapses": out, "dropped": dropped }),
        warnings,
    })
}

/// One power-law fit per p0 of the table; with an `N` column, the rows of
/// the largest N of each (p0, v0).
pub fn fits(path: &Path, quantity: Quantity) -> Result<Analysis> {
    let (name, sign) = quantity.exponent();
    let (rows, dropped) = with_errors(read_rows(path, false)?);
    let mut warnings: Vec<String> = dropped.iter().map(|d| d.to_string()).collect();
    let mut rows_by_p0: BTreeMap<Num, Vec<Row>> = BTreeMap::new();
    for r in rows {
        rows_by_p0.entry(Num(r.p0)).or_default().push(r);
    }
    let mut by_p0: BTreeMap<Num, Vec<FitPoint>> = BTreeMap::new();
    for (p0, rows) in &rows_by_p0 {
        // The same rule as the live fits; a table without N has one row per v0.
        let chosen = largest_n_per_v0(rows.iter().map(|r| (r.v0, r.n.unwrap_or(0), r)));
        let ns: Vec<usize> = chosen.values().filter_map(|(_, r)| r.n).collect();
        if ns.iter().any(|n| *n != ns[0]) {
            warnings.push(format!(
                "p0 = {}: the largest N differs between v0 ({ns:?}): the fit mixes system sizes",
                p0.0
            ));
        }
        by_p0.insert(
            *p0,
            chosen
                .values()
                .map(|(_, r)| FitPoint {
                    v0: r.v0,
                    value: r.value,
                    error: r.error,
                })
                .collect(),
        );
    }
    let mut out = Vec::new();
    for (p0, points) in by_p0 {
        let entry = match fit(&points, &format!("fit:{}:{}", p0.0, quantity.name())) {
            Ok(f) => {
                for flag in f.flags.iter() {
                    warnings.push(format!("p0 = {}: {flag}", p0.0));
                }
                serde_json::json!({
                    "p0": p0.0, "quantity": quantity, "exponent_name": name,
                    "exponent": sign * f.exponent, "exponent_err": f.exponent_err,
                    "vc": f.vc, "vc_err": f.vc_err, "amplitude": f.amplitude, "amplitude_err": f.amplitude_err,
                    "chi2": f.chi2, "dof": f.dof, "chi2_dof": f.chi2_dof, "error_scale": f.error_scale,
                    "v_g": if quantity == Quantity::Tau { f.v0_where(1e3) } else { None },
                    "points": f.points, "flags": f.flags,
                })
            }
            Err(e) => {
                warnings.push(format!("p0 = {}: {e}", p0.0));
                serde_json::json!({"p0": p0.0, "quantity": quantity, "note": e.to_string(), "points": points})
            }
        };
        out.push(entry);
    }
    if out.is_empty() {
        bail!("{}: no rows with a positive error to fit", path.display());
    }
    Ok(Analysis {
        json: serde_json::json!({ "fits": out, "dropped": dropped }),
        warnings,
    })
}
