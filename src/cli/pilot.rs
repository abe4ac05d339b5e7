//! `avmfss pilot` (alias `worker`): a pilot that leases jobs from a server over HTTP.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{ensure, Result};

use super::{cores, init_logging};
use crate::pilot::run::{default_name, default_spool, run_pilot, PilotConfig};

#[derive(clap::Args)]
pub struct PilotArgs {
    /// The server, e.g. http://head-node:8080.
    #[arg(long)]
    server: String,
    #[arg(long, env = "AVMFSS_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Jobs run at once [default: the number of cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Exit after this many seconds without work.
    #[arg(long, default_value_t = 60.0)]
    max_idle: f64,
    /// The allocation's length in seconds: running jobs pause before its
    /// end and are handed back with their checkpoints.
    #[arg(long, default_value_t = 1e9)]
    max_time: f64,
    /// Send each running job's checkpoint to the server this often, so a
    /// pilot killed mid-job loses only the time since (0: never).
    #[arg(long, default_value_t = 600.0)]
    checkpoint_every: f64,
    /// Where undeliverable results wait to be sent again [default:
    /// `$XDG_STATE_HOME/avmfss/spool`, else `~/.local/state/avmfss/spool`].
    #[arg(long)]
    spool: Option<PathBuf>,
    /// A unique name [default: host, process id and Slurm job].
    #[arg(long)]
    name: Option<String>,
    /// Lease at most this many jobs, then exit (a pilot for a fixed share of
    /// a campaign; at least 1) [default: no limit].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    max_leases: Option<u64>,
    /// Seconds to retry delivering a result before spooling it.
    #[arg(long, default_value_t = 300.0)]
    retry_for: f64,
}

pub fn run(args: PilotArgs) -> Result<()> {
    ensure!(
        args.max_idle.is_finite() && args.max_idle >= 0.0,
        "--max-idle: must be >= 0"
    );
    ensure!(
        args.max_time.is_finite() && args.max_time > 0.0,
        "--max-time: must be > 0"
    );
    ensure!(
        args.checkpoint_every.is_finite() && args.checkpoint_every >= 0.0,
        "--checkpoint-every: must be >= 0 (0: never)"
    );
    init_logging("info");
    let config = PilotConfig {
        server: args.server,
        token: args.token.filter(|t| !t.is_empty()),
        threads: args.threads.unwrap_or_else(cores),
        max_idle: Duration::from_secs_f64(args.max_idle),
        max_time: Duration::from_secs_f64(args.max_time),
        checkpoint_every: (args.checkpoint_every > 0.0)
            .then(|| Duration::from_secs_f64(args.checkpoint_every)),
        name: args.name.unwrap_or_else(default_name),
        spool: args.spool.unwrap_or_else(default_spool),
        retry_for: Duration::from_secs_f64(args.retry_for.max(0.0)),
        max_leases: args.max_leases,
    };
    let summary = run_pilot(config)?;
    println!(
        "pilot done: {} jobs delivered, {} failed, {} paused and handed back, {} results spooled, {} re-sent",
        summary.jobs_done, summary.jobs_failed, summary.jobs_paused, summary.results_spooled, summary.results_resent
    );
    Ok(())
}
