//! `avmfss simulate`: one job, its result JSON on stdout.

use std::path::PathBuf;

use anyhow::{Context, Result};

use super::IntegratorArg;
use crate::job::{run_job, JobSpec};

/// A job from a file, or from flags named like the spec's fields. The flags
/// serialise to the spec's JSON (an absent flag is left out, so the spec's
/// default applies): flags and files go through one parser.
#[derive(clap::Args, serde::Serialize)]
pub struct SimulateArgs {
    /// A job spec (JSON); the other flags are then not allowed.
    #[arg(long, conflicts_with_all = ["n", "v0", "p0", "seed"])]
    #[serde(skip)]
    job: Option<PathBuf>,
    #[arg(long = "n", required_unless_present = "job")]
    #[serde(rename = "N")]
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
    #[serde(serialize_with = "names")]
    observables: Option<String>,
}

/// `"fs, msd"` as `["fs", "msd"]`; split here rather than by clap's
/// `value_delimiter` so that spaces and an empty list ("none") are accepted.
fn names<S: serde::Serializer>(list: &Option<String>, s: S) -> Result<S::Ok, S::Error> {
    let names: Option<Vec<&str>> = list.as_ref().map(|l| {
        l.split(',')
            .map(str::trim)
            .filter(|n| !n.is_empty())
            .collect()
    });
    serde::Serialize::serialize(&names, s)
}

impl SimulateArgs {
    /// The spec as JSON.
    fn spec_json(&self) -> Result<serde_json::Value> {
        if let Some(path) = &self.job {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            return serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", path.display()));
        }
        let mut value = serde_json::to_value(self)?;
        if let Some(map) = value.as_object_mut() {
            map.retain(|_, v| !v.is_null());
        }
        Ok(value)
    }
}

pub fn run(args: &SimulateArgs) -> Result<()> {
    let spec: JobSpec = serde_json::from_value(args.spec_json()?).context("job spec")?;
    let result = run_job(&spec)?;
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}
