//! `avmfss bench`: the service's read latency, independent jobs, a job's
//! cost under load, the simulation step with its effect ablation, and a
//! round of the precision targets.

use anyhow::{anyhow, ensure, Result};
use clap::Subcommand;

use super::{init_logging, IntegratorArg};
mod api;
mod load;
mod sim;
mod targets;

use crate::job::JobSpec;
use crate::sim::{Dynamics, T1Rule};
use api::ApiBenchArgs;
use sim::{bench_jobs, bench_sim, BenchConfig, EffectSelection};

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Read latency of the campaign and its tables while every core
    /// simulates and the campaign's analysis refreshes.
    Api(ApiBenchArgs),
    /// Independent jobs on one thread, then on all cores (rayon).
    Jobs(JobsArgs),
    /// One job alone, then beside threads spinning on every core: its wall
    /// and CPU seconds (what the cost model learns from) under load.
    Load(load::LoadArgs),
    /// Time the simulation step, with an ablation over the effects.
    #[command(allow_negative_numbers = true)]
    Sim(SimArgs),
    /// One round of the precision targets on a large synthetic grid.
    Targets(targets::TargetsArgs),
}

#[derive(clap::Args)]
pub struct JobsArgs {
    #[arg(long = "n", default_value_t = 256)]
    n: usize,
    #[arg(long, default_value_t = 4)]
    jobs: usize,
    #[arg(long, default_value_t = 0.2)]
    v0: f64,
    #[arg(long, default_value_t = 3.78)]
    p0: f64,
    /// Measured time of each job (after t_equil = 10).
    #[arg(long, default_value_t = 50.0)]
    t_run: f64,
}

#[derive(clap::Args)]
pub struct SimArgs {
    #[arg(long = "n")]
    n: usize,
    #[arg(long)]
    steps: u64,
    #[arg(long, default_value_t = 0.1)]
    v0: f64,
    #[arg(long, default_value_t = 3.78)]
    p0: f64,
    #[arg(long, default_value_t = 0.01)]
    dt: f64,
    #[arg(long, value_enum, default_value_t = IntegratorArg::Euler)]
    integrator: IntegratorArg,
    /// Effects to switch on: propulsion, rotation, thermal, tension, t1,
    /// all or none [default: propulsion,rotation,t1 when v0 > 0, else t1].
    #[arg(long)]
    effects: Option<String>,
    /// Temperature used when 'thermal' is on.
    #[arg(long, default_value_t = 0.01)]
    temperature: f64,
    /// Line tension used when 'tension' is on.
    #[arg(long, default_value_t = 0.1)]
    line_tension: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Threads of the one trajectory (its passes split into chunks).
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

pub fn run(command: BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Api(args) => {
            init_logging("warn");
            println!("{}", api::run(&args)?);
        }
        BenchCommand::Jobs(args) => jobs(&args)?,
        BenchCommand::Load(args) => load::run(&args)?,
        BenchCommand::Sim(args) => sim(&args)?,
        BenchCommand::Targets(args) => targets::run(&args)?,
    }
    Ok(())
}

fn jobs(args: &JobsArgs) -> Result<()> {
    let specs: Vec<JobSpec> = (0..args.jobs as u64)
        .map(|seed| {
            let mut spec = JobSpec::new(args.n, args.v0, args.p0, seed);
            spec.run.t_equil = 10.0;
            spec.run.t_run = args.t_run;
            spec
        })
        .collect();
    println!("{}", bench_jobs(&specs)?);
    Ok(())
}

fn sim(args: &SimArgs) -> Result<()> {
    ensure!(args.steps > 0, "--steps: must be at least 1");
    let v0 = args.v0;
    let default_effects = if v0 > 0.0 {
        "propulsion,rotation,t1"
    } else {
        "t1"
    };
    let effects = EffectSelection::parse(args.effects.as_deref().unwrap_or(default_effects))
        .map_err(|e| anyhow!("--effects: {e}"))?;
    ensure!(
        !effects.propulsion || v0 > 0.0,
        "--effects: 'propulsion' needs --v0 > 0"
    );
    let mut dynamics = Dynamics {
        v0: if effects.propulsion { v0 } else { 0.0 },
        rotational_diffusion: if effects.rotation { 1.0 } else { 0.0 },
        temperature: if effects.thermal {
            args.temperature
        } else {
            0.0
        },
        dt: args.dt,
        integrator: args.integrator.into(),
        t1: T1Rule::with_threshold(if effects.t1 { 0.01 } else { 0.0 }),
        threads: args.threads,
        ..Dynamics::default()
    };
    dynamics.elasticity.line_tension = if effects.tension {
        args.line_tension
    } else {
        0.0
    };
    let report = bench_sim(&BenchConfig {
        n_cells: args.n,
        steps: args.steps,
        p0: args.p0,
        seed: args.seed,
        dynamics,
        effects,
    })?;
    println!("{report}");
    Ok(())
}
