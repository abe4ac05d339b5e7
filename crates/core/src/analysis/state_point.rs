//! One state point `(p0, v0, N)`: the seeds' sums pooled, and what follows.
//!
//! ```text
//! Fs(t)   = sum(sum_fs) / sum(n)
//! chi4(t) = N_alpha (sum(sum_fs2) / sum(n) - Fs(t)^2)
//! MSD(t)  = sum(sum_msd) / sum(n)
//! ```
//!
//! Errors come from a bootstrap over seeds: jobs are the independent units
//! (the origins inside one job are correlated).

use serde::Serialize;

use super::beta::plateau;
use super::bootstrap::{generator, resample, std_dev, RESAMPLES};
use super::flags::{FlagCodes, FlagKind, Flags};
use super::linefit::line;
use crate::sim::observe::LagSums;
pub use crate::sim::observe::TAU_LEVEL;
use crate::sim::structure::{first_peak, StructureSums};

/// One seed's contribution.
#[derive(Clone, Debug, PartialEq)]
pub struct SeedSample {
    pub seed: u64,
    pub sums: LagSums,
    pub shape_index: Option<f64>,
    /// The seed's summed S(k), when its job measured it.
    pub structure: Option<StructureSums>,
    /// Steps of its run taken in substeps (a move would have crushed a cell).
    pub rescued_steps: u64,
}

/// Everything measured at one state point, from all its seeds so far.
#[derive(Clone, Debug, PartialEq)]
pub struct StatePointData {
    pub p0: f64,
    pub v0: f64,
    pub n: usize,
    pub n_alpha: usize,
    /// The rotational diffusion constant (for `D_0 = v0^2 / (2 D_r)`).
    pub dr: f64,
    /// Lags in time units; the first is 0.
    pub lags: Vec<f64>,
    /// The run length of its jobs, when known (for the run-length flags).
    pub t_run: Option<f64>,
    pub seeds: Vec<SeedSample>,
}

/// A run shorter than this many tau averages few independent
/// relaxations: tau and chi4 carry a bias the seed bootstrap does not see.
pub const MIN_RUN_OVER_TAU: f64 = 20.0;

/// Fewer time origins per seed than this at the chi4 peak's lag flag the
/// state point (`few-origins`).
pub const MIN_ORIGINS: u64 = 10;

/// The longest lag should reach this many tau, so that chi4's peak and
/// Fs's decay are inside the lags.
pub const MIN_LAG_OVER_TAU: f64 = 3.0;

/// The pooled curves with bootstrap errors, one entry per lag.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Curves {
    pub t: Vec<f64>,
    pub fs: Vec<f64>,
    pub fs_err: Vec<Option<f64>>,
    pub chi4: Vec<f64>,
    pub chi4_err: Vec<Option<f64>>,
    pub msd: Vec<f64>,
    pub msd_err: Vec<Option<f64>>,
    /// The shells of the static structure factor, and S(k) of all cells
    /// pooled over seeds (both empty unless the jobs measured it).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub structure_k: Vec<f64>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub structure: Vec<f64>,
}

/// The published numbers of one state point.
#[derive(Clone, Debug, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct StatePointRow {
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    /// Seeds whose results are in the averages.
    pub seeds: usize,
    /// Seeds that failed for good (a crushed cell, say): the averages are
    /// over the survivors only.
    pub seeds_failed: usize,
    pub tau: Option<f64>,
    pub tau_err: Option<f64>,
    /// Fs never fell to 0.3: `tau` is the longest lag, a lower bound.
    pub tau_is_lower_bound: bool,
    pub chi4_peak: Option<f64>,
    pub chi4_peak_err: Option<f64>,
    pub t_peak: Option<f64>,
    /// The maximum is at the longest lag: the peak was not reached.
    pub chi4_peak_at_edge: bool,
    pub d_s: Option<f64>,
    pub d_eff: Option<f64>,
    pub d_eff_err: Option<f64>,
    pub shape_index: Option<f64>,
    pub shape_index_err: Option<f64>,
    /// Fs at its plateau, the flattest point between 0.95 and 0.3, where Fs
    /// falls in two steps (none where it falls in one).
    pub fs_plateau: Option<f64>,
    pub fs_plateau_err: Option<f64>,
    /// The first peak of the static structure factor of all cells, and its
    /// height (when the jobs measured it).
    pub k_max: Option<f64>,
    pub k_max_err: Option<f64>,
    pub s_max: Option<f64>,
    pub s_max_err: Option<f64>,
    /// Why a number of this row should not be read as clean, or is left
    /// out of the collapses and fits.
    pub flags: Flags,
    /// The kinds of `flags`, as codes (set where the table is served).
    pub flag_codes: FlagCodes,
}

/// The bootstrap replicas over seeds of the numbers that the collapses and
/// fits use, one entry per resample (NaN where a resample has none); empty
/// with fewer than two seeds. Resample `r` of every state point is used
/// together, so the collapses and fits are refitted per resample.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Replicas {
    pub tau: Vec<f64>,
    pub chi4_peak: Vec<f64>,
    pub d_eff: Vec<f64>,
    pub fs_plateau: Vec<f64>,
}

/// Fs, chi4, MSD of pooled sums.
pub fn pooled_curves(sums: &LagSums, n_alpha: usize) -> PooledCurves {
    let len = sums.n.len();
    let (mut fs, mut chi4, mut msd) = (
        Vec::with_capacity(len),
        Vec::with_capacity(len),
        Vec::with_capacity(len),
    );
    for l in 0..len {
        let n = sums.n[l] as f64;
        if n == 0.0 {
            fs.push(f64::NAN);
            chi4.push(f64::NAN);
            msd.push(f64::NAN);
            continue;
        }
        let f = sums.sum_fs[l] / n;
        fs.push(f);
        chi4.push(n_alpha as f64 * (sums.sum_fs2[l] / n - f * f));
        msd.push(sums.sum_msd[l] / n);
    }
    PooledCurves { fs, chi4, msd }
}

/// The lag where `fs` first falls to `level`, interpolated linearly in
/// `log t` (linearly in `t` from lag 0); `(tau, is_lower_bound)`. When it
/// never falls that far, the longest lag with data is a lower bound.
pub fn relaxation_time(t: &[f64], fs: &[f64], level: f64) -> Option<(f64, bool)> {
    let valid: Vec<usize> = (0..t.len()).filter(|&i| fs[i].is_finite()).collect();
    for w in valid.windows(2) {
        let (a, b) = (w[0], w[1]);
        if fs[a] > level && fs[b] <= level {
            let frac = (fs[a] - level) / (fs[a] - fs[b]);
            let tau = if t[a] > 0.0 {
                (t[a].ln() + frac * (t[b].ln() - t[a].ln())).exp()
            } else {
                t[a] + frac * (t[b] - t[a])
            };
            return Some((tau, false));
        }
    }
    let last = *valid.last()?;
    if fs[last] <= level {
        // Already below at the first lag with data.
        return Some((t[last], false));
    }
    Some((t[last], true))
}

/// The maximum of `chi4` over lags `t > 0`, refined by a parabola in
/// `log t` through the top three lags: `(chi4_peak, t_peak, at_edge)`.
pub fn chi4_peak(t: &[f64], chi4: &[f64]) -> Option<(f64, f64, bool)> {
    let candidates: Vec<usize> = (0..t.len())
        .filter(|&i| t[i] > 0.0 && chi4[i].is_finite())
        .collect();
    let &best = candidates
        .iter()
        .max_by(|&&a, &&b| chi4[a].total_cmp(&chi4[b]))?;
    let pos = candidates.iter().position(|&i| i == best)?;
    if pos == 0 || pos + 1 == candidates.len() {
        return Some((chi4[best], t[best], pos + 1 == candidates.len()));
    }
    let (i0, i1, i2) = (candidates[pos - 1], best, candidates[pos + 1]);
    let (x0, x1, x2) = (t[i0].ln(), t[i1].ln(), t[i2].ln());
    let (y0, y1, y2) = (chi4[i0], chi4[i1], chi4[i2]);
    // The parabola through three points, in Lagrange form.
    let d0 = (x0 - x1) * (x0 - x2);
    let d1 = (x1 - x0) * (x1 - x2);
    let d2 = (x2 - x0) * (x2 - x1);
    let a = y0 / d0 + y1 / d1 + y2 / d2;
    let b = -(y0 * (x1 + x2) / d0 + y1 * (x0 + x2) / d1 + y2 * (x0 + x1) / d2);
    let c = y0 * x1 * x2 / d0 + y1 * x0 * x2 / d1 + y2 * x0 * x1 / d2;
    if a >= 0.0 {
        return Some((chi4[best], t[best], false));
    }
    let xv = (-b / (2.0 * a)).clamp(x0, x2);
    Some((a * xv * xv + b * xv + c, xv.exp(), false))
}

/// `D_s`: a quarter of the least-squares slope of MSD against t over the
/// last decade of lags, if MSD is diffusive there (local log-log slope
/// between 0.8 and 1.2); otherwise `None`.
pub fn self_diffusion(t: &[f64], msd: &[f64]) -> Option<f64> {
    let t_last = t
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max);
    let idx: Vec<usize> = (0..t.len())
        .filter(|&i| t[i] >= t_last / 10.0 && t[i] > 0.0 && msd[i].is_finite() && msd[i] > 0.0)
        .collect();
    if idx.len() < 3 {
        return None;
    }
    let (first, last) = (idx[0], *idx.last()?);
    let log_slope = (msd[last].ln() - msd[first].ln()) / (t[last].ln() - t[first].ln());
    if !(0.8..=1.2).contains(&log_slope) {
        return None;
    }
    let ts: Vec<f64> = idx.iter().map(|&i| t[i]).collect();
    let ms: Vec<f64> = idx.iter().map(|&i| msd[i]).collect();
    Some(line(&ts, &ms).slope / 4.0)
}

/// Fs, chi4 and MSD per lag, of pooled sums (NaN at a lag without samples).
pub struct PooledCurves {
    pub fs: Vec<f64>,
    pub chi4: Vec<f64>,
    pub msd: Vec<f64>,
}

/// The estimates of one set of pooled sums.
struct Estimates {
    tau: Option<(f64, bool)>,
    peak: Option<(f64, f64, bool)>,
    d_s: Option<f64>,
    shape: Option<f64>,
    plateau: Option<f64>,
    /// The first peak of S(k), `(k, S)`.
    structure_peak: Option<(f64, f64)>,
}

/// Per bootstrap resample of the seeds, its estimates (NaN where it has
/// none), and per lag its pooled curves' values.
#[derive(Default)]
struct Resampled {
    taus: Vec<f64>,
    peaks: Vec<f64>,
    deffs: Vec<f64>,
    shapes: Vec<f64>,
    plateaus: Vec<f64>,
    k_peaks: Vec<f64>,
    s_peaks: Vec<f64>,
    /// tau where it is no bound, and the chi4 peak where it is not at the
    /// edge: the collapses' replicas.
    rep_tau: Vec<f64>,
    rep_peak: Vec<f64>,
    /// Fs, chi4 and the MSD.
    per_lag: Vec<[Vec<f64>; 3]>,
}

/// S(k) is searched for its first peak above this `|k|` (a finite sample's
/// few longest waves can scatter more than a confluent sheet's low S there).
pub const STRUCTURE_PEAK_K_MIN: f64 = 2.0;

impl StatePointData {
    /// Whether `seed` is among its seeds.
    pub fn has(&self, seed: u64) -> bool {
        self.seeds.binary_search_by_key(&seed, |s| s.seed).is_ok()
    }

    fn pooled(&self, picks: &[usize]) -> LagSums {
        let mut sums = LagSums::zeros(self.lags.len());
        for &i in picks {
            sums.add(&self.seeds[i].sums);
        }
        sums
    }

    fn estimate(&self, picks: &[usize]) -> (Estimates, PooledCurves) {
        let curves = pooled_curves(&self.pooled(picks), self.n_alpha);
        let shapes: Vec<f64> = picks
            .iter()
            .filter_map(|&i| self.seeds[i].shape_index)
            .collect();
        let structure = self.pooled_structure(picks);
        let estimates = Estimates {
            tau: relaxation_time(&self.lags, &curves.fs, TAU_LEVEL),
            peak: chi4_peak(&self.lags, &curves.chi4),
            d_s: self_diffusion(&self.lags, &curves.msd),
            shape: (!shapes.is_empty()).then(|| shapes.iter().sum::<f64>() / shapes.len() as f64),
            plateau: plateau(&self.lags, &curves.fs).map(|p| p.1),
            structure_peak: structure.and_then(|(k, s)| first_peak(&k, &s, STRUCTURE_PEAK_K_MIN)),
        };
        (estimates, curves)
    }

    /// The shells and S(k) of all cells over the picked seeds that measured
    /// it on the same shells (every snapshot weighs the same).
    fn pooled_structure(&self, picks: &[usize]) -> Option<(Vec<f64>, Vec<f64>)> {
        let first = picks
            .iter()
            .find_map(|&i| self.seeds[i].structure.as_ref())?;
        let mut sum = vec![0.0; first.k.len()];
        let mut samples = 0;
        for &i in picks {
            if let Some(s) = self.seeds[i].structure.as_ref().filter(|s| s.k == first.k) {
                for (a, b) in sum.iter_mut().zip(&s.sum_all) {
                    *a += b;
                }
                samples += s.samples;
            }
        }
        (samples > 0).then(|| {
            let s = sum.iter().map(|x| x / samples as f64).collect();
            (first.k.clone(), s)
        })
    }

    fn d0(&self) -> Option<f64> {
        (self.v0 > 0.0 && self.dr > 0.0).then(|| self.v0 * self.v0 / (2.0 * self.dr))
    }

    fn label(&self) -> String {
        format!("{}:{}:{}", self.p0, self.v0, self.n)
    }

    /// The summary, the curves and the replicas, with bootstrap errors over
    /// seeds.
    pub fn analyse(&self) -> (StatePointRow, Curves, Replicas) {
        let all: Vec<usize> = (0..self.seeds.len()).collect();
        let (central, PooledCurves { fs, chi4, msd }) = self.estimate(&all);
        let d0 = self.d0();
        let r = self.resampled(d0);
        let err = |v: &[f64]| {
            if self.seeds.len() >= 2 {
                std_dev(v)
            } else {
                None
            }
        };
        // A number that only some resamples have (a plateau found in a
        // few of them) has no honest spread: the rest are not counted.
        let err_of_most = |v: &[f64]| {
            let found = v.iter().filter(|x| x.is_finite()).count();
            if found as f64 >= 0.9 * v.len() as f64 {
                err(v)
            } else {
                None
            }
        };
        let summary = StatePointRow {
            p0: self.p0,
            v0: self.v0,
            n: self.n,
            seeds: self.seeds.len(),
            seeds_failed: 0,
            tau: central.tau.map(|t| t.0),
            tau_err: err(&r.taus),
            tau_is_lower_bound: central.tau.is_some_and(|t| t.1),
            chi4_peak: central.peak.map(|p| p.0),
            chi4_peak_err: err(&r.peaks),
            t_peak: central.peak.map(|p| p.1),
            chi4_peak_at_edge: central.peak.is_some_and(|p| p.2),
            d_s: central.d_s,
            d_eff: central.d_s.zip(d0).map(|(d, d0)| d / d0),
            d_eff_err: err(&r.deffs),
            shape_index: central.shape,
            shape_index_err: err(&r.shapes),
            fs_plateau: central.plateau,
            fs_plateau_err: central.plateau.and(err_of_most(&r.plateaus)),
            k_max: central.structure_peak.map(|p| p.0),
            k_max_err: central.structure_peak.and(err_of_most(&r.k_peaks)),
            s_max: central.structure_peak.map(|p| p.1),
            s_max_err: central.structure_peak.and(err_of_most(&r.s_peaks)),
            flags: self.flags(&central),
            flag_codes: FlagCodes::default(),
        };
        let (structure_k, structure) = self.pooled_structure(&all).unwrap_or_default();
        let curves = Curves {
            t: self.lags.clone(),
            fs,
            fs_err: r.per_lag.iter().map(|p| err(&p[0])).collect(),
            chi4,
            chi4_err: r.per_lag.iter().map(|p| err(&p[1])).collect(),
            msd,
            msd_err: r.per_lag.iter().map(|p| err(&p[2])).collect(),
            structure_k,
            structure,
        };
        let replicas = Replicas {
            tau: r.rep_tau,
            chi4_peak: r.rep_peak,
            d_eff: r.deffs,
            fs_plateau: r.plateaus,
        };
        (summary, curves, replicas)
    }

    /// The estimates of every bootstrap resample of the seeds (none with
    /// fewer than two seeds); `d0` scales the diffusion.
    fn resampled(&self, d0: Option<f64>) -> Resampled {
        let mut rng = generator(&self.label());
        let mut r = Resampled {
            per_lag: (0..self.lags.len())
                .map(|_| [Vec::new(), Vec::new(), Vec::new()])
                .collect(),
            ..Resampled::default()
        };
        if self.seeds.len() >= 2 {
            for _ in 0..RESAMPLES {
                let picks = resample(&mut rng, self.seeds.len());
                let (e, pooled) = self.estimate(&picks);
                r.taus.push(e.tau.map_or(f64::NAN, |t| t.0));
                r.peaks.push(e.peak.map_or(f64::NAN, |p| p.0));
                // A resample whose tau is a bound or whose peak is at the
                // edge has no value for the collapses, as such a central one.
                r.rep_tau
                    .push(e.tau.filter(|t| !t.1).map_or(f64::NAN, |t| t.0));
                r.rep_peak
                    .push(e.peak.filter(|p| !p.2).map_or(f64::NAN, |p| p.0));
                r.deffs.push(match (e.d_s, d0) {
                    (Some(d), Some(d0)) => d / d0,
                    _ => f64::NAN,
                });
                r.shapes.push(e.shape.unwrap_or(f64::NAN));
                r.plateaus.push(e.plateau.unwrap_or(f64::NAN));
                r.k_peaks.push(e.structure_peak.map_or(f64::NAN, |p| p.0));
                r.s_peaks.push(e.structure_peak.map_or(f64::NAN, |p| p.1));
                for (l, at_lag) in r.per_lag.iter_mut().enumerate() {
                    at_lag[0].push(pooled.fs[l]);
                    at_lag[1].push(pooled.chi4[l]);
                    at_lag[2].push(pooled.msd[l]);
                }
            }
        }
        r
    }

    /// The flags of the state point at its `central` estimates.
    fn flags(&self, central: &Estimates) -> Flags {
        let mut flags = Flags::default();
        if self.seeds.len() < 2 {
            flags.push(
                FlagKind::FewSeeds,
                "one seed: no error bar, left out of the collapses and fits",
            );
        }
        if central.tau.is_some_and(|t| t.1) {
            flags.push(
                FlagKind::LowerBound,
                "tau is a lower bound: Fs never fell to 0.3, left out of the tau collapse and fits",
            );
        }
        if central.peak.is_some_and(|p| p.2) {
            flags.push(FlagKind::PeakAtEdge, "chi4 peaks at the longest lag: not reached, left out of the chi4 collapse and fits");
        }
        // chi4 is a variance over time origins: from a handful of them per
        // seed its peak is noise, whatever the seeds.
        if let Some((_, t_peak, _)) = central.peak {
            let at = self.lags.iter().position(|&l| l >= t_peak);
            let fewest = at.and_then(|l| self.seeds.iter().map(|s| s.sums.n[l]).min());
            if let Some(n) = fewest.filter(|&n| n < MIN_ORIGINS) {
                flags.push(
                    FlagKind::FewOrigins,
                    format!(
                        "chi4 from {n} time origins per seed at its peak (fewer than {MIN_ORIGINS}): run longer or shorten origin_interval"
                    ),
                );
            }
        }
        // Run lengths that do not fit the state point (a lower-bound tau
        // is flagged above already).
        if let Some((tau, false)) = central.tau {
            if self.t_run.is_some_and(|t| t < MIN_RUN_OVER_TAU * tau) {
                flags.push(
                    FlagKind::ShortRun,
                    "t_run < 20 tau: few independent relaxations in each run; run longer",
                );
            }
            if self
                .lags
                .last()
                .is_some_and(|&l| l < MIN_LAG_OVER_TAU * tau)
            {
                flags.push(
                    FlagKind::ShortLags,
                    "t_lag_max < 3 tau: the lags end before Fs has decayed; raise t_lag_max",
                );
            }
        }
        flags
    }
}
