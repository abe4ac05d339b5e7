//! `avmfss study accuracy`: the ladder of (integrator, dt) run on the local
//! pool at a campaign's state points, compared paired, with the table that
//! `dt = "auto"` reads.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};

use crate::campaign::Limits;
use crate::cli::init_logging;
use crate::plan::{cached_model, default_cache_path, plan_campaign};
use crate::report::to_csv;
use crate::study::accuracy::{
    bias_plot, compare, dt_table, rung_campaigns, t1_plot, Accuracy, JobCosts, Observable, Rung,
    RungRun,
};

#[derive(clap::Args)]
pub struct AccuracyArgs {
    /// The campaign (TOML) whose state points, seeds and run lengths every
    /// rung runs; its own dt and integrator are replaced by the rungs'.
    #[arg(default_value = "campaigns/accuracy.toml")]
    base: PathBuf,
    /// Comma-separated time steps.
    #[arg(long, default_value = "0.005,0.01,0.02,0.032")]
    dts: String,
    /// Comma-separated integrators (euler, heun): each at every step.
    #[arg(long, default_value = "euler,heun")]
    integrators: String,
    /// The rungs one by one instead, `integrator:dt` comma-separated (e.g.
    /// `euler:0.005,euler:0.01,heun:0.032`); the sampling follows the
    /// steps listed, so a subset of a ladder samples like the ladder only
    /// if its steps share the ladder's common multiple.
    #[arg(long, conflicts_with_all = ["dts", "integrators"])]
    rungs: Option<String>,
    /// Seeds 0..K on every rung instead of the base's.
    #[arg(long)]
    seeds: Option<u64>,
    /// Print the plan (the cost of every rung) and stop.
    #[arg(long)]
    plan: bool,
    /// Where the tables and figures go [default: out/<base name>-accuracy].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    pool: crate::cli::PoolArgs,
}

pub fn run(args: AccuracyArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.base)
        .with_context(|| format!("reading {}", args.base.display()))?;
    let mut base =
        crate::campaign::parse_toml(&text).map_err(|e| anyhow!("{}: {e}", args.base.display()))?;
    if let Some(k) = args.seeds {
        base.grid.seeds = crate::campaign::Seeds::Count(k);
    }
    let rungs = rungs_of(&args)?;
    let specs =
        rung_campaigns(&base, &rungs).map_err(|e| anyhow!("{}: {e}", args.base.display()))?;
    let command = study_command(&args);
    let pool = args.pool.pool();
    say_the_plan(&specs, &args.base, pool.workers)?;
    if args.plan {
        return Ok(());
    }
    init_logging("warn");
    let Some((finished, costs)) = run_the_rungs(&specs, &pool, &args.base)? else {
        std::process::exit(130);
    };
    let runs: Vec<RungRun> = rungs
        .iter()
        .zip(&finished)
        .zip(costs)
        .map(|((rung, f), cost)| RungRun::from_analysis(*rung, &f.analysis, &cost))
        .collect();
    let accuracy = compare(&runs);
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{}-accuracy", base.name)));
    write_outputs(&out, &base, &accuracy, &command)?;
    print_tables(&accuracy);
    println!(
        "wrote accuracy.csv, limits.csv, accuracy.json, tau.svg, chi4_peak.svg, fs_plateau.svg, t1_rate.svg, dt_table.toml to {}",
        out.display()
    );
    let failed: i64 = finished.iter().map(|f| f.failed).sum();
    if failed > 0 {
        bail!("{failed} job(s) failed: their seeds are not in the table, and the rungs are compared unpaired where they differ");
    }
    Ok(())
}

/// The rungs `--rungs` lists, or every integrator at every step.
fn rungs_of(args: &AccuracyArgs) -> Result<Vec<Rung>> {
    Ok(match &args.rungs {
        Some(list) => list
            .split(',')
            .map(|r| {
                let (i, dt) = r.trim().split_once(':').ok_or_else(|| {
                    anyhow!("--rungs: `{r}` is not integrator:dt, e.g. euler:0.01")
                })?;
                let dt = dt
                    .parse::<f64>()
                    .map_err(|_| anyhow!("--rungs: `{dt}` in `{r}` is not a time step"))?;
                Ok(Rung {
                    integrator: super::integrator("rungs", i)?,
                    dt,
                })
            })
            .collect::<Result<_>>()?,
        None => {
            let dts: Vec<f64> = super::list("dts", &args.dts)?;
            let integrators = args
                .integrators
                .split(',')
                .map(|i| super::integrator("integrators", i))
                .collect::<Result<Vec<_>>>()?;
            integrators
                .iter()
                .flat_map(|&integrator| dts.iter().map(move |&dt| Rung { integrator, dt }))
                .collect()
        }
    })
}

/// The command that measured the table, for its header.
fn study_command(args: &AccuracyArgs) -> String {
    let seeds = args
        .seeds
        .map_or(String::new(), |k| format!(" --seeds {k}"));
    match &args.rungs {
        Some(r) => format!(
            "avmfss study accuracy {}{seeds} --rungs {r}",
            args.base.display()
        ),
        None => format!(
            "avmfss study accuracy {}{seeds} --dts {} --integrators {}",
            args.base.display(),
            args.dts,
            args.integrators
        ),
    }
}

/// The cost of every rung's campaign on `workers`, printed; `base` labels
/// an error.
fn say_the_plan(
    specs: &[crate::campaign::CampaignSpec],
    base: &Path,
    workers: usize,
) -> Result<()> {
    let (model, _) = cached_model(&default_cache_path())?;
    let mut core_hours = 0.0;
    println!("{:<40} {:>6} {:>10}", "campaign", "jobs", "core-h");
    for spec in specs {
        let plan = plan_campaign(spec, &Limits::default(), &model, workers)
            .map_err(|e| anyhow!("{}: {}: {e}", base.display(), spec.name))?;
        println!(
            "{:<40} {:>6} {:>10.4}",
            spec.name, plan.jobs, plan.core_hours
        );
        core_hours += plan.core_hours;
    }
    println!(
        "total: {} rungs, {core_hours:.3} core-hours; on {workers} cores about {:.2} hours",
        specs.len(),
        core_hours / workers as f64
    );
    Ok(())
}

/// The rungs' campaigns run on `pool`, each with its jobs' costs; `None`
/// when interrupted. `label` labels an error of a spec.
fn run_the_rungs(
    specs: &[crate::campaign::CampaignSpec],
    pool: &crate::cli::run::local::Pool,
    label: &Path,
) -> Result<Option<(Vec<crate::cli::run::local::Finished>, Vec<JobCosts>)>> {
    tokio::runtime::Runtime::new()?.block_on(async {
        let ran = crate::cli::run::local::run_campaigns(specs, pool, true, |e| {
            anyhow!("{}: {e}", label.display())
        })
        .await?;
        let Some(ran) = ran else {
            return Ok::<_, anyhow::Error>(None);
        };
        let mut costs = Vec::new();
        for f in &ran.finished {
            let results: Vec<crate::job::JobResult> = ran
                .server
                .state
                .store
                .campaign_results(f.id)
                .await?
                .iter()
                .map(|text| serde_json::from_str(text))
                .collect::<Result<_, _>>()?;
            costs.push(JobCosts::of(&results));
        }
        ran.server.stop().await?;
        Ok(Some((ran.finished, costs)))
    })
}

/// The tables, the figures and the `dt = "auto"` table `command` measured,
/// written to `out`.
fn write_outputs(
    out: &Path,
    base: &crate::campaign::CampaignSpec,
    accuracy: &Accuracy,
    command: &str,
) -> Result<()> {
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("accuracy.csv"), to_csv(&accuracy.rows)?)?;
    std::fs::write(out.join("limits.csv"), to_csv(&accuracy.limits)?)?;
    std::fs::write(
        out.join("accuracy.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "reference": accuracy.reference,
            "rows": accuracy.rows,
            "limits": accuracy.limits,
        }))?,
    )?;
    std::fs::write(out.join("t1_rate.svg"), t1_plot(accuracy).render())?;
    for obs in Observable::ALL {
        std::fs::write(
            out.join(format!("{}.svg", obs.name())),
            bias_plot(accuracy, obs).render(),
        )?;
    }
    let table = dt_table(base, accuracy, crate::sim::SIM_VERSION, command);
    std::fs::write(
        out.join("dt_table.toml"),
        format!(
            "# tau's bias against dt, measured by `{command}`.\n# `dt = \"auto\"` reads this table from crates/core/src/campaign/dt_table.toml.\n{}",
            table.to_toml()
        ),
    )?;
    Ok(())
}

fn pct(x: f64, e: f64) -> String {
    if x.is_finite() && e.is_finite() {
        format!("{:+.1} ± {:.1} %", 100.0 * x, 100.0 * e)
    } else if x.is_finite() {
        format!("{:+.1} %", 100.0 * x)
    } else {
        "–".into()
    }
}

fn print_tables(accuracy: &crate::study::accuracy::Accuracy) {
    println!(
        "reference: {}; bias against the limit dt -> 0 of the Euler rungs on one line; errors paired over the seeds",
        accuracy.reference
    );
    println!(
        "{:>5} {:>4} {:<6} {:>6} {:>17} {:>18} {:>18} {:>7} {:>9} {:>10}",
        "v0", "N", "", "dt", "tau", "vs reference", "bias", "cost", "T1/cell-t", "core-h 3%"
    );
    for r in accuracy.rows.iter().filter(|r| r.observable == "tau") {
        println!(
            "{:>5} {:>4} {:<6} {:>6} {:>17} {:>18} {:>18} {:>7} {:>9.4} {:>10}{}",
            r.v0,
            r.n,
            r.integrator,
            r.dt,
            format!("{:.1} ± {:.1}", r.value, r.err),
            pct(r.vs_reference, r.vs_reference_err),
            pct(r.bias, r.bias_err),
            if r.cost_vs_default.is_finite() {
                format!("{:.2}x", r.cost_vs_default)
            } else {
                "–".into()
            },
            r.t1_rate,
            if r.core_hours_for_3pct.is_finite() {
                format!("{:.3}", r.core_hours_for_3pct)
            } else {
                "never".into()
            },
            match (r.in_limit, r.paired) {
                (true, true) => "  (in the limit)",
                (true, false) => "  (in the limit; unpaired)",
                (false, true) => "",
                (false, false) => "  (unpaired)",
            }
        );
    }
    println!("tau at dt -> 0:");
    for l in accuracy.limits.iter().filter(|l| l.observable == "tau") {
        println!(
            "{:>5} {:>4} {:<28} {:>17} {:>12} {:>10}",
            l.v0,
            l.n,
            l.from,
            format!("{:.1} ± {:.1}", l.value, l.err),
            pct(l.vs_limit, f64::NAN),
            if l.core_hours_for_3pct.is_finite() {
                format!("{:.3}", l.core_hours_for_3pct)
            } else {
                "–".into()
            }
        );
    }
}
