//! `avmfss study`: what accuracy costs.

use std::path::PathBuf;

use anyhow::{anyhow, ensure, Context, Result};
use clap::Subcommand;

use crate::collapse_study::{self, CollapseStudyArgs};
use crate::report::to_csv;
use crate::sim::Integrator;
use crate::study::{accuracy_study, cost_plot, spec, StudyConfig};

#[derive(Subcommand)]
pub enum StudyCommand {
    /// The collapse estimator on synthetic data of known answer: bias,
    /// spread and coverage of its error bars.
    Collapse(CollapseStudyArgs),
    /// Euler and Heun over a ladder of dt, and error bars against seeds.
    Accuracy(AccuracyArgs),
}

#[derive(clap::Args)]
pub struct AccuracyArgs {
    #[arg(long = "n", default_value_t = 100)]
    n: usize,
    #[arg(long, default_value_t = 0.4)]
    v0: f64,
    #[arg(long, default_value_t = 3.85)]
    p0: f64,
    #[arg(long, default_value_t = 8)]
    seeds: u64,
    /// Measured time of each run.
    #[arg(long, default_value_t = 300.0)]
    t_run: f64,
    /// Comma-separated time steps.
    // Parsed by hand rather than with clap's value_delimiter, which would
    // reject spaces after the commas and change the error message.
    #[arg(long, default_value = "0.04,0.02,0.01,0.005,0.0025")]
    dts: String,
    #[arg(long, default_value = "out/accuracy")]
    out: PathBuf,
}

pub fn run(command: StudyCommand) -> Result<()> {
    match command {
        StudyCommand::Collapse(args) => collapse_study::run(&args),
        StudyCommand::Accuracy(args) => accuracy(args),
    }
}

fn accuracy(args: AccuracyArgs) -> Result<()> {
    let AccuracyArgs {
        n,
        v0,
        p0,
        seeds,
        t_run,
        dts,
        out,
    } = args;
    let dts: Vec<f64> = dts
        .split(',')
        .map(|d| d.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .context("--dts: a comma-separated list of numbers")?;
    ensure!(
        !dts.is_empty() && seeds >= 2,
        "--dts needs a value and --seeds at least 2"
    );
    let config = StudyConfig {
        n,
        v0,
        p0,
        seeds,
        t_run,
        dts,
    };
    for dt in &config.dts {
        spec(&config, 0, Integrator::Euler, *dt)
            .validate()
            .map_err(|e| anyhow!("dt = {dt}: {e}"))?;
    }
    let study = accuracy_study(&config);
    std::fs::create_dir_all(&out)?;
    std::fs::write(out.join("accuracy.csv"), to_csv(&study.accuracy)?)?;
    std::fs::write(out.join("seeds.csv"), to_csv(&study.seeds)?)?;
    std::fs::write(
        out.join("accuracy.svg"),
        cost_plot(&study.accuracy).render(),
    )?;
    println!(
        "reference: {}; N = {n}, v0 = {v0}, p0 = {p0}, {seeds} seeds, t_run = {t_run}",
        study.reference
    );
    println!(
        "{:<6} {:>7} {:>9} {:>22} {:>22} {:>18} {:>7} {:>7}",
        "",
        "dt",
        "s/time",
        "tau: diff (sigma)",
        "chi4: diff (sigma)",
        "Fs: max diff",
        "noise?",
        "stable"
    );
    for r in &study.accuracy {
        println!(
            "{:<6} {:>7} {:>9.4} {:>22} {:>22} {:>18} {:>7} {:>7}",
            r.integrator,
            r.dt,
            r.seconds_per_time_unit,
            format!("{:.3} ({:.3})", r.tau_diff, r.tau_sigma),
            format!("{:.4} ({:.4})", r.chi4_peak_diff, r.chi4_peak_sigma),
            format!("{:.4} ({:.4})", r.fs_max_diff, r.fs_sigma),
            if r.within_noise { "yes" } else { "no" },
            if r.stable { "yes" } else { "no" }
        );
    }
    println!(
        "{:>6} {:>16} {:>18} {:>14} {:>14}",
        "seeds", "tau", "chi4_peak", "h for 1% tau", "h for 1% chi4"
    );
    for s in &study.seeds {
        println!(
            "{:>6} {:>16} {:>18} {:>14.3} {:>14.3}",
            s.seeds,
            format!("{:.3} ± {:.3}", s.tau, s.tau_err),
            format!("{:.4} ± {:.4}", s.chi4_peak, s.chi4_peak_err),
            s.core_hours_tau_1pct,
            s.core_hours_chi4_1pct
        );
    }
    println!(
        "wrote accuracy.csv, seeds.csv, accuracy.svg to {}",
        out.display()
    );
    Ok(())
}
