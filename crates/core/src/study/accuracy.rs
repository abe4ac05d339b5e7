//! `avmfss study accuracy`: what the time step costs in accuracy and in
//! time, at the state points a campaign names. Every rung of a ladder of
//! (integrator, dt) runs the campaign's grid with the same seeds, and every
//! comparison is paired: resample `r` of the seed bootstrap picks the same
//! seeds on every rung, so a ratio's spread over resamples is the paired
//! error, not the sum of two.
//!
//! Each observable is compared with the reference rung (Euler at its
//! smallest step) and with its limit dt -> 0, a straight line in dt through
//! the Euler rungs (Euler is first order), fitted per resample. Two rungs of
//! one integrator also give a limit of their own (the line through the two),
//! whose error and cost say whether two cheap rungs beat one expensive one.

use serde::Serialize;

use crate::analysis::campaign::{CampaignAnalysis, Key};
use crate::analysis::state_point::{Replicas, StatePointRow};
use crate::campaign::{CampaignSpec, DtRow, DtTable, Step};
use crate::sim::Integrator;

/// One (integrator, dt) of the ladder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rung {
    pub integrator: Integrator,
    pub dt: f64,
}

impl Rung {
    /// The rung's campaign name, `<base>-<integrator>-dt<dt>-sample<dt_sample>-<k>seeds`:
    /// a ladder of other steps samples otherwise, and other seeds are
    /// another comparison, so each is a campaign of its own (their jobs are
    /// shared: nothing runs twice).
    pub fn campaign_name(&self, base: &str, dt_sample: f64, seeds: u64) -> String {
        format!(
            "{base}-{}-dt{}-sample{dt_sample}-{seeds}seeds",
            self.integrator.name(),
            self.dt
        )
    }
}

/// Steps are compared on a grid of a millionth of a time unit.
const STEP_UNIT: f64 = 1e-6;

fn units(dt: f64) -> Option<u64> {
    let u = (dt / STEP_UNIT).round();
    (dt > 0.0 && dt.is_finite() && ((u * STEP_UNIT - dt) / dt).abs() < 1e-9).then_some(u as u64)
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// One campaign per rung: the base's grid, seeds and run lengths, with the
/// rung's integrator and dt, and a sampling every rung's step divides (the
/// base's `dt_sample` rounded to a multiple of all the steps), so that every
/// rung samples the same times.
pub fn rung_campaigns(base: &CampaignSpec, rungs: &[Rung]) -> Result<Vec<CampaignSpec>, String> {
    if rungs.is_empty() {
        return Err("the ladder has no rung: give --dts and --integrators".into());
    }
    if !base.target.is_none() {
        return Err("the base has a [target]: targets add seeds or lengthen runs per rung, and the rungs would no longer share their seeds and lengths; drop it".into());
    }
    if base.grid.seeds.count() < 2 {
        return Err("the base has one seed: a rung's error, and so every comparison, needs 2 or more (8 or more to mean much)".into());
    }
    let mut lcm: u64 = 1;
    for (i, r) in rungs.iter().enumerate() {
        let u = units(r.dt).ok_or_else(|| {
            format!(
                "dt = {} is not a positive multiple of {STEP_UNIT}; the rungs must share a sampling grid",
                r.dt
            )
        })?;
        if rungs[..i].contains(r) {
            return Err(format!(
                "{} at dt = {} is listed twice",
                r.integrator.name(),
                r.dt
            ));
        }
        lcm = lcm / gcd(lcm, u) * u;
        if lcm > 1_000_000_000 {
            return Err("the steps share no sampling grid under 1000 time units; pick steps with a common multiple, such as 0.005, 0.01, 0.02, 0.04".into());
        }
    }
    if rungs
        .iter()
        .filter(|r| r.integrator == Integrator::Euler)
        .count()
        < 2
    {
        return Err("the ladder has fewer than two Euler rungs: the limit dt -> 0 is drawn through them; add Euler steps".into());
    }
    let common = lcm as f64 * STEP_UNIT;
    let dt_sample = common * (base.observe.dt_sample / common).round().max(1.0);
    let origin_interval = dt_sample * (base.observe.origin_interval / dt_sample).round().max(1.0);
    Ok(rungs
        .iter()
        .map(|r| {
            let mut spec = base.clone();
            spec.name = r.campaign_name(&base.name, dt_sample, base.grid.seeds.count());
            spec.description = format!(
                "{} with {} at dt = {}",
                base.name,
                r.integrator.name(),
                r.dt
            );
            spec.run.dt = Step::Fixed(r.dt);
            spec.run.dt_tolerance = None;
            spec.run.integrator = r.integrator;
            spec.observe.dt_sample = dt_sample;
            spec.observe.origin_interval = origin_interval;
            spec
        })
        .collect())
}

/// What one rung measured at one state point.
#[derive(Clone, Debug)]
pub struct Measured {
    pub summary: StatePointRow,
    pub replicas: Replicas,
    /// Mean core-seconds of one job.
    pub job_core_seconds: f64,
    /// T1 transitions per cell and unit time over `t_run`, mean over seeds.
    pub t1_rate: f64,
}

/// A state point `(p0, v0, N)`.
type PointKey = (f64, f64, usize);

/// Per state point, the mean over its finished jobs of their core-seconds
/// and T1 rate.
#[derive(Clone, Debug, Default)]
pub struct JobCosts(pub Vec<(PointKey, f64, f64)>);

impl JobCosts {
    pub fn of(results: &[crate::job::JobResult]) -> JobCosts {
        let mut sums: Vec<(PointKey, f64, f64, usize)> = Vec::new();
        for r in results {
            let key = (r.spec.p0, r.spec.v0, r.spec.n);
            let rate = r.t1_count as f64 / (r.spec.n as f64 * r.spec.run.t_run);
            match sums.iter_mut().find(|s| s.0 == key) {
                Some(s) => {
                    s.1 += r.wall_seconds;
                    s.2 += rate;
                    s.3 += 1;
                }
                None => sums.push((key, r.wall_seconds, rate, 1)),
            }
        }
        JobCosts(
            sums.into_iter()
                .map(|(k, w, t, n)| (k, w / n as f64, t / n as f64))
                .collect(),
        )
    }

    fn at(&self, key: PointKey) -> (f64, f64) {
        self.0
            .iter()
            .find(|c| c.0 == key)
            .map_or((f64::NAN, f64::NAN), |c| (c.1, c.2))
    }
}

/// What one rung measured, per state point.
pub struct RungRun {
    pub rung: Rung,
    pub points: Vec<Measured>,
}

impl RungRun {
    /// From a rung's campaign analysis and its jobs' costs.
    pub fn from_analysis(rung: Rung, analysis: &CampaignAnalysis, cost: &JobCosts) -> RungRun {
        let points = analysis
            .statepoints()
            .into_iter()
            .map(|summary| {
                let key = (summary.p0, summary.v0, summary.n);
                let (job_core_seconds, t1_rate) = cost.at(key);
                Measured {
                    replicas: analysis
                        .replicas(&Key::new(key.0, key.1, key.2))
                        .cloned()
                        .unwrap_or_default(),
                    job_core_seconds,
                    t1_rate,
                    summary,
                }
            })
            .collect();
        RungRun { rung, points }
    }

    fn at(&self, key: (f64, f64, usize)) -> Option<Measured> {
        self.points
            .iter()
            .find(|m| (m.summary.p0, m.summary.v0, m.summary.n) == key)
            .cloned()
    }
}

/// A value and its error, `NaN` where there is none.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Est {
    pub value: f64,
    pub err: f64,
}

impl Est {
    const NONE: Est = Est {
        value: f64::NAN,
        err: f64::NAN,
    };
}

/// The observables compared.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Observable {
    Tau,
    Chi4Peak,
    FsPlateau,
}

impl Observable {
    pub const ALL: [Observable; 3] = [Observable::Tau, Observable::Chi4Peak, Observable::FsPlateau];

    pub fn name(self) -> &'static str {
        match self {
            Observable::Tau => "tau",
            Observable::Chi4Peak => "chi4_peak",
            Observable::FsPlateau => "fs_plateau",
        }
    }

    fn central(self, s: &StatePointRow) -> f64 {
        match self {
            Observable::Tau => s.tau.filter(|_| !s.tau_is_lower_bound),
            Observable::Chi4Peak => s.chi4_peak.filter(|_| !s.chi4_peak_at_edge),
            Observable::FsPlateau => s.fs_plateau,
        }
        .unwrap_or(f64::NAN)
    }

    fn error(self, s: &StatePointRow) -> f64 {
        match self {
            Observable::Tau => s.tau_err,
            Observable::Chi4Peak => s.chi4_peak_err,
            Observable::FsPlateau => s.fs_plateau_err,
        }
        .unwrap_or(f64::NAN)
    }

    fn replicas(self, r: &Replicas) -> &[f64] {
        match self {
            Observable::Tau => &r.tau,
            Observable::Chi4Peak => &r.chi4_peak,
            Observable::FsPlateau => &r.fs_plateau,
        }
    }
}

/// The spread of `f` over the resamples where every input is finite; none
/// when fewer than nine in ten are.
fn paired_spread(inputs: &[&[f64]], f: impl Fn(&[f64]) -> f64) -> f64 {
    let len = inputs.iter().map(|r| r.len()).min().unwrap_or(0);
    if len < 2 {
        return f64::NAN;
    }
    let mut values = Vec::with_capacity(len);
    let mut row = vec![0.0; inputs.len()];
    for b in 0..len {
        for (x, r) in row.iter_mut().zip(inputs) {
            *x = r[b];
        }
        let v = f(&row);
        if v.is_finite() {
            values.push(v);
        }
    }
    if (values.len() as f64) < 0.9 * len as f64 {
        return f64::NAN;
    }
    crate::analysis::bootstrap::std_dev(&values).unwrap_or(f64::NAN)
}

/// The least-squares line through `(dt, y)`, at `x`.
fn line_at(dts: &[f64], ys: &[f64], x: f64) -> f64 {
    let n = dts.len() as f64;
    if dts.len() < 2 || ys.iter().any(|y| !y.is_finite()) {
        return f64::NAN;
    }
    let (mx, my) = (dts.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxx: f64 = dts.iter().map(|d| (d - mx).powi(2)).sum();
    let sxy: f64 = dts.iter().zip(ys).map(|(d, y)| (d - mx) * (y - my)).sum();
    if sxx <= 0.0 {
        return f64::NAN;
    }
    my + sxy / sxx * (x - mx)
}

/// The intercept at dt = 0 of the least-squares line through `(dt, y)`.
fn intercept(dts: &[f64], ys: &[f64]) -> f64 {
    line_at(dts, ys, 0.0)
}

/// A rung whose T1 rate is more than this many times that of the smallest
/// step flickers (edges made by T1s shrink back under the threshold within
/// steps), and is left out of the limit.
pub const FLICKER_RATE: f64 = 2.0;

/// A rung further than this many paired errors from the line through the
/// smaller steps is off the line: in another regime (T1s that flicker),
/// not in the first-order one the limit is drawn through.
pub const OFF_THE_LINE_SIGMAS: f64 = 3.0;

/// The points, sorted by dt, that the limit is drawn through: all, less the
/// largest steps while the largest lies off the line through the others.
fn on_the_line(mut points: Vec<(f64, f64, &[f64])>) -> Vec<(f64, f64, &[f64])> {
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    while points.len() > 2 {
        let (last, rest) = points.split_last().expect("more than two");
        let dts: Vec<f64> = rest.iter().map(|p| p.0).collect();
        let ys: Vec<f64> = rest.iter().map(|p| p.1).collect();
        let off = last.1 - line_at(&dts, &ys, last.0);
        let mut reps: Vec<&[f64]> = rest.iter().map(|p| p.2).collect();
        reps.push(last.2);
        let err = paired_spread(&reps, |v| {
            let (y, rest) = v.split_last().expect("a value per point");
            y - line_at(&dts, rest, last.0)
        });
        if off.abs() > OFF_THE_LINE_SIGMAS * err {
            points.pop();
        } else {
            break;
        }
    }
    points
}

/// An observable's limit dt -> 0 through `points`, each `(dt, central,
/// replicas)`, with its paired error and its replicas (resample `b` the
/// line through every point's resample `b`; NaN where one has none).
fn limit(points: &[(f64, f64, &[f64])]) -> (Est, Vec<f64>) {
    let dts: Vec<f64> = points.iter().map(|p| p.0).collect();
    let central: Vec<f64> = points.iter().map(|p| p.1).collect();
    let len = points.iter().map(|p| p.2.len()).min().unwrap_or(0);
    let reps: Vec<f64> = (0..len)
        .map(|b| {
            let ys: Vec<f64> = points.iter().map(|p| p.2[b]).collect();
            intercept(&dts, &ys)
        })
        .collect();
    let est = Est {
        value: intercept(&dts, &central),
        err: paired_spread(&[&reps], |v| v[0]),
    };
    (est, reps)
}

/// `x / reference - 1` and its paired error.
fn relative(x: (f64, &[f64]), reference: (f64, &[f64])) -> Est {
    Est {
        value: x.0 / reference.0 - 1.0,
        err: paired_spread(&[x.1, reference.1], |v| v[0] / v[1] - 1.0),
    }
}

/// `x - reference` and its paired error (for the plateau, a fraction
/// already).
fn difference(x: (f64, &[f64]), reference: (f64, &[f64])) -> Est {
    Est {
        value: x.0 - reference.0,
        err: paired_spread(&[x.1, reference.1], |v| v[0] - v[1]),
    }
}

/// One observable at one rung and state point.
#[derive(Clone, Debug, Serialize)]
pub struct AccuracyRow {
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub integrator: &'static str,
    pub dt: f64,
    pub observable: &'static str,
    pub seeds: usize,
    /// Whether every rung at this state point has the same seeds, all
    /// done: the comparisons are then paired.
    pub paired: bool,
    pub value: f64,
    pub err: f64,
    /// Against the reference rung: a relative difference (a difference for
    /// the plateau), paired.
    pub vs_reference: f64,
    pub vs_reference_err: f64,
    /// Against the limit dt -> 0 (the line through the Euler rungs on it):
    /// the bias, relative (a difference for the plateau), paired.
    pub bias: f64,
    pub bias_err: f64,
    /// Whether the limit dt -> 0 is drawn through this rung (an Euler rung
    /// on the line).
    pub in_limit: bool,
    /// Mean core-seconds of one job.
    pub job_core_seconds: f64,
    /// T1 transitions per cell and unit time, mean over seeds.
    pub t1_rate: f64,
    /// A job's cost over the cost of one at Euler, dt = 0.01.
    pub cost_vs_default: f64,
    /// Core-hours for this rung alone to put the observable within 3 % of
    /// its limit (95 %): the seeds for `|bias| + 2 err <= 0.03`, from its
    /// error at these seeds; none where the bias alone is that large.
    pub core_hours_for_3pct: f64,
    /// The state point's flag codes on this rung.
    pub flags: String,
}

/// The limit dt -> 0 of one observable at one state point, from all the
/// Euler rungs, or from two rungs of one integrator.
#[derive(Clone, Debug, Serialize)]
pub struct LimitRow {
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub observable: &'static str,
    /// The limit of the Euler rungs on the line (the one every bias is
    /// against), not a line through two rungs.
    pub line: bool,
    /// `euler, the line through dt ...` or `<integrator>, dt a and b`.
    pub from: String,
    pub value: f64,
    pub err: f64,
    /// Against the all-rung Euler limit, relative (plateau: difference).
    pub vs_limit: f64,
    /// Core-seconds of one seed of the rungs it uses.
    pub seed_core_seconds: f64,
    /// Core-hours for its error alone to be 1.5 %, a 3 % bound at 95 %
    /// (for the plateau, 0.015 absolute).
    pub core_hours_for_3pct: f64,
}

pub struct Accuracy {
    pub rows: Vec<AccuracyRow>,
    pub limits: Vec<LimitRow>,
    /// `<integrator> dt = <dt>`.
    pub reference: String,
}

/// The tolerance the cost columns are for.
pub const COST_TOLERANCE: f64 = 0.03;

/// Core-hours of `seeds` seeds at `seed_seconds` each, scaled to the seeds
/// for which `|bias| + 2 err <= tol`.
fn hours_for(seeds: usize, seed_seconds: f64, bias: f64, err: f64, tol: f64) -> f64 {
    let room = tol - bias.abs();
    if !(room > 0.0 && err.is_finite() && seed_seconds.is_finite()) {
        return f64::NAN;
    }
    let needed = seeds as f64 * (2.0 * err / room).powi(2);
    needed * seed_seconds / 3600.0
}

/// The rung every other is compared to: the Euler rung of the smallest dt,
/// or, without Euler rungs, the rung of the smallest dt.
fn reference_rung(runs: &[RungRun]) -> Option<usize> {
    runs.iter()
        .enumerate()
        .filter(|(_, r)| r.rung.integrator == Integrator::Euler)
        .min_by(|a, b| a.1.rung.dt.total_cmp(&b.1.rung.dt))
        .or_else(|| {
            runs.iter()
                .enumerate()
                .min_by(|a, b| a.1.rung.dt.total_cmp(&b.1.rung.dt))
        })
        .map(|(i, _)| i)
}

/// The comparison of every rung at every state point of the first rung.
pub fn compare(runs: &[RungRun]) -> Accuracy {
    let reference_index = reference_rung(runs);
    let mut out = Accuracy {
        rows: Vec::new(),
        limits: Vec::new(),
        reference: reference_index.map_or(String::new(), |i| {
            let r = runs[i].rung;
            format!("{} dt = {}", r.integrator.name(), r.dt)
        }),
    };
    let Some(reference_index) = reference_index else {
        return out;
    };
    let keys: Vec<(f64, f64, usize)> = runs[reference_index]
        .points
        .iter()
        .map(|m| (m.summary.p0, m.summary.v0, m.summary.n))
        .collect();
    for key in keys {
        let Some(point) = PointRuns::at(runs, reference_index, key) else {
            continue;
        };
        // The rungs of the limit, chosen on tau (Observable::ALL starts with
        // it) and kept for the others: a noisier observable does not pick
        // a line of its own.
        let mut tau_line: Option<Vec<f64>> = None;
        for obs in Observable::ALL {
            let line = point.limit_line(obs, tau_line.as_deref());
            let line_dts: Vec<f64> = line.iter().map(|p| p.0).collect();
            if obs == Observable::Tau {
                tau_line = Some(line_dts.clone());
            }
            // With its replicas, for the paired bias of every rung.
            let (euler_limit, limit_reps) = if line.len() >= 2 {
                limit(&line)
            } else {
                (Est::NONE, Vec::new())
            };
            point.push_rung_rows(obs, &line_dts, (euler_limit, &limit_reps), &mut out.rows);
            if !euler_limit.value.is_finite() {
                continue;
            }
            out.limits
                .push(point.line_limit_row(obs, &line_dts, euler_limit));
            point.push_pair_limit_rows(obs, euler_limit, &mut out.limits);
        }
    }
    out
}

/// `m`'s value of `obs` against `to`: a relative difference, a difference
/// for the plateau, paired.
fn compare_to(obs: Observable, m: &Measured, to: (f64, &[f64])) -> Est {
    let x = (obs.central(&m.summary), obs.replicas(&m.replicas));
    if obs == Observable::FsPlateau {
        difference(x, to)
    } else {
        relative(x, to)
    }
}

/// `x` relative to the limit `euler_limit` (for the plateau, a fraction
/// already, `x` itself).
fn scaled(obs: Observable, x: f64, euler_limit: Est) -> f64 {
    if obs == Observable::FsPlateau {
        x
    } else {
        x / euler_limit.value
    }
}

/// What every rung measured at one state point of the reference rung.
struct PointRuns<'a> {
    runs: &'a [RungRun],
    key: PointKey,
    /// Per rung of `runs`, none where it has no such state point.
    measured: Vec<Option<Measured>>,
    reference: Measured,
    seeds: usize,
    /// Whether every rung has the reference's seeds, all done.
    paired: bool,
    /// A job's core-seconds at Euler, dt = 0.01.
    default_cost: f64,
}

impl<'a> PointRuns<'a> {
    /// None where the reference rung has nothing at `key`.
    fn at(runs: &'a [RungRun], reference_index: usize, key: PointKey) -> Option<PointRuns<'a>> {
        let measured: Vec<Option<Measured>> = runs.iter().map(|r| r.at(key)).collect();
        let reference = measured[reference_index].clone()?;
        let seeds = reference.summary.seeds;
        let paired = measured.iter().all(|m| {
            m.as_ref()
                .is_some_and(|m| m.summary.seeds == seeds && m.summary.seeds_failed == 0)
        });
        let default_cost = runs
            .iter()
            .zip(&measured)
            .find(|(r, _)| {
                r.rung.integrator == Integrator::Euler && (r.rung.dt - 0.01).abs() < 1e-12
            })
            .and_then(|(_, m)| m.as_ref())
            .map_or(f64::NAN, |m| m.job_core_seconds);
        Some(PointRuns {
            runs,
            key,
            measured,
            reference,
            seeds,
            paired,
            default_cost,
        })
    }

    /// The Euler rungs the limit of `obs` is drawn through, each `(dt,
    /// central, replicas)`: those of `tau_line` where tau chose them, else
    /// the ones on the line among those whose T1s do not flicker.
    fn limit_line(&self, obs: Observable, tau_line: Option<&[f64]>) -> Vec<(f64, f64, &[f64])> {
        let euler: Vec<(f64, f64, &[f64])> = self
            .runs
            .iter()
            .zip(&self.measured)
            .filter(|(r, _)| r.rung.integrator == Integrator::Euler)
            .filter_map(|(r, m)| {
                let m = m.as_ref()?;
                Some((
                    r.rung.dt,
                    obs.central(&m.summary),
                    obs.replicas(&m.replicas),
                ))
            })
            .collect();
        // A rung whose T1s flicker (an edge a T1 made shrinking back
        // under the threshold within steps) is in another regime.
        let rate = |dt: f64| {
            self.runs
                .iter()
                .zip(&self.measured)
                .find(|(r, _)| r.rung.integrator == Integrator::Euler && r.rung.dt == dt)
                .and_then(|(_, m)| m.as_ref())
                .map_or(f64::NAN, |m| m.t1_rate)
        };
        let smallest_rate = euler.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let smallest_rate = rate(smallest_rate);
        // Unknown rates (NaN) flicker for no one.
        let flickers = |dt: f64| rate(dt) > FLICKER_RATE * smallest_rate;
        match tau_line {
            Some(dts) => euler
                .iter()
                .filter(|p| dts.contains(&p.0))
                .cloned()
                .collect(),
            None => on_the_line(euler.iter().filter(|p| !flickers(p.0)).cloned().collect()),
        }
    }

    /// A row of `obs` per rung measured here, against the reference and
    /// against the limit `(value, replicas)` through the rungs of
    /// `line_dts`.
    fn push_rung_rows(
        &self,
        obs: Observable,
        line_dts: &[f64],
        (euler_limit, limit_reps): (Est, &[f64]),
        rows: &mut Vec<AccuracyRow>,
    ) {
        let reference_at = (
            obs.central(&self.reference.summary),
            obs.replicas(&self.reference.replicas),
        );
        for (run, m) in self.runs.iter().zip(&self.measured) {
            let Some(m) = m else { continue };
            let vs_reference = compare_to(obs, m, reference_at);
            let bias = if euler_limit.value.is_finite() {
                compare_to(obs, m, (euler_limit.value, limit_reps))
            } else {
                Est::NONE
            };
            let (value, err) = (obs.central(&m.summary), obs.error(&m.summary));
            rows.push(AccuracyRow {
                p0: self.key.0,
                v0: self.key.1,
                n: self.key.2,
                integrator: run.rung.integrator.name(),
                dt: run.rung.dt,
                observable: obs.name(),
                seeds: m.summary.seeds,
                paired: self.paired,
                value,
                err,
                vs_reference: vs_reference.value,
                vs_reference_err: vs_reference.err,
                bias: bias.value,
                bias_err: bias.err,
                in_limit: run.rung.integrator == Integrator::Euler
                    && line_dts.contains(&run.rung.dt),
                job_core_seconds: m.job_core_seconds,
                t1_rate: m.t1_rate,
                cost_vs_default: m.job_core_seconds / self.default_cost,
                // The bound the table holds: the bias and its paired
                // error (the limit's doubt included).
                core_hours_for_3pct: hours_for(
                    m.summary.seeds,
                    m.job_core_seconds,
                    bias.value,
                    bias.err,
                    COST_TOLERANCE,
                ),
                flags: m.summary.flags.codes().to_string(),
            });
        }
    }

    /// Core-seconds of one seed of the rungs `idx` (NaN where one has
    /// none).
    fn seed_cost(&self, idx: &[usize]) -> f64 {
        idx.iter()
            .map(|&i| {
                self.measured[i]
                    .as_ref()
                    .map_or(f64::NAN, |m| m.job_core_seconds)
            })
            .sum::<f64>()
    }

    /// The limit of `obs` through the Euler rungs of `line_dts`, the one
    /// every bias is against.
    fn line_limit_row(&self, obs: Observable, line_dts: &[f64], euler_limit: Est) -> LimitRow {
        let euler_idx: Vec<usize> = self
            .runs
            .iter()
            .enumerate()
            .filter(|(i, r)| {
                r.rung.integrator == Integrator::Euler
                    && self.measured[*i].is_some()
                    && line_dts.contains(&r.rung.dt)
            })
            .map(|(i, _)| i)
            .collect();
        let all_cost = self.seed_cost(&euler_idx);
        LimitRow {
            p0: self.key.0,
            v0: self.key.1,
            n: self.key.2,
            observable: obs.name(),
            line: true,
            from: format!(
                "euler, the line through dt {}",
                line_dts
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            value: euler_limit.value,
            err: euler_limit.err,
            vs_limit: 0.0,
            seed_core_seconds: all_cost,
            core_hours_for_3pct: hours_for(
                self.seeds,
                all_cost,
                0.0,
                scaled(obs, euler_limit.err, euler_limit),
                COST_TOLERANCE,
            ),
        }
    }

    /// Every pair of rungs of one integrator: the line through two, against
    /// `euler_limit`.
    fn push_pair_limit_rows(&self, obs: Observable, euler_limit: Est, limits: &mut Vec<LimitRow>) {
        for (i, a) in self.runs.iter().enumerate() {
            for (j, b) in self.runs.iter().enumerate().skip(i + 1) {
                if a.rung.integrator != b.rung.integrator {
                    continue;
                }
                let (Some(ma), Some(mb)) = (&self.measured[i], &self.measured[j]) else {
                    continue;
                };
                let (est, _) = limit(&[
                    (
                        a.rung.dt,
                        obs.central(&ma.summary),
                        obs.replicas(&ma.replicas),
                    ),
                    (
                        b.rung.dt,
                        obs.central(&mb.summary),
                        obs.replicas(&mb.replicas),
                    ),
                ]);
                let cost = self.seed_cost(&[i, j]);
                limits.push(LimitRow {
                    p0: self.key.0,
                    v0: self.key.1,
                    n: self.key.2,
                    observable: obs.name(),
                    line: false,
                    from: format!(
                        "{}, dt {} and {}",
                        a.rung.integrator.name(),
                        a.rung.dt.min(b.rung.dt),
                        a.rung.dt.max(b.rung.dt)
                    ),
                    value: est.value,
                    err: est.err,
                    vs_limit: scaled(obs, est.value - euler_limit.value, euler_limit),
                    seed_core_seconds: cost,
                    core_hours_for_3pct: hours_for(
                        self.seeds,
                        cost,
                        0.0,
                        scaled(obs, est.err, euler_limit),
                        COST_TOLERANCE,
                    ),
                });
            }
        }
    }
}

/// The table `dt = "auto"` reads: tau's bias per rung and state point.
pub fn dt_table(
    base: &CampaignSpec,
    accuracy: &Accuracy,
    sim_version: &str,
    command: &str,
) -> DtTable {
    let rows = accuracy
        .rows
        .iter()
        .filter(|r| {
            r.observable == "tau" && r.paired && r.bias.is_finite() && r.bias_err.is_finite()
        })
        .filter_map(|r| {
            let tau = accuracy
                .limits
                .iter()
                .find(|l| {
                    l.observable == "tau" && l.line && (l.p0, l.v0, l.n) == (r.p0, r.v0, r.n)
                })?
                .value;
            Some(DtRow {
                p0: r.p0,
                v0: r.v0,
                n: r.n,
                integrator: match r.integrator {
                    "heun" => Integrator::Heun,
                    _ => Integrator::Euler,
                },
                dt: r.dt,
                tau,
                bias: r.bias,
                bias_err: r.bias_err,
            })
        })
        .collect();
    DtTable {
        sim_version: sim_version.to_string(),
        command: command.to_string(),
        model: base.model.clone(),
        rows,
    }
}

/// An observable's bias against dt, one series per (integrator, v0), with
/// the cost of a job against dt beside it.
pub fn bias_plot(accuracy: &Accuracy, observable: Observable) -> crate::figures::svg::Plot {
    use crate::figures::svg::{Plot, Series};
    let name = observable.name();
    let rel = observable != Observable::FsPlateau;
    let mut plot = Plot {
        title: format!("{name}: bias against dt"),
        x_label: "dt [1/(mu a0)]".into(),
        y_label: if rel {
            format!("{name}(dt) / {name}(dt -> 0) - 1")
        } else {
            format!("{name}(dt) - {name}(dt -> 0)")
        },
        caption: format!(
            "The bias of {name} against its limit dt -> 0 (the line through the Euler rungs), with paired errors over the same seeds; beside it, a job's cost against dt."
        ),
        missing: "no rung measured it".into(),
        ..Plot::default()
    };
    let mut cost = Plot {
        title: "cost of a job".into(),
        x_label: "dt".into(),
        y_label: "core-seconds".into(),
        y_log: true,
        ..Plot::default()
    };
    let mut keys: Vec<(&str, f64, f64, usize)> = accuracy
        .rows
        .iter()
        .filter(|r| r.observable == name)
        .map(|r| (r.integrator, r.p0, r.v0, r.n))
        .collect();
    keys.sort_by(|a, b| a.0.cmp(b.0).then(a.2.total_cmp(&b.2)).then(a.3.cmp(&b.3)));
    keys.dedup();
    let many_p0 = keys.iter().any(|k| k.1 != keys[0].1);
    for (integrator, p0, v0, n) in keys {
        let rows: Vec<&AccuracyRow> = accuracy
            .rows
            .iter()
            .filter(|r| {
                r.observable == name && (r.integrator, r.p0, r.v0, r.n) == (integrator, p0, v0, n)
            })
            .collect();
        let label = if many_p0 {
            format!("{integrator}, p0 {p0}, v0 {v0}, N {n}")
        } else {
            format!("{integrator}, v0 {v0}, N {n}")
        };
        plot.series.push(Series {
            label: label.clone(),
            points: rows
                .iter()
                .filter(|r| r.bias.is_finite())
                .map(|r| (r.dt, r.bias, r.bias_err.is_finite().then_some(r.bias_err)))
                .collect(),
            connect: true,
            fit_line: false,
        });
        cost.series.push(Series {
            label,
            points: rows
                .iter()
                .filter(|r| r.job_core_seconds > 0.0)
                .map(|r| (r.dt, r.job_core_seconds, None))
                .collect(),
            connect: true,
            fit_line: false,
        });
    }
    let flagged: Vec<&str> = accuracy
        .rows
        .iter()
        .filter(|r| r.observable == name && !r.flags.is_empty())
        .map(|r| r.flags.as_str())
        .collect();
    if !flagged.is_empty() {
        let mut codes: Vec<&str> = flagged.iter().flat_map(|f| f.split(' ')).collect();
        codes.sort();
        codes.dedup();
        plot.flag = format!("flagged: {}", codes.join(", "));
    }
    plot.inset = Some(Box::new(cost));
    plot
}

/// The T1 rate against dt, one series per (integrator, v0): where the step
/// is too long for the T1 rule, an edge made by a T1 shrinks back under
/// the threshold within steps, and the rate leaves its limit.
pub fn t1_plot(accuracy: &Accuracy) -> crate::figures::svg::Plot {
    use crate::figures::svg::{Plot, Series};
    let mut plot = Plot {
        title: "T1 rate against dt".into(),
        x_label: "dt [1/(mu a0)]".into(),
        y_label: "T1s per cell and unit time".into(),
        y_log: true,
        caption:
            "T1 transitions per cell and unit time over t_run, the mean over seeds, at every rung."
                .into(),
        missing: "no rung measured it".into(),
        ..Plot::default()
    };
    let mut keys: Vec<(&str, f64, usize)> = accuracy
        .rows
        .iter()
        .filter(|r| r.observable == "tau")
        .map(|r| (r.integrator, r.v0, r.n))
        .collect();
    keys.sort_by(|a, b| a.0.cmp(b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
    keys.dedup();
    for (integrator, v0, n) in keys {
        plot.series.push(Series {
            label: format!("{integrator}, v0 {v0}, N {n}"),
            points: accuracy
                .rows
                .iter()
                .filter(|r| {
                    r.observable == "tau" && (r.integrator, r.v0, r.n) == (integrator, v0, n)
                })
                .filter(|r| r.t1_rate > 0.0)
                .map(|r| (r.dt, r.t1_rate, None))
                .collect(),
            connect: true,
            fit_line: false,
        });
    }
    plot
}
