//! `avmfss run`: a campaign file to completion on this machine.

use std::path::PathBuf;

use anyhow::Result;

use super::{cores, init_logging};
use crate::runner::{self, Outcome, RunConfig};

#[derive(clap::Args)]
pub struct RunArgs {
    /// The campaign (TOML), e.g. campaigns/demo.toml.
    campaign: PathBuf,
    #[arg(long, default_value = "avmfss.db")]
    db: PathBuf,
    /// Where tables and figures go [default: out/<campaign name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Local workers [default: the number of cores].
    #[arg(long)]
    workers: Option<usize>,
    /// The dashboard's address (a free port if it is taken).
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: String,
}

pub fn run(args: RunArgs) -> Result<()> {
    init_logging("warn");
    let config = RunConfig {
        campaign: args.campaign,
        db: args.db,
        out: args.out,
        workers: args.workers.unwrap_or_else(cores),
        addr: args.addr,
    };
    match tokio::runtime::Runtime::new()?.block_on(runner::run(config))? {
        Outcome::Finished { out, files } => {
            println!(
                "wrote {} files to {}: {}",
                files.len(),
                out.display(),
                files.join(", ")
            );
        }
        // 128 + SIGINT, as a shell reports a process stopped by Ctrl-C.
        Outcome::Interrupted => std::process::exit(130),
    }
    Ok(())
}
