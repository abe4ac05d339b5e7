//! The static structure factor of the cell centres,
//!
//! ```text
//! S(k) = (1/N) |sum_i exp(i k . r_i)|^2
//! ```
//!
//! over the wave vectors the periodic box allows, `k = 2 pi (m/Lx, n/Ly)`,
//! averaged in shells of `|k|` one `2 pi / L` wide. `S(k) = S(-k)`, so half
//! the plane is summed. Its first peak is where Fs's wave number is meant to
//! sit; the study's `k = 4.5` is not at it for cells of unit mean area (a
//! hexagonal tiling of such cells peaks at `4 pi / (sqrt(3) a)`,
//! `a = sqrt(2 / sqrt(3))`, about 6.75).
//!
//! The phases of one point are built by repeated multiplication of
//! `exp(i 2 pi x / Lx)` and `exp(i 2 pi y / Ly)`, so a sample costs about
//! `N * modes` complex products (`modes` about `K_MAX^2 N / (8 pi)`): the
//! sampler takes S(k) about [`MAX_SAMPLES`] times a run.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use super::geometry::Vec2;

/// The largest `|k|` measured: past the first peak (about 6.7) and the
/// study's `k = 4.5`.
pub const K_MAX: f64 = 10.0;

/// About how many samples of S(k) one run takes (it costs `O(N^2)` a
/// sample): the time origins, thinned to at most this many after the first.
pub const MAX_SAMPLES: u64 = 50;

/// The allowed wave vectors up to `k_max`, in shells of `|k|`.
#[derive(Clone, Debug, PartialEq)]
pub struct WaveVectors {
    dk: [f64; 2],
    m_max: usize,
    n_max: usize,
    /// `(m, n + n_max, shell)` of each mode in the upper half-plane.
    modes: Vec<(u32, u32, u32)>,
    /// The mean `|k|` of each shell's modes.
    pub shell_k: Vec<f64>,
    shell_modes: Vec<u32>,
}

impl WaveVectors {
    /// The modes of a box `lx` by `ly` with `0 < |k| <= k_max`.
    pub fn new(lx: f64, ly: f64, k_max: f64) -> Self {
        let dk = [2.0 * PI / lx, 2.0 * PI / ly];
        let width = dk[0].min(dk[1]);
        let m_max = (k_max / dk[0]).floor() as usize;
        let n_max = (k_max / dk[1]).floor() as usize;
        let shells = (k_max / width).round() as usize + 1;
        let mut shell_sum = vec![0.0; shells];
        let mut shell_modes = vec![0u32; shells];
        let mut modes = Vec::new();
        for m in 0..=m_max {
            for n in -(n_max as i64)..=(n_max as i64) {
                // The upper half-plane: m > 0, or m = 0 and n > 0.
                if m == 0 && n <= 0 {
                    continue;
                }
                let k = (m as f64 * dk[0]).hypot(n as f64 * dk[1]);
                if k > k_max {
                    continue;
                }
                let shell = (k / width).round() as usize;
                shell_sum[shell] += k;
                shell_modes[shell] += 1;
                modes.push((m as u32, (n + n_max as i64) as u32, shell as u32));
            }
        }
        // Shells that hold no mode (k below the first, or gaps) are left out.
        let kept: Vec<usize> = (0..shells).filter(|&s| shell_modes[s] > 0).collect();
        let mut renumber = vec![0u32; shells];
        for (i, &s) in kept.iter().enumerate() {
            renumber[s] = i as u32;
        }
        for mode in &mut modes {
            mode.2 = renumber[mode.2 as usize];
        }
        WaveVectors {
            dk,
            m_max,
            n_max,
            modes,
            shell_k: kept
                .iter()
                .map(|&s| shell_sum[s] / f64::from(shell_modes[s]))
                .collect(),
            shell_modes: kept.iter().map(|&s| shell_modes[s]).collect(),
        }
    }

    /// `S(k)` shell by shell of all the points and of those marked in
    /// `alpha`, each normalised by its number of points (zeros where it
    /// has none), in one pass over the points.
    pub fn structure_factors(&self, points: &[Vec2], alpha: &[bool]) -> [Vec<f64>; 2] {
        let mut rho_all = vec![[0.0f64; 2]; self.modes.len()];
        let mut rho_alpha = vec![[0.0f64; 2]; self.modes.len()];
        let mut ex = vec![[0.0f64; 2]; self.m_max + 1];
        let mut ey = vec![[0.0f64; 2]; 2 * self.n_max + 1];
        let mut n_alpha = 0usize;
        for (p, &is_alpha) in points.iter().zip(alpha) {
            n_alpha += usize::from(is_alpha);
            powers(self.dk[0] * p[0], &mut ex, 0);
            powers(self.dk[1] * p[1], &mut ey, self.n_max);
            for (k, &(m, n, _)) in self.modes.iter().enumerate() {
                let (a, b) = (ex[m as usize], ey[n as usize]);
                let term = [a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0]];
                let r = &mut rho_all[k];
                r[0] += term[0];
                r[1] += term[1];
                if is_alpha {
                    let r = &mut rho_alpha[k];
                    r[0] += term[0];
                    r[1] += term[1];
                }
            }
        }
        [
            self.shells(&rho_all, points.len()),
            self.shells(&rho_alpha, n_alpha),
        ]
    }

    /// `|rho|^2 / count` averaged over each shell's modes.
    fn shells(&self, rho: &[[f64; 2]], count: usize) -> Vec<f64> {
        let mut s = vec![0.0; self.shell_k.len()];
        if count == 0 {
            return s;
        }
        for (r, &(_, _, shell)) in rho.iter().zip(&self.modes) {
            s[shell as usize] += (r[0] * r[0] + r[1] * r[1]) / count as f64;
        }
        for (s, &m) in s.iter_mut().zip(&self.shell_modes) {
            *s /= f64::from(m);
        }
        s
    }
}

/// `out[zero + j] = exp(i j phase)` for every `j` the slice holds
/// (negative `j` below `zero`).
fn powers(phase: f64, out: &mut [[f64; 2]], zero: usize) {
    let step = [libm::cos(phase), libm::sin(phase)];
    out[zero] = [1.0, 0.0];
    for j in zero + 1..out.len() {
        let p = out[j - 1];
        out[j] = [
            p[0] * step[0] - p[1] * step[1],
            p[0] * step[1] + p[1] * step[0],
        ];
    }
    for j in (0..zero).rev() {
        let p = out[j + 1];
        // Times the conjugate of the step.
        out[j] = [
            p[0] * step[0] + p[1] * step[1],
            p[1] * step[0] - p[0] * step[1],
        ];
    }
}

/// The summed S(k) of a run's samples: mergeable by addition, like the
/// lag sums.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct StructureSums {
    /// The shells' mean `|k|`.
    pub k: Vec<f64>,
    /// Snapshots summed.
    pub samples: u64,
    /// Per shell: the sum over snapshots of S(k) of all cells.
    pub sum_all: Vec<f64>,
    /// Per shell: the same for the alpha cells.
    pub sum_alpha: Vec<f64>,
}

impl StructureSums {
    pub fn zeros(k: Vec<f64>) -> Self {
        let shells = k.len();
        StructureSums {
            k,
            samples: 0,
            sum_all: vec![0.0; shells],
            sum_alpha: vec![0.0; shells],
        }
    }
}

/// The first peak of a shell-averaged S(k): the highest shell, refined by a
/// parabola through it and its neighbours; `(k_peak, S(k_peak))`. `None`
/// without a shell. The shells below `k_min` are left out (at small `k` a
/// finite sample can rise where a fluid's S(k) is low).
pub fn first_peak(k: &[f64], s: &[f64], k_min: f64) -> Option<(f64, f64)> {
    let top = (0..k.len())
        .filter(|&i| k[i] >= k_min && s[i].is_finite())
        .max_by(|&a, &b| s[a].total_cmp(&s[b]))?;
    if top == 0 || top + 1 >= k.len() {
        return Some((k[top], s[top]));
    }
    let (x0, x1, x2) = (k[top - 1], k[top], k[top + 1]);
    let (y0, y1, y2) = (s[top - 1], s[top], s[top + 1]);
    // The parabola's vertex through three points.
    let d = (x0 - x1) * (x0 - x2) * (x1 - x2);
    let a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / d;
    let b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / d;
    let c = (x1 * x2 * (x1 - x2) * y0 + x2 * x0 * (x2 - x0) * y1 + x0 * x1 * (x0 - x1) * y2) / d;
    if a >= 0.0 {
        return Some((x1, y1));
    }
    let xv = (-b / (2.0 * a)).clamp(x0, x2);
    Some((xv, a * xv * xv + b * xv + c))
}

/// `S` at `k`, linear between the shells around it (`None` outside them).
pub fn at(k: &[f64], s: &[f64], at: f64) -> Option<f64> {
    let i = k.windows(2).position(|w| w[0] <= at && at <= w[1])?;
    let f = (at - k[i]) / (k[i + 1] - k[i]);
    Some(s[i] + f * (s[i + 1] - s[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A triangular lattice (the centres of a hexagonal tiling) of cells of
    /// unit area in a box it fills exactly: S(k) peaks at the first Bragg
    /// shell, `4 pi / (sqrt(3) a)`, where it is N over the shell's modes
    /// times the six Bragg peaks (three in the half-plane), and is zero
    /// below it.
    #[test]
    fn a_hexagonal_tiling_peaks_at_its_first_bragg_shell() {
        let a = (2.0 / 3f64.sqrt()).sqrt();
        let (nx, ny) = (16usize, 18usize);
        let (lx, ly) = (nx as f64 * a, ny as f64 * a * 3f64.sqrt() / 2.0);
        let mut points = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let x = (i as f64 + 0.5 * (j % 2) as f64) * a;
                points.push([x, j as f64 * a * 3f64.sqrt() / 2.0]);
            }
        }
        let n = points.len() as f64;
        let waves = WaveVectors::new(lx, ly, K_MAX);
        let all = vec![true; points.len()];
        let [s, alpha] = waves.structure_factors(&points, &all);
        assert_eq!(s, alpha, "every point marked: the two are one");
        let bragg = 4.0 * PI / (3f64.sqrt() * a);
        let (k_peak, _) = first_peak(&waves.shell_k, &s, 0.0).unwrap();
        let top = (0..s.len()).max_by(|&x, &y| s[x].total_cmp(&s[y])).unwrap();
        let width = waves.dk[0].min(waves.dk[1]);
        assert!(
            (waves.shell_k[top] - bragg).abs() < 0.5 * width,
            "peak shell at {}, Bragg {bragg}",
            waves.shell_k[top]
        );
        assert!((k_peak - bragg).abs() < width);
        // Every mode of the shell that is a Bragg vector gives N.
        let expected = 3.0 * n / f64::from(waves.shell_modes[top]);
        assert!(
            (s[top] - expected).abs() < 1e-6 * expected,
            "S = {}, expected {expected}",
            s[top]
        );
        for (i, &k) in waves.shell_k.iter().enumerate() {
            if k < bragg - width {
                assert!(s[i] < 1e-9, "S({k}) = {} below the first peak", s[i]);
            }
        }
        // A shift of every point changes no |rho|.
        let moved: Vec<Vec2> = points.iter().map(|p| [p[0] + 0.37, p[1] - 0.11]).collect();
        let [s2, _] = waves.structure_factors(&moved, &all);
        for (x, y) in s.iter().zip(&s2) {
            assert!((x - y).abs() < 1e-9 * expected);
        }
    }

    /// One point: S(k) = 1 at every k; the alpha set counts only its
    /// points.
    #[test]
    fn a_single_point_scatters_equally_everywhere() {
        let waves = WaveVectors::new(8.0, 8.0, K_MAX);
        let [_, s] = waves.structure_factors(&[[1.3, 2.9], [4.0, 4.0]], &[true, false]);
        assert!(s.iter().all(|&x| (x - 1.0).abs() < 1e-12));
        let [one, none] = waves.structure_factors(&[[1.0, 1.0]], &[false]);
        assert!(one.iter().all(|&x| (x - 1.0).abs() < 1e-12));
        assert!(none.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn the_peak_of_a_parabola_is_found_between_shells() {
        let k: Vec<f64> = (1..20).map(|i| i as f64 * 0.5).collect();
        let s: Vec<f64> = k.iter().map(|&x| 3.0 - (x - 6.1) * (x - 6.1)).collect();
        let (kp, sp) = first_peak(&k, &s, 0.0).unwrap();
        assert!((kp - 6.1).abs() < 1e-9 && (sp - 3.0).abs() < 1e-9);
        assert!((at(&k, &s, 4.5).unwrap() - (3.0 - 1.6 * 1.6)).abs() < 0.3);
        assert_eq!(at(&k, &s, 0.1), None);
    }
}
