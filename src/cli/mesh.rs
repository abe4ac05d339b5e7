//! `avmfss mesh` and `avmfss forces`: writing a mesh file, and the energy
//! and elastic forces of one.

use std::path::PathBuf;

use anyhow::{ensure, Context, Result};

use crate::figures::monolayer::{self, Colour, Panel};
use crate::sim::forces::{elastic_forces, energy, ForceScratch};
use crate::sim::meshfile::MeshFile;
use crate::sim::snapshot::snapshot;
use crate::sim::{initial_mesh, Dynamics, JobStreams, Simulation};

#[derive(clap::Args)]
pub struct MeshArgs {
    /// Number of cells (even, at least 16).
    #[arg(long = "n", visible_alias = "N")]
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
    /// The mesh file (JSON) to write.
    #[arg(long, required_unless_present = "svg")]
    out: Option<PathBuf>,
    /// Also (or only) draw the mesh as SVG, each cell coloured by its shape
    /// index.
    #[arg(long)]
    svg: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct ForcesArgs {
    #[arg(long)]
    mesh: PathBuf,
}

pub fn mesh(args: &MeshArgs) -> Result<()> {
    let relax = args.relax;
    ensure!(
        relax.is_finite() && relax >= 0.0,
        "--relax: must be >= 0, got {relax}"
    );
    let mut streams = JobStreams::from_seed(args.seed);
    let mesh = initial_mesh(args.n, args.p0, &mut streams)?;
    let dynamics = Dynamics {
        v0: args.v0,
        ..Dynamics::default()
    };
    let mut sim = Simulation::new(mesh, dynamics, streams.noise)?;
    sim.advance(relax)?;
    if let Some(out) = &args.out {
        let file = MeshFile::from_mesh(sim.mesh(), &dynamics.elasticity);
        let json = serde_json::to_string(&file)?;
        std::fs::write(out, json).with_context(|| format!("writing {}", out.display()))?;
    }
    if let Some(path) = &args.svg {
        let cells = snapshot(sim.mesh(), None, 0.0);
        let panel = Panel {
            label: format!(
                "N={} p0={} seed={} after t={}",
                args.n, args.p0, args.seed, relax
            ),
            snapshot: &cells,
        };
        let svg = monolayer::render(
            "The mesh: shape index",
            "the initial mesh coloured by each cell's shape index p / sqrt(a)",
            &[panel],
            Colour::ShapeIndex,
            "",
        );
        std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

pub fn forces(args: &ForcesArgs) -> Result<()> {
    let path = &args.mesh;
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let file: MeshFile =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let (mesh, elasticity) = file.into_mesh()?;
    let mut forces = vec![[0.0; 2]; mesh.vertex_count()];
    elastic_forces(
        &mesh,
        &elasticity,
        &mesh.target_perimeter,
        &mut forces,
        &mut ForceScratch::default(),
    )?;
    let e = energy(&mesh, &elasticity, &mut Vec::new());
    println!("{}", serde_json::json!({"energy": e, "forces": forces}));
    Ok(())
}
