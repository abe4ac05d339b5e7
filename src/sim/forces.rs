//! Energy and analytic elastic forces (physics.md §1).
//!
//! ```text
//! H = sum_i [ lambda_A (a_i - a0_i)^2 + lambda_P (p_i - p0_i)^2 ] + Lambda * sum_edges l_e
//! ```
//!
//! The line tension `Lambda` (zero unless a job asks for it) is the same as
//! `Lambda / 2` times each cell's perimeter, since every edge borders two
//! cells; and `lambda_P (p - p0)^2 + (Lambda/2) p` differs from
//! `lambda_P (p - p0 + Lambda/(4 lambda_P))^2` only by a constant. So the
//! forces with line tension are exactly those of a shifted target perimeter:
//! the kernel takes the effective targets, and a line tension costs nothing
//! per step.

use super::error::{Invariant, SimError};
use super::geometry::{Torus, Vec2};
use super::mesh::Mesh;

/// The elastic moduli and the optional line tension.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Elasticity {
    /// `lambda_A`, the area modulus (default 1).
    pub lambda_a: f64,
    /// `lambda_P`, the perimeter modulus (default 1).
    pub lambda_p: f64,
    /// `Lambda`, the tension of every edge (default 0: absent).
    pub line_tension: f64,
}

impl Default for Elasticity {
    fn default() -> Self {
        Elasticity {
            lambda_a: 1.0,
            lambda_p: 1.0,
            line_tension: 0.0,
        }
    }
}

impl Elasticity {
    /// The target perimeters that give the forces of `H` including the line
    /// tension (see the module comment). Needs `lambda_p > 0` when
    /// `line_tension != 0`, which parameter validation ensures.
    pub fn effective_target_perimeters(&self, mesh: &Mesh) -> Vec<f64> {
        let shift = if self.line_tension == 0.0 {
            0.0
        } else {
            self.line_tension / (4.0 * self.lambda_p)
        };
        mesh.target_perimeter.iter().map(|p| p - shift).collect()
    }
}

/// The total energy `H` of the mesh.
pub fn energy(mesh: &Mesh, elasticity: &Elasticity, local: &mut Vec<Vec2>) -> f64 {
    let mut total = 0.0;
    for c in 0..mesh.cell_count() {
        let (area, perimeter, _) = mesh.cell_geometry(c, local);
        let da = area - mesh.target_area[c];
        let dp = perimeter - mesh.target_perimeter[c];
        total += elasticity.lambda_a * da * da
            + elasticity.lambda_p * dp * dp
            + 0.5 * elasticity.line_tension * perimeter;
    }
    total
}

/// Writes `F_j = -dH/dr_j` into `forces` (one entry per vertex).
///
/// For cell `i` with counter-clockwise vertices `r_k` and unit edge vectors
/// `e_k = (r_{k+1} - r_k) / |r_{k+1} - r_k|`:
///
/// ```text
/// dA/dr_k = 1/2 (y_{k+1} - y_{k-1}, x_{k-1} - x_{k+1})
/// dP/dr_k = e_{k-1} - e_k
/// ```
///
/// `target_perimeter` is the effective one from
/// [`Elasticity::effective_target_perimeters`]. `scratch` keeps the mesh's
/// topology between calls: after changing the topology (a T1), call
/// [`ForceScratch::topology_changed`].
pub fn elastic_forces(
    mesh: &Mesh,
    elasticity: &Elasticity,
    target_perimeter: &[f64],
    forces: &mut [Vec2],
    scratch: &mut ForceScratch,
) {
    elastic_forces_finding_short_edges(
        mesh,
        elasticity,
        target_perimeter,
        forces,
        scratch,
        0.0,
        &mut Vec::new(),
    )
    .expect("a mesh that passed its invariant check has a topology");
}

/// [`elastic_forces`], and on the way every edge shorter than `threshold`
/// pushed to `short_edges` as `(a, b, cell)` with `b` after `a` in `cell` and
/// `a < b` (each edge once, in the order of the cells). The kernel measures
/// every edge anyway, so the T1 search costs one comparison per edge here
/// instead of a pass of its own.
///
/// The kernel runs in three passes over flat arrays (a CSR copy of the
/// topology, rebuilt only when it changes): each edge's vector, length and
/// unit vector, once for the two cells it borders; each cell's area,
/// perimeter and the force it puts on each of its corners (one entry per
/// half-edge); each vertex's force, the sum of its three corners in cell
/// order. The sums are those of a loop over cells that scatters into the
/// vertices, term by term, so the forces are bitwise those of that loop;
/// and each pass is a map over independent items, so splitting a pass
/// into chunks for threads changes no bit.
pub fn elastic_forces_finding_short_edges(
    mesh: &Mesh,
    elasticity: &Elasticity,
    target_perimeter: &[f64],
    forces: &mut [Vec2],
    scratch: &mut ForceScratch,
    threshold: f64,
    short_edges: &mut Vec<(u32, u32, u32)>,
) -> Result<(), SimError> {
    short_edges.clear();
    if scratch.topology.is_none() {
        scratch.topology = Some(Topology::of(mesh)?);
    }
    let t = scratch.topology.as_ref().expect("built above");
    let edges = t.ends.len();
    let halves = t.from.len();
    scratch.edge.resize(edges, EdgeGeometry::default());
    scratch.corner.resize(halves, [0.0; 2]);
    let torus = mesh.torus;
    edge_pass(t, &mesh.positions, &torus, &mut scratch.edge, 0);
    if threshold > 0.0 {
        for (e, g) in scratch.edge.iter().enumerate() {
            if g.len < threshold {
                let [a, b] = t.ends[e];
                short_edges.push((a, b, t.edge_cell[e]));
            }
        }
    }
    let coefs = Coefficients {
        two_la: 2.0 * elasticity.lambda_a,
        two_lp: 2.0 * elasticity.lambda_p,
        target_area: &mesh.target_area,
        target_perimeter,
    };
    cell_pass(
        t,
        &scratch.edge,
        &coefs,
        &mut scratch.corner,
        0..mesh.cell_count(),
    );
    vertex_pass(t, &scratch.corner, forces, 0);
    Ok(())
}

/// The mesh's topology as flat arrays. Half-edges are numbered cell by
/// cell: cell `c`'s are `first[c]..first[c + 1]`, half-edge `h` running
/// from vertex `from[h]` to the next corner of its cell. Edge `e` joins
/// `ends[e] = [a, b]` with `a < b`; it runs `a -> b` in cell
/// `edge_cell[e]`, and half-edge `h` is `sign[h]` (+1 or -1) times it.
#[derive(Clone, Debug, Default)]
pub struct Topology {
    first: Vec<u32>,
    from: Vec<u32>,
    edge: Vec<u32>,
    sign: Vec<f64>,
    ends: Vec<[u32; 2]>,
    edge_cell: Vec<u32>,
    /// Each vertex's three half-edges (those leaving it), ascending: in
    /// the order of their cells.
    corners: Vec<[u32; 3]>,
}

impl Topology {
    /// The topology of `mesh`; an error if a vertex is not in exactly three
    /// cells or an edge has no twin (a broken mesh).
    pub fn of(mesh: &Mesh) -> Result<Topology, SimError> {
        let broken = |detail: String| SimError::Invariant {
            invariant: Invariant::VertexDegree,
            time: 0.0,
            step: 0,
            cell: None,
            detail,
        };
        let cells = mesh.cell_count();
        let vertices = mesh.vertex_count();
        let mut t = Topology {
            first: Vec::with_capacity(cells + 1),
            corners: vec![[u32::MAX; 3]; vertices],
            ..Topology::default()
        };
        let mut to = Vec::new();
        let mut filled = vec![0u8; vertices];
        for vs in &mesh.cells {
            t.first.push(t.from.len() as u32);
            for (k, &v) in vs.iter().enumerate() {
                let h = t.from.len() as u32;
                t.from.push(v);
                to.push(vs[if k + 1 == vs.len() { 0 } else { k + 1 }]);
                let slot = &mut filled[v as usize];
                if *slot == 3 {
                    return Err(broken(format!(
                        "vertex {v} is a corner of more than three cells"
                    )));
                }
                t.corners[v as usize][*slot as usize] = h;
                *slot += 1;
            }
        }
        t.first.push(t.from.len() as u32);
        if let Some(v) = filled.iter().position(|&k| k != 3) {
            return Err(broken(format!(
                "vertex {v} is a corner of {} cells, not three",
                filled[v]
            )));
        }
        let halves = t.from.len();
        t.edge = vec![u32::MAX; halves];
        t.sign = vec![1.0; halves];
        // Edges in the order their a -> b half-edges come: the order in
        // which a loop over the cells meets them.
        let mut cell = 0;
        for (h, (&a, &b)) in t.from.iter().zip(&to).enumerate() {
            while t.first[cell + 1] as usize <= h {
                cell += 1;
            }
            if a < b {
                t.edge[h] = t.ends.len() as u32;
                t.ends.push([a, b]);
                t.edge_cell.push(cell as u32);
            }
        }
        for h in 0..halves {
            let (a, b) = (t.from[h], to[h]);
            if a > b {
                let twin = t.corners[b as usize]
                    .iter()
                    .copied()
                    .find(|&g| to[g as usize] == a)
                    .ok_or_else(|| broken(format!("the edge {a}-{b} borders one cell only")))?;
                t.edge[h] = t.edge[twin as usize];
                t.sign[h] = -1.0;
            }
        }
        Ok(t)
    }
}

/// One edge this step: its vector `a -> b`, its length and unit vector.
#[derive(Clone, Copy, Debug, Default)]
struct EdgeGeometry {
    d: Vec2,
    len: f64,
    unit: Vec2,
}

/// The per-cell constants of the cell pass.
struct Coefficients<'a> {
    two_la: f64,
    two_lp: f64,
    target_area: &'a [f64],
    target_perimeter: &'a [f64],
}

/// Pass 1, for the edges from `start` on (as many as `out` holds). Two
/// edges at a time, so that their square roots and divisions pair into
/// one SSE2 instruction each (`sqrtpd`, `divpd`).
fn edge_pass(
    t: &Topology,
    positions: &[Vec2],
    torus: &Torus,
    out: &mut [EdgeGeometry],
    start: usize,
) {
    let ends = &t.ends[start..start + out.len()];
    let mut pairs = out.chunks_exact_mut(2);
    let mut ends2 = ends.chunks_exact(2);
    for (g, e) in (&mut pairs).zip(&mut ends2) {
        let d0 = torus.delta(positions[e[0][0] as usize], positions[e[0][1] as usize]);
        let d1 = torus.delta(positions[e[1][0] as usize], positions[e[1][1] as usize]);
        let (len, inv) =
            lengths_and_inverses([d0[0] * d0[0] + d0[1] * d0[1], d1[0] * d1[0] + d1[1] * d1[1]]);
        g[0] = EdgeGeometry {
            d: d0,
            len: len[0],
            unit: [d0[0] * inv[0], d0[1] * inv[0]],
        };
        g[1] = EdgeGeometry {
            d: d1,
            len: len[1],
            unit: [d1[0] * inv[1], d1[1] * inv[1]],
        };
    }
    for (g, &[a, b]) in pairs.into_remainder().iter_mut().zip(ends2.remainder()) {
        let d = torus.delta(positions[a as usize], positions[b as usize]);
        let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let inv = 1.0 / len;
        *g = EdgeGeometry {
            d,
            len,
            unit: [d[0] * inv, d[1] * inv],
        };
    }
}

/// `sqrt(x)` and `1 / sqrt(x)` of two numbers. IEEE 754 rounds both
/// operations correctly, so the packed SSE2 instructions give the bits of
/// the scalar ones, on any machine; the compiler does not pair them itself.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[inline(always)]
fn lengths_and_inverses(squares: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    use safe_arch::{div_m128d, m128d, set_splat_m128d, sqrt_m128d};
    let len = sqrt_m128d(m128d::from_array(squares));
    let inv = div_m128d(set_splat_m128d(1.0), len);
    (len.to_array(), inv.to_array())
}

#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
#[inline(always)]
fn lengths_and_inverses(squares: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    let len = squares.map(f64::sqrt);
    (len, len.map(|l| 1.0 / l))
}

/// Pass 2, for `cells`: with `d_k = r_{k+1} - r_k` (the shoelace on the
/// chained positions gives the area),
///   dA/dr_k = 1/2 ((d_{k-1} + d_k).y, -(d_{k-1} + d_k).x),
///   dP/dr_k = u_{k-1} - u_k,
/// and each corner's term goes to `out`, whose first entry is the first
/// half-edge of `cells.start`.
fn cell_pass(
    t: &Topology,
    edges: &[EdgeGeometry],
    k: &Coefficients<'_>,
    out: &mut [Vec2],
    cells: std::ops::Range<usize>,
) {
    let base = t.first[cells.start] as usize;
    // The half-edge `h` as a vector of its own cell.
    let half = |h: usize| {
        let g = &edges[t.edge[h] as usize];
        let s = t.sign[h];
        (
            [s * g.d[0], s * g.d[1]],
            g.len,
            [s * g.unit[0], s * g.unit[1]],
        )
    };
    for c in cells {
        let (lo, hi) = (t.first[c] as usize, t.first[c + 1] as usize);
        let mut twice_area = 0.0;
        let mut perimeter = 0.0;
        let mut at = [0.0, 0.0];
        for h in lo..hi {
            let (d, len, _) = half(h);
            twice_area += at[0] * d[1] - at[1] * d[0];
            at = [at[0] + d[0], at[1] + d[1]];
            perimeter += len;
        }
        let half_coef_a = 0.5 * k.two_la * (0.5 * twice_area - k.target_area[c]);
        let coef_p = k.two_lp * (perimeter - k.target_perimeter[c]);
        let (mut prev_d, _, mut prev_u) = half(hi - 1);
        for h in lo..hi {
            let (d, _, u) = half(h);
            let sx = prev_d[0] + d[0];
            let sy = prev_d[1] + d[1];
            out[h - base] = [
                half_coef_a * sy + coef_p * (prev_u[0] - u[0]),
                -half_coef_a * sx + coef_p * (prev_u[1] - u[1]),
            ];
            prev_d = d;
            prev_u = u;
        }
    }
}

/// Pass 3, for the vertices from `start` on: minus the sum of the three
/// corner terms, in cell order (as `0 - c1 - c2 - c3`, the loop it replaces).
fn vertex_pass(t: &Topology, corner: &[Vec2], forces: &mut [Vec2], start: usize) {
    for (f, hs) in forces.iter_mut().zip(&t.corners[start..]) {
        let [c1, c2, c3] = hs.map(|h| corner[h as usize]);
        *f = [0.0 - c1[0] - c2[0] - c3[0], 0.0 - c1[1] - c2[1] - c3[1]];
    }
}

/// Scratch space of the force kernel: the topology (kept until
/// [`ForceScratch::topology_changed`]), each edge's geometry and each
/// corner's force.
#[derive(Clone, Debug, Default)]
pub struct ForceScratch {
    topology: Option<Topology>,
    edge: Vec<EdgeGeometry>,
    corner: Vec<Vec2>,
}

impl ForceScratch {
    /// The mesh's topology changed: the next call rebuilds its copy.
    pub fn topology_changed(&mut self) {
        self.topology = None;
    }
}
