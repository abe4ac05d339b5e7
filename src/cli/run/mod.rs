//! `avmfss run`: a campaign file to completion on this machine.

use std::path::PathBuf;

use anyhow::Result;

use super::{init_logging, PoolArgs};
pub mod local;

use local::{Outcome, RunConfig};

#[derive(clap::Args)]
pub struct RunArgs {
    /// The campaign (TOML), e.g. campaigns/demo.toml.
    campaign: PathBuf,
    /// Where tables and figures go [default: out/<campaign name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// The file changed since its campaign last ran on this database: queue
    /// the jobs it adds (finished results are kept). Without it, an edited
    /// file is refused with what it changes.
    #[arg(long)]
    extend: bool,
    #[command(flatten)]
    pool: PoolArgs,
}

pub fn run(args: RunArgs) -> Result<()> {
    init_logging("warn");
    let config = RunConfig {
        campaign: args.campaign,
        out: args.out,
        pool: args.pool.pool(),
        extend: args.extend,
    };
    match tokio::runtime::Runtime::new()?.block_on(local::run(config))? {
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
