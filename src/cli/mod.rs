//! The command line's subcommands: each module holds a group's clap
//! arguments and the function that runs it, so that `src/main.rs` only
//! parses and dispatches.

pub mod analyze;
pub mod bench;
pub mod mesh;
pub mod pilot;
pub mod plan;
pub mod run;
pub mod serve;
pub mod simulate;
pub mod slurm;
pub mod study;

use clap::ValueEnum;

use crate::sim::Integrator;

/// `--integrator`: a clap value for [`Integrator`], which stays free of clap.
#[derive(Clone, Copy, ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum IntegratorArg {
    Euler,
    Heun,
}

impl From<IntegratorArg> for Integrator {
    fn from(a: IntegratorArg) -> Self {
        match a {
            IntegratorArg::Euler => Integrator::Euler,
            IntegratorArg::Heun => Integrator::Heun,
        }
    }
}

/// The default of `--workers` and `--threads`.
pub fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Logs to stderr; `RUST_LOG` overrides the default level.
pub fn init_logging(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

/// The local pool a command runs campaigns on: `run` and `study
/// sensitivity` share these flags.
#[derive(clap::Args)]
pub struct PoolArgs {
    #[arg(long, default_value = "avmfss.db")]
    db: std::path::PathBuf,
    /// Local workers [default: the number of cores].
    #[arg(long)]
    workers: Option<usize>,
    /// The dashboard's address (a free port if it is taken).
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: String,
}

impl PoolArgs {
    pub fn pool(self) -> crate::cli::run::local::Pool {
        crate::cli::run::local::Pool {
            db: self.db,
            workers: self.workers.unwrap_or_else(cores),
            addr: self.addr,
        }
    }
}
