//! What `avmfss run` prints when a campaign is done: the state points, the
//! lengths and the fits, each number marked as the tables mark it (a `*`
//! where a row carries a fault, `undetermined` where the rule in the core
//! dropped an error), the reasons left to the CSV files.

use crate::analysis::campaign::CampaignAnalysis;
use crate::analysis::flags::FlagKind;
use crate::analysis::p0::{FitRow, LengthRow, Quantity};
use crate::analysis::state_point::StatePointRow;
use crate::report::shown;

/// Every table, in the order a reader wants them.
pub fn print(analysis: &CampaignAnalysis) {
    let rows = analysis.statepoints();
    print_summary(&rows);
    print_flag_counts(&rows);
    print_lengths(&analysis.lengths());
    print_fits(analysis);
}

fn print_summary(rows: &[StatePointRow]) {
    println!(
        "{:>6} {:>6} {:>6} {:>5}  {:>22}  {:>22}  {:>22}",
        "p0", "v0", "N", "seeds", "tau", "chi4_peak", "D_eff"
    );
    for s in rows {
        let tau = if s.tau_is_lower_bound {
            format!("> {}", shown(s.tau, None, ""))
        } else {
            shown(s.tau, s.tau_err, "no Fs")
        };
        println!(
            "{:>6} {:>6} {:>6} {:>5}  {:>22}  {:>22}  {:>22}{}",
            s.p0,
            s.v0,
            s.n,
            s.seeds,
            tau,
            shown(s.chi4_peak, s.chi4_peak_err, "no chi4"),
            shown(s.d_eff, s.d_eff_err, "no diffusive MSD"),
            if s.flags.is_empty() { "" } else { "  *" }
        );
    }
}

/// The lengths per (p0, v0): the reference marked as such, a length whose
/// error is as large as itself as undetermined, a missing one with a note
/// of the collapse's reason (each reason written once, below the table),
/// and a row whose collapse carries faults marked `*` as the state points
/// are (its numbers are not a result to quote as is). A p0 with no length
/// at any v0 is one line with its reason.
fn print_lengths(rows: &[LengthRow]) {
    // Why a collapse gave no length: its flag, without the collapse's name.
    let why = |l: &LengthRow, collapse: &str| -> String {
        l.flags
            .iter()
            .find(|f| f.starts_with(&format!("no {collapse} collapse")))
            .and_then(|f| f.split_once(": ").map(|(_, why)| why.to_string()))
            .unwrap_or_else(|| "no collapse".into())
    };
    let mut p0s: Vec<f64> = rows.iter().map(|l| l.p0).collect();
    p0s.dedup();
    let mut shown_rows = Vec::new();
    for p0 in p0s {
        let of_p0: Vec<&LengthRow> = rows.iter().filter(|l| l.p0 == p0).collect();
        if of_p0
            .iter()
            .all(|l| l.xi_d.is_none() && l.xi_ratio.is_none())
        {
            println!(
                "p0 = {p0}: no xi_d or xi_s at any v0: {}",
                why(of_p0[0], "chi4")
            );
        } else {
            shown_rows.extend(of_p0);
        }
    }
    if shown_rows.is_empty() {
        return;
    }
    println!(
        "{:>6} {:>6}  {:>28}  {:>28}",
        "p0", "v0", "xi_d", "xi_s / xi_d"
    );
    let mut notes: Vec<String> = Vec::new();
    let mut note = |reason: String| -> String {
        let i = notes.iter().position(|n| *n == reason).unwrap_or_else(|| {
            notes.push(reason);
            notes.len() - 1
        });
        format!("– [{}]", i + 1)
    };
    for l in &shown_rows {
        let reference = l.reference_v0 == Some(l.v0);
        // A length of another v0 without an error (on the edge of its
        // search, or from one seed) is not a result either.
        let mut length =
            |value: Option<f64>, error: Option<f64>, collapse: &str| match (value, error) {
                // 1 by definition where it is pinned (the tau collapse may pin
                // xi_s elsewhere: then it is measured here).
                (Some(v), _) if reference && v == 1.0 => "1 (the reference v0)".to_string(),
                (Some(v), None) => format!("undetermined ({v:.3}, no error)"),
                (None, _) => note(why(l, collapse)),
                _ => shown(value, error, ""),
            };
        let xi_d = length(l.xi_d, l.xi_d_err, "chi4");
        let ratio = length(l.xi_ratio, l.xi_ratio_err, "tau");
        let mark = if l.flags.is_empty() { "" } else { "  *" };
        println!("{:>6} {:>6}  {xi_d:>28}  {ratio:>28}{mark}", l.p0, l.v0);
    }
    for (i, n) in notes.iter().enumerate() {
        println!("[{}] {n}", i + 1);
    }
    let flagged = shown_rows.iter().filter(|l| !l.flags.is_empty()).count();
    if flagged > 0 {
        println!(
            "* flagged: {flagged} of {} length rows; the reasons are in lengths.csv",
            shown_rows.len()
        );
    }
}

/// How many state points are flagged, and for what (counted by kind, each
/// state point once per kind); the full reasons are in statepoints.csv.
fn print_flag_counts(rows: &[StatePointRow]) {
    let flagged = rows.iter().filter(|s| !s.flags.is_empty()).count();
    if flagged == 0 {
        println!("no state point is flagged");
        return;
    }
    let list: Vec<String> = FlagKind::ALL
        .iter()
        .filter_map(|&kind| {
            let count = rows.iter().filter(|s| s.flags.has_kind(kind)).count();
            (count > 0).then(|| format!("{}: {count}", kind.label()))
        })
        .collect();
    println!(
        "* flagged: {flagged} of {} state points ({}); the reasons are in statepoints.csv",
        rows.len(),
        list.join(", ")
    );
}

/// A derived number: `undetermined (v)` where it has a value and no error
/// (the core's rule dropped it), `*` after it where its row has a fault.
fn derived(value: Option<f64>, error: Option<f64>, faulty: bool) -> String {
    let mark = if faulty { " *" } else { "" };
    match (value, error) {
        (None, _) => "–".into(),
        (Some(v), None) => format!("undetermined ({v:.3}){mark}"),
        _ => format!("{}{mark}", shown(value, error, "")),
    }
}

/// vc and the exponents per p0 and source (the collapse plateaus, with
/// nu from the chi4 collapse and z; the fixed N, with gamma'), as the
/// dashboard's summary shows them.
fn print_fits(analysis: &CampaignAnalysis) {
    let fits = analysis.fits();
    let mct = analysis.mct();
    if fits.iter().all(|f| f.exponent.is_none()) {
        return;
    }
    let find = |p0: f64, q: Quantity, plateau: bool| -> Option<&FitRow> {
        fits.iter().find(|f| {
            f.p0 == p0
                && f.quantity == q
                && (f.source == "collapse plateau" || f.source == "chi4 collapse") == plateau
        })
    };
    let cell = |f: Option<&FitRow>, vc: bool| match f {
        None => "–".to_string(),
        Some(f) if vc => derived(f.vc, f.vc_err, f.flags.has_fault()),
        Some(f) => derived(f.exponent, f.exponent_err, f.flags.has_fault()),
    };
    println!(
        "{:>6} {:>18}  {:>22} {:>22} {:>22} {:>22} {:>22} {:>22}",
        "p0", "source", "vc (tau)", "gamma", "delta", "nu", "z", "gamma'"
    );
    let mut p0s: Vec<f64> = fits.iter().map(|f| f.p0).collect();
    p0s.dedup();
    for p0 in p0s {
        for plateau in [true, false] {
            let Some(tau) = find(p0, Quantity::Tau, plateau) else {
                continue;
            };
            let (nu, z, gamma_prime) = if plateau {
                let z = mct.iter().find(|m| m.p0 == p0).map(|m| &m.z);
                (
                    cell(find(p0, Quantity::XiD, true), false),
                    z.map_or("–".into(), |z| derived(z.z, z.z_err, z.flags.has_fault())),
                    String::new(),
                )
            } else {
                (
                    String::new(),
                    String::new(),
                    cell(find(p0, Quantity::DEff, false), false),
                )
            };
            println!(
                "{p0:>6} {:>18}  {:>22} {:>22} {:>22} {nu:>22} {z:>22} {gamma_prime:>22}",
                tau.source,
                cell(Some(tau), true),
                cell(Some(tau), false),
                cell(find(p0, Quantity::Chi4Peak, plateau), false),
            );
        }
    }
    println!("* a fault in the fit or its inputs; undetermined (v): no error, by the rule in the core; undetermined (v ± e): an error as large as the value (the reasons are in fits.csv and mct.json)");
}
