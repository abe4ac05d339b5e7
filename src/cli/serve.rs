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

impl ServeArgs {
    /// The server these arguments ask for, or what is wrong with them.
    pub fn into_config(self) -> Result<ServeConfig> {
        ensure!(
            self.lease_secs.is_finite() && self.lease_secs >= 0.5,
            "--lease-secs: must be at least 0.5, got {}",
            self.lease_secs
        );
        ensure!(self.max_attempts >= 1, "--max-attempts: must be at least 1");
        Ok(ServeConfig {
            db: self.db,
            addr: self.addr,
            workers: self.workers.unwrap_or_else(cores),
            queue: QueueConfig {
                lease_secs: self.lease_secs,
                max_attempts: self.max_attempts,
                ..QueueConfig::default()
            },
            token: self.token.filter(|t| !t.is_empty()),
            limits: Limits {
                max_jobs: self.max_jobs,
            },
            max_event_streams: self.max_event_streams,
            analysis_hook: None,
        })
    }
}

pub fn run(args: ServeArgs) -> Result<()> {
    let config = args.into_config()?;
    init_logging("info");
    tokio::runtime::Runtime::new()?.block_on(async { serve(config, signal()).await })?;
    Ok(())
}
