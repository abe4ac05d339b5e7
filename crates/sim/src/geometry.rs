//! Periodic geometry of the square torus: minimum-image differences and wrapping.
//!
//! Every position the simulator stores lies in `[0, side)`; differences of two
//! stored positions therefore lie in `(-side, side)` and one conditional shift
//! gives the minimum image. That avoids `f64::round`, which on baseline x86_64
//! is a library call in the innermost loop.

/// A point or a vector in the plane.
pub type Vec2 = [f64; 2];

/// The square periodic box of side `side` (lengths in units of `sqrt(A0)`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Torus {
    side: f64,
    half: f64,
}

impl Torus {
    pub fn new(side: f64) -> Self {
        Torus {
            side,
            half: 0.5 * side,
        }
    }

    /// The side length `L`.
    #[inline]
    pub fn side(&self) -> f64 {
        self.side
    }

    /// The area `L^2` of the box, which the cells must tile exactly.
    pub fn area(&self) -> f64 {
        self.side * self.side
    }

    /// Minimum image of a difference of two wrapped coordinates.
    #[inline(always)]
    pub fn min_image(&self, d: f64) -> f64 {
        if d > self.half {
            d - self.side
        } else if d < -self.half {
            d + self.side
        } else {
            d
        }
    }

    /// The minimum-image vector from `a` to `b` (both wrapped).
    #[inline(always)]
    pub fn delta(&self, a: Vec2, b: Vec2) -> Vec2 {
        [self.min_image(b[0] - a[0]), self.min_image(b[1] - a[1])]
    }

    /// A coordinate moved into `[0, side)`. Cheap for the common case of a
    /// coordinate that left the box by less than one side in one step.
    #[inline(always)]
    pub fn wrap(&self, x: f64) -> f64 {
        if x >= self.side {
            let y = x - self.side;
            if y < self.side {
                y
            } else {
                self.wrap_far(x)
            }
        } else if x < 0.0 {
            let y = x + self.side;
            // `y` can round up to exactly `side` for a tiny negative `x`.
            if y >= 0.0 && y < self.side {
                y
            } else {
                self.wrap_far(x)
            }
        } else {
            x
        }
    }

    /// Wrapping for coordinates far outside the box (input files, unstable runs).
    /// A non-finite coordinate stays non-finite so the invariant check sees it.
    #[cold]
    fn wrap_far(&self, x: f64) -> f64 {
        let y = x - self.side * (x / self.side).floor();
        // Rounding can land exactly on `side` or a hair below zero; a NaN
        // fails both comparisons and is returned as it is.
        if y >= self.side || y < 0.0 {
            0.0
        } else {
            y
        }
    }

    /// A point moved into the box.
    #[inline(always)]
    pub fn wrap_point(&self, p: Vec2) -> Vec2 {
        [self.wrap(p[0]), self.wrap(p[1])]
    }
}

/// Signed area, perimeter and area-weighted centroid of a polygon given in
/// local (already unwrapped) coordinates, counter-clockwise for positive area.
pub fn polygon_area_perimeter_centroid(local: &[Vec2]) -> (f64, f64, Vec2) {
    let m = local.len();
    let (mut twice_area, mut perimeter, mut cx, mut cy) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..m {
        let p = local[k];
        let q = local[(k + 1) % m];
        let cross = p[0] * q[1] - q[0] * p[1];
        twice_area += cross;
        cx += (p[0] + q[0]) * cross;
        cy += (p[1] + q[1]) * cross;
        perimeter += ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
    }
    let area = 0.5 * twice_area;
    let centroid = [cx / (6.0 * area), cy / (6.0 * area)];
    (area, perimeter, centroid)
}

/// The mean of a polygon's vertices in local coordinates: cellGPU's cell
/// centre. It equals the area-weighted centroid for a regular polygon, not
/// in general (a vertex in the middle of a straight side moves it, not the
/// centroid).
pub fn polygon_vertex_mean(local: &[Vec2]) -> Vec2 {
    let m = local.len() as f64;
    let (sx, sy) = local
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
    [sx / m, sy / m]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regular polygons of 3 to 9 sides, turned and shifted: the vertex
    /// mean is the centroid.
    #[test]
    fn the_vertex_mean_of_a_regular_polygon_is_its_centroid() {
        for m in 3..10 {
            let local: Vec<Vec2> = (0..m)
                .map(|k| {
                    let t = 0.3 + 2.0 * std::f64::consts::PI * k as f64 / m as f64;
                    [1.7 + 0.6 * t.cos(), -0.4 + 0.6 * t.sin()]
                })
                .collect();
            let (_, _, centroid) = polygon_area_perimeter_centroid(&local);
            let mean = polygon_vertex_mean(&local);
            assert!((mean[0] - centroid[0]).abs() < 1e-12, "{m} sides");
            assert!((mean[1] - centroid[1]).abs() < 1e-12, "{m} sides");
        }
    }

    /// A unit square with a fifth vertex in the middle of its bottom side:
    /// the same polygon, so the same centroid (1/2, 1/2); the vertex mean
    /// moves to (1/2, 2/5).
    #[test]
    fn the_vertex_mean_of_an_irregular_polygon_is_not_its_centroid() {
        let local = [[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let (area, _, centroid) = polygon_area_perimeter_centroid(&local);
        assert!((area - 1.0).abs() < 1e-15);
        assert!((centroid[0] - 0.5).abs() < 1e-15 && (centroid[1] - 0.5).abs() < 1e-15);
        let mean = polygon_vertex_mean(&local);
        assert!((mean[0] - 0.5).abs() < 1e-15 && (mean[1] - 0.4).abs() < 1e-15);
    }
}
