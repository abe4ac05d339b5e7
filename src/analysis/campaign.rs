//! A campaign's analysis, refreshed one job result at a time.
//!
//! A new result refreshes its state point (cost: that state point's seeds)
//! and then its p0's collapses and fits (cost: that p0's state points); no
//! other state point is touched, so a refresh does not grow with the jobs
//! finished elsewhere. Seeds are kept in seed order, so the tables do not
//! depend on the order in which results arrived.

use std::cmp::Ordering;
use std::collections::BTreeMap;

use serde::Serialize;

use super::beta::{beta_regime, BetaRegime};
use super::collapse::{collapse, Collapse, Point};
use super::powerlaw::{dynamic_exponent, fit, FitPoint, PowerLaw};
use super::statepoint::{Curves, SeedSample, StatePointData, Summary};
use crate::job::JobResult;
use crate::sim::observe::LagSums;

/// A number used as a key (ordered by `total_cmp`).
#[derive(Clone, Copy, Debug)]
pub struct Num(pub f64);

impl PartialEq for Num {
    fn eq(&self, other: &Self) -> bool {
        self.0.total_cmp(&other.0) == Ordering::Equal
    }
}
impl Eq for Num {}
impl PartialOrd for Num {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Num {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// A state point `(p0, v0, N)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Key {
    pub p0: Num,
    pub v0: Num,
    pub n: usize,
}

impl Key {
    pub fn new(p0: f64, v0: f64, n: usize) -> Self {
        Key {
            p0: Num(p0),
            v0: Num(v0),
            n,
        }
    }
}

/// What the analysis needs of one job result.
#[derive(Clone, Debug, PartialEq)]
pub struct JobSample {
    pub key: Key,
    pub n_alpha: usize,
    pub dr: f64,
    pub lags: Vec<f64>,
    pub seed: SeedSample,
}

impl From<&JobResult> for JobSample {
    fn from(r: &JobResult) -> Self {
        JobSample {
            key: Key::new(r.spec.p0, r.spec.v0, r.spec.n),
            n_alpha: r.n_alpha,
            dr: r.spec.dr,
            lags: r.lags.clone(),
            seed: SeedSample {
                seed: r.spec.seed,
                sums: LagSums {
                    n: r.n.clone(),
                    sum_fs: r.sum_fs.clone(),
                    sum_fs2: r.sum_fs2.clone(),
                    sum_msd: r.sum_msd.clone(),
                },
                shape_index: r.mean_shape_index,
            },
        }
    }
}

/// A length row: per `(p0, v0)`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LengthRow {
    pub p0: f64,
    pub v0: f64,
    pub xi_d: Option<f64>,
    pub xi_d_err: Option<f64>,
    pub chi4_inf: Option<f64>,
    pub chi4_inf_err: Option<f64>,
    pub xi_s: Option<f64>,
    pub xi_s_err: Option<f64>,
    pub tau_inf: Option<f64>,
    pub tau_inf_err: Option<f64>,
    /// `xi_s / xi_d` (both in units of their value at the reference v0).
    pub xi_ratio: Option<f64>,
    /// `S` of the chi4 collapse of this p0.
    pub collapse_quality: Option<f64>,
    /// `S` of the tau collapse of this p0.
    pub collapse_quality_s: Option<f64>,
}

/// One power-law fit, or why there is none.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FitRow {
    pub p0: f64,
    /// `tau`, `chi4_peak`, `xi_d`, `d_eff`.
    pub quantity: &'static str,
    /// The name of the exponent: gamma, delta, nu, gamma_prime.
    pub exponent_name: &'static str,
    /// The exponent as physics.md names it (`-p` for the divergent ones).
    pub exponent: Option<f64>,
    pub exponent_err: Option<f64>,
    pub vc: Option<f64>,
    pub vc_err: Option<f64>,
    pub amplitude: Option<f64>,
    pub amplitude_err: Option<f64>,
    pub chi2: Option<f64>,
    /// The v0 where the fitted tau is 10^3 (tau only).
    pub v_g: Option<f64>,
    /// Where the values come from: `collapse plateau` or `largest N`.
    pub source: &'static str,
    pub points: Vec<FitPoint>,
    /// Why there is no fit, when there is none.
    pub note: Option<String>,
}

/// `z` of one p0 from `xi_d ~ tau^(1/z)`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DynamicExponent {
    pub p0: f64,
    pub z: Option<f64>,
    pub z_err: Option<f64>,
    pub note: Option<String>,
}

/// Everything across the state points of one p0.
#[derive(Clone, Debug, PartialEq)]
pub struct P0Analysis {
    pub p0: f64,
    pub chi4_collapse: Result<Collapse, String>,
    pub tau_collapse: Result<Collapse, String>,
    pub fits: Vec<FitRow>,
    pub z: DynamicExponent,
    /// The beta regime at the largest N of each v0.
    pub beta: Vec<(f64, Option<BetaRegime>)>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct CampaignAnalysis {
    data: BTreeMap<Key, StatePointData>,
    results: BTreeMap<Key, (Summary, Curves)>,
    per_p0: BTreeMap<Num, P0Analysis>,
}

impl CampaignAnalysis {
    pub fn new() -> Self {
        CampaignAnalysis::default()
    }

    /// Every result at once, analysed once (the from-scratch path).
    pub fn from_samples(samples: impl IntoIterator<Item = JobSample>) -> Self {
        let mut analysis = CampaignAnalysis::new();
        for s in samples {
            analysis.insert(s);
        }
        let keys: Vec<Key> = analysis.data.keys().copied().collect();
        for key in &keys {
            analysis.refresh_state_point(key);
        }
        let p0s: Vec<Num> = analysis.data.keys().map(|k| k.p0).collect();
        for p0 in p0s {
            analysis.refresh_p0(p0);
        }
        analysis
    }

    /// Adds one result and refreshes what depends on it; returns its state
    /// point. A seed seen before replaces its earlier sample.
    pub fn add(&mut self, sample: JobSample) -> Key {
        let key = sample.key;
        self.insert(sample);
        self.refresh_state_point(&key);
        self.refresh_p0(key.p0);
        key
    }

    /// Adds several results, refreshing each touched state point and p0
    /// once; returns the touched state points.
    pub fn add_many(&mut self, samples: Vec<JobSample>) -> Vec<Key> {
        let mut keys: Vec<Key> = samples.iter().map(|s| s.key).collect();
        keys.sort();
        keys.dedup();
        for s in samples {
            self.insert(s);
        }
        for key in &keys {
            self.refresh_state_point(key);
        }
        let mut p0s: Vec<Num> = keys.iter().map(|k| k.p0).collect();
        p0s.dedup();
        for p0 in p0s {
            self.refresh_p0(p0);
        }
        keys
    }

    fn insert(&mut self, sample: JobSample) {
        let data = self
            .data
            .entry(sample.key)
            .or_insert_with(|| StatePointData {
                p0: sample.key.p0.0,
                v0: sample.key.v0.0,
                n: sample.key.n,
                n_alpha: sample.n_alpha,
                dr: sample.dr,
                lags: sample.lags.clone(),
                seeds: Vec::new(),
            });
        match data
            .seeds
            .binary_search_by_key(&sample.seed.seed, |s| s.seed)
        {
            Ok(at) => data.seeds[at] = sample.seed,
            Err(at) => data.seeds.insert(at, sample.seed),
        }
    }

    fn refresh_state_point(&mut self, key: &Key) {
        if let Some(data) = self.data.get(key) {
            if data.seeds.iter().all(|s| s.sums.n.len() == data.lags.len()) {
                self.results.insert(*key, data.analyse());
            }
        }
    }

    fn refresh_p0(&mut self, p0: Num) {
        let summaries: Vec<&Summary> = self
            .results
            .iter()
            .filter(|(k, _)| k.p0 == p0)
            .map(|(_, (s, _))| s)
            .collect();
        let analysis = analyse_p0(p0.0, &summaries, &self.results);
        self.per_p0.insert(p0, analysis);
    }

    /// One row per state point, in (p0, v0, N) order.
    pub fn statepoints(&self) -> Vec<Summary> {
        self.results.values().map(|(s, _)| s.clone()).collect()
    }

    pub fn curves(&self, key: &Key) -> Option<&Curves> {
        self.results.get(key).map(|(_, c)| c)
    }

    pub fn p0_analyses(&self) -> impl Iterator<Item = &P0Analysis> {
        self.per_p0.values()
    }

    pub fn lengths(&self) -> Vec<LengthRow> {
        let mut rows = Vec::new();
        for a in self.per_p0.values() {
            let mut v0s: Vec<f64> = self
                .results
                .keys()
                .filter(|k| k.p0.0 == a.p0)
                .map(|k| k.v0.0)
                .collect();
            v0s.dedup();
            let find = |c: &Result<Collapse, String>, v0: f64| {
                c.as_ref()
                    .ok()
                    .and_then(|c| c.points.iter().find(|p| p.v0 == v0).cloned())
            };
            for v0 in v0s {
                let d = find(&a.chi4_collapse, v0);
                let s = find(&a.tau_collapse, v0);
                rows.push(LengthRow {
                    p0: a.p0,
                    v0,
                    xi_d: d.as_ref().map(|l| l.xi),
                    xi_d_err: d.as_ref().and_then(|l| l.xi_err),
                    chi4_inf: d.as_ref().map(|l| l.plateau),
                    chi4_inf_err: d.as_ref().and_then(|l| l.plateau_err),
                    xi_s: s.as_ref().map(|l| l.xi),
                    xi_s_err: s.as_ref().and_then(|l| l.xi_err),
                    tau_inf: s.as_ref().map(|l| l.plateau),
                    tau_inf_err: s.as_ref().and_then(|l| l.plateau_err),
                    xi_ratio: d.as_ref().zip(s.as_ref()).map(|(d, s)| s.xi / d.xi),
                    collapse_quality: a.chi4_collapse.as_ref().ok().map(|c| c.quality),
                    collapse_quality_s: a.tau_collapse.as_ref().ok().map(|c| c.quality),
                });
            }
        }
        rows
    }

    pub fn fits(&self) -> Vec<FitRow> {
        self.per_p0.values().flat_map(|a| a.fits.clone()).collect()
    }
}

/// The values of one quantity per v0 for the power laws: the collapse's
/// plateau where there is a collapse, else the value at the largest N.
fn per_v0(
    summaries: &[&Summary],
    collapse: Option<&Collapse>,
    value: impl Fn(&Summary) -> Option<(f64, f64)>,
) -> (Vec<FitPoint>, &'static str) {
    if let Some(c) = collapse {
        let points = c
            .points
            .iter()
            .map(|l| FitPoint {
                v0: l.v0,
                value: l.plateau,
                error: l.plateau_err.unwrap_or(0.0),
            })
            .collect();
        return (points, "collapse plateau");
    }
    let mut by_v0: BTreeMap<Num, &Summary> = BTreeMap::new();
    for s in summaries {
        let e = by_v0.entry(Num(s.v0)).or_insert(s);
        if s.n > e.n {
            *e = s;
        }
    }
    let points = by_v0
        .values()
        .filter_map(|s| {
            value(s).map(|(value, error)| FitPoint {
                v0: s.v0,
                value,
                error,
            })
        })
        .collect();
    (points, "largest N")
}

fn fit_row(
    p0: f64,
    quantity: &'static str,
    exponent_name: &'static str,
    sign: f64,
    (points, source): (Vec<FitPoint>, &'static str),
) -> FitRow {
    let label = format!("fit:{p0}:{quantity}");
    let result: Result<PowerLaw, String> = fit(&points, &label).map_err(|e| e.to_string());
    match result {
        Ok(f) => FitRow {
            p0,
            quantity,
            exponent_name,
            exponent: Some(sign * f.exponent),
            exponent_err: f.exponent_err,
            vc: Some(f.vc),
            vc_err: f.vc_err,
            amplitude: Some(f.amplitude),
            amplitude_err: f.amplitude_err,
            chi2: Some(f.chi2),
            v_g: if quantity == "tau" {
                f.v0_where(1e3)
            } else {
                None
            },
            source,
            points: f.points,
            note: None,
        },
        Err(note) => FitRow {
            p0,
            quantity,
            exponent_name,
            exponent: None,
            exponent_err: None,
            vc: None,
            vc_err: None,
            amplitude: None,
            amplitude_err: None,
            chi2: None,
            v_g: None,
            source,
            points,
            note: Some(note),
        },
    }
}

fn analyse_p0(
    p0: f64,
    summaries: &[&Summary],
    results: &BTreeMap<Key, (Summary, Curves)>,
) -> P0Analysis {
    let points = |value: &dyn Fn(&Summary) -> Option<(f64, f64)>| -> Vec<Point> {
        summaries
            .iter()
            .filter_map(|s| {
                value(s).map(|(value, error)| Point {
                    v0: s.v0,
                    n: s.n,
                    value,
                    error,
                })
            })
            .collect()
    };
    let chi4 = |s: &Summary| {
        s.chi4_peak
            .filter(|_| !s.chi4_peak_at_edge)
            .map(|v| (v, s.chi4_peak_err.unwrap_or(0.0)))
    };
    let tau = |s: &Summary| {
        s.tau
            .filter(|_| !s.tau_is_lower_bound)
            .map(|v| (v, s.tau_err.unwrap_or(0.0)))
    };
    let d_eff = |s: &Summary| s.d_eff.map(|v| (v, s.d_eff_err.unwrap_or(0.0)));
    let chi4_collapse =
        collapse(&points(&chi4), &format!("collapse:{p0}:chi4")).map_err(|e| e.to_string());
    let tau_collapse =
        collapse(&points(&tau), &format!("collapse:{p0}:tau")).map_err(|e| e.to_string());

    let xi_points: Vec<FitPoint> = chi4_collapse
        .as_ref()
        .map(|c| {
            c.points
                .iter()
                .map(|l| FitPoint {
                    v0: l.v0,
                    value: l.xi,
                    error: l.xi_err.unwrap_or(0.0),
                })
                .collect()
        })
        .unwrap_or_default();
    let fits = vec![
        fit_row(
            p0,
            "tau",
            "gamma",
            -1.0,
            per_v0(summaries, tau_collapse.as_ref().ok(), tau),
        ),
        fit_row(
            p0,
            "chi4_peak",
            "delta",
            -1.0,
            per_v0(summaries, chi4_collapse.as_ref().ok(), chi4),
        ),
        fit_row(p0, "xi_d", "nu", -1.0, (xi_points, "chi4 collapse")),
        fit_row(
            p0,
            "d_eff",
            "gamma_prime",
            1.0,
            per_v0(summaries, None, d_eff),
        ),
    ];

    // z from the collapse lengths against the relaxation times.
    let z = match (&chi4_collapse, &tau_collapse) {
        (Ok(d), Ok(s)) => {
            let pairs: Vec<(f64, f64, f64)> = d
                .points
                .iter()
                .filter_map(|l| {
                    s.points
                        .iter()
                        .find(|t| t.v0 == l.v0)
                        .map(|t| (t.plateau, l.xi, l.xi_err.unwrap_or(0.0)))
                })
                .collect();
            let tau: Vec<f64> = pairs.iter().map(|p| p.0).collect();
            let xi: Vec<f64> = pairs.iter().map(|p| p.1).collect();
            let err: Vec<f64> = pairs.iter().map(|p| p.2).collect();
            match dynamic_exponent(&tau, &xi, &err, &format!("z:{p0}")) {
                Ok((z, z_err)) => DynamicExponent {
                    p0,
                    z: Some(z),
                    z_err,
                    note: None,
                },
                Err(e) => DynamicExponent {
                    p0,
                    z: None,
                    z_err: None,
                    note: Some(e.to_string()),
                },
            }
        }
        _ => DynamicExponent {
            p0,
            z: None,
            z_err: None,
            note: Some("needs both collapses".into()),
        },
    };

    let mut largest: BTreeMap<Num, (usize, &Curves)> = BTreeMap::new();
    for (k, (_, c)) in results.iter().filter(|(k, _)| k.p0.0 == p0) {
        let e = largest.entry(k.v0).or_insert((k.n, c));
        if k.n > e.0 {
            *e = (k.n, c);
        }
    }
    let beta = largest
        .iter()
        .map(|(v0, (_, c))| (v0.0, beta_regime(&c.t, &c.fs)))
        .collect();
    P0Analysis {
        p0,
        chi4_collapse,
        tau_collapse,
        fits,
        z,
        beta,
    }
}
