//! T1 transitions (docs/model.md §1): a short edge is rotated by 90 degrees
//! about its midpoint and the four cells around it are reconnected.
//!
//! Names used below, for an edge from vertex `a` to vertex `b`:
//! `c1` is the cell in which `b` follows `a` counter-clockwise (it lies to the
//! left of a->b), `c2` the other cell holding the edge, `c3` the third cell
//! of `a`, `c4` the third cell of `b`. After the transition `a` belongs to
//! `c1, c3, c4` and `b` to `c2, c3, c4`: `c1` and `c2` lose the edge, `c3` and
//! `c4` share the new one.

use super::error::{Invariant, SimError};
use super::geometry::Vec2;
use super::mesh::Mesh;

/// Passes per call beyond which a cascade of T1s is taken as broken dynamics.
const MAX_PASSES: usize = 1000;

/// When and how edges flip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct T1Rule {
    /// `l_T1`: edges shorter than this flip (default 0.01; 0 disables T1s).
    pub threshold: f64,
    /// The length of the new edge (default `1.5 l_T1`).
    pub new_length: f64,
}

/// The new edge's length over the threshold when none is given: long enough
/// that the new edge does not flip back at once.
pub const DEFAULT_NEW_LENGTH_FACTOR: f64 = 1.5;

impl T1Rule {
    pub fn with_threshold(threshold: f64) -> Self {
        T1Rule {
            threshold,
            new_length: DEFAULT_NEW_LENGTH_FACTOR * threshold,
        }
    }

    /// A rule whose new edges have length `new_length`, or the default
    /// `1.5 l_T1` when it is `None`.
    pub fn with_new_length(threshold: f64, new_length: Option<f64>) -> Self {
        T1Rule {
            new_length: new_length.unwrap_or(DEFAULT_NEW_LENGTH_FACTOR * threshold),
            ..T1Rule::with_threshold(threshold)
        }
    }
}

/// What one call of [`apply_t1s`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct T1Outcome {
    /// Transitions carried out.
    pub performed: u64,
    /// Short edges left alone because a cell that would lose an edge has 3.
    pub refused: u64,
}

/// Scratch of the T1 search, kept between steps.
#[derive(Clone, Debug, Default)]
pub struct T1Scratch {
    /// Short edges `(a, b, cell with b after a)`, `a < b`.
    candidates: Vec<(u32, u32, u32)>,
    touched: Vec<bool>,
    /// The cells the last call changed (each once per flip).
    changed: Vec<u32>,
}

impl T1Scratch {
    /// Where a search (the force kernel's) leaves the short edges it finds.
    pub fn short_edges(&mut self) -> &mut Vec<(u32, u32, u32)> {
        &mut self.candidates
    }

    /// The cells whose vertex lists the last [`apply_t1s_to_found`]
    /// changed.
    pub fn changed_cells(&self) -> &[u32] {
        &self.changed
    }

    /// True if the last search found a short edge.
    pub fn found_any(&self) -> bool {
        !self.candidates.is_empty()
    }
}

/// Flips short edges, one transition per cell per pass, in passes until a
/// pass flips none. `time` and `step` label an error.
pub fn apply_t1s(
    mesh: &mut Mesh,
    rule: &T1Rule,
    scratch: &mut T1Scratch,
    time: f64,
    step: u64,
) -> Result<T1Outcome, SimError> {
    collect_short_edges(
        mesh,
        rule.threshold * rule.threshold,
        &mut scratch.candidates,
    );
    apply_t1s_to_found(mesh, rule, scratch, time, step)
}

/// [`apply_t1s`] when the short edges of the current mesh are already in
/// [`T1Scratch::short_edges`] (as the force kernel leaves them).
pub fn apply_t1s_to_found(
    mesh: &mut Mesh,
    rule: &T1Rule,
    scratch: &mut T1Scratch,
    time: f64,
    step: u64,
) -> Result<T1Outcome, SimError> {
    let mut outcome = T1Outcome::default();
    let t2 = rule.threshold * rule.threshold;
    scratch.changed.clear();
    scratch.touched.clear();
    scratch.touched.resize(mesh.cell_count(), false);
    let mut deferred: Vec<u32> = Vec::new();
    let mut pass_start = 0;
    for pass in 0..MAX_PASSES {
        if pass > 0 {
            // Only an edge with a moved end (in a changed cell), one left
            // for later, or one refused for a cell that has changed since
            // (its a -> b side may lie in the changed cell's neighbour) can
            // flip now: every other short edge is refused again, with no
            // change. So the cells changed, their neighbours and the
            // deferred edges' cells are scanned, in order: the list a scan
            // of the whole mesh gives, less edges it refuses again.
            let mut cells: Vec<u32> = Vec::new();
            for &c in &scratch.changed[pass_start..] {
                for &v in &mesh.cells[c as usize] {
                    cells.extend_from_slice(&mesh.vertex_cells[v as usize]);
                }
            }
            cells.append(&mut deferred);
            cells.sort_unstable();
            cells.dedup();
            for &c in &scratch.changed[pass_start..] {
                scratch.touched[c as usize] = false;
            }
            pass_start = scratch.changed.len();
            collect_short_edges_of(mesh, &cells, t2, &mut scratch.candidates);
        }
        let mut flipped = 0;
        let mut refused = 0;
        for &(a, b, c1) in &scratch.candidates {
            match flip(
                mesh,
                a,
                b,
                c1,
                rule.new_length,
                &mut scratch.touched,
                &mut scratch.changed,
            ) {
                Flip::Done => flipped += 1,
                Flip::Refused => refused += 1,
                Flip::Deferred => deferred.push(c1),
            }
        }
        outcome.performed += flipped;
        if flipped == 0 {
            outcome.refused = refused;
            for &c in &scratch.changed[pass_start..] {
                scratch.touched[c as usize] = false;
            }
            return Ok(outcome);
        }
    }
    Err(SimError::Invariant {
        invariant: Invariant::T1Settles,
        time,
        step,
        cell: None,
        detail: format!("short edges remain after {MAX_PASSES} passes of T1 transitions"),
    })
}

fn collect_short_edges(mesh: &Mesh, t2: f64, out: &mut Vec<(u32, u32, u32)>) {
    out.clear();
    for c in 0..mesh.cell_count() {
        push_short_edges(mesh, c, t2, out);
    }
}

/// [`collect_short_edges`] of `cells` only (ascending).
fn collect_short_edges_of(mesh: &Mesh, cells: &[u32], t2: f64, out: &mut Vec<(u32, u32, u32)>) {
    out.clear();
    for &c in cells {
        push_short_edges(mesh, c as usize, t2, out);
    }
}

fn push_short_edges(mesh: &Mesh, c: usize, t2: f64, out: &mut Vec<(u32, u32, u32)>) {
    let vs = &mesh.cells[c];
    let m = vs.len();
    for k in 0..m {
        let a = vs[k];
        let b = vs[if k + 1 == m { 0 } else { k + 1 }];
        // Each edge is a->b in one cell and b->a in the other: take it once.
        if a < b {
            let d = mesh
                .torus
                .delta(mesh.positions[a as usize], mesh.positions[b as usize]);
            if d[0] * d[0] + d[1] * d[1] < t2 {
                out.push((a, b, c as u32));
            }
        }
    }
}

enum Flip {
    Done,
    /// A cell that would lose the edge has only three sides.
    Refused,
    /// One of the four cells already took part in a T1 this pass.
    Deferred,
}

fn other_cell(of: [u32; 3], not_a: u32, not_b: u32) -> Option<u32> {
    of.into_iter().find(|&c| c != not_a && c != not_b)
}

fn flip(
    mesh: &mut Mesh,
    a: u32,
    b: u32,
    c1: u32,
    new_length: f64,
    touched: &mut [bool],
    changed: &mut Vec<u32>,
) -> Flip {
    let (ai, bi) = (a as usize, b as usize);
    let Some(c2) = mesh.vertex_cells[ai]
        .into_iter()
        .find(|&c| c != c1 && mesh.vertex_cells[bi].contains(&c))
    else {
        return Flip::Refused;
    };
    let (Some(c3), Some(c4)) = (
        other_cell(mesh.vertex_cells[ai], c1, c2),
        other_cell(mesh.vertex_cells[bi], c1, c2),
    ) else {
        return Flip::Refused;
    };
    let four = [c1, c2, c3, c4].map(|c| c as usize);
    if four.iter().any(|&c| touched[c]) {
        return Flip::Deferred;
    }
    // On a small torus the same cell can sit at both ends; a flip would then
    // give a cell an edge with itself.
    if c3 == c4 || mesh.cells[four[0]].len() <= 3 || mesh.cells[four[1]].len() <= 3 {
        return Flip::Refused;
    }

    // Geometry: the new edge is perpendicular to a->b through its midpoint,
    // with `a` on the side of c1. In a calm mesh that is the left of a->b;
    // but a fast pair of vertices can pass through each other within one
    // step, reversing the edge, so the side is taken from where c1 and c2
    // actually are (their centroids), which puts a tangled edge right again.
    let torus = mesh.torus;
    let pa = mesh.positions[ai];
    let e = torus.delta(pa, mesh.positions[bi]);
    let mid = [pa[0] + 0.5 * e[0], pa[1] + 0.5 * e[1]];
    let mut local = Vec::new();
    let (_, _, centroid_1) = mesh.cell_geometry(four[0], &mut local);
    let (_, _, centroid_2) = mesh.cell_geometry(four[1], &mut local);
    let towards_c1 = torus.delta(centroid_2, centroid_1);
    let len = (e[0] * e[0] + e[1] * e[1]).sqrt();
    let left: Vec2 = if len > 0.0 {
        let perpendicular = [-e[1] / len, e[0] / len];
        if perpendicular[0] * towards_c1[0] + perpendicular[1] * towards_c1[1] >= 0.0 {
            perpendicular
        } else {
            [-perpendicular[0], -perpendicular[1]]
        }
    } else {
        // A zero-length edge has no direction of its own.
        let d = (towards_c1[0] * towards_c1[0] + towards_c1[1] * towards_c1[1]).sqrt();
        [towards_c1[0] / d, towards_c1[1] / d]
    };
    let h = 0.5 * new_length;
    mesh.positions[ai] = torus.wrap_point([mid[0] + h * left[0], mid[1] + h * left[1]]);
    mesh.positions[bi] = torus.wrap_point([mid[0] - h * left[0], mid[1] - h * left[1]]);

    // Topology.
    remove_vertex(&mut mesh.cells[four[0]], b);
    remove_vertex(&mut mesh.cells[four[1]], a);
    // In c3, `a`'s neighbour that also lies in c2 now meets `b` instead.
    insert_beside(mesh, four[2], a, b, four[1]);
    // In c4, `b`'s neighbour that also lies in c1 now meets `a` instead.
    insert_beside(mesh, four[3], b, a, four[0]);
    replace_cell(&mut mesh.vertex_cells[ai], c2, c4);
    replace_cell(&mut mesh.vertex_cells[bi], c1, c3);

    for c in four {
        touched[c] = true;
        changed.push(c as u32);
    }
    Flip::Done
}

fn remove_vertex(cell: &mut Vec<u32>, v: u32) {
    if let Some(k) = cell.iter().position(|&x| x == v) {
        cell.remove(k);
    }
}

fn replace_cell(cells: &mut [u32; 3], old: u32, new: u32) {
    for c in cells.iter_mut() {
        if *c == old {
            *c = new;
        }
    }
}

/// In `cell`, puts `new` between `at` and whichever neighbour of `at` in
/// that cell also belongs to `shared_with`.
fn insert_beside(mesh: &mut Mesh, cell: usize, at: u32, new: u32, shared_with: usize) {
    let vs = &mesh.cells[cell];
    let m = vs.len();
    let k = vs
        .iter()
        .position(|&x| x == at)
        .expect("vertex listed in its cell");
    let next = vs[(k + 1) % m];
    let position = if mesh.cells[shared_with].contains(&next) {
        k + 1
    } else {
        k
    };
    mesh.cells[cell].insert(position, new);
}
