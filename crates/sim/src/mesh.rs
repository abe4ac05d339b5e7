//! The vertex-model mesh: vertices on the torus, cells as counter-clockwise
//! vertex lists, and the per-cell targets of the binary mixture.

use super::error::{Invariant, SimError};
use super::geometry::{polygon_area_perimeter_centroid, polygon_vertex_mean, Torus, Vec2};
use super::rng::RandomStream;

/// Target area of the small (alpha) and large (beta) cells; their mean is 1.
pub const A0_ALPHA: f64 = 0.8;
pub const A0_BETA: f64 = 1.2;

/// Relative tolerance on `sum(a_i) = L^2`.
pub const AREA_SUM_TOLERANCE: f64 = 1e-9;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CellType {
    Alpha,
    Beta,
}

impl CellType {
    pub fn target_area(self) -> f64 {
        match self {
            CellType::Alpha => A0_ALPHA,
            CellType::Beta => A0_BETA,
        }
    }
}

/// The state of the tiling. Vertices are wrapped into `[0, L)`; a cell's
/// polygon is unwrapped relative to its first vertex when it is used.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Mesh {
    pub torus: Torus,
    /// Vertex positions, each in `[0, L)^2`.
    pub positions: Vec<Vec2>,
    /// Each cell's vertices in counter-clockwise order.
    pub cells: Vec<Vec<u32>>,
    /// The three cells around each vertex (unordered).
    pub vertex_cells: Vec<[u32; 3]>,
    pub cell_type: Vec<CellType>,
    /// `a0_i`: 0.8 for alpha, 1.2 for beta.
    pub target_area: Vec<f64>,
    /// `p0_i = p0 * sqrt(a0_i)`.
    pub target_perimeter: Vec<f64>,
}

/// The 50:50 binary mixture of `n` cells, types shuffled by `stream`.
pub fn binary_mixture(n: usize, stream: &mut RandomStream) -> Vec<CellType> {
    let mut types: Vec<CellType> = (0..n)
        .map(|i| {
            if i < n / 2 {
                CellType::Alpha
            } else {
                CellType::Beta
            }
        })
        .collect();
    // Fisher–Yates.
    for i in (1..n).rev() {
        let j = stream.below(i + 1);
        types.swap(i, j);
    }
    types
}

impl Mesh {
    /// Builds a mesh from its parts and checks that it tiles the torus.
    /// `shape_index` is the system's `p0`; each cell gets `p0 * sqrt(a0_i)`.
    pub fn new(
        side: f64,
        positions: Vec<Vec2>,
        cells: Vec<Vec<u32>>,
        cell_type: Vec<CellType>,
        shape_index: f64,
    ) -> Result<Mesh, SimError> {
        let target_area: Vec<f64> = cell_type.iter().map(|t| t.target_area()).collect();
        let target_perimeter = target_area.iter().map(|a| shape_index * a.sqrt()).collect();
        Mesh::with_targets(
            side,
            positions,
            cells,
            cell_type,
            target_area,
            target_perimeter,
        )
    }

    /// Like [`Mesh::new`] with explicit per-cell targets (as read from a file).
    pub fn with_targets(
        side: f64,
        positions: Vec<Vec2>,
        cells: Vec<Vec<u32>>,
        cell_type: Vec<CellType>,
        target_area: Vec<f64>,
        target_perimeter: Vec<f64>,
    ) -> Result<Mesh, SimError> {
        if !(side.is_finite() && side > 0.0) {
            return Err(SimError::InvalidMesh(format!(
                "box side {side} must be positive"
            )));
        }
        let n = cells.len();
        if cell_type.len() != n || target_area.len() != n || target_perimeter.len() != n {
            return Err(SimError::InvalidMesh(format!(
                "{n} cells but {} types, {} target areas and {} target perimeters",
                cell_type.len(),
                target_area.len(),
                target_perimeter.len()
            )));
        }
        if positions.len() != 2 * n {
            return Err(SimError::InvalidMesh(format!(
                "a torus tiling of {n} cells with degree-3 vertices has {} vertices, not {}",
                2 * n,
                positions.len()
            )));
        }
        let torus = Torus::new(side);
        let positions = positions.into_iter().map(|p| torus.wrap_point(p)).collect();
        let vertex_cells = vertex_cells_of(&cells, 2 * n).map_err(SimError::InvalidMesh)?;
        let mesh = Mesh {
            torus,
            positions,
            cells,
            vertex_cells,
            cell_type,
            target_area,
            target_perimeter,
        };
        mesh.check_invariants(0.0, 0)
            .map_err(|e| SimError::InvalidMesh(e.to_string()))?;
        Ok(mesh)
    }

    pub fn cell_count(&self) -> usize {
        self.cells.len()
    }

    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// The polygon of `cell` unwrapped edge by edge from its first vertex,
    /// which sits at the origin of `local`; returns that vertex's wrapped
    /// position. Chaining minimum images along the edges (each shorter than
    /// half the box) stays right for cells of any size, where unwrapping every
    /// vertex against the first would fail once a cell spans half the box.
    #[inline]
    pub fn local_polygon(&self, cell: usize, local: &mut Vec<Vec2>) -> Vec2 {
        let vs = &self.cells[cell];
        let origin = self.positions[vs[0] as usize];
        local.clear();
        local.push([0.0, 0.0]);
        let (mut previous, mut at) = (origin, [0.0, 0.0]);
        for &v in &vs[1..] {
            let p = self.positions[v as usize];
            let d = self.torus.delta(previous, p);
            at = [at[0] + d[0], at[1] + d[1]];
            local.push(at);
            previous = p;
        }
        origin
    }

    /// Area, perimeter and wrapped area-weighted centroid of one cell.
    pub fn cell_geometry(&self, cell: usize, local: &mut Vec<Vec2>) -> (f64, f64, Vec2) {
        let origin = self.local_polygon(cell, local);
        let (area, perimeter, c) = polygon_area_perimeter_centroid(local);
        let centroid = self.torus.wrap_point([origin[0] + c[0], origin[1] + c[1]]);
        (area, perimeter, centroid)
    }

    /// The wrapped mean of one cell's vertices.
    pub fn cell_vertex_mean(&self, cell: usize, local: &mut Vec<Vec2>) -> Vec2 {
        let origin = self.local_polygon(cell, local);
        let c = polygon_vertex_mean(local);
        self.torus.wrap_point([origin[0] + c[0], origin[1] + c[1]])
    }

    /// Checks every invariant of docs/model.md §1; returns the relative error of
    /// the area sum. `time` and `step` go into the error for the report.
    // The negated comparisons are deliberate: a NaN must fail them.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub fn check_invariants(&self, time: f64, step: u64) -> Result<f64, SimError> {
        let broken = |invariant, cell, detail: String| SimError::Invariant {
            invariant,
            time,
            step,
            cell,
            detail,
        };
        if let Some(v) = self
            .positions
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            let cell = self.vertex_cells[v][0] as usize;
            return Err(broken(
                Invariant::Finite,
                Some(cell),
                format!("vertex {v} is at {:?}", self.positions[v]),
            ));
        }
        // Degree 3: each vertex is listed by exactly the three cells that it names.
        let mut seen = vec![0u8; self.positions.len()];
        for (c, vs) in self.cells.iter().enumerate() {
            if vs.len() < 3 {
                return Err(broken(
                    Invariant::MinSides,
                    Some(c),
                    format!("it has {} sides", vs.len()),
                ));
            }
            for &v in vs {
                let v = v as usize;
                if !self.vertex_cells[v].contains(&(c as u32)) {
                    return Err(broken(
                        Invariant::VertexDegree,
                        Some(c),
                        format!("vertex {v} is in this cell but not in its cell list"),
                    ));
                }
                seen[v] += 1;
            }
        }
        if let Some(v) = seen.iter().position(|&k| k != 3) {
            return Err(broken(
                Invariant::VertexDegree,
                Some(self.vertex_cells[v][0] as usize),
                format!("vertex {v} belongs to {} cells", seen[v]),
            ));
        }
        let mut local = Vec::with_capacity(16);
        let mut sum = 0.0;
        for c in 0..self.cells.len() {
            let (area, _, _) = self.cell_geometry(c, &mut local);
            if !(area > 0.0) {
                return Err(broken(
                    Invariant::PositiveArea,
                    Some(c),
                    format!("its area is {area}"),
                ));
            }
            sum += area;
        }
        let box_area = self.torus.area();
        let rel = ((sum - box_area) / box_area).abs();
        if !(rel <= AREA_SUM_TOLERANCE) {
            return Err(broken(
                Invariant::AreaSum,
                None,
                format!("areas add up to {sum}, the box has {box_area} (relative error {rel:.3e})"),
            ));
        }
        Ok(rel)
    }
}

/// The three cells of each vertex, or why the cell lists are not a tiling
/// with degree-3 vertices.
fn vertex_cells_of(cells: &[Vec<u32>], vertex_count: usize) -> Result<Vec<[u32; 3]>, String> {
    let mut lists = vec![[u32::MAX; 3]; vertex_count];
    let mut counts = vec![0usize; vertex_count];
    for (c, vs) in cells.iter().enumerate() {
        for &v in vs {
            let v = v as usize;
            if v >= vertex_count {
                return Err(format!(
                    "cell {c} names vertex {v}, but there are {vertex_count}"
                ));
            }
            if counts[v] >= 3 {
                return Err(format!("vertex {v} belongs to more than 3 cells"));
            }
            if lists[v][..counts[v]].contains(&(c as u32)) {
                return Err(format!("cell {c} names vertex {v} twice"));
            }
            lists[v][counts[v]] = c as u32;
            counts[v] += 1;
        }
    }
    if let Some(v) = counts.iter().position(|&k| k != 3) {
        return Err(format!("vertex {v} belongs to {} cells, not 3", counts[v]));
    }
    Ok(lists)
}
