//! `avmfss study`: what accuracy costs.

use std::path::PathBuf;

use anyhow::{anyhow, bail, ensure, Context, Result};

use super::init_logging;
use clap::Subcommand;

mod accuracy;
mod calibrate;
mod collapse;

use crate::report::to_csv;
use crate::sim::Integrator;
use collapse::CollapseStudyArgs;

#[derive(Subcommand)]
pub enum StudyCommand {
    /// The collapse estimator on synthetic data of known answer: bias,
    /// spread and coverage of its error bars.
    Collapse(CollapseStudyArgs),
    /// What the time step costs: a campaign's state points run at every
    /// (integrator, dt) of a ladder on the local pool (planned first), the
    /// same seeds on every rung, tau, the chi4 peak and the Fs plateau
    /// against dt with paired errors, their limit dt -> 0, and the table
    /// that `dt = "auto"` reads.
    Accuracy(accuracy::AccuracyArgs),
    /// What each model convention does to tau, the chi4 peak and the Fs
    /// plateau: the base campaign and one campaign per changed knob, run on
    /// the local pool (planned first), against each other.
    Sensitivity(SensitivityArgs),
    /// Where the explicit step holds: over a grid of p0, v0, N, dt and
    /// integrators, the runs that crush a cell (even in substeps) or need
    /// substeps, their crush rate per cell-time and their cost.
    Stability(StabilityArgs),
    /// The model's conventions fitted to a study's curve: a design over the
    /// knobs run on the local pool (planned first), a surface through it,
    /// the best point with its uncertainty and chi2/dof, and that point run
    /// to check it.
    Calibrate(calibrate::CalibrateArgs),
}

#[derive(clap::Args)]
pub struct StabilityArgs {
    /// Comma-separated shape indices.
    #[arg(long, default_value = "3.8,3.85,3.9,3.95,4.0")]
    p0: String,
    /// Comma-separated activities.
    #[arg(long, default_value = "0.4,0.5,0.6,0.7,0.8,0.9,1.0")]
    v0: String,
    /// Comma-separated cell counts.
    #[arg(long = "n", default_value = "576,1024")]
    n: String,
    /// Comma-separated time steps.
    #[arg(long, default_value = "0.01")]
    dts: String,
    /// Comma-separated integrators (euler, heun).
    #[arg(long, default_value = "euler")]
    integrators: String,
    /// Comma-separated moduli, lambda_a = lambda_p.
    #[arg(long, default_value = "1")]
    lambda: String,
    #[arg(long, default_value_t = 16)]
    seeds: u64,
    /// Time each run is taken to, from its initial mesh.
    #[arg(long, default_value_t = 22.0)]
    t_run: f64,
    #[arg(long, default_value = "out/stability")]
    out: PathBuf,
}

#[derive(clap::Args)]
pub struct SensitivityArgs {
    /// The base campaign (TOML): its state points, run lengths and the
    /// conventions taken as the reference.
    #[arg(default_value = "campaigns/sensitivity.toml")]
    base: PathBuf,
    /// Comma-separated knobs to vary [default: all]: lambda_a, lambda_p,
    /// lambda (both), t1_threshold, t1_new_length, centre, drift, initial,
    /// dt, integrator.
    #[arg(long)]
    knobs: Option<String>,
    /// Print the plan (the cost of every arm) and stop.
    #[arg(long)]
    plan: bool,
    /// Where the table and figure go [default: out/<base name>-sensitivity].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    pool: super::PoolArgs,
}

pub fn run(command: StudyCommand) -> Result<()> {
    match command {
        StudyCommand::Collapse(args) => collapse::run(&args),
        StudyCommand::Accuracy(args) => accuracy::run(args),
        StudyCommand::Sensitivity(args) => sensitivity(args),
        StudyCommand::Stability(args) => stability(args),
        StudyCommand::Calibrate(args) => calibrate::run(args),
    }
}

fn sensitivity(args: SensitivityArgs) -> Result<()> {
    use crate::study::sensitivity::{arms, chart, rows};
    let text = std::fs::read_to_string(&args.base)
        .with_context(|| format!("reading {}", args.base.display()))?;
    let base =
        crate::campaign::parse_toml(&text).map_err(|e| anyhow!("{}: {e}", args.base.display()))?;
    let knobs = sensitivity_knobs(args.knobs.as_deref())?;
    ensure!(
        base.run.dt.fixed().is_some(),
        "{}: run.dt = \"auto\" chooses the step per state point; the sensitivity study needs one fixed dt in its base",
        args.base.display()
    );
    let arms = arms(&base, &knobs);
    let pool = args.pool.pool();
    say_the_sensitivity_plan(&arms, pool.workers)?;
    if args.plan {
        return Ok(());
    }
    init_logging("warn");
    let specs: Vec<_> = arms.iter().map(|a| a.spec.clone()).collect();
    let Some(finished) = run_on_the_pool(&specs, &pool, &args.base)? else {
        std::process::exit(130);
    };
    let tables: Vec<_> = finished.iter().map(|f| f.analysis.statepoints()).collect();
    let table = rows(&arms, &tables);
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{}-sensitivity", base.name)));
    std::fs::create_dir_all(&out)?;
    std::fs::write(out.join("sensitivity.csv"), to_csv(&table)?)?;
    std::fs::write(
        out.join("sensitivity.json"),
        serde_json::to_string_pretty(&table)?,
    )?;
    std::fs::write(out.join("sensitivity.svg"), chart(&table).render())?;
    print_sensitivity(&table);
    println!(
        "wrote sensitivity.csv, sensitivity.json, sensitivity.svg to {}",
        out.display()
    );
    let failed: i64 = finished.iter().map(|f| f.failed).sum();
    if failed > 0 {
        bail!("{failed} job(s) failed: their seeds are not in the table");
    }
    Ok(())
}

/// The knobs `--knobs` lists, or all of them.
fn sensitivity_knobs(list: Option<&str>) -> Result<Vec<crate::study::sensitivity::Knob>> {
    use crate::study::sensitivity::Knob;
    Ok(match list {
        None => Knob::ALL.to_vec(),
        Some(list) => list
            .split(',')
            .map(|k| {
                Knob::parse(k.trim()).ok_or_else(|| {
                    let names: Vec<&str> = Knob::ALL.iter().map(|k| k.name()).collect();
                    anyhow!(
                        "--knobs: no knob `{}`; choose from {}",
                        k.trim(),
                        names.join(", ")
                    )
                })
            })
            .collect::<Result<_>>()?,
    })
}

/// The cost of every arm's campaign on `workers`, printed.
fn say_the_sensitivity_plan(arms: &[crate::study::sensitivity::Arm], workers: usize) -> Result<()> {
    use crate::plan::{cached_model, default_cache_path, plan_campaign};
    let (model, _) = cached_model(&default_cache_path())?;
    let mut core_hours = 0.0;
    let mut longest: f64 = 0.0;
    println!("{:<44} {:>6} {:>10}", "campaign", "jobs", "core-h");
    for arm in arms {
        let plan = plan_campaign(
            &arm.spec,
            &crate::campaign::Limits::default(),
            &model,
            workers,
        )
        .map_err(|e| anyhow!("{}: {e}", arm.spec.name))?;
        println!(
            "{:<44} {:>6} {:>10.4}",
            arm.spec.name, plan.jobs, plan.core_hours
        );
        core_hours += plan.core_hours;
        longest = longest.max(plan.longest_job_seconds);
    }
    println!(
        "total: {} campaigns, {core_hours:.3} core-hours; on {workers} cores about {:.2} hours (longest job {longest:.0} s)",
        arms.len(),
        core_hours / workers as f64
    );
    Ok(())
}

/// The sensitivity table, a row per arm and v0.
fn print_sensitivity(table: &[crate::study::sensitivity::SensitivityRow]) {
    use crate::study::sensitivity::Bound;
    let cell = |v: Option<f64>, e: Option<f64>| match (v, e) {
        (Some(v), Some(e)) => format!("{v:.3} ± {e:.3}"),
        (Some(v), None) => format!("{v:.3}"),
        _ => "–".into(),
    };
    println!(
        "{:<14} {:>12} {:>6} {:>18} {:>16} {:>16} {:>16} {:>14}",
        "knob", "value", "v0", "tau", "tau / base", "dln tau/dln x", "chi4 peak", "Fs plateau"
    );
    let mark = |b: Option<Bound>| match b {
        None | Some(Bound::Value) => "",
        Some(Bound::Lower) => "> ",
        Some(Bound::Upper) => "< ",
    };
    for r in table {
        let tau = if r.tau_is_lower_bound {
            format!("> {:.0}", r.tau.unwrap_or(f64::NAN))
        } else {
            cell(r.tau, r.tau_err)
        };
        println!(
            "{:<14} {:>12} {:>6} {:>18} {:>16} {:>16} {:>16} {:>14}",
            r.knob,
            r.value,
            r.v0,
            tau,
            format!(
                "{}{}",
                mark(r.tau_ratio_bound),
                cell(r.tau_ratio, r.tau_ratio_err)
            ),
            format!(
                "{}{}",
                mark(r.dln_tau_dln_x_bound),
                cell(r.dln_tau_dln_x, r.dln_tau_dln_x_err)
            ),
            cell(r.chi4_peak, r.chi4_peak_err),
            cell(r.fs_plateau, r.fs_plateau_err)
        );
    }
}

/// A study's campaigns run to completion on the local pool, the server
/// stopped after; `None` when interrupted. A study's campaigns follow its
/// file: an edited one extends them. `label` names the file in errors.
fn run_on_the_pool(
    specs: &[crate::campaign::CampaignSpec],
    pool: &crate::cli::run::local::Pool,
    label: &std::path::Path,
) -> Result<Option<Vec<crate::cli::run::local::Finished>>> {
    tokio::runtime::Runtime::new()?.block_on(async {
        let ran = crate::cli::run::local::run_campaigns(specs, pool, true, |e| {
            anyhow!("{}: {e}", label.display())
        })
        .await?;
        let Some(ran) = ran else {
            return Ok(None);
        };
        ran.server.stop().await?;
        Ok(Some(ran.finished))
    })
}

/// A comma-separated list of `flag`'s values.
fn list<T: std::str::FromStr>(flag: &str, text: &str) -> Result<Vec<T>> {
    let values: Vec<T> = text
        .split(',')
        .map(|d| d.trim().parse::<T>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow!("--{flag}: a comma-separated list, got `{text}`"))?;
    ensure!(!values.is_empty(), "--{flag} needs a value");
    Ok(values)
}

/// An integrator by name, for the flag `flag`.
fn integrator(flag: &str, name: &str) -> Result<Integrator> {
    match name.trim() {
        "euler" => Ok(Integrator::Euler),
        "heun" => Ok(Integrator::Heun),
        other => Err(anyhow!(
            "--{flag}: no integrator `{other}`; choose euler or heun"
        )),
    }
}

fn stability(args: StabilityArgs) -> Result<()> {
    use crate::study::stability::{stability_plot, stability_study, StabilityConfig};
    let integrators = args
        .integrators
        .split(',')
        .map(|i| integrator("integrators", i))
        .collect::<Result<Vec<_>>>()?;
    let config = StabilityConfig {
        n: list("n", &args.n)?,
        p0: list("p0", &args.p0)?,
        v0: list("v0", &args.v0)?,
        dt: list("dts", &args.dts)?,
        integrators,
        lambda: list("lambda", &args.lambda)?,
        seeds: args.seeds,
        t_run: args.t_run,
    };
    crate::study::stability::validate_config(&config).map_err(|e| anyhow!("{e}"))?;
    let runs = config.p0.len()
        * config.v0.len()
        * config.n.len()
        * config.dt.len()
        * config.integrators.len()
        * config.lambda.len()
        * config.seeds as usize;
    println!(
        "{runs} runs of t = {} from their initial meshes",
        args.t_run
    );
    let rows = stability_study(&config);
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(args.out.join("stability.csv"), to_csv(&rows)?)?;
    std::fs::write(
        args.out.join("stability.json"),
        serde_json::to_string_pretty(&rows)?,
    )?;
    std::fs::write(
        args.out.join("stability.svg"),
        stability_plot(&rows).render(),
    )?;
    println!(
        "{:>5} {:>5} {:>6} {:>6} {:>7} {:>6} {:>7} {:>8} {:>8} {:>22} {:>8}",
        "p0",
        "v0",
        "N",
        "lambda",
        "dt",
        "int",
        "failed",
        "rescued",
        "first",
        "crushes/1e6 cell-t",
        "s/run"
    );
    for r in &rows {
        let rate = if r.failed == 0 {
            format!("< {:.2}", r.crush_rate_upper)
        } else {
            format!("{:.2} (< {:.2})", r.crush_rate, r.crush_rate_upper)
        };
        println!(
            "{:>5} {:>5} {:>6} {:>6} {:>7} {:>6} {:>7} {:>8} {:>8} {:>22} {:>8.3}",
            r.p0,
            r.v0,
            r.n,
            r.lambda,
            r.dt,
            r.integrator,
            format!("{}/{}", r.failed, r.runs),
            r.rescued_runs,
            r.first_failure.map_or("–".into(), |t| format!("{t:.2}")),
            rate,
            r.seconds_per_run
        );
    }
    println!(
        "wrote stability.csv, stability.json, stability.svg to {}",
        args.out.display()
    );
    Ok(())
}
