//! Energy and analytic elastic forces (physics.md §1).
//!
//!     H = sum_i [ lambda_A (a_i - a0_i)^2 + lambda_P (p_i - p0_i)^2 ] + Lambda * sum_edges l_e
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
///     dA/dr_k = 1/2 (y_{k+1} - y_{k-1}, x_{k-1} - x_{k+1})
///     dP/dr_k = e_{k-1} - e_k
///
/// `target_perimeter` is the effective one from
/// [`Elasticity::effective_target_perimeters`]. `local` and `unit_edges` are
/// scratch buffers, reused across calls.
pub fn elastic_forces(
    mesh: &Mesh,
    elasticity: &Elasticity,
    target_perimeter: &[f64],
    forces: &mut [Vec2],
    scratch: &mut ForceScratch,
) {
    forces.fill([0.0, 0.0]);
    let two_la = 2.0 * elasticity.lambda_a;
    let two_lp = 2.0 * elasticity.lambda_p;
    let ForceScratch { local, unit_edges } = scratch;
    for (c, vs) in mesh.cells.iter().enumerate() {
        mesh.local_polygon(c, local);
        let m = vs.len();
        unit_edges.clear();
        let mut twice_area = 0.0;
        let mut perimeter = 0.0;
        for k in 0..m {
            let p = local[k];
            let q = local[if k + 1 == m { 0 } else { k + 1 }];
            twice_area += p[0] * q[1] - q[0] * p[1];
            let (ex, ey) = (q[0] - p[0], q[1] - p[1]);
            let len = (ex * ex + ey * ey).sqrt();
            perimeter += len;
            let inv = 1.0 / len;
            unit_edges.push([ex * inv, ey * inv]);
        }
        let coef_a = two_la * (0.5 * twice_area - mesh.target_area[c]);
        let coef_p = two_lp * (perimeter - target_perimeter[c]);
        // The 1/2 of dA/dr_k, folded into the coefficient.
        let half_coef_a = 0.5 * coef_a;
        for k in 0..m {
            let prev = if k == 0 { m - 1 } else { k - 1 };
            let next = if k + 1 == m { 0 } else { k + 1 };
            let (rp, rn) = (local[prev], local[next]);
            let (ep, ek) = (unit_edges[prev], unit_edges[k]);
            let fx = half_coef_a * (rn[1] - rp[1]) + coef_p * (ep[0] - ek[0]);
            let fy = half_coef_a * (rp[0] - rn[0]) + coef_p * (ep[1] - ek[1]);
            let f = &mut forces[vs[k] as usize];
            f[0] -= fx;
            f[1] -= fy;
        }
    }
}

/// Scratch space of the force kernel: one cell's polygon and unit edges.
#[derive(Clone, Debug, Default)]
pub struct ForceScratch {
    local: Vec<Vec2>,
    unit_edges: Vec<Vec2>,
}
