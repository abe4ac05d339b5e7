//! `avmfss study calibrate`: the design over the knobs run on the local
//! pool, the fit to the anchors, and the best point run to check it.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};

use crate::campaign::{CampaignSpec, Limits};
use crate::cli::init_logging;
use crate::plan::{cached_model, default_cache_path, plan_campaign};
use crate::report::to_csv;
use crate::study::calibrate::{
    curve_plot, design_rows, fit, measurements, AnchorFile, Calibration, DesignPoint, Fit,
    Measurement,
};

#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// The anchor file (TOML): the base campaign, the anchors (state point,
    /// observable, target, relative tolerance) and the knobs with their values.
    #[arg(default_value = "campaigns/anchors/study-p378.toml")]
    anchors: PathBuf,
    /// Print the plan (the cost of every design point) and stop.
    #[arg(long)]
    plan: bool,
    /// Fit only: do not run the best point as a campaign of its own to
    /// check the fit's prediction.
    #[arg(long)]
    no_check: bool,
    /// Where the tables and figure go [default: out/<base name>-calibrate].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    pool: crate::cli::PoolArgs,
}

fn load(path: &Path) -> Result<Calibration> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let file = AnchorFile::parse(&text).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let base_path = path.parent().unwrap_or(Path::new(".")).join(&file.base);
    let base_text = std::fs::read_to_string(&base_path)
        .with_context(|| format!("{}: base = {:?}", path.display(), file.base))?;
    let base = crate::campaign::parse_toml(&base_text)
        .map_err(|e| anyhow!("{}: {e}", base_path.display()))?;
    Calibration::new(file, base).map_err(|e| anyhow!("{}: {e}", path.display()))
}

/// A value rounded to three significant digits: the best point as a
/// campaign would write it.
fn rounded(x: f64) -> f64 {
    format!("{x:.2e}").parse().unwrap_or(x)
}

pub fn run(args: CalibrateArgs) -> Result<()> {
    let cal = load(&args.anchors)?;
    // The base on its own first, so that its faults are named as its own.
    crate::campaign::expand(&cal.base, &Limits::default())
        .map_err(|e| anyhow!("{}: the base campaign: {e}", args.anchors.display()))?;
    let design = cal.design();
    let pool = args.pool.pool();
    say_the_plan(&cal, &design, pool.workers, args.no_check)?;
    if args.plan {
        return Ok(());
    }
    init_logging("warn");
    let specs: Vec<CampaignSpec> = design.iter().map(|p| p.spec.clone()).collect();
    let Some(finished) = super::run_on_the_pool(&specs, &pool, &args.anchors)? else {
        std::process::exit(130);
    };
    let tables: Vec<_> = finished.iter().map(|f| f.analysis.statepoints()).collect();
    let measured = measurements(&cal, &design, &tables);
    let rows = design_rows(&cal, &design, &tables);
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{}-calibrate", cal.base.name)));
    std::fs::create_dir_all(&out)?;
    std::fs::write(out.join("design.csv"), to_csv(&rows)?)?;
    print_design(&cal, &rows);
    let Some(result) = fit(&cal, &measured) else {
        bail!("no anchor was measured (as a value, not a bound) at enough design points to fit; see {}", out.join("design.csv").display());
    };
    std::fs::write(out.join("fit.json"), serde_json::to_string_pretty(&result)?)?;
    let figure = |check: Option<&[Vec<Measurement>]>| {
        let plot = curve_plot(&cal, &result, &design, &measured, check);
        std::fs::write(out.join("calibrate.svg"), plot.render())
    };
    figure(None)?;
    print_fit(&cal, &result);
    let failed: i64 = finished.iter().map(|f| f.failed).sum();
    if !args.no_check {
        check_the_best_point(&cal, &result, (&pool, &args.anchors), &out, figure)?;
    }
    println!(
        "wrote design.csv, fit.json, calibrate.svg{} to {}",
        if args.no_check { "" } else { ", check.csv" },
        out.display()
    );
    if failed > 0 {
        bail!("{failed} job(s) of the design failed: their seeds are not in the table");
    }
    Ok(())
}

/// The cost of every design point on `workers`, and of the best point's
/// check unless `no_check`, printed.
fn say_the_plan(
    cal: &Calibration,
    design: &[DesignPoint],
    workers: usize,
    no_check: bool,
) -> Result<()> {
    let (model, _) = cached_model(&default_cache_path())?;
    let mut core_hours = 0.0;
    println!("{:<64} {:>6} {:>10}", "design point", "jobs", "core-h");
    for point in design {
        let plan = plan_campaign(&point.spec, &Limits::default(), &model, workers)
            .map_err(|e| anyhow!("design point {}: {e}", point.spec.name))?;
        println!(
            "{:<64} {:>6} {:>10.4}",
            point.spec.name, plan.jobs, plan.core_hours
        );
        core_hours += plan.core_hours;
    }
    // The check runs the base's own seeds at one point of the design's
    // range (its cost there is about the design's mean).
    let check_hours = core_hours / design.len() as f64 * cal.check_base.grid.seeds.count() as f64
        / cal.base.grid.seeds.count() as f64;
    println!(
        "total: {} design points ({} seeds each), {core_hours:.3} core-hours; on {workers} cores about {:.2} hours{}",
        design.len(),
        cal.base.grid.seeds.count(),
        core_hours / workers as f64,
        if no_check {
            String::new()
        } else {
            format!(
                ", and about {check_hours:.3} core-hours more to check the best point with the base's {} seeds",
                cal.check_base.grid.seeds.count()
            )
        }
    );
    Ok(())
}

/// The best point of `result`, rounded, run as a campaign of its own on
/// `pool` (`anchors` labels an error): its table written to `out` and
/// printed against the targets, and drawn by `figure`.
fn check_the_best_point(
    cal: &Calibration,
    result: &Fit,
    (pool, anchors): (&crate::cli::run::local::Pool, &Path),
    out: &Path,
    figure: impl Fn(Option<&[Vec<Measurement>]>) -> std::io::Result<()>,
) -> Result<()> {
    let best: Vec<f64> = result.knobs.iter().map(|k| rounded(k.best)).collect();
    let check = cal.check(best);
    println!(
        "\nthe best point as a campaign of its own: {}",
        check.spec.name
    );
    let Some(ran) = super::run_on_the_pool(std::slice::from_ref(&check.spec), pool, anchors)?
    else {
        std::process::exit(130);
    };
    if ran[0].failed > 0 {
        eprintln!(
            "{} job(s) of the best point's run failed: its table lacks their seeds",
            ran[0].failed
        );
    }
    let table = ran[0].analysis.statepoints();
    let rows = design_rows(
        cal,
        std::slice::from_ref(&check),
        std::slice::from_ref(&table),
    );
    std::fs::write(out.join("check.csv"), to_csv(&rows)?)?;
    let own = measurements(
        cal,
        std::slice::from_ref(&check),
        std::slice::from_ref(&table),
    );
    figure(Some(&own))?;
    print_check(cal, &rows);
    println!("{}", cal.model_block(&check.values));
    Ok(())
}

/// The best point's own run against the targets, a row per anchor.
fn print_check(cal: &Calibration, rows: &[crate::study::calibrate::DesignRow]) {
    println!(
        "{:>6} {:>6} {:>12} {:>10} {:>18} {:>12} {:>8}  flags",
        "v0", "N", "observable", "target", "measured", "/ target", "within"
    );
    for r in rows {
        let tol = cal
            .anchors
            .iter()
            .find(|a| {
                a.p0 == Some(r.p0)
                    && a.v0 == r.v0
                    && a.n == Some(r.n)
                    && a.observable.name() == r.observable
            })
            .map_or(0.0, |a| a.rel_tol);
        let (measured, ratio, within) = match r.value {
            Some(v) if !r.bound => (
                format!("{v:.4} ± {:.2}", r.err.unwrap_or(f64::NAN)),
                format!("{:.3}", v / r.target),
                if (v / r.target - 1.0).abs() <= tol {
                    "yes"
                } else {
                    "no"
                },
            ),
            Some(v) => (format!("> {v:.4}"), "–".into(), "no"),
            None => ("–".into(), "–".into(), "no"),
        };
        println!(
            "{:>6} {:>6} {:>12} {:>10} {:>18} {:>12} {:>8}  {}",
            r.v0, r.n, r.observable, r.target, measured, ratio, within, r.flag_codes
        );
    }
}

fn print_design(cal: &Calibration, rows: &[crate::study::calibrate::DesignRow]) {
    let header: Vec<String> = cal
        .anchors
        .iter()
        .map(|a| format!("{} v0={}", a.observable.name(), a.v0))
        .collect();
    println!(
        "\n{:<64} {}",
        "design point",
        header
            .iter()
            .map(|h| format!("{h:>18}"))
            .collect::<String>()
    );
    for chunk in rows.chunks(cal.anchors.len()) {
        let cells: String = chunk
            .iter()
            .map(|r| {
                let cell = match (r.value, r.err) {
                    (Some(v), _) if r.bound => format!("> {v:.0}"),
                    (Some(v), Some(e)) => format!("{v:.4} ± {e:.2}"),
                    (Some(v), None) => format!("{v:.4}"),
                    _ => "–".into(),
                };
                let mark = if r.flag_codes.is_empty() { " " } else { "*" };
                format!("{cell:>17}{mark}")
            })
            .collect();
        println!("{:<64} {cells}", chunk[0].campaign);
    }
    if rows.iter().any(|r| !r.flag_codes.is_empty()) {
        println!("* the state point is flagged: its codes are in design.csv (flag_codes)");
    }
    let targets: String = cal
        .anchors
        .iter()
        .map(|a| {
            format!(
                "{:>18}",
                format!("{} ± {:.0} %", a.target, 100.0 * a.rel_tol)
            )
        })
        .collect();
    println!("{:<64} {targets}", "target");
}

fn print_fit(cal: &Calibration, fit: &Fit) {
    println!("\nbest point (the interval: where chi2 is within 1 of its minimum):");
    for k in &fit.knobs {
        println!(
            "  {:<16} {:.4}  [{:.4}, {:.4}]{}",
            k.knob,
            k.best,
            k.lo,
            k.hi,
            if k.at_edge {
                "  at the edge of the design: widen its range"
            } else {
                ""
            }
        );
    }
    println!(
        "chi2 {:.2} with {} degrees of freedom{}",
        fit.chi2,
        fit.dof,
        fit.chi2_per_dof
            .map_or(String::new(), |c| format!(": chi2/dof {c:.2}"))
    );
    if fit.bounds_left_out > 0 {
        println!("{} design measurement(s) were bounds (tau past the longest lag, or a chi4 peak at it), left out of the surface", fit.bounds_left_out);
    }
    println!(
        "{:>6} {:>12} {:>10} {:>16} {:>10}",
        "v0", "observable", "target", "surface", "residual"
    );
    for r in &fit.residuals {
        match (r.predicted, r.rel_residual) {
            (Some(p), Some(res)) => println!(
                "{:>6} {:>12} {:>10} {:>16} {:>+9.1} %",
                r.v0,
                r.observable,
                r.target,
                format!(
                    "{p:.4} ± {:.1} %",
                    100.0 * r.predicted_rel_err.unwrap_or(0.0)
                ),
                100.0 * res
            ),
            _ => println!(
                "{:>6} {:>12} {:>10} {}",
                r.v0,
                r.observable,
                r.target,
                r.reason.clone().unwrap_or_default()
            ),
        }
    }
    let best: Vec<f64> = fit.knobs.iter().map(|k| rounded(k.best)).collect();
    println!(
        "\nthe conventions to paste (three significant digits):\n{}",
        cal.model_block(&best)
    );
}
