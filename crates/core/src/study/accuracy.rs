//! `avmfss study accuracy`: what accuracy costs in time. The same state
//! point and seeds for Euler and Heun over a ladder of time steps, each
//! against the smallest-step Heun run; and the error bars against the
//! number of seeds.
//!
//! The noise of a run depends on its time step (a step draws its own
//! increments), so two time steps never give one trajectory: the comparison
//! is of ensemble averages, and every difference is shown beside its
//! statistical error, `sigma = sqrt(err^2 + err_ref^2)`. A difference under
//! two sigma is called noise.

use rayon::prelude::*;
use serde::Serialize;

use crate::analysis::campaign::JobSample;
use crate::analysis::state_point::{StatePointData, Summary};
use crate::job::{run_job, JobResult, JobSpec};
use crate::sim::Integrator;

#[derive(Clone, Debug)]
pub struct StudyConfig {
    pub n: usize,
    pub v0: f64,
    pub p0: f64,
    pub seeds: u64,
    pub t_run: f64,
    pub dts: Vec<f64>,
}

impl Default for StudyConfig {
    fn default() -> Self {
        StudyConfig {
            n: 100,
            v0: 0.4,
            p0: 3.85,
            seeds: 8,
            t_run: 300.0,
            dts: vec![0.04, 0.02, 0.01, 0.005, 0.0025],
        }
    }
}

/// One (integrator, dt) of the ladder.
#[derive(Clone, Debug, Serialize)]
pub struct AccuracyRow {
    pub integrator: &'static str,
    pub dt: f64,
    pub seeds: usize,
    /// Seeds whose run broke an invariant.
    pub unstable_seeds: usize,
    pub stable: bool,
    /// Wall seconds per unit of simulated time, per job (one core).
    pub seconds_per_time_unit: f64,
    pub tau: f64,
    pub tau_err: f64,
    pub tau_diff: f64,
    pub tau_sigma: f64,
    pub chi4_peak: f64,
    pub chi4_peak_err: f64,
    pub chi4_peak_diff: f64,
    pub chi4_peak_sigma: f64,
    /// max over lags of |Fs - Fs_ref|.
    pub fs_max_diff: f64,
    /// The pooled error of Fs at that lag.
    pub fs_sigma: f64,
    /// All three differences under two sigma.
    pub within_noise: bool,
    pub t1_per_time_unit: f64,
}

/// The error bars against the number of seeds.
#[derive(Clone, Debug, Serialize)]
pub struct SeedsRow {
    pub seeds: usize,
    pub tau: f64,
    pub tau_err: f64,
    pub chi4_peak: f64,
    pub chi4_peak_err: f64,
    /// Core-hours for a 1% error of tau, extrapolating err ~ 1/sqrt(seeds).
    pub core_hours_tau_1pct: f64,
    /// The same for chi4_peak.
    pub core_hours_chi4_1pct: f64,
}

pub struct Study {
    pub accuracy: Vec<AccuracyRow>,
    pub seeds: Vec<SeedsRow>,
    pub reference: String,
}

/// The job of one seed at one (integrator, dt).
pub fn spec(config: &StudyConfig, seed: u64, integrator: Integrator, dt: f64) -> JobSpec {
    let mut s = JobSpec::new(config.n, config.v0, config.p0, seed);
    s.run.integrator = integrator;
    s.run.dt = dt;
    s.run.t_equil = 20.0;
    s.run.t_run = config.t_run;
    s.observe.t_lag_max = Some((config.t_run / 2.0).min(100.0));
    // Samples and origins on a grid that every step of the ladder divides,
    // so every dt samples the same times: a multiple of the coarsest step,
    // near 0.1.
    let coarsest = config.dts.iter().copied().fold(0.0, f64::max);
    let mut sample = coarsest * (0.1 / coarsest).ceil().max(1.0);
    let divides = |t: f64| {
        config
            .dts
            .iter()
            .all(|dt| ((t / dt) - (t / dt).round()).abs() < 1e-9 * (t / dt))
    };
    while !divides(sample) {
        sample += coarsest;
    }
    s.observe.dt_sample = sample;
    s.observe.origin_interval = sample * (5.0 / sample).round().max(1.0);
    s
}

fn pooled(results: &[JobResult]) -> Option<(Summary, Vec<f64>, Vec<Option<f64>>)> {
    let first = results.first()?;
    let samples: Vec<JobSample> = results.iter().map(JobSample::from).collect();
    let data = StatePointData {
        p0: first.spec.p0,
        v0: first.spec.v0,
        n: first.spec.n,
        n_alpha: first.n_alpha,
        dr: first.spec.model.dr,
        lags: first.lags.clone(),
        t_run: Some(first.spec.run.t_run),
        seeds: samples.into_iter().map(|s| s.seed).collect(),
    };
    let (summary, curves, _) = data.analyse();
    Some((summary, curves.fs, curves.fs_err))
}

/// The results of every seed at one (integrator, dt).
type LadderRun = ((Integrator, f64), Vec<Result<JobResult, String>>);

/// Runs the study (on all cores; each job on one).
pub fn accuracy_study(config: &StudyConfig) -> Study {
    let mut ladder: Vec<(Integrator, f64)> = Vec::new();
    for integrator in [Integrator::Euler, Integrator::Heun] {
        for &dt in &config.dts {
            ladder.push((integrator, dt));
        }
    }
    let runs: Vec<LadderRun> = ladder
        .par_iter()
        .map(|&(integrator, dt)| {
            let results = (0..config.seeds)
                .into_par_iter()
                .map(|seed| run_job(&spec(config, seed, integrator, dt)).map_err(|e| e.to_string()))
                .collect();
            ((integrator, dt), results)
        })
        .collect();
    let smallest = config.dts.iter().copied().fold(f64::INFINITY, f64::min);
    let reference = runs
        .iter()
        .find(|((i, dt), _)| *i == Integrator::Heun && *dt == smallest)
        .map(|(_, r)| {
            r.iter()
                .filter_map(|x| x.as_ref().ok().cloned())
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    let reference_pooled = pooled(&reference);
    let mut rows = Vec::new();
    for ((integrator, dt), results) in &runs {
        let ok: Vec<JobResult> = results
            .iter()
            .filter_map(|r| r.as_ref().ok().cloned())
            .collect();
        let unstable = results.len() - ok.len();
        let name = match integrator {
            Integrator::Euler => "euler",
            Integrator::Heun => "heun",
        };
        let time = config.t_run + 20.0;
        let seconds =
            ok.iter().map(|r| r.wall_seconds).sum::<f64>() / ok.len().max(1) as f64 / time;
        let t1 = ok
            .iter()
            .map(|r| (r.t1_count + r.t1_count_equil) as f64)
            .sum::<f64>()
            / ok.len().max(1) as f64
            / time;
        let nan = f64::NAN;
        let (mut row_tau, mut row_chi) = ((nan, nan, nan, nan), (nan, nan, nan, nan));
        let (mut fs_diff, mut fs_sigma) = (nan, nan);
        if let (Some((s, fs, fs_err)), Some((r, rfs, rfs_err))) =
            (pooled(&ok), reference_pooled.as_ref())
        {
            let compare = |v: Option<f64>, e: Option<f64>, rv: Option<f64>, re: Option<f64>| {
                let (v, rv) = (v.unwrap_or(nan), rv.unwrap_or(nan));
                let (e, re) = (e.unwrap_or(0.0), re.unwrap_or(0.0));
                (v, e, (v - rv).abs(), (e * e + re * re).sqrt())
            };
            row_tau = compare(s.tau, s.tau_err, r.tau, r.tau_err);
            row_chi = compare(s.chi4_peak, s.chi4_peak_err, r.chi4_peak, r.chi4_peak_err);
            let (mut worst, mut at) = (0.0, 0);
            for l in 0..fs.len().min(rfs.len()) {
                let d = (fs[l] - rfs[l]).abs();
                if d > worst {
                    worst = d;
                    at = l;
                }
            }
            fs_diff = worst;
            let e = fs_err.get(at).copied().flatten().unwrap_or(0.0);
            let re = rfs_err.get(at).copied().flatten().unwrap_or(0.0);
            fs_sigma = (e * e + re * re).sqrt();
        }
        let within = row_tau.2 <= 2.0 * row_tau.3
            && row_chi.2 <= 2.0 * row_chi.3
            && fs_diff <= 2.0 * fs_sigma;
        rows.push(AccuracyRow {
            integrator: name,
            dt: *dt,
            seeds: results.len(),
            unstable_seeds: unstable,
            stable: unstable == 0,
            seconds_per_time_unit: seconds,
            tau: row_tau.0,
            tau_err: row_tau.1,
            tau_diff: row_tau.2,
            tau_sigma: row_tau.3,
            chi4_peak: row_chi.0,
            chi4_peak_err: row_chi.1,
            chi4_peak_diff: row_chi.2,
            chi4_peak_sigma: row_chi.3,
            fs_max_diff: fs_diff,
            fs_sigma,
            within_noise: within,
            t1_per_time_unit: t1,
        });
    }

    // Seeds: the reference-step Euler runs (the field's default), in prefixes.
    let euler_default: Vec<JobResult> = runs
        .iter()
        .find(|((i, dt), _)| *i == Integrator::Euler && (*dt - 0.01).abs() < 1e-12)
        .or_else(|| runs.iter().find(|((i, _), _)| *i == Integrator::Euler))
        .map(|(_, r)| r.iter().filter_map(|x| x.as_ref().ok().cloned()).collect())
        .unwrap_or_default();
    let job_hours = euler_default.iter().map(|r| r.wall_seconds).sum::<f64>()
        / euler_default.len().max(1) as f64
        / 3600.0;
    let mut seeds_rows = Vec::new();
    let mut k = 2;
    while k <= euler_default.len() {
        if let Some((s, _, _)) = pooled(&euler_default[..k]) {
            let hours = |value: Option<f64>, err: Option<f64>| match (value, err) {
                (Some(v), Some(e)) if v > 0.0 => k as f64 * (e / v / 0.01).powi(2) * job_hours,
                _ => f64::NAN,
            };
            seeds_rows.push(SeedsRow {
                seeds: k,
                tau: s.tau.unwrap_or(f64::NAN),
                tau_err: s.tau_err.unwrap_or(f64::NAN),
                chi4_peak: s.chi4_peak.unwrap_or(f64::NAN),
                chi4_peak_err: s.chi4_peak_err.unwrap_or(f64::NAN),
                core_hours_tau_1pct: hours(s.tau, s.tau_err),
                core_hours_chi4_1pct: hours(s.chi4_peak, s.chi4_peak_err),
            });
        }
        k *= 2;
    }
    Study {
        accuracy: rows,
        seeds: seeds_rows,
        reference: format!("heun, dt = {smallest}"),
    }
}

/// The error of tau and chi4_peak against the cost, one series per integrator.
pub fn cost_plot(rows: &[AccuracyRow]) -> crate::figures::svg::Plot {
    use crate::figures::svg::{Plot, Series};
    let mut plot = Plot {
        title: "What accuracy costs".into(),
        x_label: "wall seconds per time unit (one core)".into(),
        y_label: "|difference| from the reference".into(),
        x_log: true,
        y_log: true,
        ..Plot::default()
    };
    for integrator in ["euler", "heun"] {
        for (what, pick) in [("tau", 0), ("chi4 peak", 1)] {
            plot.series.push(Series {
                label: format!("{integrator} {what}"),
                points: rows
                    .iter()
                    .filter(|r| r.integrator == integrator && r.stable)
                    .map(|r| {
                        let (d, s) = if pick == 0 {
                            (r.tau_diff, r.tau_sigma)
                        } else {
                            (r.chi4_peak_diff, r.chi4_peak_sigma)
                        };
                        (r.seconds_per_time_unit, d, Some(s))
                    })
                    .filter(|p| p.1 > 0.0)
                    .collect(),
                connect: true,
                fit_line: false,
            });
        }
    }
    plot
}
