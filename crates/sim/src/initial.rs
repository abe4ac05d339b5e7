//! The initial state of a run: the periodic Voronoi tessellation of random
//! points as it is, or that tessellation relaxed first to a minimum of the
//! energy. The study this model comes from does not say which it used; a
//! raw Voronoi mesh starts far from mechanical balance (its cells' areas
//! spread widely), and near the glass transition the memory of that start
//! can outlast a short equilibration.

use serde::{Deserialize, Serialize};

use super::dynamics::{Dynamics, Integrator, Simulation};
use super::error::SimError;
use super::forces::energy;
use super::mesh::Mesh;
use super::rng::JobStreams;

/// How the mesh a run starts from is made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum InitialState {
    /// The Voronoi tessellation of the random points, unrelaxed.
    #[default]
    Voronoi,
    /// The Voronoi tessellation taken by overdamped dynamics without
    /// activity or noise (the job's moduli, time step and T1 rule) to a
    /// minimum of the energy: until the energy falls by less than
    /// [`RELAX_TOLERANCE`] a cell over one time unit, or for at most
    /// [`RELAX_TIME_MAX`].
    Relaxed,
}

impl InitialState {
    pub fn is_default(&self) -> bool {
        *self == InitialState::default()
    }
}

/// Longest relaxation of a `relaxed` initial state, in time units.
pub const RELAX_TIME_MAX: f64 = 1000.0;

/// Energy change a cell per time unit under which the relaxation stops.
pub const RELAX_TOLERANCE: f64 = 1e-9;

/// What a relaxation did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relaxation {
    pub energy_before: f64,
    pub energy_after: f64,
    /// Time it ran.
    pub time: f64,
    pub t1_count: u64,
}

/// Takes `mesh` down the energy of `dynamics`' moduli with neither activity
/// nor noise: nothing is drawn, so the job's random streams are untouched.
pub fn relax(mesh: Mesh, dynamics: &Dynamics) -> Result<(Mesh, Relaxation), SimError> {
    let quiet = Dynamics {
        v0: 0.0,
        temperature: 0.0,
        integrator: Integrator::Euler,
        ..*dynamics
    };
    let mut local = Vec::new();
    let energy_before = energy(&mesh, &quiet.elasticity, &mut local);
    let cells = mesh.cell_count() as f64;
    // The stream is never drawn from: without activity or noise a step
    // draws nothing.
    let mut sim = Simulation::new(mesh, quiet, JobStreams::from_seed(0).noise)?;
    let per_unit = (1.0 / quiet.dt).round().max(1.0) as u64;
    let mut previous = energy_before;
    // A broken invariant says that it broke on the relaxation's own clock,
    // before the job's time 0.
    let during = |e: SimError| e.in_relaxation();
    while sim.time < RELAX_TIME_MAX {
        sim.run_steps(per_unit).map_err(during)?;
        let now = energy(sim.mesh(), &quiet.elasticity, &mut local);
        let settled = previous - now <= RELAX_TOLERANCE * cells;
        previous = now;
        if settled {
            break;
        }
    }
    sim.check().map_err(during)?;
    let relaxation = Relaxation {
        energy_before,
        energy_after: previous,
        time: sim.time,
        t1_count: sim.t1_count,
    };
    Ok((sim.into_mesh(), relaxation))
}
