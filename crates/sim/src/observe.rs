//! The mergeable measurements of one trajectory (docs/model.md §2).
//!
//! Cell positions are area-weighted centroids, unwrapped by adding the
//! minimum-image increment between consecutive samples, with the mean over
//! all cells subtracted (self-propulsion does not conserve momentum). Time
//! origins open every `origin_interval`; each keeps its own copy of the
//! positions (and, for cage-relative displacements, its neighbour lists)
//! until it has been compared at every lag, then it is dropped: memory is
//! bounded by the open origins, never by the length of the run.
//!
//! For each lag the sampler accumulates over origins
//!
//! ```text
//! n        the number of origins compared at that lag
//! sum_fs   sum of Fs~(k, t; t0) = (1/N_alpha) sum_{i in alpha} J0(k |dr_i|)
//! sum_fs2  sum of Fs~^2
//! sum_msd  sum of (1/N) sum_i |dr_i|^2
//! ```
//!
//! sums, so that jobs merge by addition.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::dynamics::Simulation;
use super::error::SimError;
use super::geometry::Vec2;
use super::mesh::{CellType, Mesh};
use super::structure::{self, StructureSums, WaveVectors};

/// How a displacement is measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Displacement {
    /// Relative to the mean displacement of all cells.
    #[default]
    Plain,
    /// Relative to the mean displacement of the cell's neighbours at the time
    /// origin, which removes the long-wavelength (Mermin–Wagner) motion.
    CageRelative,
}

/// The point of a cell whose motion is measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Centre {
    /// The area-weighted centroid of the polygon.
    #[default]
    Centroid,
    /// The mean of the polygon's vertices (cellGPU's choice).
    VertexMean,
}

impl Centre {
    pub fn is_default(&self) -> bool {
        *self == Centre::default()
    }
}

/// What is done with the sheet's mean displacement.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Drift {
    /// Subtracted from every cell's displacement (self-propulsion does not
    /// conserve momentum, so the sheet as a whole wanders).
    #[default]
    Subtracted,
    /// Kept: displacements are taken in the box's frame.
    Kept,
}

impl Drift {
    pub fn is_default(&self) -> bool {
        *self == Drift::default()
    }
}

/// The value of Fs that defines tau (the analysis's tau, and a snapshot's
/// default lag).
pub const TAU_LEVEL: f64 = 0.3;

/// What to sample and when, in whole steps and samples.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SamplingPlan {
    /// Steps between two samples (`dt_sample / dt`).
    pub steps_per_sample: u64,
    /// Samples between two time origins (`origin_interval / dt_sample`).
    pub samples_per_origin: u64,
    /// The lags, in samples, ascending, starting at 0.
    pub lags: Vec<u64>,
    /// The wave number `k` of Fs.
    pub wave_number: f64,
    pub displacement: Displacement,
    /// Checkpoints from before these conventions carry neither, and took
    /// their defaults.
    #[serde(default)]
    pub centre: Centre,
    #[serde(default)]
    pub drift: Drift,
    /// Measure Fs (needs the position tracking).
    pub fs: bool,
    /// Measure the MSD (needs the position tracking).
    pub msd: bool,
    /// Measure the mean shape index.
    pub shape: bool,
    /// Samples between two snapshots of the structure factor, at time
    /// origins (0: not measured).
    #[serde(default)]
    pub structure_every: u64,
}

/// Lags from 1 to `last` samples, `per_decade` per decade, log spaced and
/// rounded to whole samples, with 0 in front and `last` at the end.
pub fn log_spaced_lags(last: u64, per_decade: u32) -> Vec<u64> {
    let mut lags = vec![0];
    if last == 0 {
        return lags;
    }
    let mut j = 0u32;
    loop {
        let lag = libm::pow(10.0, j as f64 / per_decade as f64).round() as u64;
        if lag > last {
            break;
        }
        if lags.last() != Some(&lag) {
            lags.push(lag);
        }
        j += 1;
    }
    if lags.last() != Some(&last) {
        lags.push(last);
    }
    lags
}

/// The per-lag sums of one or more trajectories.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LagSums {
    pub n: Vec<u64>,
    pub sum_fs: Vec<f64>,
    pub sum_fs2: Vec<f64>,
    pub sum_msd: Vec<f64>,
}

impl LagSums {
    pub fn zeros(lags: usize) -> Self {
        LagSums {
            n: vec![0; lags],
            sum_fs: vec![0.0; lags],
            sum_fs2: vec![0.0; lags],
            sum_msd: vec![0.0; lags],
        }
    }

    /// Adds another set of sums over the same lags.
    pub fn add(&mut self, other: &LagSums) {
        assert_eq!(self.n.len(), other.n.len(), "sums over different lag grids");
        for l in 0..self.n.len() {
            self.n[l] += other.n[l];
            self.sum_fs[l] += other.sum_fs[l];
            self.sum_fs2[l] += other.sum_fs2[l];
            self.sum_msd[l] += other.sum_msd[l];
        }
    }
}

/// What a finished sampler hands back.
#[derive(Clone, Debug, PartialEq)]
pub struct Observations {
    pub sums: LagSums,
    /// Mean of `p_i / sqrt(a_i)` over cells and samples (NaN if not measured).
    pub mean_shape_index: f64,
    pub samples: u64,
    /// The summed S(k), when the plan asks for it.
    pub structure: Option<StructureSums>,
}

/// One open time origin.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Origin {
    sample: u64,
    /// Centred unwrapped positions at the origin.
    positions: Vec<Vec2>,
    /// Neighbours of each cell at the origin (CSR), for cage-relative
    /// displacements only.
    neighbours: Option<(Vec<u32>, Vec<u32>)>,
    /// Index into the plan's lags of the next comparison.
    next_lag: usize,
}

/// Samples one trajectory.
/// Its whole state serialises (a checkpoint keeps the open time origins).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Sampler {
    plan: SamplingPlan,
    alpha: Vec<bool>,
    n_alpha: usize,
    /// Unwrapped centroids and the wrapped ones of the last sample.
    unwrapped: Vec<Vec2>,
    last_centroid: Vec<Vec2>,
    centred: Vec<Vec2>,
    displacement: Vec<Vec2>,
    origins: VecDeque<Origin>,
    sums: LagSums,
    sample: u64,
    shape_sum: f64,
    shape_samples: u64,
    /// A polygon unwrapped, for the vertex mean.
    #[serde(skip)]
    local: Vec<Vec2>,
    #[serde(default)]
    structure: Option<StructureSums>,
    /// The box's wave vectors, built at the first snapshot of S(k).
    #[serde(skip)]
    waves: Option<WaveVectors>,
}

impl Sampler {
    /// Starts sampling; the current state is sample 0 (and the first
    /// origin).
    pub fn new(plan: SamplingPlan, sim: &mut Simulation) -> Result<Self, SimError> {
        let mesh = sim.mesh();
        let alpha: Vec<bool> = mesh
            .cell_type
            .iter()
            .map(|&t| t == CellType::Alpha)
            .collect();
        let n_alpha = alpha.iter().filter(|&&a| a).count();
        let n = mesh.cell_count();
        let lags = plan.lags.len();
        let mut sampler = Sampler {
            plan,
            alpha,
            n_alpha,
            unwrapped: vec![[0.0; 2]; n],
            last_centroid: vec![[0.0; 2]; n],
            centred: vec![[0.0; 2]; n],
            displacement: vec![[0.0; 2]; n],
            origins: VecDeque::new(),
            sums: LagSums::zeros(lags),
            sample: 0,
            shape_sum: 0.0,
            shape_samples: 0,
            local: Vec::new(),
            structure: None,
            waves: None,
        };
        sampler.measure(sim, true)?;
        Ok(sampler)
    }

    /// Records the next sample (`steps_per_sample` steps after the last).
    pub fn sample(&mut self, sim: &mut Simulation) -> Result<(), SimError> {
        self.sample += 1;
        self.measure(sim, false)
    }

    pub fn finish(self) -> Observations {
        Observations {
            sums: self.sums,
            mean_shape_index: if self.shape_samples > 0 {
                self.shape_sum / self.shape_samples as f64
            } else {
                f64::NAN
            },
            samples: self.sample + 1,
            structure: self.structure,
        }
    }

    fn measure(&mut self, sim: &mut Simulation, first: bool) -> Result<(), SimError> {
        let track = self.plan.fs || self.plan.msd;
        let structure =
            self.plan.structure_every > 0 && self.sample.is_multiple_of(self.plan.structure_every);
        let centres = track || structure;
        if !centres && !self.plan.shape {
            return Ok(());
        }
        // The shapes come from the force kernel, which then skips its pass
        // at the next step.
        let (mesh, shapes) = sim.cell_shapes()?;
        let torus = mesh.torus;
        let mut shape_sum = 0.0;
        for (c, shape) in shapes.iter().enumerate() {
            shape_sum += shape.perimeter / shape.area.sqrt();
            if centres {
                let centre = match self.plan.centre {
                    Centre::Centroid => shape.centroid,
                    Centre::VertexMean => mesh.cell_vertex_mean(c, &mut self.local),
                };
                if first {
                    self.unwrapped[c] = centre;
                } else {
                    let d = torus.delta(self.last_centroid[c], centre);
                    self.unwrapped[c] = [self.unwrapped[c][0] + d[0], self.unwrapped[c][1] + d[1]];
                }
                self.last_centroid[c] = centre;
            }
        }
        if structure {
            let side = torus.side();
            let waves = self
                .waves
                .get_or_insert_with(|| WaveVectors::new(side, side, structure::K_MAX));
            let sums = self
                .structure
                .get_or_insert_with(|| StructureSums::zeros(waves.shell_k.clone()));
            let [all, of_alpha] = waves.structure_factors(&self.last_centroid, &self.alpha);
            for (sum, s) in sums.sum_all.iter_mut().zip(all) {
                *sum += s;
            }
            for (sum, s) in sums.sum_alpha.iter_mut().zip(of_alpha) {
                *sum += s;
            }
            sums.samples += 1;
        }
        if self.plan.shape {
            self.shape_sum += shape_sum / mesh.cell_count() as f64;
            self.shape_samples += 1;
        }
        if !track {
            return Ok(());
        }
        let n = mesh.cell_count() as f64;
        let (mx, my) = match self.plan.drift {
            Drift::Subtracted => {
                let (sx, sy) = self
                    .unwrapped
                    .iter()
                    .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
                (sx / n, sy / n)
            }
            Drift::Kept => (0.0, 0.0),
        };
        for (c, p) in self.centred.iter_mut().zip(&self.unwrapped) {
            *c = [p[0] - mx, p[1] - my];
        }
        if self.sample.is_multiple_of(self.plan.samples_per_origin) {
            let neighbours = match self.plan.displacement {
                Displacement::Plain => None,
                Displacement::CageRelative => Some(cell_neighbours(mesh)),
            };
            self.origins.push_back(Origin {
                sample: self.sample,
                positions: self.centred.clone(),
                neighbours,
                next_lag: 0,
            });
        }
        for o in 0..self.origins.len() {
            let origin = &self.origins[o];
            let lag_index = origin.next_lag;
            if self.sample - origin.sample == self.plan.lags[lag_index] {
                let (fs, msd) = self.compare(o);
                self.sums.n[lag_index] += 1;
                self.sums.sum_fs[lag_index] += fs;
                self.sums.sum_fs2[lag_index] += fs * fs;
                self.sums.sum_msd[lag_index] += msd;
                self.origins[o].next_lag += 1;
            }
        }
        // Origins are opened in order and share one lag list, so the ones
        // done are at the front.
        while self
            .origins
            .front()
            .is_some_and(|o| o.next_lag == self.plan.lags.len())
        {
            self.origins.pop_front();
        }
        Ok(())
    }

    /// `Fs~` of the alpha cells and the MSD of all cells, between origin `o`
    /// and now.
    fn compare(&mut self, o: usize) -> (f64, f64) {
        let origin = &self.origins[o];
        for ((d, now), then) in self
            .displacement
            .iter_mut()
            .zip(&self.centred)
            .zip(&origin.positions)
        {
            *d = [now[0] - then[0], now[1] - then[1]];
        }
        let k = self.plan.wave_number;
        let (want_fs, want_msd) = (self.plan.fs, self.plan.msd);
        let (mut fs, mut msd) = (0.0, 0.0);
        match &origin.neighbours {
            None => {
                for (d, &is_alpha) in self.displacement.iter().zip(&self.alpha) {
                    let r2 = d[0] * d[0] + d[1] * d[1];
                    msd += r2;
                    if want_fs && is_alpha {
                        fs += libm::j0(k * r2.sqrt());
                    }
                }
            }
            Some((start, list)) => {
                for c in 0..self.displacement.len() {
                    let nb = &list[start[c] as usize..start[c + 1] as usize];
                    let (mut ax, mut ay) = (0.0, 0.0);
                    for &j in nb {
                        ax += self.displacement[j as usize][0];
                        ay += self.displacement[j as usize][1];
                    }
                    let inv = 1.0 / nb.len() as f64;
                    let d = self.displacement[c];
                    let (dx, dy) = (d[0] - ax * inv, d[1] - ay * inv);
                    let r2 = dx * dx + dy * dy;
                    msd += r2;
                    if want_fs && self.alpha[c] {
                        fs += libm::j0(k * r2.sqrt());
                    }
                }
            }
        }
        // An observable not asked for is reported as 0 (its sums stay empty
        // in the job result); the squared lengths cost nothing next to J0.
        let fs = if want_fs {
            fs / self.n_alpha as f64
        } else {
            0.0
        };
        let msd = if want_msd {
            msd / self.displacement.len() as f64
        } else {
            0.0
        };
        (fs, msd)
    }
}

/// The cells sharing an edge with each cell, as CSR (`start`, `list`). In a
/// degree-3 mesh the cells around a cell's vertices are exactly those.
pub fn cell_neighbours(mesh: &Mesh) -> (Vec<u32>, Vec<u32>) {
    let mut start = Vec::with_capacity(mesh.cell_count() + 1);
    let mut list = Vec::with_capacity(6 * mesh.cell_count());
    start.push(0);
    for (c, vs) in mesh.cells.iter().enumerate() {
        let from = list.len();
        for &v in vs {
            for &other in &mesh.vertex_cells[v as usize] {
                if other as usize != c && !list[from..].contains(&other) {
                    list.push(other);
                }
            }
        }
        start.push(list.len() as u32);
    }
    (start, list)
}
