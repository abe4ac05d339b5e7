//! `avmfss simulate`: one job, its result JSON on stdout.

use std::io::Write;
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
    /// Number of cells N (even, at least 16; the campaign field N).
    #[arg(
        long = "n",
        visible_alias = "N",
        group = "flags",
        required_unless_present = "job"
    )]
    #[serde(skip_serializing_if = "Option::is_none")]
    #[serde(rename = "N")]
    n: Option<usize>,
    /// Self-propulsion speed.
    #[arg(long, group = "flags", required_unless_present = "job")]
    #[serde(skip_serializing_if = "Option::is_none")]
    v0: Option<f64>,
    /// Target shape index.
    #[arg(long, group = "flags", required_unless_present = "job")]
    #[serde(skip_serializing_if = "Option::is_none")]
    p0: Option<f64>,
    /// Seed of the job's random streams.
    #[arg(long, group = "flags", required_unless_present = "job")]
    #[serde(skip_serializing_if = "Option::is_none")]
    seed: Option<u64>,
    /// Time step [default: 0.01].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    dt: Option<f64>,
    /// Integrator [default: euler].
    #[arg(long, group = "flags", value_enum)]
    #[serde(skip_serializing_if = "Option::is_none")]
    integrator: Option<IntegratorArg>,
    /// Equilibration time before sampling [default: 100].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t_equil: Option<f64>,
    /// Sampled run time [default: 1000].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t_run: Option<f64>,
    /// Area modulus; 0.5 with lambda_p = 0.5 is an energy with a factor 1/2 [default: 1].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    lambda_a: Option<f64>,
    /// Perimeter modulus [default: 1].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    lambda_p: Option<f64>,
    /// Rotational diffusion D_r of the polarity [default: 1].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    dr: Option<f64>,
    /// Edge length below which a T1 happens, at most 0.2; 0: no T1s [default: 0.01].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t1_threshold: Option<f64>,
    /// Translational noise temperature [default: 0].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    temperature: Option<f64>,
    /// Line tension [default: 0].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    line_tension: Option<f64>,
    /// Length of the edge a T1 creates, above t1_threshold, at most 0.3 [default: 1.5 t1_threshold].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t1_new_length: Option<f64>,
    /// Initial state: voronoi, or relaxed (the Voronoi mesh taken to an energy minimum) [default: voronoi].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    initial: Option<String>,
    /// Wave number of Fs [default: 4.5].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    k: Option<f64>,
    /// The point of a cell Fs and the MSD follow: centroid or vertex_mean [default: centroid].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    centre: Option<String>,
    /// The sheet's mean displacement before Fs and the MSD: subtracted or kept [default: subtracted].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    drift: Option<String>,
    /// Also measure the static structure factor S(k)
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    structure_factor: bool,
    /// Displacements: plain or cage_relative [default: plain].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    displacement: Option<String>,
    /// Lags per decade of time [default: 10].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    lags_per_decade: Option<u32>,
    /// Time between samples, a multiple of dt [default: 0.1].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    dt_sample: Option<f64>,
    /// Longest lag, at most t_run [default: min(100, t_run)].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    t_lag_max: Option<f64>,
    /// Time between time origins, a multiple of dt_sample [default: 10].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    origin_interval: Option<f64>,
    /// Keep the final monolayer and each cell's displacement over
    /// snapshot_lag in the result.
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    snapshot: bool,
    /// The lag of the snapshot's displacements [default: the job's tau].
    #[arg(long, group = "flags")]
    #[serde(skip_serializing_if = "Option::is_none")]
    snapshot_lag: Option<f64>,
    /// Comma-separated: fs, msd, shape_index (empty: none) [default: fs,msd,shape_index]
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
    // A reader that stops early (`| head`) is not an error of the job's.
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{}", serde_json::to_string(&result)?) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
        written => written?,
    }
    Ok(())
}
