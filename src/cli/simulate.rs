//! `avmfss simulate`: one job, its result JSON on stdout.

use std::path::PathBuf;

use anyhow::{Context, Result};

use super::IntegratorArg;
use crate::campaign::parse_json_as;
use crate::job::{run_job, JobSpec};

/// A job from a file, or from flags named like the spec's fields (not
/// both). The flags serialise to the spec's JSON: flags and files go
/// through one parser.
#[derive(clap::Args, serde::Serialize)]
#[command(group = clap::ArgGroup::new("flags").multiple(true))]
pub struct SimulateArgs {
    /// A job spec (JSON); the other flags are then not allowed.
    #[arg(long, conflicts_with = "flags")]
    #[serde(skip)]
    job: Option<PathBuf>,
    #[arg(long = "n", group = "flags", required_unless_present = "job")]
    #[serde(skip_serializing_if = "Option::is_none")]
    #[serde(rename = "N")]
    n: Option<usize>,
    #[arg(long, group = "flags", required_unless_present = "job")]
    #[serde(skip_serializing_if = "Option::is_none")]
    v0: Option<f64>,
    #[arg(long, group = "flags", required_unless_present = "job")]
    #[serde(skip_serializing_if = "Option::is_none")]
    p0: Option<f64>,
    #[arg(long, group = "flags", required_unless_present = "job")]
    #[serde(skip_serializing_if = "Option::is_none")]
    seed: Option<u64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    dt: Option<f64>,
    #[arg(long, group = "flags", value_enum)]
    #[serde(skip_serializing_if = "Option::is_none")]
    integrator: Option<IntegratorArg>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t_equil: Option<f64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t_run: Option<f64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    lambda_a: Option<f64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    lambda_p: Option<f64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    dr: Option<f64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t1_threshold: Option<f64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    temperature: Option<f64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    line_tension: Option<f64>,
    /// Length of the edge a T1 creates [default: 1.5 t1_threshold]
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t1_new_length: Option<f64>,
    /// voronoi or relaxed
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    initial: Option<String>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    k: Option<f64>,
    /// centroid or vertex_mean
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    centre: Option<String>,
    /// subtracted or kept
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    drift: Option<String>,
    /// Also measure the static structure factor S(k)
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    structure_factor: bool,
    /// plain or cage_relative
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    displacement: Option<String>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    lags_per_decade: Option<u32>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    dt_sample: Option<f64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t_lag_max: Option<f64>,
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    origin_interval: Option<f64>,
    /// Comma-separated: fs, msd, shape_index (empty: none)
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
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
    /// The spec from the file (parsed as the service parses one: a repeated
    /// or unknown field is refused by name) or from the flags.
    fn spec(&self) -> Result<JobSpec> {
        if let Some(path) = &self.job {
            let text =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            return parse_json_as(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()));
        }
        // A flag left out is left out of the spec (its default applies); a
        // NaN given as a flag stays, as null, for the parser to refuse.
        serde_json::from_value(serde_json::to_value(self)?).context("job spec")
    }
}

pub fn run(args: &SimulateArgs) -> Result<()> {
    let spec = args.spec()?;
    let result = run_job(&spec)?;
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}
