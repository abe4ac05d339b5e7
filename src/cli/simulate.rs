//! `avmfss simulate`: one job, its result JSON on stdout.

use std::path::PathBuf;

use anyhow::{Context, Result};
use serde_json::json;

use super::IntegratorArg;
use crate::job::{run_job, JobSpec};
use crate::sim::Integrator;

/// A job from a file, or from flags named like the spec's fields.
#[derive(clap::Args)]
pub struct SimulateArgs {
    /// A job spec (JSON); the other flags are then not allowed.
    #[arg(long, conflicts_with_all = ["n", "v0", "p0", "seed"])]
    job: Option<PathBuf>,
    #[arg(long = "n", required_unless_present = "job")]
    n: Option<usize>,
    #[arg(long, required_unless_present = "job")]
    v0: Option<f64>,
    #[arg(long, required_unless_present = "job")]
    p0: Option<f64>,
    #[arg(long, required_unless_present = "job")]
    seed: Option<u64>,
    #[arg(long)]
    dt: Option<f64>,
    #[arg(long, value_enum)]
    integrator: Option<IntegratorArg>,
    #[arg(long)]
    t_equil: Option<f64>,
    #[arg(long)]
    t_run: Option<f64>,
    #[arg(long)]
    lambda_a: Option<f64>,
    #[arg(long)]
    lambda_p: Option<f64>,
    #[arg(long)]
    dr: Option<f64>,
    #[arg(long)]
    t1_threshold: Option<f64>,
    #[arg(long)]
    temperature: Option<f64>,
    #[arg(long)]
    line_tension: Option<f64>,
    #[arg(long)]
    k: Option<f64>,
    /// plain or cage_relative
    #[arg(long)]
    displacement: Option<String>,
    #[arg(long)]
    lags_per_decade: Option<u32>,
    #[arg(long)]
    dt_sample: Option<f64>,
    #[arg(long)]
    t_lag_max: Option<f64>,
    #[arg(long)]
    origin_interval: Option<f64>,
    /// Comma-separated: fs, msd, shape_index (empty: none)
    #[arg(long)]
    observables: Option<String>,
}

impl SimulateArgs {
    /// The spec as JSON, so that flags and files go through one parser.
    fn spec_json(&self) -> Result<serde_json::Value> {
        if let Some(path) = &self.job {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            return serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", path.display()));
        }
        let mut map = serde_json::Map::new();
        let mut put = |key: &str, value: Option<serde_json::Value>| {
            if let Some(v) = value {
                map.insert(key.to_string(), v);
            }
        };
        put("N", self.n.map(|x| json!(x)));
        put("v0", self.v0.map(|x| json!(x)));
        put("p0", self.p0.map(|x| json!(x)));
        put("seed", self.seed.map(|x| json!(x)));
        put("dt", self.dt.map(|x| json!(x)));
        put(
            "integrator",
            self.integrator.map(|i| json!(Integrator::from(i))),
        );
        put("t_equil", self.t_equil.map(|x| json!(x)));
        put("t_run", self.t_run.map(|x| json!(x)));
        put("lambda_a", self.lambda_a.map(|x| json!(x)));
        put("lambda_p", self.lambda_p.map(|x| json!(x)));
        put("dr", self.dr.map(|x| json!(x)));
        put("t1_threshold", self.t1_threshold.map(|x| json!(x)));
        put("temperature", self.temperature.map(|x| json!(x)));
        put("line_tension", self.line_tension.map(|x| json!(x)));
        put("k", self.k.map(|x| json!(x)));
        put("displacement", self.displacement.as_ref().map(|x| json!(x)));
        put("lags_per_decade", self.lags_per_decade.map(|x| json!(x)));
        put("dt_sample", self.dt_sample.map(|x| json!(x)));
        put("t_lag_max", self.t_lag_max.map(|x| json!(x)));
        put("origin_interval", self.origin_interval.map(|x| json!(x)));
        // Split by hand rather than with clap's value_delimiter: spaces
        // around names and an empty list ("none") are accepted.
        put(
            "observables",
            self.observables.as_ref().map(|list| {
                json!(list
                    .split(',')
                    .map(str::trim)
                    .filter(|s| !s.is_empty())
                    .collect::<Vec<_>>())
            }),
        );
        Ok(serde_json::Value::Object(map))
    }
}

pub fn run(args: &SimulateArgs) -> Result<()> {
    let spec: JobSpec = serde_json::from_value(args.spec_json()?).context("job spec")?;
    let result = run_job(&spec)?;
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}
