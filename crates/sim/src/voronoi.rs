//! The initial state: random points with a minimum spacing and their periodic
//! Voronoi tessellation.
//!
//! The periodic Delaunay triangulation is taken from `delaunator` run on the
//! points and their eight periodic images. Only triangles that touch a point
//! of the central copy are used, so every triangle we read has its whole
//! neighbourhood inside the 3x3 block. Each periodic triangle is named by its
//! three point indices with the image shifts relative to its lowest-index
//! point, so the copies of one triangle seen from different cells become one
//! Voronoi vertex. The vertex order of a cell comes from walking the
//! triangle fan around its point (combinatorial, so it stays right when two
//! circumcentres nearly coincide, as for points close to a square lattice).

use std::collections::HashMap;

use super::error::SimError;
use super::geometry::{Torus, Vec2};
use super::rng::RandomStream;

/// Minimum distance between initial points, in units of the mean cell size
/// `sqrt(A0) = 1`. Random sequential addition at this spacing covers about
/// 13% of the plane with exclusion disks, far from jamming, and keeps the
/// first cells away from degenerate shapes.
pub const MIN_SPACING: f64 = 0.4;

/// `n` uniform points in the box with pairwise (periodic) distance at least
/// `min_spacing`, by random sequential addition.
pub fn random_points(
    n: usize,
    side: f64,
    min_spacing: f64,
    stream: &mut RandomStream,
) -> Result<Vec<Vec2>, SimError> {
    let torus = Torus::new(side);
    let grid = SpacingGrid::new(side, min_spacing);
    let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); grid.cells * grid.cells];
    let mut points: Vec<Vec2> = Vec::with_capacity(n);
    let max_attempts = 1000 * n.max(1);
    let mut attempts = 0;
    let min2 = min_spacing * min_spacing;
    while points.len() < n {
        attempts += 1;
        if attempts > max_attempts {
            return Err(SimError::Tessellation(format!(
                "could not place {n} points {min_spacing} apart in a box of side {side}"
            )));
        }
        let p = [stream.uniform() * side, stream.uniform() * side];
        let (gx, gy) = grid.bucket(p);
        let too_close = grid.neighbours(gx, gy).any(|b| {
            buckets[b].iter().any(|&q| {
                let d = torus.delta(p, points[q as usize]);
                d[0] * d[0] + d[1] * d[1] < min2
            })
        });
        if !too_close {
            buckets[gy * grid.cells + gx].push(points.len() as u32);
            points.push(p);
        }
    }
    Ok(points)
}

/// A bucket grid whose buckets are at least `min_spacing` wide, so a point's
/// close neighbours lie in the 3x3 buckets around it.
struct SpacingGrid {
    cells: usize,
    width: f64,
}

impl SpacingGrid {
    fn new(side: f64, min_spacing: f64) -> Self {
        let cells = ((side / min_spacing).floor() as usize).max(1);
        SpacingGrid {
            cells,
            width: side / cells as f64,
        }
    }

    fn bucket(&self, p: Vec2) -> (usize, usize) {
        let gx = ((p[0] / self.width) as usize).min(self.cells - 1);
        let gy = ((p[1] / self.width) as usize).min(self.cells - 1);
        (gx, gy)
    }

    fn neighbours(&self, gx: usize, gy: usize) -> impl Iterator<Item = usize> + '_ {
        let c = self.cells;
        let mut seen = Vec::with_capacity(9);
        for dy in [c - 1, 0, 1] {
            for dx in [c - 1, 0, 1] {
                let b = ((gy + dy) % c) * c + (gx + dx) % c;
                if !seen.contains(&b) {
                    seen.push(b);
                }
            }
        }
        seen.into_iter()
    }
}

/// The periodic Voronoi tessellation of `points` in the box of side `side`:
/// vertex positions (wrapped) and each cell's vertices counter-clockwise,
/// cell `i` being the cell of point `i`.
pub fn periodic_voronoi(
    points: &[Vec2],
    side: f64,
) -> Result<(Vec<Vec2>, Vec<Vec<u32>>), SimError> {
    let n = points.len();
    let torus = Torus::new(side);
    // Image `s` (0..9) of point `i` has index `s * n + i`; image 4 is central.
    const SHIFTS: [(i32, i32); 9] = [
        (-1, -1),
        (0, -1),
        (1, -1),
        (-1, 0),
        (0, 0),
        (1, 0),
        (-1, 1),
        (0, 1),
        (1, 1),
    ];
    let image_point = |e: usize| -> Vec2 {
        let (sx, sy) = SHIFTS[e / n];
        let p = points[e % n];
        [p[0] + sx as f64 * side, p[1] + sy as f64 * side]
    };
    let extended: Vec<delaunator::Point> = (0..9 * n)
        .map(|e| {
            let p = image_point(e);
            delaunator::Point { x: p[0], y: p[1] }
        })
        .collect();
    let triangulation = delaunator::triangulate(&extended);

    // For each central point: its incident triangles as (next, after-next)
    // extended indices in counter-clockwise order around it.
    let mut fans: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
    for t in triangulation.triangles.chunks_exact(3) {
        let (a, b, c) = (t[0], t[1], t[2]);
        let (pa, pb, pc) = (image_point(a), image_point(b), image_point(c));
        let cross = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0]);
        let [a, b, c] = if cross > 0.0 { [a, b, c] } else { [a, c, b] };
        for (x, y, z) in [(a, b, c), (b, c, a), (c, a, b)] {
            if x / n == 4 {
                fans[x % n].push((y, z));
            }
        }
    }

    let mut key_to_vertex: HashMap<[(usize, i32, i32); 3], u32> = HashMap::new();
    let mut vertices: Vec<Vec2> = Vec::with_capacity(2 * n);
    let mut cells: Vec<Vec<u32>> = Vec::with_capacity(n);
    for (i, fan) in fans.iter().enumerate() {
        if fan.len() < 3 {
            return Err(SimError::Tessellation(format!(
                "point {i} has {} Delaunay neighbours",
                fan.len()
            )));
        }
        let centre = 4 * n + i;
        let mut cell = Vec::with_capacity(fan.len());
        let (mut y, mut z) = fan[0];
        for _ in 0..fan.len() {
            let key = triangle_key([centre, y, z], n, &SHIFTS)
                .map_err(|why| SimError::Tessellation(format!("cell {i}: {why}")))?;
            let id = *key_to_vertex.entry(key).or_insert_with(|| {
                let corner = |(o, sx, sy): (usize, i32, i32)| -> Vec2 {
                    let p = points[o];
                    [p[0] + sx as f64 * side, p[1] + sy as f64 * side]
                };
                let cc = circumcentre(corner(key[0]), corner(key[1]), corner(key[2]));
                vertices.push(torus.wrap_point(cc));
                (vertices.len() - 1) as u32
            });
            cell.push(id);
            // The next triangle counter-clockwise shares the edge (centre, z).
            match fan.iter().find(|&&(b, _)| b == z) {
                Some(&(b, c)) => {
                    y = b;
                    z = c;
                }
                None => {
                    return Err(SimError::Tessellation(format!(
                        "the triangle fan around point {i} is not closed"
                    )))
                }
            }
        }
        if (y, z) != fan[0] {
            return Err(SimError::Tessellation(format!(
                "the triangle fan around point {i} does not close after {} triangles",
                fan.len()
            )));
        }
        cells.push(cell);
    }
    if vertices.len() != 2 * n {
        return Err(SimError::Tessellation(format!(
            "{} Voronoi vertices for {n} points instead of {} (points nearly cocircular across periodic images?)",
            vertices.len(),
            2 * n
        )));
    }
    Ok((vertices, cells))
}

/// The name of a periodic triangle: its corners as (point, shift relative to
/// the corner with the lowest point index), sorted.
fn triangle_key(
    corners: [usize; 3],
    n: usize,
    shifts: &[(i32, i32); 9],
) -> Result<[(usize, i32, i32); 3], String> {
    let mut named = corners.map(|e| (e % n, shifts[e / n].0, shifts[e / n].1));
    named.sort();
    if named[0].0 == named[1].0 || named[1].0 == named[2].0 {
        return Err(
            "a Delaunay triangle joins a point to its own image: the box is too small".into(),
        );
    }
    let (_, bx, by) = named[0];
    Ok(named.map(|(o, sx, sy)| (o, sx - bx, sy - by)))
}

fn circumcentre(a: Vec2, b: Vec2, c: Vec2) -> Vec2 {
    let (bx, by) = (b[0] - a[0], b[1] - a[1]);
    let (cx, cy) = (c[0] - a[0], c[1] - a[1]);
    let b2 = bx * bx + by * by;
    let c2 = cx * cx + cy * cy;
    let d = 2.0 * (bx * cy - by * cx);
    [
        a[0] + (cy * b2 - by * c2) / d,
        a[1] + (bx * c2 - cx * b2) / d,
    ]
}
