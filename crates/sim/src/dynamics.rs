//! Overdamped dynamics of the active vertex model: the time step for each
//! integrator, monomorphised over the effects a job asks for.
//!
//! ```text
//! dr_j/dt = F_j + (v0/3) sum_{l in cells(j)} n_l  [+ sqrt(2T) xi_j]
//! d theta_i = sqrt(2 D_r) dW_i
//! ```
//!
//! State (mesh, polarities, random stream, clock) is kept apart from scratch
//! buffers, which can be dropped and rebuilt at any step.

use super::error::{Invariant, SimError};
use super::forces::{
    elastic_forces_finding_short_edges, elastic_forces_on, CellShape, Elasticity, ForceScratch,
};
use super::geometry::{Torus, Vec2};
use super::mesh::Mesh;
use super::rng::RandomStream;
use super::t1::{apply_t1s_to_found, T1Rule, T1Scratch};
use super::team::Team;

/// The integrators a job can choose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// Euler–Maruyama: first order, the field's reference.
    #[default]
    Euler,
    /// Heun: predictor with the polarities frozen, trapezoidal corrector.
    Heun,
}

impl Integrator {
    /// Its name in specs and tables (`euler`, `heun`), as serde writes it.
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Euler => "euler",
            Integrator::Heun => "heun",
        }
    }
}

/// Everything that sets the dynamics of one trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dynamics {
    pub elasticity: Elasticity,
    /// `v0`: self-propulsion speed (0: no polarities at all).
    pub v0: f64,
    /// `D_r`: rotational diffusion constant of the polarities (default 1).
    pub rotational_diffusion: f64,
    /// `T`: translational noise temperature (0: no noise drawn).
    pub temperature: f64,
    /// The time step (default 0.01).
    pub dt: f64,
    pub integrator: Integrator,
    pub t1: T1Rule,
    /// The step's passes run on a team of this many threads, borrowed
    /// from the current rayon pool while they are idle (1: this thread
    /// alone; see `sim::team`). Changes no bit of the trajectory.
    pub threads: usize,
}

impl Default for Dynamics {
    fn default() -> Self {
        Dynamics {
            elasticity: Elasticity::default(),
            v0: 0.0,
            rotational_diffusion: 1.0,
            temperature: 0.0,
            dt: 0.01,
            integrator: Integrator::Euler,
            t1: T1Rule::with_threshold(0.01),
            threads: 1,
        }
    }
}

impl Dynamics {
    /// Rejects settings no run can use, with a message that says what to change.
    pub fn validate(&self) -> Result<(), SimError> {
        let finite_nonneg = |name: &'static str, x: f64| {
            if x.is_finite() && x >= 0.0 {
                Ok(())
            } else {
                Err(SimError::parameter(
                    name,
                    format!("must be a finite number >= 0, got {x}"),
                ))
            }
        };
        finite_nonneg("lambda_a", self.elasticity.lambda_a)?;
        finite_nonneg("lambda_p", self.elasticity.lambda_p)?;
        finite_nonneg("v0", self.v0)?;
        finite_nonneg("dr", self.rotational_diffusion)?;
        finite_nonneg("temperature", self.temperature)?;
        // Without T2s a cell squeezed hard enough is crushed to a negative
        // area, whatever the step: refused here, not found at t = 2.
        if self.v0 > MAX_V0 {
            return Err(SimError::parameter(
                "v0",
                format!(
                    "must be at most {MAX_V0} (this model has no T2s: stronger activity crushes cells, at v0 = 2 in 16 of 30 runs at p0 = 3.5 ... 4), got {}",
                    self.v0
                ),
            ));
        }
        if self.temperature > MAX_TEMPERATURE {
            return Err(SimError::parameter(
                "temperature",
                format!(
                    "must be at most {MAX_TEMPERATURE} (stronger noise crushes cells: at 0.15 in 2 of 12 runs, at 0.2 in 9 of 12), got {}",
                    self.temperature
                ),
            ));
        }
        finite_nonneg("t1_threshold", self.t1.threshold)?;
        if self.t1.threshold > MAX_T1_THRESHOLD {
            return Err(SimError::parameter(
                "t1_threshold",
                format!(
                    "must be at most {MAX_T1_THRESHOLD} (the edge a T1 creates must be longer, and at most {MAX_T1_NEW_LENGTH}: a cell's edges are about 0.6 long, and above about 0.5 a T1 turns cells inside out), got {}",
                    self.t1.threshold
                ),
            ));
        }
        if self.t1.threshold > 0.0
            && !(self.t1.new_length.is_finite() && self.t1.new_length > self.t1.threshold)
        {
            return Err(SimError::parameter(
                "t1_new_length",
                format!(
                    "must be longer than t1_threshold = {} (a shorter new edge flips back at once), got {}",
                    self.t1.threshold, self.t1.new_length
                ),
            ));
        }
        // Within rounding: 1.5 x 0.2 is 0.30000000000000004.
        if self.t1.new_length > MAX_T1_NEW_LENGTH * (1.0 + 1e-12) {
            return Err(SimError::parameter(
                "t1_new_length",
                format!(
                    "must be at most {MAX_T1_NEW_LENGTH} (a cell's edges are about 0.6 long; a longer new edge turns its neighbours inside out), got {}",
                    self.t1.new_length
                ),
            ));
        }
        if !self.elasticity.line_tension.is_finite() {
            return Err(SimError::parameter(
                "line_tension",
                "must be a finite number",
            ));
        }
        if self.elasticity.line_tension != 0.0 && self.elasticity.lambda_p == 0.0 {
            return Err(SimError::parameter(
                "line_tension",
                "needs lambda_p > 0 (the tension acts through the perimeter term)",
            ));
        }
        if !(1..=MAX_THREADS).contains(&self.threads) {
            return Err(SimError::parameter(
                "threads",
                format!("must be 1 to {MAX_THREADS}, got {}", self.threads),
            ));
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(SimError::parameter(
                "dt",
                format!("must be a time > 0, got {}; 0.01 is the reference", self.dt),
            ));
        }
        // The elastic forces scale with the larger lambda, and so does the
        // stiffest mode an explicit step must resolve.
        let stiffness = 1f64
            .max(self.elasticity.lambda_a)
            .max(self.elasticity.lambda_p)
            .max(self.elasticity.line_tension.abs());
        let max_dt = MAX_STABLE_DT / stiffness;
        if self.dt > max_dt * (1.0 + 1e-12) {
            return Err(SimError::parameter(
                "dt",
                format!(
                    "must be at most {MAX_STABLE_DT} / max(1, lambda_a, lambda_p, |line_tension|) = {max_dt} (a longer explicit step turns cells inside out within a few steps), got {}; 0.01 is the reference at lambda = 1",
                    self.dt
                ),
            ));
        }
        Ok(())
    }

    /// The effects present in this job; absent ones are not in the step at all.
    pub fn effects(&self) -> Effects {
        let propulsion = self.v0 > 0.0;
        Effects {
            propulsion,
            rotation: propulsion && self.rotational_diffusion > 0.0,
            thermal: self.temperature > 0.0,
            line_tension: self.elasticity.line_tension != 0.0,
            t1: self.t1.threshold > 0.0,
        }
    }
}

/// Which terms a step contains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Effects {
    pub propulsion: bool,
    pub rotation: bool,
    pub thermal: bool,
    /// Folded into the target perimeters: costs nothing per step.
    pub line_tension: bool,
    pub t1: bool,
}

/// The longest edge a T1 may create.
pub const MAX_T1_NEW_LENGTH: f64 = 0.3;

/// The largest T1 threshold: its default new edge, 1.5 times it, is then
/// the longest allowed.
pub const MAX_T1_THRESHOLD: f64 = 0.2;

/// The longest stable time step at lambda_a = lambda_p = 1 (shorter in
/// proportion for stiffer cells): over p0 = 3.6 ... 4.2, v0 = 0 ... 1 and
/// four seeds at N = 64, no run failed at dt = 0.04, 5 of 60 did at 0.05 and
/// 15 of 60 at 0.06, each within its first steps. A line tension stiffens
/// the cells too: at dt = 0.04 it crushed 1 of 12 runs at 2 and 6 of 12 at
/// 5, at dt = 0.01 all 12 at 50 (none at 20), so it counts as a lambda
/// (conservatively).
pub const MAX_STABLE_DT: f64 = 0.04;

/// The largest self-propulsion speed: at v0 = 1.5 no run at p0 = 3.5 ... 3.8
/// was crushed (N = 64, t = 20, 6 seeds each), at v0 = 2 16 of 30 were; at
/// p0 >= 3.9 a crush can come from v0 = 1 (the hard-case grid: 3 of 6 at
/// p0 = 4, v0 = 1.5), and near both this and [`MAX_TEMPERATURE`] too (9 of
/// 12 at v0 = 1.5, T = 0.1; none at v0 = 1, T = 0.1).
pub const MAX_V0: f64 = 1.5;

/// The activity a job may ask for, per square root of the area modulus:
/// `v0 <= 0.7 sqrt(lambda_a)`. Beyond it the active push flattens a cell
/// into a sliver at its target perimeter, where only the area term resists
/// (a barrier of about `lambda_a A0^2`, crossed at a rate that grows with
/// `v0^2 / lambda_a`, as an effective temperature would), and crushes it
/// whatever the step; without T2s the run cannot go on. `avmfss study
/// stability` (N = 576 and 1024, t = 22, 16 seeds each, D_r = 1) found no
/// crush at or below it over p0 = 3.6 ... 4.5 at lambda = 1 (dt = 0.01 and
/// 0.04, Euler and Heun), and at lambda = 1/2 one of 32 at p0 = 4.2 just
/// above it (v0 = 0.5); above it, at v0 = 0.8 and lambda = 1, 2 and 3 of
/// 128 at p0 = 4.2 and 4.5, and at v0 = 1 up to 20 of 32. It is a rate, not
/// a wall: at the bound, p0 = 4, lambda = 1, about 0.15 crushes per million
/// cell-time units (7 in 6000 runs to t = 10 at N = 576 and 1024).
pub const MAX_V0_PER_ROOT_LAMBDA: f64 = 0.7;

/// The activity bound a job must keep ([`MAX_V0_PER_ROOT_LAMBDA`]); the
/// simulator itself runs beyond it, for the studies that map it.
pub fn validate_activity(dynamics: &Dynamics) -> Result<(), SimError> {
    let lambda_a = dynamics.elasticity.lambda_a;
    let bound = MAX_V0_PER_ROOT_LAMBDA * lambda_a.sqrt();
    if dynamics.v0 <= bound {
        return Ok(());
    }
    // Rounded up at the third decimal, so the value named is accepted.
    let needed = ((dynamics.v0 / MAX_V0_PER_ROOT_LAMBDA).powi(2) * 1000.0).ceil() / 1000.0;
    Err(SimError::parameter(
        "v0",
        format!(
            "must be at most {MAX_V0_PER_ROOT_LAMBDA} sqrt(lambda_a) = {bound:.3} at lambda_a = {lambda_a}, got {}: stronger activity crushes cells flat, whatever the time step (at v0 = 0.8, lambda_a = 1, 1 in 16 runs of N = 1024 for t = 22 at p0 = 4.2 and 4.5; this model has no T2s to remove them); lower v0, or raise lambda_a to at least {needed} (dt is then at most {MAX_STABLE_DT} / lambda_a)",
            dynamics.v0,
        ),
    ))
}

/// The largest temperature of the translational noise (measured as
/// [`MAX_V0`]: no crush at 0.1, 2 of 12 runs at 0.15).
pub const MAX_TEMPERATURE: f64 = 0.1;

/// Most substeps a step is split into (2, 4, ... up to this) when its move
/// would crush a cell. A collapse that 64 substeps cannot avoid is the
/// dynamics' own (a cell shrinking to a point, which needs a T2 this model
/// does not have), not the explicit step's.
pub const MAX_SUBSTEPS: u32 = 64;

/// Most threads one trajectory may use.
pub const MAX_THREADS: usize = 64;

/// Steps between two full invariant checks: a check costs about one force
/// evaluation, so this keeps it under 1% of the run.
pub const CHECK_INTERVAL: u64 = 200;

/// One trajectory: the state and its scratch.
#[derive(Clone)]
pub struct Simulation {
    /// Read through [`Simulation::mesh`]; changed only through
    /// [`Simulation::mesh_mut`], which tells the kernel its output is stale.
    mesh: Mesh,
    /// Unit polarity vectors `n_i = (cos theta_i, sin theta_i)`, one per cell
    /// (empty without propulsion).
    pub polarity: Vec<Vec2>,
    /// Changed only through [`Simulation::set_dynamics`].
    dynamics: Dynamics,
    pub noise: RandomStream,
    pub time: f64,
    pub steps: u64,
    pub t1_count: u64,
    /// Largest relative error of the area sum seen at the checks.
    pub area_sum_rel_error_max: f64,
    /// Steps whose move crushed a cell and were taken again in substeps.
    pub rescued_steps: u64,
    /// The most substeps one of them needed.
    pub substeps_max: u32,
    scratch: StepScratch,
}

/// `r <- r + dt F (+ kick)`, wrapped, from `from` into `to`: the Euler
/// step, and Heun's predictor. The positions the move started from stay in
/// `from`, so that a move that crushed a cell can be taken again.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn euler_move<const THERMAL: bool>(
    team: Team<'_>,
    from: &[Vec2],
    to: &mut [Vec2],
    forces: &[Vec2],
    kicks: &[Vec2],
    dt: f64,
    torus: &Torus,
) {
    team.for_chunks(to, |start, chunk| {
        for (k, p) in chunk.iter_mut().enumerate() {
            let v = start + k;
            let (r, f) = (from[v], forces[v]);
            let mut q = [r[0] + dt * f[0], r[1] + dt * f[1]];
            if THERMAL {
                q[0] += kicks[v][0];
                q[1] += kicks[v][1];
            }
            *p = torus.wrap_point(q);
        }
    });
}

/// The active force `(v0/3) sum n` of each vertex's three cells added to
/// `forces`.
#[inline(always)]
fn add_active(
    team: Team<'_>,
    forces: &mut [Vec2],
    vertex_cells: &[[u32; 3]],
    polarity: &[Vec2],
    active_scale: f64,
) {
    team.for_chunks(forces, |start, chunk| {
        for (f, cells) in chunk.iter_mut().zip(&vertex_cells[start..]) {
            let [n0, n1, n2] = cells.map(|c| polarity[c as usize]);
            f[0] += active_scale * (n0[0] + n1[0] + n2[0]);
            f[1] += active_scale * (n0[1] + n1[1] + n2[1]);
        }
    });
}

/// What Heun's corrector reads: the step's start, its first-stage drift
/// (elastic + active at the start), the elastic forces at the predicted
/// positions, and the frozen polarities.
struct HeunStage<'a> {
    start: &'a [Vec2],
    drift: &'a [Vec2],
    forces: &'a [Vec2],
    kicks: &'a [Vec2],
    vertex_cells: &'a [[u32; 3]],
    polarity: &'a [Vec2],
}

/// Heun's corrector into `positions`: `r + dt (F(r) + F(r~))/2 + dt
/// f_active + kick`. With `drift = F(r) + f_active` that is
/// `r + dt ((drift + F(r~))/2 + f_active/2)`.
#[inline(always)]
fn heun_correct<const PROP: bool, const THERMAL: bool>(
    team: Team<'_>,
    positions: &mut [Vec2],
    stage: &HeunStage<'_>,
    active_scale: f64,
    dt: f64,
    torus: &Torus,
) {
    team.for_chunks(positions, |first, chunk| {
        for (k, p) in chunk.iter_mut().enumerate() {
            let v = first + k;
            let r = stage.start[v];
            let d = stage.drift[v];
            let f = stage.forces[v];
            let mut vx = 0.5 * (d[0] + f[0]);
            let mut vy = 0.5 * (d[1] + f[1]);
            if PROP {
                let [n0, n1, n2] = stage.vertex_cells[v].map(|c| stage.polarity[c as usize]);
                vx += 0.5 * active_scale * (n0[0] + n1[0] + n2[0]);
                vy += 0.5 * active_scale * (n0[1] + n1[1] + n2[1]);
            }
            let mut q = [r[0] + dt * vx, r[1] + dt * vy];
            if THERMAL {
                q[0] += stage.kicks[v][0];
                q[1] += stage.kicks[v][1];
            }
            *p = torus.wrap_point(q);
        }
    });
}

impl StepScratch {
    fn new(dynamics: &Dynamics, mesh: &Mesh) -> Self {
        StepScratch {
            target_perimeter: dynamics.elasticity.effective_target_perimeters(mesh),
            ..StepScratch::default()
        }
    }

    /// The elastic forces of `mesh` into `forces` (no T1 search).
    fn elastic(
        &mut self,
        mesh: &Mesh,
        elasticity: &Elasticity,
        team: Team<'_>,
    ) -> Result<(), SimError> {
        elastic_forces_on(
            mesh,
            elasticity,
            &self.target_perimeter,
            &mut self.forces,
            &mut self.kernel,
            team,
        )
    }

    /// The elastic forces of `mesh` with the short edges of the T1 rule,
    /// as a step's first pass finds them, and the cells' shapes if asked.
    fn forces_and_short_edges(
        &mut self,
        mesh: &Mesh,
        dynamics: &Dynamics,
        team: Team<'_>,
        with_shapes: bool,
    ) -> Result<(), SimError> {
        self.forces.resize(mesh.vertex_count(), [0.0; 2]);
        elastic_forces_finding_short_edges(
            mesh,
            &dynamics.elasticity,
            &self.target_perimeter,
            &mut self.forces,
            &mut self.kernel,
            team,
            dynamics.t1.threshold,
            self.t1.short_edges(),
            with_shapes.then_some(&mut self.shapes),
        )
    }
}

/// Rotates each polarity of `from` by its angle in `angles` into `to`
/// (exact for additive noise). `libm`'s `sincos` (pure Rust: the same bits on every machine)
/// is a short polynomial itself for these small angles; a Taylor series in
/// its place measured no faster, the Gaussian draw being most of the cost.
fn rotate_all(from: &[Vec2], to: &mut [Vec2], angles: &[f64]) {
    for ((n, &a), out) in from.iter().zip(angles).zip(to) {
        let (sin, cos) = libm::sincos(a);
        *out = [cos * n[0] - sin * n[1], sin * n[0] + cos * n[1]];
    }
}

/// Uniformly random unit polarities.
fn random_polarities(n_cells: usize, noise: &mut RandomStream) -> Vec<Vec2> {
    (0..n_cells)
        .map(|_| {
            let (s, c) = libm::sincos(2.0 * std::f64::consts::PI * noise.uniform());
            [c, s]
        })
        .collect()
}

/// Buffers that each step overwrites.
#[derive(Clone, Default)]
struct StepScratch {
    target_perimeter: Vec<f64>,
    forces: Vec<Vec2>,
    /// The positions at the start of the last move (the mesh's own are
    /// written from them): Heun's `r`, and what a move that crushed a cell
    /// is taken again from.
    before: Vec<Vec2>,
    /// The polarities at the start of the last step, frozen over its move.
    polarity_before: Vec<Vec2>,
    /// Heun: the first-stage drift.
    drift: Vec<Vec2>,
    /// Thermal displacements of this step (Heun uses them in both stages),
    /// and of the step before it.
    kicks: Vec<Vec2>,
    kicks_before: Vec<Vec2>,
    /// The polarities' rotation angles of this step.
    turns: Vec<f64>,
    kernel: ForceScratch,
    t1: T1Scratch,
    /// The cells' shapes of the last [`Simulation::cell_shapes`].
    shapes: Vec<CellShape>,
    /// Whether the kernel's output (forces, short edges, shapes) is of the
    /// state now: left by the last step or sample, and dropped by any
    /// change the forces depend on (`mesh_mut`, `set_dynamics`).
    ready: bool,
    /// Whether the mesh was handed out to change since the target
    /// perimeters (which follow its target areas) were computed.
    perimeters_stale: bool,
}

/// A trajectory's whole state but its dynamics (which the job's spec
/// gives): what a checkpoint keeps. Every number round-trips exactly.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct SimState {
    pub mesh: Mesh,
    pub polarity: Vec<Vec2>,
    pub noise: RandomStream,
    pub time: f64,
    pub steps: u64,
    pub t1_count: u64,
    pub area_sum_rel_error_max: f64,
    /// Absent from the checkpoints of releases without substeps: none.
    #[serde(default)]
    pub rescued_steps: u64,
    #[serde(default)]
    pub substeps_max: u32,
}

impl Simulation {
    /// The state to continue from ([`Simulation::resume`]).
    pub fn state(&self) -> SimState {
        SimState {
            mesh: self.mesh.clone(),
            polarity: self.polarity.clone(),
            noise: self.noise.clone(),
            time: self.time,
            steps: self.steps,
            t1_count: self.t1_count,
            area_sum_rel_error_max: self.area_sum_rel_error_max,
            rescued_steps: self.rescued_steps,
            substeps_max: self.substeps_max,
        }
    }

    /// Continues from `state` under `dynamics`: the steps that follow are
    /// bitwise those the trajectory would have taken (the scratch space is
    /// rebuilt; it carries nothing from one step to the next but the
    /// kernel's copy of the topology, whose numbering changes no number).
    ///
    /// A state from outside (a file, a pilot) is checked whole first: its
    /// arrays agree in length, every index is in range, and the mesh's
    /// invariants hold; a bad one is an error, never a panic later.
    pub fn resume(mut state: SimState, dynamics: Dynamics) -> Result<Self, SimError> {
        dynamics.validate()?;
        let bad = |what: String| SimError::parameter("checkpoint", what);
        let m = &state.mesh;
        let (cells, vertices) = (m.cells.len(), m.positions.len());
        let side = m.torus.side();
        if !(side.is_finite() && side > 0.0) {
            return Err(bad(format!("its box side is {side}")));
        }
        if m.vertex_cells.len() != vertices
            || m.cell_type.len() != cells
            || m.target_area.len() != cells
            || m.target_perimeter.len() != cells
            || !(state.polarity.is_empty() || state.polarity.len() == cells)
        {
            return Err(bad(
                "its per-cell and per-vertex arrays differ in length".into()
            ));
        }
        if m.cells.iter().flatten().any(|&v| v as usize >= vertices)
            || m.vertex_cells
                .iter()
                .flatten()
                .any(|&c| c as usize >= cells)
        {
            return Err(bad("it names a vertex or a cell that does not exist".into()));
        }
        // The half side is derived, not trusted.
        state.mesh.torus = crate::geometry::Torus::new(side);
        state.mesh.check_invariants(state.time, state.steps)?;
        if dynamics.effects().propulsion == state.polarity.is_empty() {
            return Err(SimError::parameter(
                "v0",
                "the checkpoint's polarities do not match the dynamics' propulsion",
            ));
        }
        let scratch = StepScratch::new(&dynamics, &state.mesh);
        Ok(Simulation {
            mesh: state.mesh,
            polarity: state.polarity,
            dynamics,
            noise: state.noise,
            time: state.time,
            steps: state.steps,
            t1_count: state.t1_count,
            area_sum_rel_error_max: state.area_sum_rel_error_max,
            rescued_steps: state.rescued_steps,
            substeps_max: state.substeps_max,
            scratch,
        })
    }

    /// Starts a trajectory on `mesh`; polarities are drawn from `noise` when
    /// the job has propulsion.
    pub fn new(mesh: Mesh, dynamics: Dynamics, mut noise: RandomStream) -> Result<Self, SimError> {
        dynamics.validate()?;
        let polarity = if dynamics.effects().propulsion {
            random_polarities(mesh.cell_count(), &mut noise)
        } else {
            Vec::new()
        };
        let scratch = StepScratch::new(&dynamics, &mesh);
        Ok(Simulation {
            mesh,
            polarity,
            dynamics,
            noise,
            time: 0.0,
            steps: 0,
            t1_count: 0,
            area_sum_rel_error_max: 0.0,
            rescued_steps: 0,
            substeps_max: 0,
            scratch,
        })
    }

    /// Switches to other dynamics from the current state (used by the
    /// benchmark's ablation and by staged runs); polarities are drawn if the
    /// new dynamics needs them and the old one had none.
    pub fn set_dynamics(&mut self, dynamics: Dynamics) -> Result<(), SimError> {
        dynamics.validate()?;
        if dynamics.effects().propulsion && self.polarity.is_empty() {
            self.polarity = random_polarities(self.mesh.cell_count(), &mut self.noise);
        }
        self.scratch.target_perimeter = dynamics.elasticity.effective_target_perimeters(&self.mesh);
        self.scratch.ready = false;
        self.scratch.perimeters_stale = false;
        self.dynamics = dynamics;
        Ok(())
    }

    /// The mesh now.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// The mesh, to change (positions, target areas, the box): the
    /// kernel's output of the last sample is dropped, and the target
    /// perimeters follow the target areas at the next step.
    pub fn mesh_mut(&mut self) -> &mut Mesh {
        self.scratch.ready = false;
        self.scratch.perimeters_stale = true;
        &mut self.mesh
    }

    /// The mesh, the simulation done with.
    pub fn into_mesh(self) -> Mesh {
        self.mesh
    }

    /// The dynamics it runs (changed by [`Simulation::set_dynamics`]).
    pub fn dynamics(&self) -> &Dynamics {
        &self.dynamics
    }

    /// The target perimeters again, if the mesh was changed by hand.
    fn refresh_perimeters(&mut self) {
        if self.scratch.perimeters_stale {
            self.scratch.target_perimeter = self
                .dynamics
                .elasticity
                .effective_target_perimeters(&self.mesh);
            self.scratch.perimeters_stale = false;
        }
    }

    /// Runs for `duration` time units (rounded to whole steps), checking the
    /// invariants every [`CHECK_INTERVAL`] steps and at the end.
    pub fn advance(&mut self, duration: f64) -> Result<(), SimError> {
        let steps = (duration / self.dynamics.dt).round() as u64;
        self.run_steps(steps)?;
        self.check()
    }

    /// Runs `steps` steps, checking the invariants whenever the step count
    /// passes a multiple of [`CHECK_INTERVAL`] (not at the end: a caller
    /// that runs many short stretches, such as the sampler, would otherwise
    /// pay a check for each; [`Simulation::advance`] and the job runner check
    /// at the end).
    pub fn run_steps(&mut self, steps: u64) -> Result<(), SimError> {
        let mut left = steps;
        while left > 0 {
            let chunk = left.min(CHECK_INTERVAL - self.steps % CHECK_INTERVAL);
            self.run_unchecked(chunk)?;
            left -= chunk;
            if self.steps.is_multiple_of(CHECK_INTERVAL) {
                self.check()?;
            }
        }
        Ok(())
    }

    /// Every cell's area, perimeter and centroid now, with the mesh they
    /// are of. They come from the force kernel's own cell pass, run here
    /// for the next step (which then skips it): a sample costs the
    /// centroid sums, not a pass of its own. Asked again before a step (or
    /// any change the forces depend on), they are the same ones, not
    /// measured again.
    pub fn cell_shapes(&mut self) -> Result<(&Mesh, &[CellShape]), SimError> {
        if self.scratch.ready {
            return Ok((&self.mesh, &self.scratch.shapes));
        }
        self.refresh_perimeters();
        let (mesh, dynamics, s) = (&self.mesh, &self.dynamics, &mut self.scratch);
        Team::with(dynamics.threads, |team| {
            s.forces_and_short_edges(mesh, dynamics, team, true)
        })
        .map_err(|e| e.at(self.time, self.steps))?;
        self.scratch.ready = true;
        Ok((&self.mesh, &self.scratch.shapes))
    }

    /// Checks all invariants now.
    pub fn check(&mut self) -> Result<(), SimError> {
        let rel = self.mesh.check_invariants(self.time, self.steps)?;
        if let Some(c) = self
            .polarity
            .iter()
            .position(|n| !(n[0].is_finite() && n[1].is_finite()))
        {
            return Err(SimError::Invariant {
                invariant: Invariant::Finite,
                time: self.time,
                step: self.steps,
                cell: Some(c),
                detail: "its polarity is not finite".into(),
            });
        }
        self.area_sum_rel_error_max = self.area_sum_rel_error_max.max(rel);
        Ok(())
    }

    /// Runs `steps` steps with no invariant check, on a team of the job's
    /// threads; dispatches once to the step compiled for this job's effects
    /// and integrator.
    fn run_unchecked(&mut self, steps: u64) -> Result<(), SimError> {
        Team::with(self.dynamics.threads, |team| self.run_on(steps, team))
    }

    fn run_on(&mut self, steps: u64, team: Team<'_>) -> Result<(), SimError> {
        let e = self.dynamics.effects();
        let heun = self.dynamics.integrator == Integrator::Heun;
        match (e.propulsion, e.rotation, e.thermal, heun) {
            (false, _, false, false) => self.steps_with::<false, false, false, false>(steps, team),
            (false, _, true, false) => self.steps_with::<false, false, true, false>(steps, team),
            (true, false, false, false) => {
                self.steps_with::<true, false, false, false>(steps, team)
            }
            (true, false, true, false) => self.steps_with::<true, false, true, false>(steps, team),
            (true, true, false, false) => self.steps_with::<true, true, false, false>(steps, team),
            (true, true, true, false) => self.steps_with::<true, true, true, false>(steps, team),
            (false, _, false, true) => self.steps_with::<false, false, false, true>(steps, team),
            (false, _, true, true) => self.steps_with::<false, false, true, true>(steps, team),
            (true, false, false, true) => self.steps_with::<true, false, false, true>(steps, team),
            (true, false, true, true) => self.steps_with::<true, false, true, true>(steps, team),
            (true, true, false, true) => self.steps_with::<true, true, false, true>(steps, team),
            (true, true, true, true) => self.steps_with::<true, true, true, true>(steps, team),
        }
    }

    fn steps_with<const PROP: bool, const ROT: bool, const THERMAL: bool, const HEUN: bool>(
        &mut self,
        steps: u64,
        team: Team<'_>,
    ) -> Result<(), SimError> {
        if steps == 0 {
            return Ok(());
        }
        // The kernel's output of a sample, if it is of this very state.
        self.refresh_perimeters();
        let mut ready = std::mem::take(&mut self.scratch.ready);
        let n_vertices = self.mesh.vertex_count();
        let s = &mut self.scratch;
        s.forces.resize(n_vertices, [0.0; 2]);
        s.before.resize(n_vertices, [0.0; 2]);
        if HEUN {
            s.drift.resize(n_vertices, [0.0; 2]);
        }
        if THERMAL {
            s.kicks.resize(n_vertices, [0.0; 2]);
            s.kicks_before.resize(n_vertices, [0.0; 2]);
        }
        if ROT {
            s.polarity_before.resize(self.polarity.len(), [0.0; 2]);
        }
        let dt = self.dynamics.dt;
        let active_scale = self.dynamics.v0 / 3.0;
        let kick_scale = (2.0 * self.dynamics.temperature * dt).sqrt();
        let turn_scale = (2.0 * self.dynamics.rotational_diffusion * dt).sqrt();
        let t1_threshold = self.dynamics.t1.threshold;
        // The stream before this step's draws: a step whose kernel finds
        // the last move crushed a cell draws again after that move is
        // taken in substeps, and so draws the same numbers.
        let mut noise_before = self.noise.clone();
        // Whether the last move of this loop is yet to be checked by a
        // kernel (which checks every cell's area).
        let mut unchecked_move = false;
        let mut done = 0;
        while done < steps {
            // The kernel also finds the short edges; in the rare step that
            // has a T1, the forces are computed again on the new topology.
            // The result is as if T1s were applied first, then forces taken.
            // The step's noise (kicks, then turns: the stream's order) is
            // drawn beside the kernel's first pass, on another thread if
            // the team has one; nothing before its use reads it.
            if THERMAL {
                std::mem::swap(&mut s.kicks, &mut s.kicks_before);
            }
            noise_before.clone_from(&self.noise);
            let (noise, kicks, turns) = (&mut self.noise, &mut s.kicks, &mut s.turns);
            let n_cells = self.polarity.len();
            let mut draw = move || {
                if THERMAL {
                    for k in kicks.iter_mut() {
                        *k = [kick_scale * noise.normal(), kick_scale * noise.normal()];
                    }
                }
                if ROT {
                    turns.clear();
                    turns.extend((0..n_cells).map(|_| turn_scale * noise.normal()));
                }
            };
            if ready {
                // The kernel ran at these very positions for a sample, at
                // the end of the last call, or after substeps.
                ready = false;
                draw();
            } else {
                let found = team.beside(draw, || {
                    elastic_forces_finding_short_edges(
                        &self.mesh,
                        &self.dynamics.elasticity,
                        &s.target_perimeter,
                        &mut s.forces,
                        &mut s.kernel,
                        team,
                        t1_threshold,
                        s.t1.short_edges(),
                        None,
                    )
                });
                match found {
                    Err(e) if unchecked_move && e.is_crushed() => {
                        // The last step's move crushed a cell: its draws
                        // are put back, it is taken again in substeps from
                        // its start, and this step begins anew.
                        self.noise.clone_from(&noise_before);
                        if THERMAL {
                            std::mem::swap(&mut s.kicks, &mut s.kicks_before);
                        }
                        let last = self.steps - 1;
                        rescue_last::<PROP, ROT, THERMAL, HEUN>(
                            Rescued {
                                mesh: &mut self.mesh,
                                dynamics: &self.dynamics,
                                t1_count: &mut self.t1_count,
                                time: last as f64 * dt,
                                step: last,
                            },
                            s,
                            &self.polarity,
                            team,
                            &mut self.rescued_steps,
                            &mut self.substeps_max,
                        )?;
                        (unchecked_move, ready) = (false, true);
                        continue;
                    }
                    other => other.map_err(|e| e.at(self.time, self.steps))?,
                }
            }
            if s.t1.found_any() {
                let outcome = apply_t1s_to_found(
                    &mut self.mesh,
                    &self.dynamics.t1,
                    &mut s.t1,
                    self.time,
                    self.steps,
                )?;
                self.t1_count += outcome.performed;
                if outcome.performed > 0 {
                    s.kernel
                        .cells_changed(
                            &self.mesh,
                            &self.dynamics.elasticity,
                            &s.target_perimeter,
                            &mut s.forces,
                            s.t1.changed_cells(),
                            team,
                        )
                        .map_err(|e| e.at(self.time, self.steps))?;
                }
            }
            if PROP {
                // The active force enters both Heun stages alike (polarities
                // frozen over the step), so it is added to the first-stage force.
                add_active(
                    team,
                    &mut s.forces,
                    &self.mesh.vertex_cells,
                    &self.polarity,
                    active_scale,
                );
            }
            let torus = self.mesh.torus;
            if HEUN {
                // Predictor: an Euler step; the drift (elastic + active) is kept.
                s.drift.copy_from_slice(&s.forces);
            }
            std::mem::swap(&mut self.mesh.positions, &mut s.before);
            euler_move::<THERMAL>(
                team,
                &s.before,
                &mut self.mesh.positions,
                &s.forces,
                &s.kicks,
                dt,
                &torus,
            );
            unchecked_move = true;
            if HEUN {
                match s.elastic(&self.mesh, &self.dynamics.elasticity, team) {
                    Err(e) if e.is_crushed() => {
                        // The predictor crushed a cell: this step is taken
                        // in substeps.
                        let k = substeps::<PROP, THERMAL, HEUN>(
                            Rescued {
                                mesh: &mut self.mesh,
                                dynamics: &self.dynamics,
                                t1_count: &mut self.t1_count,
                                time: self.time,
                                step: self.steps,
                            },
                            s,
                            &self.polarity,
                            team,
                        )
                        .map_err(|e| e.at(self.time, self.steps).in_heun_predictor())?;
                        self.rescued_steps += 1;
                        self.substeps_max = self.substeps_max.max(k);
                        (unchecked_move, ready) = (false, true);
                    }
                    other => {
                        other.map_err(|e| e.at(self.time, self.steps).in_heun_predictor())?;
                        let stage = HeunStage {
                            start: &s.before,
                            drift: &s.drift,
                            forces: &s.forces,
                            kicks: &s.kicks,
                            vertex_cells: &self.mesh.vertex_cells,
                            polarity: &self.polarity,
                        };
                        heun_correct::<PROP, THERMAL>(
                            team,
                            &mut self.mesh.positions,
                            &stage,
                            active_scale,
                            dt,
                            &torus,
                        );
                    }
                }
            }
            if ROT {
                // Exact for additive noise: rotate each polarity by its
                // angle increment, the angles drawn in one batch above.
                std::mem::swap(&mut self.polarity, &mut s.polarity_before);
                let (from, turns) = (&s.polarity_before, &s.turns);
                team.for_chunks(&mut self.polarity, |start, chunk| {
                    rotate_all(&from[start..], chunk, &turns[start..])
                });
            }
            self.steps += 1;
            done += 1;
            // Counting steps, not summing dt, keeps the clock free of round-off drift.
            self.time = self.steps as f64 * dt;
        }
        // The kernel the next step (or a sample) would run, run now: it
        // checks the last move, and its forces, short edges and shapes
        // are that step's, so nothing is computed twice.
        loop {
            match s.forces_and_short_edges(&self.mesh, &self.dynamics, team, true) {
                Err(e) if unchecked_move && e.is_crushed() => {
                    let last = self.steps - 1;
                    rescue_last::<PROP, ROT, THERMAL, HEUN>(
                        Rescued {
                            mesh: &mut self.mesh,
                            dynamics: &self.dynamics,
                            t1_count: &mut self.t1_count,
                            time: last as f64 * dt,
                            step: last,
                        },
                        s,
                        &self.polarity,
                        team,
                        &mut self.rescued_steps,
                        &mut self.substeps_max,
                    )?;
                    unchecked_move = false;
                }
                other => {
                    other.map_err(|e| e.at(self.time, self.steps))?;
                    break;
                }
            }
        }
        self.scratch.ready = true;
        Ok(())
    }
}

/// [`substeps`] for the last step taken, whose polarities at its start are
/// `s.polarity_before` once it has rotated them (`polarity` is the
/// polarities now), counted in `rescued_steps` and `substeps_max`; an error
/// is placed at that step.
fn rescue_last<const PROP: bool, const ROT: bool, const THERMAL: bool, const HEUN: bool>(
    sim: Rescued<'_>,
    s: &mut StepScratch,
    polarity: &[Vec2],
    team: Team<'_>,
    rescued_steps: &mut u64,
    substeps_max: &mut u32,
) -> Result<(), SimError> {
    let (time, step) = (sim.time, sim.step);
    let k = if ROT {
        let frozen = std::mem::take(&mut s.polarity_before);
        let k = substeps::<PROP, THERMAL, HEUN>(sim, s, &frozen, team);
        s.polarity_before = frozen;
        k
    } else {
        substeps::<PROP, THERMAL, HEUN>(sim, s, polarity, team)
    }
    .map_err(|e| e.at(time, step))?;
    *rescued_steps += 1;
    *substeps_max = (*substeps_max).max(k);
    Ok(())
}

/// What a step taken again in substeps changes of its trajectory, and the
/// step's clock (for its errors).
struct Rescued<'a> {
    mesh: &'a mut Mesh,
    dynamics: &'a Dynamics,
    t1_count: &'a mut u64,
    time: f64,
    step: u64,
}

/// Takes the move of the step that starts at `s.before` (after its T1s,
/// with the polarities `polarity` frozen over it and its kicks `s.kicks`)
/// again as `k = 2, 4, ...` steps of `dt / k`, each with its own T1 search
/// (an edge that shrinks through zero within the step must flip, not
/// cross), until none crushes a cell; returns `k`. An attempt that fails
/// leaves nothing: the mesh and the kernel's topology are put back. The
/// step's thermal kick is split evenly over its substeps, so the step's
/// displacement has the distribution it had and no number is drawn: the
/// stream, and so every later step's noise, stays the one the seed gives.
/// The last substep's positions are checked by the kernel the next step
/// runs, whose forces and short edges it leaves in `s`.
fn substeps<const PROP: bool, const THERMAL: bool, const HEUN: bool>(
    mut sim: Rescued<'_>,
    s: &mut StepScratch,
    polarity: &[Vec2],
    team: Team<'_>,
) -> Result<u32, SimError> {
    sim.mesh.positions.copy_from_slice(&s.before);
    let (mesh0, kernel0) = (sim.mesh.clone(), s.kernel.clone());
    let mut k = 2;
    loop {
        match substep_attempt::<PROP, THERMAL, HEUN>(&mut sim, s, polarity, team, k) {
            Ok(t1s) => {
                *sim.t1_count += t1s;
                return Ok(k);
            }
            Err(e) if e.is_crushed() => {
                sim.mesh.clone_from(&mesh0);
                s.kernel.clone_from(&kernel0);
                if k >= MAX_SUBSTEPS {
                    return Err(e.not_saved_by_substeps());
                }
                k *= 2;
            }
            Err(e) => return Err(e),
        }
    }
}

/// One attempt of [`substeps`] with `k` substeps; returns its T1 count.
fn substep_attempt<const PROP: bool, const THERMAL: bool, const HEUN: bool>(
    sim: &mut Rescued<'_>,
    s: &mut StepScratch,
    polarity: &[Vec2],
    team: Team<'_>,
    k: u32,
) -> Result<u64, SimError> {
    let (mesh, dynamics) = (&mut *sim.mesh, sim.dynamics);
    let h = dynamics.dt / k as f64;
    let active_scale = dynamics.v0 / 3.0;
    let torus = mesh.torus;
    let kicks: Vec<Vec2> = if THERMAL {
        s.kicks
            .iter()
            .map(|q| [q[0] / k as f64, q[1] / k as f64])
            .collect()
    } else {
        Vec::new()
    };
    let mut start = mesh.positions.clone();
    let mut t1s = 0;
    for j in 0..k {
        // The first substep starts where the step did, after its T1s.
        if j > 0 {
            s.forces_and_short_edges(mesh, dynamics, team, false)?;
            if s.t1.found_any() {
                let outcome =
                    apply_t1s_to_found(mesh, &dynamics.t1, &mut s.t1, sim.time, sim.step)?;
                t1s += outcome.performed;
                if outcome.performed > 0 {
                    s.kernel.cells_changed(
                        mesh,
                        &dynamics.elasticity,
                        &s.target_perimeter,
                        &mut s.forces,
                        s.t1.changed_cells(),
                        team,
                    )?;
                }
            }
        } else {
            s.elastic(mesh, &dynamics.elasticity, team)?;
        }
        if PROP {
            add_active(
                team,
                &mut s.forces,
                &mesh.vertex_cells,
                polarity,
                active_scale,
            );
        }
        start.copy_from_slice(&mesh.positions);
        euler_move::<THERMAL>(
            team,
            &start,
            &mut mesh.positions,
            &s.forces,
            &kicks,
            h,
            &torus,
        );
        if HEUN {
            s.drift.copy_from_slice(&s.forces);
            s.elastic(mesh, &dynamics.elasticity, team)?;
            let stage = HeunStage {
                start: &start,
                drift: &s.drift,
                forces: &s.forces,
                kicks: &kicks,
                vertex_cells: &mesh.vertex_cells,
                polarity,
            };
            heun_correct::<PROP, THERMAL>(
                team,
                &mut mesh.positions,
                &stage,
                active_scale,
                h,
                &torus,
            );
        }
    }
    s.forces_and_short_edges(mesh, dynamics, team, true)?;
    Ok(t1s)
}
