//! `avmfss slurm`: pilots through Slurm.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Subcommand;

use crate::pilot::slurm;

#[derive(Subcommand)]
pub enum SlurmCommand {
    /// Write an sbatch script (a job array of pilots) and submit it.
    Submit(SubmitArgs),
    /// The pilots' Slurm states beside the workers the service knows.
    Status {
        #[arg(long)]
        server: String,
    },
}

#[derive(clap::Args)]
pub struct SubmitArgs {
    #[arg(long)]
    server: String,
    /// Pilots (array tasks).
    #[arg(long, alias = "workers")]
    pilots: usize,
    #[arg(long)]
    partition: Option<String>,
    /// The time limit of each pilot.
    #[arg(long, default_value = "01:00:00")]
    time: String,
    #[arg(long, default_value_t = 1)]
    cpus_per_task: usize,
    /// Where the script, the pilots' logs and spools go.
    #[arg(long)]
    workdir: Option<PathBuf>,
    #[arg(long, env = "AVMFSS_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Each pilot leases at most this many jobs, then exits.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    max_leases: Option<u64>,
    /// Print the script instead of submitting it.
    #[arg(long)]
    dry_run: bool,
}

pub fn run(command: SlurmCommand) -> Result<()> {
    match command {
        SlurmCommand::Submit(args) => submit(args),
        SlurmCommand::Status { server } => status(&server),
    }
}

fn submit(args: SubmitArgs) -> Result<()> {
    let workdir = args.workdir.unwrap_or_else(slurm::default_workdir);
    std::fs::create_dir_all(&workdir)?;
    let config = slurm::SubmitConfig {
        server: args.server,
        pilots: args.pilots,
        partition: args.partition,
        time: args.time,
        cpus_per_task: args.cpus_per_task,
        binary: std::env::current_exe()?.canonicalize()?,
        workdir: workdir.canonicalize()?,
        max_leases: args.max_leases,
    };
    if args.dry_run {
        print!("{}", slurm::script(&config)?);
    } else {
        let (id, path) = slurm::submit(&config, args.token.as_deref())?;
        println!(
            "submitted Slurm job {id}: {} pilots ({})",
            args.pilots,
            path.display()
        );
    }
    Ok(())
}

fn status(server: &str) -> Result<()> {
    let pilots = slurm::squeue()?;
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .timeout_global(Some(Duration::from_secs(30)))
        .build()
        .into();
    let workers: serde_json::Value = agent
        .get(format!("{}/api/workers", server.trim_end_matches('/')))
        .call()
        .context("asking the server for its workers")?
        .body_mut()
        .read_json()?;
    print!("{}", slurm::status_table(&pilots, &workers));
    Ok(())
}
