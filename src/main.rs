//! The `avmfss` command line: argument parsing and dispatch only; each
//! subcommand's arguments and wiring live in `avmfss::cli`.
#![forbid(unsafe_code)]

use std::process::ExitCode;

use anyhow::Result;
use clap::{CommandFactory, Parser, Subcommand};

use avmfss::cli;

#[derive(Parser)]
#[command(
    name = "avmfss",
    version,
    about = "Finite-size-scaling campaigns of the active vertex model"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build an initial mesh (periodic Voronoi of random points), optionally
    /// relax it with dynamics, and write it as JSON.
    #[command(allow_negative_numbers = true)]
    Mesh(cli::mesh::MeshArgs),
    /// Run one job and print its result JSON on stdout.
    #[command(allow_negative_numbers = true)]
    Simulate(Box<cli::simulate::SimulateArgs>),
    /// Print the energy and the elastic forces -dH/dr of a mesh file.
    Forces(cli::mesh::ForcesArgs),
    /// Run a campaign file to completion on this machine, with the dashboard.
    Run(cli::run::RunArgs),
    /// A campaign's predicted core-hours and wall time, before it runs.
    Plan(cli::plan::PlanArgs),
    /// A pilot: leases jobs from a server over HTTP and runs them.
    #[command(alias = "worker")]
    Pilot(cli::pilot::PilotArgs),
    /// Pilots through Slurm.
    Slurm {
        #[command(subcommand)]
        what: cli::slurm::SlurmCommand,
    },
    /// Studies of what accuracy costs.
    Study {
        #[command(subcommand)]
        what: cli::study::StudyCommand,
    },
    /// Collapses and power-law fits of a CSV table.
    Analyze {
        #[command(subcommand)]
        what: cli::analyze::AnalyzeCommand,
    },
    /// Run the HTTP service with its local workers.
    Serve(cli::serve::ServeArgs),
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: cli::bench::BenchCommand,
    },
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            // One line that says what to change, not a page of usage: the
            // message, with the arguments clap lists under it (the missing
            // ones), and the help of the subcommand it is about.
            let text = e.render().to_string();
            let mut lines = text.lines().skip_while(|l| l.trim().is_empty());
            let first = lines.next().unwrap_or("invalid arguments");
            let listed: Vec<&str> = lines
                .take_while(|l| l.starts_with(' ') && !l.trim().is_empty())
                .map(str::trim)
                .collect();
            let mut line = if listed.is_empty() {
                first.to_string()
            } else {
                format!("{first} {}", listed.join(", "))
            };
            // A near miss (`--inptu`) keeps clap's tip of the flag meant.
            if let Some(tip) = text.lines().map(str::trim).find(|l| l.starts_with("tip:")) {
                line = format!("{line}; {tip}");
            }
            // The help of the innermost subcommand named (`analyze fit`).
            let mut command = Cli::command();
            let mut path = vec!["avmfss".to_string()];
            for arg in std::env::args().skip(1) {
                match command.find_subcommand(&arg) {
                    Some(sub) => {
                        path.push(arg);
                        command = sub.clone();
                    }
                    None => break,
                }
            }
            let help = format!("{} --help", path.join(" "));
            eprintln!("{line} (see '{help}')");
            return ExitCode::from(2);
        }
        Err(e) => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(command: Command) -> Result<()> {
    match command {
        Command::Mesh(args) => cli::mesh::mesh(&args),
        Command::Simulate(args) => cli::simulate::run(&args),
        Command::Forces(args) => cli::mesh::forces(&args),
        Command::Run(args) => cli::run::run(args),
        Command::Plan(args) => cli::plan::run(args),
        Command::Pilot(args) => cli::pilot::run(args),
        Command::Slurm { what } => cli::slurm::run(what),
        Command::Study { what } => cli::study::run(what),
        Command::Analyze { what } => cli::analyze::run(what),
        Command::Serve(args) => cli::serve::run(args),
        Command::Bench { what } => cli::bench::run(what),
    }
}
