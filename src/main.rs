//! The `avmfss` command line: argument parsing and wiring only.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};

use avmfss::bench::{bench_sim, BenchConfig, EffectSelection};
use avmfss::meshfile::MeshFile;
use avmfss::sim::forces::{elastic_forces, energy, ForceScratch};
use avmfss::sim::{initial_mesh, Dynamics, Integrator, JobStreams, Simulation, T1Rule};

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
    Mesh {
        /// Number of cells (even, at least 16).
        #[arg(long = "n")]
        n: usize,
        #[arg(long)]
        seed: u64,
        /// Shape parameter p0.
        #[arg(long, default_value_t = 3.78)]
        p0: f64,
        /// Self-propulsion speed used while relaxing.
        #[arg(long, default_value_t = 0.0)]
        v0: f64,
        /// Time units of dynamics before the mesh is written.
        #[arg(long, default_value_t = 0.0)]
        relax: f64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Print the energy and the elastic forces -dH/dr of a mesh file.
    Forces {
        #[arg(long)]
        mesh: PathBuf,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Time the simulation step, with an ablation over the effects.
    #[command(allow_negative_numbers = true)]
    Sim {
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
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum IntegratorArg {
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

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            // One line that says what to change, not a page of usage.
            let text = e.render().to_string();
            let line = text
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("invalid arguments");
            eprintln!("{line} (see 'avmfss --help')");
            return ExitCode::from(2);
        }
        Err(e) => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Mesh {
            n,
            seed,
            p0,
            v0,
            relax,
            out,
        } => {
            anyhow::ensure!(
                relax.is_finite() && relax >= 0.0,
                "--relax: must be >= 0, got {relax}"
            );
            let mut streams = JobStreams::from_seed(seed);
            let mesh = initial_mesh(n, p0, &mut streams)?;
            let dynamics = Dynamics {
                v0,
                ..Dynamics::default()
            };
            let mut sim = Simulation::new(mesh, dynamics, streams.noise)?;
            sim.advance(relax)?;
            let file = MeshFile::from_mesh(&sim.mesh, &dynamics.elasticity);
            let json = serde_json::to_string(&file)?;
            std::fs::write(&out, json).with_context(|| format!("writing {}", out.display()))?;
        }
        Command::Forces { mesh } => {
            let text = std::fs::read_to_string(&mesh)
                .with_context(|| format!("reading {}", mesh.display()))?;
            let file: MeshFile = serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", mesh.display()))?;
            let (mesh, elasticity) = file.into_mesh()?;
            let mut forces = vec![[0.0; 2]; mesh.vertex_count()];
            elastic_forces(
                &mesh,
                &elasticity,
                &mesh.target_perimeter,
                &mut forces,
                &mut ForceScratch::default(),
            );
            let e = energy(&mesh, &elasticity, &mut Vec::new());
            println!("{}", serde_json::json!({"energy": e, "forces": forces}));
        }
        Command::Bench {
            what:
                BenchCommand::Sim {
                    n,
                    steps,
                    v0,
                    p0,
                    dt,
                    integrator,
                    effects,
                    temperature,
                    line_tension,
                    seed,
                },
        } => {
            anyhow::ensure!(steps > 0, "--steps: must be at least 1");
            let default_effects = if v0 > 0.0 {
                "propulsion,rotation,t1"
            } else {
                "t1"
            };
            let effects = EffectSelection::parse(effects.as_deref().unwrap_or(default_effects))
                .map_err(|e| anyhow::anyhow!("--effects: {e}"))?;
            anyhow::ensure!(
                !effects.propulsion || v0 > 0.0,
                "--effects: 'propulsion' needs --v0 > 0"
            );
            let mut dynamics = Dynamics {
                v0: if effects.propulsion { v0 } else { 0.0 },
                rotational_diffusion: if effects.rotation { 1.0 } else { 0.0 },
                temperature: if effects.thermal { temperature } else { 0.0 },
                dt,
                integrator: integrator.into(),
                t1: T1Rule::with_threshold(if effects.t1 { 0.01 } else { 0.0 }),
                ..Dynamics::default()
            };
            dynamics.elasticity.line_tension = if effects.tension { line_tension } else { 0.0 };
            let report = bench_sim(&BenchConfig {
                n_cells: n,
                steps,
                p0,
                seed,
                dynamics,
                effects,
            })?;
            println!("{report}");
        }
    }
    Ok(())
}
