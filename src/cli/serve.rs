//! `avmfss serve`: the HTTP service with a local worker pool.

use std::path::PathBuf;

use anyhow::{ensure, Result};

use super::{cores, init_logging};
use crate::campaign::Limits;
use crate::service::queue::QueueConfig;
use crate::service::server::{serve, signal, ServeConfig};

#[derive(clap::Args)]
pub struct ServeArgs {
    /// The SQLite database file (created if missing).
    #[arg(long, default_value = "avmfss.db")]
    db: PathBuf,
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: String,
    /// Local workers [default: the number of cores]; 0 for remote workers only.
    #[arg(long)]
    workers: Option<usize>,
    /// Lease length in seconds; a worker silent this long loses its job.
    #[arg(long, default_value_t = 60.0)]
    lease_secs: f64,
    /// Attempts before a job is marked failed.
    #[arg(long, default_value_t = 3)]
    max_attempts: i64,
    /// Most jobs one campaign may expand to.
    #[arg(long, default_value_t = 100_000)]
    max_jobs: usize,
    /// Require 'Authorization: Bearer TOKEN' on every change.
    #[arg(long, env = "AVMFSS_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Most open event streams (GET /api/events); more are answered 503.
    #[arg(long, default_value_t = 64)]
    max_event_streams: usize,
}

pub fn run(args: ServeArgs) -> Result<()> {
    ensure!(
        args.lease_secs.is_finite() && args.lease_secs >= 0.5,
        "--lease-secs: must be at least 0.5, got {}",
        args.lease_secs
    );
    ensure!(args.max_attempts >= 1, "--max-attempts: must be at least 1");
    init_logging("info");
    let config = ServeConfig {
        db: args.db,
        addr: args.addr,
        workers: args.workers.unwrap_or_else(cores),
        queue: QueueConfig {
            lease_secs: args.lease_secs,
            max_attempts: args.max_attempts,
            ..QueueConfig::default()
        },
        token: args.token.filter(|t| !t.is_empty()),
        limits: Limits {
            max_jobs: args.max_jobs,
        },
        max_event_streams: args.max_event_streams,
        analysis_hook: None,
    };
    tokio::runtime::Runtime::new()?.block_on(async { serve(config, signal()).await })?;
    Ok(())
}
