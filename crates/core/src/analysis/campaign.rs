//! A campaign's analysis, refreshed one job result at a time.
//!
//! A new result refreshes its state point (cost: that state point's seeds)
//! and then its p0's collapses and fits (cost: that p0's state points); no
//! other state point is touched, so a refresh does not grow with the jobs
//! finished elsewhere. Seeds are kept in seed order, so the tables do not
//! depend on the order in which results arrived. What is computed across
//! the state points of one p0 is in [`super::p0`].

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use super::beta::BetaRegime;
use super::flags::FlagKind;
use super::p0::{
    analyse_p0, AnalysisSettings, DynamicExponent, FitRow, LengthRow, P0Analysis, StatePoint,
};
use super::state_point::{Curves, Replicas, SeedSample, StatePointData, StatePointRow};
use crate::job::JobResult;
use crate::sim::observe::LagSums;
use crate::sim::snapshot::Snapshot;

use crate::num::Num;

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

/// `z` and the beta regime of one p0.
#[derive(Clone, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct MctRow {
    pub p0: f64,
    pub z: DynamicExponent,
    pub beta: Vec<BetaAt>,
}

/// The beta regime at one v0 (its largest N), if Fs shows one.
#[derive(Clone, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct BetaAt {
    pub v0: f64,
    pub beta: Option<BetaRegime>,
}

/// What the analysis needs of one job result.
#[derive(Clone, Debug, PartialEq)]
pub struct JobSample {
    pub key: Key,
    pub n_alpha: usize,
    pub dr: f64,
    /// The area and perimeter moduli (lambda_A, lambda_P): the unit of time
    /// is `1/(mu a0)`, so the figures say which moduli their times are at.
    pub moduli: (f64, f64),
    pub lags: Vec<f64>,
    pub t_run: Option<f64>,
    pub seed: SeedSample,
    /// The monolayer at the end of the run, if the job kept it.
    pub snapshot: Option<Arc<Snapshot>>,
}

impl From<&JobResult> for JobSample {
    fn from(r: &JobResult) -> Self {
        JobSample {
            key: Key::new(r.spec.p0, r.spec.v0, r.spec.n),
            n_alpha: r.n_alpha,
            dr: r.spec.model.dr,
            moduli: (r.spec.model.lambda_a, r.spec.model.lambda_p),
            lags: r.lags.clone(),
            t_run: Some(r.spec.run.t_run),
            seed: SeedSample {
                seed: r.spec.seed,
                sums: LagSums {
                    n: r.n.clone(),
                    sum_fs: r.sum_fs.clone(),
                    sum_fs2: r.sum_fs2.clone(),
                    sum_msd: r.sum_msd.clone(),
                },
                shape_index: r.mean_shape_index,
                structure: r.structure.clone(),
                rescued_steps: r.rescued_steps,
            },
            snapshot: r.snapshot.clone().map(Arc::new),
        }
    }
}

/// The analysis of one state point: its row, its curves and the replicas
/// of its seed bootstrap.
#[derive(Clone, Debug, PartialEq)]
struct StatePointResult {
    summary: StatePointRow,
    curves: Curves,
    replicas: Replicas,
}

/// A seed of a state point that failed for good, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct FailedSeed {
    pub key: Key,
    pub seed: u64,
    pub error: String,
}

/// A state point's samples by run length: the campaign's own, and the
/// longer runs `auto_extend` continued them to (ascending). A seed counts
/// once, at its longest run; the state point is analysed at the length
/// most seeds have (the longer on a tie), so it moves to the longer runs
/// once half its seeds are in.
#[derive(Clone, Debug, Default, PartialEq)]
struct Runs(Vec<StatePointData>);

impl Runs {
    fn insert(&mut self, sample: JobSample) {
        let seed = sample.seed.seed;
        let longer = |d: &StatePointData| d.t_run > sample.t_run;
        // A late result of a shorter run whose longer one is in.
        if self.0.iter().any(|d| longer(d) && d.has(seed)) {
            return;
        }
        for d in self.0.iter_mut().filter(|d| d.t_run < sample.t_run) {
            d.seeds.retain(|s| s.seed != seed);
        }
        let at = match self
            .0
            .iter()
            .position(|d| d.t_run == sample.t_run && d.lags == sample.lags)
        {
            Some(at) => at,
            None => {
                let at = self.0.partition_point(|d| d.t_run <= sample.t_run);
                self.0.insert(
                    at,
                    StatePointData {
                        p0: sample.key.p0.0,
                        v0: sample.key.v0.0,
                        n: sample.key.n,
                        n_alpha: sample.n_alpha,
                        dr: sample.dr,
                        lags: sample.lags.clone(),
                        t_run: sample.t_run,
                        seeds: Vec::new(),
                    },
                );
                at
            }
        };
        let data = &mut self.0[at];
        match data.seeds.binary_search_by_key(&seed, |s| s.seed) {
            Ok(i) => data.seeds[i] = sample.seed,
            Err(i) => data.seeds.insert(i, sample.seed),
        }
    }

    /// The run length analysed, and how many seeds other lengths hold.
    fn current(&self) -> Option<(&StatePointData, usize)> {
        let data = self
            .0
            .iter()
            .filter(|d| !d.seeds.is_empty())
            // The last of equals: the longest.
            .max_by_key(|d| d.seeds.len())?;
        let all: usize = self.0.iter().map(|d| d.seeds.len()).sum();
        Some((data, all - data.seeds.len()))
    }
}

/// The longest failure reason a state point's flag quotes.
const REASON_CHARS: usize = 160;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct CampaignAnalysis {
    settings: AnalysisSettings,
    /// Failed seeds per state point, for the state-point table.
    failed: BTreeMap<Key, Vec<FailedSeed>>,
    data: BTreeMap<Key, Runs>,
    results: BTreeMap<Key, StatePointResult>,
    per_p0: BTreeMap<Num, P0Analysis>,
    /// One snapshot per state point: the lowest seed's, so the picture does
    /// not depend on the order results arrive in.
    snapshots: BTreeMap<Key, (u64, Arc<Snapshot>)>,
    /// The (lambda_A, lambda_P) of the results, each pair once.
    moduli: BTreeSet<(Num, Num)>,
}

impl CampaignAnalysis {
    /// An empty analysis with the campaign's `[analysis]` settings.
    pub fn new(settings: AnalysisSettings) -> Self {
        CampaignAnalysis {
            settings,
            ..CampaignAnalysis::default()
        }
    }

    /// Every result at once, analysed once (the from-scratch path).
    pub fn from_samples(
        settings: AnalysisSettings,
        samples: impl IntoIterator<Item = JobSample>,
    ) -> Self {
        let mut analysis = CampaignAnalysis::new(settings);
        for s in samples {
            analysis.insert(s);
        }
        let keys: Vec<Key> = analysis.data.keys().copied().collect();
        for key in &keys {
            analysis.refresh_state_point(key);
        }
        let mut p0s: Vec<Num> = analysis.data.keys().map(|k| k.p0).collect();
        p0s.dedup();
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
        self.moduli
            .insert((Num(sample.moduli.0), Num(sample.moduli.1)));
        if let Some(snapshot) = &sample.snapshot {
            let seed = sample.seed.seed;
            let kept = self
                .snapshots
                .entry(sample.key)
                .or_insert((seed, snapshot.clone()));
            if seed <= kept.0 {
                *kept = (seed, snapshot.clone());
            }
        }
        self.data.entry(sample.key).or_default().insert(sample);
    }

    /// The kept snapshot of each state point that has one, in key order.
    pub fn snapshots(&self) -> impl Iterator<Item = (&Key, &Snapshot)> {
        self.snapshots.iter().map(|(k, (_, s))| (k, s.as_ref()))
    }

    fn refresh_state_point(&mut self, key: &Key) {
        if let Some((data, left_out)) = self.data.get(key).and_then(Runs::current) {
            if data.seeds.iter().all(|s| s.sums.n.len() == data.lags.len()) {
                let (mut summary, curves, replicas) = data.analyse();
                let rescued: Vec<&SeedSample> =
                    data.seeds.iter().filter(|s| s.rescued_steps > 0).collect();
                if !rescued.is_empty() {
                    let steps: u64 = rescued.iter().map(|s| s.rescued_steps).sum();
                    let seeds: Vec<String> = rescued.iter().map(|s| s.seed.to_string()).collect();
                    summary.flags.push(FlagKind::Substeps, format!(
                        "{} of {} seeds took {steps} steps in substeps (seed {}): their moves would have crushed a cell, so this state point is near where the model without T2s breaks down",
                        rescued.len(),
                        data.seeds.len(),
                        seeds.join(", ")
                    ));
                }
                if left_out > 0 {
                    summary.flags.push(FlagKind::MixedRuns, format!(
                        "{left_out} seeds of another run length left out (a run being extended); the row is of t_run = {}",
                        data.t_run.map_or("?".to_string(), |t| t.to_string())
                    ));
                }
                self.results.insert(
                    *key,
                    StatePointResult {
                        summary,
                        curves,
                        replicas,
                    },
                );
            }
        }
    }

    fn refresh_p0(&mut self, p0: Num) {
        let sps: Vec<StatePoint> = self
            .results
            .iter()
            .filter(|(k, _)| k.p0 == p0)
            .map(|(_, r)| StatePoint {
                summary: &r.summary,
                curves: &r.curves,
                replicas: &r.replicas,
            })
            .collect();
        let analysis = analyse_p0(p0.0, &self.settings, &sps);
        self.per_p0.insert(p0, analysis);
    }

    /// Replaces the list of failed seeds (they only annotate the
    /// state-point table; the analysis is of the results there are).
    pub fn set_failures(&mut self, failed: impl IntoIterator<Item = FailedSeed>) {
        self.failed.clear();
        for f in failed {
            self.failed.entry(f.key).or_default().push(f);
        }
    }

    /// Whether `failed` (in store order) is the list set last.
    pub fn failures_are(&self, failed: &[FailedSeed]) -> bool {
        self.failed.values().flatten().eq(failed.iter())
    }

    /// The p0 values analysed, in order.
    pub fn p0s(&self) -> Vec<f64> {
        self.per_p0.keys().map(|p| p.0).collect()
    }

    /// The same analysis with only the state points of `p0`: what a figure
    /// of one p0 is drawn from (the raw samples are left behind, so it is a
    /// view to draw, not one to add results to).
    pub fn only_p0(&self, p0: f64) -> CampaignAnalysis {
        let keep = |k: &Key| k.p0.0 == p0;
        CampaignAnalysis {
            settings: self.settings.clone(),
            failed: self
                .failed
                .iter()
                .filter(|(k, _)| keep(k))
                .map(|(k, v)| (*k, v.clone()))
                .collect(),
            data: BTreeMap::new(),
            results: self
                .results
                .iter()
                .filter(|(k, _)| keep(k))
                .map(|(k, v)| (*k, v.clone()))
                .collect(),
            per_p0: self
                .per_p0
                .iter()
                .filter(|(p, _)| p.0 == p0)
                .map(|(p, v)| (*p, v.clone()))
                .collect(),
            snapshots: self
                .snapshots
                .iter()
                .filter(|(k, _)| keep(k))
                .map(|(k, v)| (*k, v.clone()))
                .collect(),
            moduli: self.moduli.clone(),
        }
    }

    /// The (lambda_A, lambda_P) pairs the results were run at, in order.
    pub fn moduli(&self) -> Vec<(f64, f64)> {
        self.moduli.iter().map(|(a, p)| (a.0, p.0)).collect()
    }

    /// One row per state point, in (p0, v0, N) order; a state point whose
    /// every seed failed has a row of its own, without numbers.
    pub fn statepoints(&self) -> Vec<StatePointRow> {
        let mut rows: BTreeMap<Key, StatePointRow> = self
            .results
            .iter()
            .map(|(k, r)| (*k, r.summary.clone()))
            .collect();
        for (key, failed) in &self.failed {
            let row = rows.entry(*key).or_insert_with(|| StatePointRow {
                p0: key.p0.0,
                v0: key.v0.0,
                n: key.n,
                ..StatePointRow::default()
            });
            row.seeds_failed = failed.len();
            let mut reasons: Vec<String> = Vec::new();
            for f in failed {
                let reason: String = f.error.chars().take(REASON_CHARS).collect();
                if !reasons.contains(&reason) {
                    reasons.push(reason);
                }
            }
            let seeds: Vec<String> = failed.iter().map(|f| f.seed.to_string()).collect();
            let why = format!("seed {} ({})", seeds.join(", "), reasons.join(" / "));
            let kind = if row.seeds == 0 {
                FlagKind::AllFailed
            } else {
                FlagKind::FailedSeeds
            };
            row.flags.push(
                kind,
                if row.seeds == 0 {
                    format!("every seed failed: {why}")
                } else {
                    format!(
                        "{} of {} seeds failed: {why}; the averages are over the survivors",
                        failed.len(),
                        failed.len() + row.seeds
                    )
                },
            );
        }
        rows.into_values()
            .map(|mut row| {
                row.flag_codes = row.flags.codes();
                row
            })
            .collect()
    }

    /// The bootstrap replicas of a state point: resample `r` of two
    /// analyses of the same seeds picks the same seeds, so they compare
    /// paired.
    pub fn replicas(&self, key: &Key) -> Option<&Replicas> {
        self.results.get(key).map(|r| &r.replicas)
    }

    pub fn curves(&self, key: &Key) -> Option<&Curves> {
        self.results.get(key).map(|r| &r.curves)
    }

    pub fn p0_analyses(&self) -> impl Iterator<Item = &P0Analysis> {
        self.per_p0.values()
    }

    /// One row per (p0, v0).
    pub fn lengths(&self) -> Vec<LengthRow> {
        self.per_p0
            .values()
            .flat_map(|a| a.lengths.clone())
            .map(|mut row| {
                row.flag_codes = row.flags.codes();
                row
            })
            .collect()
    }

    /// Per p0: `z` and the beta regime of each v0 (the `mct` table).
    pub fn mct(&self) -> Vec<MctRow> {
        self.per_p0
            .values()
            .map(|a| MctRow {
                p0: a.p0,
                z: {
                    let mut z = a.z.clone();
                    z.flag_codes = z.flags.codes();
                    z
                },
                beta: a
                    .beta
                    .iter()
                    .map(|(v0, beta)| BetaAt {
                        v0: *v0,
                        beta: beta.clone(),
                    })
                    .collect(),
            })
            .collect()
    }

    pub fn fits(&self) -> Vec<FitRow> {
        self.per_p0
            .values()
            .flat_map(|a| a.fits.clone())
            .map(|mut row| {
                row.flag_codes = row.flags.codes();
                row
            })
            .collect()
    }
}
