//! `avmfss analyze`: collapses and power-law fits of a CSV table, without a
//! server. Rows are `p0,v0,N,value,error` (with that header; `N` may be left
//! out for `fit`, which then takes each (p0, v0) row as it is).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use crate::analysis::campaign::Num;
use crate::analysis::collapse::{collapse, Length, Point};
use crate::analysis::powerlaw::{fit, FitPoint};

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
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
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
    for (i, record) in reader.deserialize().enumerate() {
        let row: Row = record.with_context(|| format!("{}: row {}", path.display(), i + 2))?;
        rows.push(row);
    }
    Ok(rows)
}

#[derive(Serialize)]
pub struct CollapseOut {
    pub p0: f64,
    pub quantity: String,
    pub reference_v0: f64,
    pub quality: f64,
    pub points: Vec<Length>,
}

/// One collapse per p0 of the table.
pub fn collapses(path: &Path, quantity: &str) -> Result<serde_json::Value> {
    let rows = read_rows(path, true)?;
    let mut by_p0: BTreeMap<Num, Vec<Point>> = BTreeMap::new();
    for r in rows {
        by_p0.entry(Num(r.p0)).or_default().push(Point {
            v0: r.v0,
            n: r.n.expect("checked column"),
            value: r.value,
            error: r.error,
        });
    }
    let mut out = Vec::new();
    for (p0, points) in by_p0 {
        let c = collapse(&points, &format!("collapse:{}:{quantity}", p0.0))
            .with_context(|| format!("p0 = {}", p0.0))?;
        out.push(CollapseOut {
            p0: p0.0,
            quantity: quantity.to_string(),
            reference_v0: c.reference_v0,
            quality: c.quality,
            points: c.points,
        });
    }
    Ok(serde_json::json!({ "collapses": out }))
}

/// The name and sign of the exponent of each quantity (physics.md §4).
pub fn exponent_of(quantity: &str) -> Option<(&'static str, f64)> {
    match quantity {
        "tau" => Some(("gamma", -1.0)),
        "chi4_peak" => Some(("delta", -1.0)),
        "xi_d" => Some(("nu", -1.0)),
        "d_eff" => Some(("gamma_prime", 1.0)),
        _ => None,
    }
}

/// One power-law fit per p0 of the table; with an `N` column, the rows of
/// the largest N of each (p0, v0).
pub fn fits(path: &Path, quantity: &str) -> Result<serde_json::Value> {
    let (name, sign) = exponent_of(quantity).with_context(|| {
        format!("--quantity: '{quantity}' is not one of tau, chi4_peak, xi_d, d_eff")
    })?;
    let rows = read_rows(path, false)?;
    let mut chosen: BTreeMap<(Num, Num), Row> = BTreeMap::new();
    for r in rows {
        let key = (Num(r.p0), Num(r.v0));
        match chosen.get(&key) {
            Some(old) if old.n >= r.n => {}
            _ => {
                chosen.insert(key, r);
            }
        }
    }
    let mut by_p0: BTreeMap<Num, Vec<FitPoint>> = BTreeMap::new();
    for ((p0, _), r) in chosen {
        by_p0.entry(p0).or_default().push(FitPoint {
            v0: r.v0,
            value: r.value,
            error: r.error,
        });
    }
    let mut out = Vec::new();
    for (p0, points) in by_p0 {
        let entry = match fit(&points, &format!("fit:{}:{quantity}", p0.0)) {
            Ok(f) => serde_json::json!({
                "p0": p0.0, "quantity": quantity, "exponent_name": name,
                "exponent": sign * f.exponent, "exponent_err": f.exponent_err,
                "vc": f.vc, "vc_err": f.vc_err, "amplitude": f.amplitude, "amplitude_err": f.amplitude_err,
                "chi2": f.chi2,
                "v_g": if quantity == "tau" { f.v0_where(1e3) } else { None },
                "points": f.points,
            }),
            Err(e) => {
                serde_json::json!({"p0": p0.0, "quantity": quantity, "note": e.to_string(), "points": points})
            }
        };
        out.push(entry);
    }
    Ok(serde_json::json!({ "fits": out }))
}
