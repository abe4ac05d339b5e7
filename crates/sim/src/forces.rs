//! Energy and analytic elastic forces (docs/model.md §1).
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

use std::sync::Mutex;

use super::error::{Invariant, SimError};
use super::geometry::{Torus, Vec2};
use super::mesh::Mesh;
use super::team::Team;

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
/// [`ForceScratch::cells_changed`].
pub fn elastic_forces(
    mesh: &Mesh,
    elasticity: &Elasticity,
    target_perimeter: &[f64],
    forces: &mut [Vec2],
    scratch: &mut ForceScratch,
) -> Result<(), SimError> {
    elastic_forces_on(
        mesh,
        elasticity,
        target_perimeter,
        forces,
        scratch,
        Team::SOLO,
    )
}

/// [`elastic_forces`], its passes run by `team`.
pub fn elastic_forces_on(
    mesh: &Mesh,
    elasticity: &Elasticity,
    target_perimeter: &[f64],
    forces: &mut [Vec2],
    scratch: &mut ForceScratch,
    team: Team<'_>,
) -> Result<(), SimError> {
    elastic_forces_finding_short_edges(
        mesh,
        elasticity,
        target_perimeter,
        forces,
        scratch,
        team,
        0.0,
        &mut Vec::new(),
        None,
    )
}

/// A cell's area, perimeter and wrapped area-weighted centroid, as the
/// kernel's cell pass measures them (for the sampler).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CellShape {
    pub area: f64,
    pub perimeter: f64,
    pub centroid: Vec2,
}

/// [`elastic_forces`], and on the way every edge shorter than `threshold`
/// pushed to `short_edges` as `(a, b, cell)` with `b` after `a` in `cell` and
/// `a < b` (each edge once, in the order of the cells). The kernel measures
/// every edge anyway, so the T1 search costs one comparison per edge here
/// instead of a pass of its own.
///
/// The kernel runs in three passes over flat arrays (a CSR copy of the
/// topology, patched where T1s change it): each edge's vector, length and
/// unit vector, once for the two cells it borders; each cell's area,
/// perimeter and the force it puts on each of its corners (one entry per
/// half-edge); each vertex's force, the sum of its three corners in cell
/// order. The sums are those of a loop over cells that scatters into the
/// vertices, term by term, so the forces are bitwise those of that loop;
/// and each pass is a map over independent items, so splitting a pass
/// into chunks for the `team`'s threads changes no bit.
#[allow(clippy::too_many_arguments)]
pub fn elastic_forces_finding_short_edges(
    mesh: &Mesh,
    elasticity: &Elasticity,
    target_perimeter: &[f64],
    forces: &mut [Vec2],
    scratch: &mut ForceScratch,
    team: Team<'_>,
    threshold: f64,
    short_edges: &mut Vec<(u32, u32, u32)>,
    shapes: Option<&mut Vec<CellShape>>,
) -> Result<(), SimError> {
    short_edges.clear();
    if scratch.topology.is_none() {
        scratch.topology = Some(Topology::of(mesh)?);
    }
    let t = scratch.topology.as_ref().expect("built above");
    scratch.edge.resize(t.ends.len(), EdgeGeometry::default());
    scratch.corner.resize(t.from.len(), [0.0; 2]);
    let torus = mesh.torus;
    let cells = mesh.cell_count();
    // The edge pass lists the edges shorter than the threshold (each chunk
    // its own, put in cell order below). At large N most steps have one
    // somewhere; a scan of every cell's half-edges for them cost 15% of
    // the step at N = 16384.
    let found = Mutex::new(Vec::new());
    team.for_chunks(&mut scratch.edge, |start, out| {
        let mine = edge_pass(t, &mesh.positions, &torus, out, start, threshold);
        if !mine.is_empty() {
            found.lock().expect("the short edges' lock").extend(mine);
        }
    });
    let coefs = Coefficients {
        two_la: 2.0 * elasticity.lambda_a,
        two_lp: 2.0 * elasticity.lambda_p,
        target_area: &mesh.target_area,
        target_perimeter,
    };
    let edges = &scratch.edge;
    let slots_end = |c: usize| t.first[c] as usize;
    let positions = &mesh.positions;
    let want_shapes = shapes.is_some();
    let shapes: &mut [CellShape] = match shapes {
        Some(shapes) => {
            shapes.resize(cells, CellShape::default());
            shapes
        }
        None => &mut [],
    };
    // The lowest-numbered cell with no positive area, if any, and its
    // area (the same for any split into ranges).
    let crushed = Mutex::new(None);
    team.by_ranges(
        cells,
        &mut scratch.corner,
        slots_end,
        shapes,
        |range, out, own| {
            let first = if want_shapes {
                cell_pass::<true>(t, edges, &coefs, out, range, positions, &torus, own)
            } else {
                cell_pass::<false>(t, edges, &coefs, out, range, positions, &torus, own)
            };
            if first.is_some() {
                let mut crushed = crushed.lock().expect("the crushed cell's lock");
                *crushed = lowest(*crushed, first);
            }
        },
    );
    check_areas(crushed.into_inner().expect("the crushed cell's lock"))?;
    let found = found.into_inner().expect("the short edges' lock");
    t.short_edges_in_cell_order(&found, short_edges);
    let corner = &scratch.corner;
    team.for_chunks(forces, |start, out| vertex_pass(t, corner, out, start));
    Ok(())
}

/// The mesh's topology as flat arrays, in cell order. Cell `c`'s
/// half-edges are the slots `first[c] .. first[c] + len[c]`, half-edge
/// `h` running from vertex `from[h]` to the next corner of its cell; each
/// cell has room for two corners more (`first[c + 1]` is the end of its
/// room), so a T1 is patched in place and the arrays are rebuilt only when
/// a cell outgrows its room. Edge `e` joins `ends[e] = [a, b]` (`a < b`);
/// half-edge `h` is `sign[h]` (+1 or -1) times edge `edge[h]`.
#[derive(Clone, Debug, Default)]
pub struct Topology {
    first: Vec<u32>,
    len: Vec<u32>,
    from: Vec<u32>,
    cell_of: Vec<u32>,
    edge: Vec<u32>,
    sign: Vec<f64>,
    ends: Vec<[u32; 2]>,
    /// Each vertex's three half-edges (those leaving it), ascending: in
    /// the order of their cells.
    corners: Vec<[u32; 3]>,
    /// Per cell, whether the patch in progress changes it (all false
    /// between patches).
    patching: Vec<bool>,
}

/// Corners a cell may gain after a rebuild before the next one.
const ROOM: usize = 2;

fn broken(detail: String) -> SimError {
    SimError::Invariant {
        invariant: Invariant::VertexDegree,
        time: 0.0,
        step: 0,
        cell: None,
        detail,
    }
}

impl Topology {
    /// The topology of `mesh`; an error if a vertex is not in exactly three
    /// cells or an edge has no twin (a broken mesh).
    pub fn of(mesh: &Mesh) -> Result<Topology, SimError> {
        let cells = mesh.cell_count();
        let slots: usize = mesh.cells.iter().map(|vs| vs.len() + ROOM).sum();
        let mut t = Topology {
            first: Vec::with_capacity(cells + 1),
            len: Vec::with_capacity(cells),
            from: vec![u32::MAX; slots],
            cell_of: vec![0; slots],
            edge: vec![u32::MAX; slots],
            sign: vec![1.0; slots],
            ends: Vec::with_capacity(slots / 2),
            corners: vec![[u32::MAX; 3]; mesh.vertex_count()],
            patching: vec![false; cells],
        };
        let mut at = 0;
        for (c, vs) in mesh.cells.iter().enumerate() {
            t.first.push(at as u32);
            t.len.push(vs.len() as u32);
            t.from[at..at + vs.len()].copy_from_slice(vs);
            t.cell_of[at..at + vs.len() + ROOM].fill(c as u32);
            at += vs.len() + ROOM;
        }
        t.first.push(at as u32);
        for v in 0..mesh.vertex_count() {
            t.set_corners(mesh, v as u32)?;
        }
        // Edges numbered as a loop over the cells meets their a -> b
        // half-edges.
        let mut fresh = 0u32..;
        for c in 0..cells {
            t.pair_cell(mesh, c, &mut || fresh.next())?;
        }
        Ok(t)
    }

    /// The topology after T1s changed the vertex lists of `cells`
    /// (ascending, each once; their corners and edges patched, the edges
    /// they drop giving their numbers to those they gain), or rebuilt if a
    /// cell outgrew its room (then true: every edge may have a new number).
    fn patch(&mut self, mesh: &Mesh, cells: &[usize]) -> Result<bool, SimError> {
        if cells
            .iter()
            .any(|&c| self.first[c] as usize + mesh.cells[c].len() > self.first[c + 1] as usize)
        {
            *self = Topology::of(mesh)?;
            return Ok(true);
        }
        // The edges whose a -> b half-edge lies in a changed cell are
        // renumbered; every other edge keeps its number and its slots.
        let mut free = Vec::new();
        for &c in cells {
            self.patching[c] = true;
            let lo = self.first[c] as usize;
            for h in lo..lo + self.len[c] as usize {
                if self.sign[h] > 0.0 {
                    free.push(self.edge[h]);
                }
            }
            let vs = &mesh.cells[c];
            self.len[c] = vs.len() as u32;
            self.from[lo..lo + vs.len()].copy_from_slice(vs);
        }
        let mut result = Ok(());
        for &c in cells {
            for &v in &mesh.cells[c] {
                if let Err(e) = self.set_corners(mesh, v) {
                    result = Err(e);
                }
            }
        }
        free.reverse();
        for &c in cells {
            if result.is_ok() {
                result = self.pair_cell(mesh, c, &mut || free.pop());
            }
        }
        for &c in cells {
            self.patching[c] = false;
        }
        if result.is_ok() && !free.is_empty() {
            result = Err(broken("a T1 changed the number of edges".into()));
        }
        result.map(|()| false)
    }

    /// Vertex `v`'s three slots, from its cells.
    fn set_corners(&mut self, mesh: &Mesh, v: u32) -> Result<(), SimError> {
        let mut cells = mesh.vertex_cells[v as usize];
        cells.sort_unstable();
        for (slot, c) in self.corners[v as usize].iter_mut().zip(cells) {
            let c = c as usize;
            let k = mesh.cells[c]
                .iter()
                .position(|&u| u == v)
                .ok_or_else(|| broken(format!("vertex {v} names cell {c}, which lacks it")))?;
            *slot = self.first[c] + k as u32;
        }
        Ok(())
    }

    /// Gives each edge of cell `c` whose a -> b half-edge is here a number
    /// from `next`, and each half-edge of `c` its edge and sign; a b -> a
    /// half-edge whose twin is in a cell being patched is left to that
    /// cell.
    fn pair_cell(
        &mut self,
        mesh: &Mesh,
        c: usize,
        next: &mut dyn FnMut() -> Option<u32>,
    ) -> Result<(), SimError> {
        let vs = &mesh.cells[c];
        let lo = self.first[c] as usize;
        for (k, &a) in vs.iter().enumerate() {
            let b = vs[if k + 1 == vs.len() { 0 } else { k + 1 }];
            let h = lo + k;
            // The twin leaves `b` and arrives at `a`.
            let twin = self.corners[b as usize]
                .iter()
                .map(|&g| g as usize)
                .find(|&g| self.next_vertex(mesh, g) == a)
                .ok_or_else(|| broken(format!("the edge {a}-{b} borders one cell only")))?;
            if a < b {
                let e = next().ok_or_else(|| broken("a T1 changed the number of edges".into()))?;
                if e as usize == self.ends.len() {
                    self.ends.push([a, b]);
                } else {
                    self.ends[e as usize] = [a, b];
                }
                self.edge[h] = e;
                self.sign[h] = 1.0;
                self.edge[twin] = e;
                self.sign[twin] = -1.0;
            } else if !self.patching[self.cell_of[twin] as usize] {
                self.edge[h] = self.edge[twin];
                self.sign[h] = -1.0;
            }
        }
        Ok(())
    }

    /// The edges `found` as (from, to, cell) of their a -> b half-edges, in
    /// the order of those half-edges' slots: cell order, the order a scan
    /// of the cells meets them in (the order the T1s are tried in).
    fn short_edges_in_cell_order(&self, found: &[u32], out: &mut Vec<(u32, u32, u32)>) {
        let mut slots: Vec<(usize, [u32; 2])> = found
            .iter()
            .map(|&e| {
                let [a, b] = self.ends[e as usize];
                let h = self.corners[a as usize]
                    .iter()
                    .map(|&h| h as usize)
                    .find(|&h| self.edge[h] == e)
                    .expect("an edge's a -> b half-edge leaves a");
                (h, [a, b])
            })
            .collect();
        slots.sort_unstable_by_key(|&(h, _)| h);
        out.extend(slots.iter().map(|&(h, [a, b])| (a, b, self.cell_of[h])));
    }

    /// The vertex half-edge `g` runs to.
    fn next_vertex(&self, mesh: &Mesh, g: usize) -> u32 {
        let c = self.cell_of[g] as usize;
        let k = g - self.first[c] as usize;
        let vs = &mesh.cells[c];
        vs[if k + 1 == vs.len() { 0 } else { k + 1 }]
    }

    /// Slots of the cells `cells`: where their room begins and ends.
    fn slots(&self, cells: &std::ops::Range<usize>) -> std::ops::Range<usize> {
        self.first[cells.start] as usize..self.first[cells.end] as usize
    }
}

/// One edge this step: its vector `a -> b`, its length and the length's
/// inverse (32 bytes, two edges a cache line). The cell pass takes the
/// unit vector as `(s d) inv`, the bits of `s (d inv)`: a sign is exact.
#[derive(Clone, Copy, Debug, Default)]
struct EdgeGeometry {
    d: Vec2,
    len: f64,
    inv: f64,
}

/// The per-cell constants of the cell pass.
struct Coefficients<'a> {
    two_la: f64,
    two_lp: f64,
    target_area: &'a [f64],
    target_perimeter: &'a [f64],
}

/// Pass 1, for the edges from `start` on (as many as `out` holds); returns
/// the numbers of those shorter than `threshold`, found by a second look
/// at `out` when its shortest is (the hot loop only keeps the minimum).
/// Two edges at a time, so that their square roots and divisions pair
/// into one SSE2 instruction each (`sqrtpd`, `divpd`).
fn edge_pass(
    t: &Topology,
    positions: &[Vec2],
    torus: &Torus,
    out: &mut [EdgeGeometry],
    start: usize,
    threshold: f64,
) -> Vec<u32> {
    let mut shortest = f64::INFINITY;
    let ends = &t.ends[start..start + out.len()];
    let geometry = |d: Vec2, len: f64, inv: f64| EdgeGeometry { d, len, inv };
    let delta = |[a, b]: [u32; 2]| torus.delta(positions[a as usize], positions[b as usize]);
    let mut pairs = out.chunks_exact_mut(2);
    let mut ends2 = ends.chunks_exact(2);
    for (g, e) in (&mut pairs).zip(&mut ends2) {
        let (d0, d1) = (delta(e[0]), delta(e[1]));
        let (len, inv) =
            lengths_and_inverses([d0[0] * d0[0] + d0[1] * d0[1], d1[0] * d1[0] + d1[1] * d1[1]]);
        shortest = shortest.min(len[0]).min(len[1]);
        g[0] = geometry(d0, len[0], inv[0]);
        g[1] = geometry(d1, len[1], inv[1]);
    }
    for (g, &e) in pairs.into_remainder().iter_mut().zip(ends2.remainder()) {
        let d = delta(e);
        let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
        shortest = shortest.min(len);
        *g = geometry(d, len, 1.0 / len);
    }
    if shortest >= threshold {
        return Vec::new();
    }
    (start..start + out.len())
        .zip(out.iter())
        .filter(|(_, g)| g.len < threshold)
        .map(|(e, _)| e as u32)
        .collect()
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
/// half-edge of `cells.start`. With `SHAPES`, each cell's area, perimeter
/// and centroid go to `shapes` too (one entry per cell of `cells`): the
/// centroid's sums ride on the area's, `sum (2 r_k + d_k) (r_k x d_k) / 6A`
/// over the chained corners `r_k` (from the cell's first corner).
#[allow(clippy::too_many_arguments)]
fn cell_pass<const SHAPES: bool>(
    t: &Topology,
    edges: &[EdgeGeometry],
    k: &Coefficients<'_>,
    out: &mut [Vec2],
    cells: std::ops::Range<usize>,
    positions: &[Vec2],
    torus: &Torus,
    shapes: &mut [CellShape],
) -> Option<(usize, f64)> {
    let mut crushed = None;
    let first_cell = cells.start;
    let base = t.first[cells.start] as usize;
    // Half-edge `j` of a cell, from its slices of the edge numbers and
    // signs, as a vector of its own cell.
    let half = |edge: &[u32], sign: &[f64], j: usize| {
        let g = &edges[edge[j] as usize];
        let s = sign[j];
        let d = [s * g.d[0], s * g.d[1]];
        (d, g.len, [d[0] * g.inv, d[1] * g.inv])
    };
    for c in cells {
        let lo = t.first[c] as usize;
        let hi = lo + t.len[c] as usize;
        // One bounds check a cell for each array, not one a half-edge.
        let (edge, sign) = (&t.edge[lo..hi], &t.sign[lo..hi]);
        let out = &mut out[lo - base..hi - base];
        let mut twice_area = 0.0;
        let mut perimeter = 0.0;
        let mut at = [0.0, 0.0];
        let (mut cx, mut cy) = (0.0, 0.0);
        for j in 0..edge.len() {
            let (d, len, _) = half(edge, sign, j);
            let cross = at[0] * d[1] - at[1] * d[0];
            twice_area += cross;
            if SHAPES {
                cx += (2.0 * at[0] + d[0]) * cross;
                cy += (2.0 * at[1] + d[1]) * cross;
            }
            at = [at[0] + d[0], at[1] + d[1]];
            perimeter += len;
        }
        if SHAPES {
            let area = 0.5 * twice_area;
            let origin = positions[t.from[lo] as usize];
            shapes[c - first_cell] = CellShape {
                area,
                perimeter,
                centroid: torus
                    .wrap_point([origin[0] + cx / (6.0 * area), origin[1] + cy / (6.0 * area)]),
            };
        }
        if (twice_area <= 0.0 || twice_area.is_nan()) && crushed.is_none() {
            crushed = Some((c, 0.5 * twice_area));
        }
        let half_coef_a = 0.5 * k.two_la * (0.5 * twice_area - k.target_area[c]);
        let coef_p = k.two_lp * (perimeter - k.target_perimeter[c]);
        let (mut prev_d, _, mut prev_u) = half(edge, sign, edge.len() - 1);
        for (j, o) in out.iter_mut().enumerate() {
            let (d, _, u) = half(edge, sign, j);
            let sx = prev_d[0] + d[0];
            let sy = prev_d[1] + d[1];
            *o = [
                half_coef_a * sy + coef_p * (prev_u[0] - u[0]),
                -half_coef_a * sx + coef_p * (prev_u[1] - u[1]),
            ];
            prev_d = d;
            prev_u = u;
        }
    }
    crushed
}

/// The lower-numbered of two crushed cells (number, area).
fn lowest(a: Option<(usize, f64)>, b: Option<(usize, f64)>) -> Option<(usize, f64)> {
    a.into_iter().chain(b).min_by_key(|&(c, _)| c)
}

/// The positive-area invariant, which the cell pass checks each time it
/// runs: `crushed` is the lowest-numbered cell it found with an area not
/// above zero, and that area as the pass measured it. A cell crushed
/// between the run's invariant checks would otherwise go on as an
/// inverted polygon, or give a sample a NaN shape index. A NaN area means
/// a position that is not finite, and is reported as that.
fn check_areas(crushed: Option<(usize, f64)>) -> Result<(), SimError> {
    let Some((cell, area)) = crushed else {
        return Ok(());
    };
    let (invariant, detail) = if area.is_nan() {
        (
            Invariant::Finite,
            "its area is NaN: a corner's position is not finite".to_string(),
        )
    } else {
        (Invariant::PositiveArea, format!("its area is {area}"))
    };
    Err(SimError::Invariant {
        invariant,
        time: 0.0,
        step: 0,
        cell: Some(cell),
        detail,
    })
}

/// Pass 3, for the vertices from `start` on: minus the sum of the three
/// corner terms, in cell order (as `0 - c1 - c2 - c3`, the loop it replaces).
fn vertex_pass(t: &Topology, corner: &[Vec2], forces: &mut [Vec2], start: usize) {
    for (f, hs) in forces.iter_mut().zip(&t.corners[start..]) {
        let [c1, c2, c3] = hs.map(|h| corner[h as usize]);
        *f = [0.0 - c1[0] - c2[0] - c3[0], 0.0 - c1[1] - c2[1] - c3[1]];
    }
}

/// Scratch space of the force kernel: the topology (patched by
/// [`ForceScratch::cells_changed`]), each edge's geometry and each
/// corner's force.
#[derive(Clone, Debug, Default)]
pub struct ForceScratch {
    topology: Option<Topology>,
    edge: Vec<EdgeGeometry>,
    corner: Vec<Vec2>,
}

impl ForceScratch {
    /// T1s changed the vertex lists (and moved the vertices) of `changed`:
    /// the copy of the topology is patched there, and `forces` (those of
    /// the mesh before the T1s) made those of the mesh now. Only the
    /// changed cells' edges, corners and vertices are computed again: no
    /// other cell has a moved vertex or a renumbered edge, so every other
    /// term is already the one a whole evaluation would give, bit for bit.
    pub fn cells_changed(
        &mut self,
        mesh: &Mesh,
        elasticity: &Elasticity,
        target_perimeter: &[f64],
        forces: &mut [Vec2],
        changed: &[u32],
        team: Team<'_>,
    ) -> Result<(), SimError> {
        // A cell in two flips is listed twice: patched and computed once.
        let mut cells: Vec<usize> = changed.iter().map(|&c| c as usize).collect();
        cells.sort_unstable();
        cells.dedup();
        let rebuilt = match &mut self.topology {
            Some(t) => t.patch(mesh, &cells)?,
            None => true,
        };
        if rebuilt {
            return elastic_forces_finding_short_edges(
                mesh,
                elasticity,
                target_perimeter,
                forces,
                self,
                team,
                0.0,
                &mut Vec::new(),
                None,
            );
        }
        let t = self.topology.as_ref().expect("patched above");
        let torus = mesh.torus;
        for &c in &cells {
            let lo = t.first[c] as usize;
            for h in lo..lo + t.len[c] as usize {
                let e = t.edge[h] as usize;
                edge_pass(t, &mesh.positions, &torus, &mut self.edge[e..e + 1], e, 0.0);
            }
        }
        let coefs = Coefficients {
            two_la: 2.0 * elasticity.lambda_a,
            two_lp: 2.0 * elasticity.lambda_p,
            target_area: &mesh.target_area,
            target_perimeter,
        };
        let (positions, torus) = (&mesh.positions, &mesh.torus);
        let mut crushed = None;
        for &c in &cells {
            let one = c..c + 1;
            let slots = t.slots(&one);
            let first = cell_pass::<false>(
                t,
                &self.edge,
                &coefs,
                &mut self.corner[slots],
                one,
                positions,
                torus,
                &mut [],
            );
            crushed = lowest(crushed, first);
        }
        check_areas(crushed)?;
        for &c in &cells {
            for &v in &mesh.cells[c] {
                let v = v as usize;
                vertex_pass(t, &self.corner, &mut forces[v..v + 1], v);
            }
        }
        Ok(())
    }
}
