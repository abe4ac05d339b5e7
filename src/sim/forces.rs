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

use super::geometry::Vec2;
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
/// [`Elasticity::effective_target_perimeters`]. `scratch` is reused across
/// calls.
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
    );
}

/// [`elastic_forces`], and on the way every edge shorter than `threshold`
/// pushed to `short_edges` as `(a, b, cell)` with `b` after `a` in `cell` and
/// `a < b` (each edge once). The kernel measures every edge anyway, so the
/// T1 search costs one comparison per edge here instead of a pass of its own.
pub fn elastic_forces_finding_short_edges(
    mesh: &Mesh,
    elasticity: &Elasticity,
    target_perimeter: &[f64],
    forces: &mut [Vec2],
    scratch: &mut ForceScratch,
    threshold: f64,
    short_edges: &mut Vec<(u32, u32, u32)>,
) {
    short_edges.clear();
    forces.fill([0.0, 0.0]);
    let two_la = 2.0 * elasticity.lambda_a;
    let two_lp = 2.0 * elasticity.lambda_p;
    let torus = mesh.torus;
    let edges = &mut scratch.edges;
    for (c, vs) in mesh.cells.iter().enumerate() {
        let m = vs.len();
        // Pass 1: edge vectors d_k = r_{k+1} - r_k (minimum image), their
        // unit vectors, and the area (shoelace on the chained positions) and
        // perimeter.
        edges.clear();
        let mut twice_area = 0.0;
        let mut perimeter = 0.0;
        let mut at = [0.0, 0.0];
        let mut from = mesh.positions[vs[0] as usize];
        for k in 0..m {
            let next = vs[if k + 1 == m { 0 } else { k + 1 }];
            let to = mesh.positions[next as usize];
            let d = torus.delta(from, to);
            twice_area += at[0] * d[1] - at[1] * d[0];
            at = [at[0] + d[0], at[1] + d[1]];
            let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
            perimeter += len;
            if len < threshold && vs[k] < next {
                short_edges.push((vs[k], next, c as u32));
            }
            let inv = 1.0 / len;
            edges.push(Edge {
                d,
                unit: [d[0] * inv, d[1] * inv],
            });
            from = to;
        }
        // Pass 2: with r_{k+1} - r_{k-1} = d_{k-1} + d_k,
        //   dA/dr_k = 1/2 ((d_{k-1} + d_k).y, -(d_{k-1} + d_k).x),
        //   dP/dr_k = u_{k-1} - u_k.
        let half_coef_a = 0.5 * two_la * (0.5 * twice_area - mesh.target_area[c]);
        let coef_p = two_lp * (perimeter - target_perimeter[c]);
        let mut previous = edges[m - 1];
        for (k, edge) in edges.iter().enumerate() {
            let sx = previous.d[0] + edge.d[0];
            let sy = previous.d[1] + edge.d[1];
            let f = &mut forces[vs[k] as usize];
            f[0] -= half_coef_a * sy + coef_p * (previous.unit[0] - edge.unit[0]);
            f[1] -= -half_coef_a * sx + coef_p * (previous.unit[1] - edge.unit[1]);
            previous = *edge;
        }
    }
}

/// One edge of the cell being processed: its vector and unit vector.
#[derive(Clone, Copy, Debug, Default)]
struct Edge {
    d: Vec2,
    unit: Vec2,
}

/// Scratch space of the force kernel: the edges of one cell.
#[derive(Clone, Debug, Default)]
pub struct ForceScratch {
    edges: Vec<Edge>,
}
