//! The active vertex model on a periodic torus (docs/model.md §1).
//!
//! Values in, values out: no I/O, no async, no global state. A run is fully
//! determined by its [`Dynamics`], its cell count, `p0` and its seed.
//! [`meshfile`] is the JSON form of a mesh that the command line reads and
//! writes. With the `schema` feature, the types the service publishes derive
//! their OpenAPI schemas.

// Denied everywhere but `team`, whose unsafe sites lend a pass's closure to
// spinning threads (see the SAFETY comments there).
#![deny(unsafe_code)]

pub mod dynamics;
pub mod error;
pub mod forces;
pub mod geometry;
pub mod initial;
pub mod mesh;
pub mod meshfile;
pub mod observe;
pub mod rng;
pub mod snapshot;
pub mod structure;
pub mod t1;
pub mod team;
pub mod voronoi;

pub use dynamics::{Dynamics, Effects, Integrator, SimState, Simulation};
pub use error::{Invariant, SimError};
pub use forces::Elasticity;
pub use initial::InitialState;
pub use mesh::{CellType, Mesh};
pub use rng::JobStreams;
pub use t1::T1Rule;

/// The smallest system the simulator accepts: below it, cells meet their own
/// periodic images and the tessellation is not a proper tiling.
pub const MIN_CELLS: usize = 16;

/// The largest system a job may ask for: a mesh of a million cells takes
/// about half a gigabyte with its scratch, a job's share of a node.
pub const MAX_CELLS: usize = 1_000_000;

/// The version of the physics code. It is part of every job's identity, so
/// a change to what a trajectory computes must bump it.
/// (`-2`: the initial cells numbered along a Z-curve; a cell's area
/// checked at every force evaluation, so a run that inverted a cell between
/// the invariant checks now fails. `-3`: the initial points smoothed by
/// Lloyd steps; a move that would crush a cell taken again in substeps.)
pub const SIM_VERSION: &str = concat!("avm-", env!("CARGO_PKG_VERSION"), "-3");

/// The place of point `p` along a Z-curve (Morton order) through the box
/// of side `side`: the bits of its coordinates on a 2^16 grid, interleaved.
fn z_curve(p: geometry::Vec2, side: f64) -> u64 {
    let [x, y] = p.map(|x| ((x / side * 65536.0) as u64).min(65535));
    (0..16).fold(0, |k, b| {
        k | ((x >> b) & 1) << (2 * b) | ((y >> b) & 1) << (2 * b + 1)
    })
}

/// The box side `L = sqrt(N * mean(a0))`; the 50:50 mixture has mean a0 = 1.
pub fn box_side(n_cells: usize) -> f64 {
    (n_cells as f64).sqrt()
}

/// Checks the cell count of a job: even (for the 50:50 mixture), at least
/// [`MIN_CELLS`] and at most [`MAX_CELLS`].
pub fn validate_cell_count(n_cells: usize) -> Result<(), SimError> {
    if n_cells < MIN_CELLS {
        return Err(SimError::parameter(
            "N",
            format!("must be at least {MIN_CELLS}, got {n_cells}"),
        ));
    }
    if n_cells > MAX_CELLS {
        return Err(SimError::parameter(
            "N",
            format!("must be at most {MAX_CELLS}, got {n_cells}"),
        ));
    }
    if !n_cells.is_multiple_of(2) {
        return Err(SimError::parameter(
            "N",
            format!(
                "must be even for the 50:50 mixture, got {n_cells}; use {}",
                n_cells + 1
            ),
        ));
    }
    Ok(())
}

/// Checks the shape parameter `p0`.
pub fn validate_shape_index(p0: f64) -> Result<(), SimError> {
    if p0.is_finite() && p0 > 0.0 {
        Ok(())
    } else {
        Err(SimError::parameter(
            "p0",
            format!("must be a finite number > 0, got {p0}"),
        ))
    }
}

/// The largest p0 a job may ask for. Above it the initial meshes grow
/// fragile again (seeds 0 ... 499 at N = 256 and 576 broken within t = 1,
/// v0 = 0 and 0.7 together: none of 2000 at p0 = 4.1, 1 at 4.2, 4 at 4.3,
/// 6 at 4.4; 2 of 500 at N = 256, p0 = 4.5), and beyond 5 the cells crush
/// without activity (N = 256, t = 20, 8 seeds: 1 at p0 = 5.5, 4 at 6).
/// The simulator itself runs beyond it.
pub const MAX_JOB_P0: f64 = 4.2;

/// Draws of the initial points before a seed is given up on.
const MAX_MESH_DRAWS: usize = 100;

/// Lloyd steps taken from the random points: each moves every point to the
/// centroid of its Voronoi cell. The raw tessellation of random points has
/// a few cells per thousand (at N = 576 and 1024) that collapse within the
/// first tenth of a time unit at p0 = 4, with or without activity: small
/// cells far below their target perimeter, whose edges buckle faster than
/// any explicit step follows, with no T2 to remove them. At p0 = 4,
/// v0 = 0.7, seeds 0 ... 999 at N = 576 and 1024: 16 broke within 0.15 time
/// units without Lloyd steps, 6 with one, none in the first time unit with
/// three (what breaks later is the activity's doing, at any count: five and
/// eight steps did no better over t = 10).
pub const LLOYD_STEPS: usize = 3;

/// The initial mesh of a job: the periodic Voronoi tessellation of `n_cells`
/// random points, smoothed by [`LLOYD_STEPS`] Lloyd steps, with the binary
/// mixture; points and types are both drawn from `streams.structure`. A
/// draw whose tessellation breaks an invariant (a few seeds in a thousand
/// at N = 16, where one cell's neighbours reach across the whole box) is
/// redrawn from the same stream, so a seed always gives the same mesh.
/// The Lloyd steps draw nothing: the cell types, and the noise stream, are
/// those the seed gave before them.
pub fn initial_mesh(n_cells: usize, p0: f64, streams: &mut JobStreams) -> Result<Mesh, SimError> {
    validate_cell_count(n_cells)?;
    validate_shape_index(p0)?;
    let side = box_side(n_cells);
    let mut last = None;
    for _ in 0..MAX_MESH_DRAWS {
        let mut points =
            voronoi::random_points(n_cells, side, voronoi::MIN_SPACING, &mut streams.structure)?;
        // Cells numbered along a Z-curve, and so their vertices (numbered as
        // the cells are walked): neighbours lie near each other in memory,
        // which makes the step a quarter faster at N = 16384. The Lloyd
        // steps move a point by a fraction of a cell and keep its number.
        points.sort_by_cached_key(|p| z_curve(*p, side));
        let mesh = voronoi::periodic_voronoi(&points, side).and_then(|(vertices, cells)| {
            let types = mesh::binary_mixture(n_cells, &mut streams.structure);
            let mut mesh = Mesh::new(side, vertices, cells, types, p0)?;
            let mut local = Vec::new();
            for _ in 0..LLOYD_STEPS {
                for (c, p) in points.iter_mut().enumerate() {
                    *p = mesh.cell_geometry(c, &mut local).2;
                }
                let (vertices, cells) = voronoi::periodic_voronoi(&points, side)?;
                mesh = Mesh::new(side, vertices, cells, mesh.cell_type.clone(), p0)?;
            }
            Ok(mesh)
        });
        match mesh {
            Err(e @ (SimError::Tessellation(_) | SimError::InvalidMesh(_))) => last = Some(e),
            other => return other,
        }
    }
    Err(last.expect("at least one draw"))
}
