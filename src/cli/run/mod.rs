//! `avmfss run`: a campaign file to completion on this machine.

use std::path::PathBuf;

use anyhow::Result;

pub mod local;
mod tables;

use super::{init_logging, PoolArgs};
use crate::service::server::signal;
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
    /// Keep the dashboard up after the run, until Ctrl-C.
    #[arg(long)]
    serve: bool,
    /// Start a campaign planned at more than 24 hours on these workers.
    #[arg(long)]
    yes: bool,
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
        yes: args.yes,
    };
    let db = config.pool.db.clone();
    let serve = args.serve;
    let runtime = tokio::runtime::Runtime::new()?;
    match runtime.block_on(local::run(config))? {
        Outcome::Finished {
            out,
            files,
            id,
            server,
        } => {
            println!(
                "wrote {} files to {}: {}",
                files.len(),
                out.display(),
                files.join(", ")
            );
            runtime.block_on(async {
                if serve {
                    // Listening before the line that says to press Ctrl-C.
                    let stop = signal();
                    println!(
                        "the dashboard stays up at http://{}/campaigns/{id} until Ctrl-C",
                        server.addr
                    );
                    stop.await;
                }
                server.stop().await
            })?;
            if !serve {
                println!(
                    "the dashboard stopped with the run; `avmfss serve --db {}` shows it again (or run with --serve)",
                    db.display()
                );
            }
        }
        // 128 + SIGINT, as a shell reports a process stopped by Ctrl-C.
        Outcome::Interrupted => std::process::exit(130),
    }
    Ok(())
}
