//! `avmfss study collapse`: what accuracy costs in the analysis. The
//! collapse estimator on synthetic tables of known answer
//! ([`crate::analysis::synthetic`]), over master-curve shapes, noise levels,
//! numbers of sizes and seeds: bias, spread, and the coverage of the
//! reported 1- and 2-sigma intervals, as a table (CSV) and a plot (SVG).

use std::path::PathBuf;

use anyhow::{ensure, Result};

use crate::analysis::synthetic::{study, Design, Shape, StudyRow};
use crate::figures::svg::{Plot, Series};

#[derive(Clone, Debug, clap::Args)]
pub struct CollapseStudyArgs {
    /// Relative noise of each point.
    #[arg(long, value_delimiter = ',', default_value = "0.01,0.02,0.05")]
    pub noise: Vec<f64>,
    /// Synthetic data sets per condition.
    #[arg(long, default_value_t = 50)]
    pub sets: usize,
    /// Numbers of system sizes (from N = 36 to 1296).
    #[arg(long, value_delimiter = ',', default_value = "6,9")]
    pub sizes: Vec<usize>,
    /// Seeds per state point; 0: points with stated errors and a
    /// parametric bootstrap.
    #[arg(long, value_delimiter = ',', default_value = "0,3,8")]
    pub seeds: Vec<usize>,
    /// Where study.csv and coverage.svg go.
    #[arg(long, default_value = "out/study-collapse")]
    pub out: PathBuf,
}

/// Every condition of the study, in table order.
pub fn rows(args: &CollapseStudyArgs) -> Vec<StudyRow> {
    let mut rows = Vec::new();
    for shape in Shape::ALL {
        for &sizes in &args.sizes {
            for &seeds in &args.seeds {
                for &noise in &args.noise {
                    let design = Design::standard(shape, noise, sizes, seeds);
                    let label = format!("study:{}:{sizes}:{seeds}:{noise}", shape.name());
                    rows.push(study(&design, args.sets, &label));
                }
            }
        }
    }
    rows
}

/// A flat row for CSV.
#[derive(serde::Serialize)]
struct CsvRow {
    shape: &'static str,
    noise: f64,
    sizes: usize,
    seeds: usize,
    sets: usize,
    fitted: usize,
    flagged: usize,
    mean_s: f64,
    xi_bias: f64,
    xi_spread: f64,
    xi_reported: f64,
    xi_worst_bias_in_errors: f64,
    xi_cover_1sigma: f64,
    xi_cover_2sigma: f64,
    plateau_bias: f64,
    plateau_spread: f64,
    plateau_reported: f64,
    plateau_cover_1sigma: f64,
    plateau_cover_2sigma: f64,
}

fn csv_row(r: &StudyRow) -> CsvRow {
    CsvRow {
        shape: r.shape.name(),
        noise: r.noise,
        sizes: r.sizes,
        seeds: r.seeds,
        sets: r.sets,
        fitted: r.fitted,
        flagged: r.flagged,
        mean_s: r.mean_quality,
        xi_bias: r.xi.bias,
        xi_spread: r.xi.spread,
        xi_reported: r.xi.reported,
        xi_worst_bias_in_errors: r.xi.worst_bias_in_errors,
        xi_cover_1sigma: r.xi.cover_1sigma,
        xi_cover_2sigma: r.xi.cover_2sigma,
        plateau_bias: r.plateau.bias,
        plateau_spread: r.plateau.spread,
        plateau_reported: r.plateau.reported,
        plateau_cover_1sigma: r.plateau.cover_1sigma,
        plateau_cover_2sigma: r.plateau.cover_2sigma,
    }
}

/// The 1-sigma coverage of the xi ratios against noise, one line per
/// (shape, sizes, seeds); 0.68 is the nominal value.
pub fn coverage_plot(rows: &[StudyRow]) -> Plot {
    let mut plot = Plot {
        title: "Collapse estimator: coverage of the reported 1-sigma xi intervals".into(),
        x_label: "relative noise per point".into(),
        y_label: "fraction of xi ratios within 1 sigma (nominal 0.68)".into(),
        x_log: true,
        ..Plot::default()
    };
    let mut keys: Vec<(Shape, usize, usize)> =
        rows.iter().map(|r| (r.shape, r.sizes, r.seeds)).collect();
    keys.dedup();
    for (shape, sizes, seeds) in keys {
        let seeds_label = if seeds == 0 {
            "stated errors".to_string()
        } else {
            format!("{seeds} seeds")
        };
        plot.series.push(Series {
            label: format!("{} {sizes} N {seeds_label}", shape.name()),
            points: rows
                .iter()
                .filter(|r| (r.shape, r.sizes, r.seeds) == (shape, sizes, seeds))
                .map(|r| (r.noise, r.xi.cover_1sigma, None))
                .collect(),
            connect: true,
            fit_line: false,
        });
    }
    let (lo, hi) = rows.iter().fold((f64::INFINITY, 0.0f64), |(a, b), r| {
        (a.min(r.noise), b.max(r.noise))
    });
    plot.series.push(Series {
        label: "nominal 0.68".into(),
        points: vec![(lo, 0.68, None), (hi, 0.68, None)],
        connect: true,
        fit_line: true,
    });
    plot
}

/// Runs the study, writes the table and plot, and prints the table.
pub fn run(args: &CollapseStudyArgs) -> Result<()> {
    ensure!(
        args.sets >= 10,
        "--sets: at least 10 data sets per condition, got {}",
        args.sets
    );
    ensure!(
        args.noise.iter().all(|n| *n > 0.0 && *n < 0.5),
        "--noise: relative noise levels between 0 and 0.5"
    );
    ensure!(
        args.sizes.iter().all(|s| (4..=12).contains(s)),
        "--sizes: between 4 and 12 sizes"
    );
    ensure!(
        args.seeds.iter().all(|s| *s == 0 || *s >= 2),
        "--seeds: 0 (stated errors) or at least 2"
    );
    let rows = rows(args);
    std::fs::create_dir_all(&args.out)?;
    let flat: Vec<CsvRow> = rows.iter().map(csv_row).collect();
    std::fs::write(args.out.join("study.csv"), crate::report::to_csv(&flat)?)?;
    std::fs::write(args.out.join("coverage.svg"), coverage_plot(&rows).render())?;
    println!(
        "{:>11} {:>5} {:>5} {:>5} {:>6} {:>8} {:>8} {:>8} {:>6} {:>6} {:>8} {:>6} {:>6} {:>7}",
        "shape",
        "noise",
        "sizes",
        "seeds",
        "sets",
        "xi bias",
        "spread",
        "error",
        "1sig",
        "2sig",
        "Q bias",
        "1sig",
        "2sig",
        "flagged"
    );
    for r in &rows {
        println!(
            "{:>11} {:>5} {:>5} {:>5} {:>6} {:>+8.4} {:>8.4} {:>8.4} {:>6.2} {:>6.2} {:>+8.4} {:>6.2} {:>6.2} {:>7}",
            r.shape.name(),
            r.noise,
            r.sizes,
            r.seeds,
            r.fitted,
            r.xi.bias,
            r.xi.spread,
            r.xi.reported,
            r.xi.cover_1sigma,
            r.xi.cover_2sigma,
            r.plateau.bias,
            r.plateau.cover_1sigma,
            r.plateau.cover_2sigma,
            r.flagged
        );
    }
    println!(
        "wrote study.csv and coverage.svg to {} (xi: the ratios to the reference v0; Q: the plateaus)",
        args.out.display()
    );
    Ok(())
}
