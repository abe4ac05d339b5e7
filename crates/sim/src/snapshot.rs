//! The monolayer itself: the final tessellation, each cell's shape index,
//! and each cell's displacement over a lag (relative to the mean), the
//! picture of dynamic heterogeneity whose size is xi_d.

use serde::{Deserialize, Serialize};

use super::dynamics::Simulation;
use super::error::SimError;
use super::geometry::{polygon_area_perimeter_centroid, Vec2};
use super::mesh::Mesh;

/// One cell of a snapshot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
pub struct SnapshotCell {
    /// The polygon's vertices, counter-clockwise, unwrapped from the first
    /// (which lies in the box; the others may lie past its edge).
    pub polygon: Vec<[f64; 2]>,
    /// `p / sqrt(a)`.
    pub shape_index: f64,
    /// Length of the centroid's displacement over the lag, less the mean
    /// displacement of all cells; `None` when no lag was tracked.
    pub displacement: Option<f64>,
}

/// The monolayer at the end of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
pub struct Snapshot {
    /// The side of the periodic box.
    pub box_length: f64,
    /// The lag of the displacements (time units).
    pub lag: f64,
    pub cells: Vec<SnapshotCell>,
}

/// Follows every cell's centroid through the end of a run by minimum-image
/// steps between samples (a cell moves far less than half the box between
/// two samples), so its motion is unwrapped. A mark keeps the motion so far
/// under a key; displacements are taken since a mark, so one pass serves
/// every candidate lag. The centroids are the force kernel's
/// ([`Simulation::cell_shapes`]), those the sampler reads too.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DisplacementTracker {
    last: Vec<Vec2>,
    moved: Vec<Vec2>,
    marks: Vec<(u64, Vec<Vec2>)>,
}

impl DisplacementTracker {
    /// Starts at the state of `sim` as it is.
    pub fn start(sim: &mut Simulation) -> Result<Self, SimError> {
        let (_, shapes) = sim.cell_shapes()?;
        let last: Vec<Vec2> = shapes.iter().map(|s| s.centroid).collect();
        Ok(DisplacementTracker {
            moved: vec![[0.0, 0.0]; last.len()],
            last,
            marks: Vec::new(),
        })
    }

    /// Adds the motion since the last look.
    pub fn observe(&mut self, sim: &mut Simulation) -> Result<(), SimError> {
        let (mesh, shapes) = sim.cell_shapes()?;
        for ((last, moved), shape) in self.last.iter_mut().zip(&mut self.moved).zip(shapes) {
            let d = mesh.torus.delta(*last, shape.centroid);
            *moved = [moved[0] + d[0], moved[1] + d[1]];
            *last = shape.centroid;
        }
        Ok(())
    }

    /// Keeps the motion so far under `key`.
    pub fn mark(&mut self, key: u64) {
        self.marks.push((key, self.moved.clone()));
    }

    /// Each cell's displacement length since the mark `key`, less the mean
    /// displacement; `None` without such a mark.
    pub fn displacements_since(&self, key: u64) -> Option<Vec<f64>> {
        let (_, then) = self.marks.iter().find(|(k, _)| *k == key)?;
        let moved: Vec<Vec2> = self
            .moved
            .iter()
            .zip(then)
            .map(|(now, then)| [now[0] - then[0], now[1] - then[1]])
            .collect();
        let n = moved.len().max(1) as f64;
        let sum = moved
            .iter()
            .fold([0.0, 0.0], |m, d| [m[0] + d[0], m[1] + d[1]]);
        let mean = [sum[0] / n, sum[1] / n];
        Some(
            moved
                .iter()
                .map(|d| ((d[0] - mean[0]).powi(2) + (d[1] - mean[1]).powi(2)).sqrt())
                .collect(),
        )
    }
}

/// The snapshot of `mesh`, with each cell's displacement (if any) over
/// `lag`.
pub fn snapshot(mesh: &Mesh, displacements: Option<&[f64]>, lag: f64) -> Snapshot {
    let mut local = Vec::new();
    let cells = (0..mesh.cell_count())
        .map(|c| {
            let origin = mesh.local_polygon(c, &mut local);
            let (area, perimeter, _) = polygon_area_perimeter_centroid(&local);
            SnapshotCell {
                polygon: local
                    .iter()
                    .map(|p| [origin[0] + p[0], origin[1] + p[1]])
                    .collect(),
                shape_index: perimeter / area.sqrt(),
                displacement: displacements.map(|d| d[c]),
            }
        })
        .collect();
    Snapshot {
        box_length: mesh.torus.side(),
        lag,
        cells,
    }
}
