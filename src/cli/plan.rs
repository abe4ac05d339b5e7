//! `avmfss plan`: a campaign's predicted cost before anything runs.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};

use crate::campaign::{parse_toml, Limits};
use crate::plan::{cached_model, default_cache_path, plan_campaign, recalibrate, Plan};

#[derive(clap::Args)]
pub struct PlanArgs {
    /// The campaign (TOML), e.g. campaigns/paper-small.toml.
    campaign: PathBuf,
    /// Cores on this machine to plan the wall time for [default: all].
    #[arg(long, conflicts_with_all = ["slurm_nodes", "cpus_per_node"])]
    workers: Option<usize>,
    /// Slurm nodes the pilots run on (with --cpus-per-node).
    #[arg(long, requires = "cpus_per_node")]
    slurm_nodes: Option<usize>,
    /// Cores per Slurm node (one pilot each).
    #[arg(long, requires = "slurm_nodes")]
    cpus_per_node: Option<usize>,
    /// Measure the cost model again instead of reading its cache (the new
    /// calibration is cached, and the correction learned from finished jobs
    /// starts again).
    #[arg(long)]
    recalibrate: bool,
    /// Print the plan as JSON (what `POST /api/campaigns?dry_run=true` answers).
    #[arg(long)]
    json: bool,
}

pub fn run(args: PlanArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.campaign)
        .with_context(|| format!("reading {}", args.campaign.display()))?;
    let spec =
        parse_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", args.campaign.display()))?;
    let cores = match (args.workers, args.slurm_nodes, args.cpus_per_node) {
        (Some(0), ..) => bail!("--workers must be at least 1"),
        (Some(k), ..) => k,
        (None, Some(m), Some(c)) if m > 0 && c > 0 => m
            .checked_mul(c)
            .ok_or_else(|| anyhow::anyhow!("--slurm-nodes x --cpus-per-node is too large"))?,
        (None, Some(_), Some(_)) => bail!("--slurm-nodes and --cpus-per-node must be at least 1"),
        _ => super::cores(),
    };
    let (model, source) = if args.recalibrate {
        recalibrate(&default_cache_path())?
    } else {
        cached_model(&default_cache_path())?
    };
    let mut plan = plan_campaign(&spec, &Limits::default(), &model, cores)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.campaign.display()))?;
    plan.model_source = Some(source);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&plan)?);
    } else {
        print(&spec.name, &plan);
    }
    Ok(())
}

fn print(name: &str, plan: &Plan) {
    println!(
        "{name}: cost model {:.1} ns a vertex-step, {:.1} ns a cell-sample, {:.2} ns a cell-lag",
        plan.model.ns_per_vertex_step, plan.model.ns_per_cell_sample, plan.model.ns_per_cell_lag
    );
    if let Some(source) = &plan.model_source {
        println!("cost model: {}", source.describe());
    }
    println!(
        "{:>6} {:>6} {:>6} {:>6} {:>14} {:>14}",
        "p0", "v0", "N", "seeds", "core-s a job", "core-h"
    );
    for r in &plan.statepoints {
        println!(
            "{:>6} {:>6} {:>6} {:>6} {:>14.1} {:>14.4}",
            r.p0,
            r.v0,
            r.n,
            r.seeds,
            r.job_core_seconds,
            r.core_seconds / 3600.0
        );
    }
    println!(
        "total: {} jobs, {:.3} core-hours; on {} cores {:.3} hours of wall time (longest job {:.0} s)",
        plan.jobs, plan.core_hours, plan.cores, plan.wall_hours, plan.longest_job_seconds
    );
    if let Some(most) = plan.target_max_core_hours {
        println!(
            "the grid is the targets' first round: at most {most:.3} core-hours in all (every state point at max_seeds, or the budget)"
        );
    }
    for c in &plan.dt_choices {
        println!("dt at p0 = {}, v0 = {}: {}", c.p0, c.v0, c.note);
    }
    if let Some(default) = plan.core_hours_at_default_dt {
        let saved = 1.0 - plan.core_hours / default;
        let share = if saved >= 0.0 {
            format!("{:.0} % saved", 100.0 * saved)
        } else {
            format!(
                "{:.0} % more: smaller steps where the tolerance asks",
                -100.0 * saved
            )
        };
        println!(
            "dt = \"auto\": {:.3} core-hours against {default:.3} at dt = {} ({share})",
            plan.core_hours,
            crate::job::Run::default().dt,
        );
    }
    for warning in &plan.warnings {
        println!("warning: {warning}");
    }
}
