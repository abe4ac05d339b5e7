//! `avmfss study stability`: where the explicit step holds. Over a grid of
//! p0, v0, dt and integrators, every seed's trajectory is run from its
//! initial mesh; a run that crushes a cell even in substeps fails, and one
//! that needed substeps is counted. Crushes are rare events in cell-time
//! (a bigger or longer run meets more), so each grid point reports its
//! crush rate per cell and time unit beside the fraction of runs, with a
//! one-sided 95 % upper bound that stays finite when no run failed.

use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::job::JobSpec;
use crate::sim::{initial_mesh, Integrator, JobStreams, SimError, Simulation};

#[derive(Clone, Debug)]
pub struct StabilityConfig {
    pub n: Vec<usize>,
    pub p0: Vec<f64>,
    pub v0: Vec<f64>,
    pub dt: Vec<f64>,
    pub integrators: Vec<Integrator>,
    /// `lambda_a = lambda_p`.
    pub lambda: Vec<f64>,
    pub seeds: u64,
    /// Time each run is taken to (from its initial mesh, no equilibration:
    /// the first steps are the ones a fragile start breaks).
    pub t_run: f64,
}

/// One grid point.
#[derive(Clone, Debug, Serialize)]
pub struct StabilityRow {
    pub p0: f64,
    pub v0: f64,
    pub n: usize,
    /// `lambda_a = lambda_p`.
    pub lambda: f64,
    pub dt: f64,
    pub integrator: &'static str,
    pub runs: usize,
    /// Runs that stopped: a cell crushed even in substeps, or another error.
    pub failed: usize,
    /// Runs that finished and took at least one step in substeps.
    pub rescued_runs: usize,
    /// Steps taken in substeps, over all runs.
    pub rescued_steps: u64,
    pub substeps_max: u32,
    /// The earliest failure, in time units.
    pub first_failure: Option<f64>,
    /// Cells times time units run, failures counted to their time.
    pub cell_time: f64,
    /// Crushes per million cell-time units, and its one-sided 95 % upper
    /// bound (Poisson).
    pub crush_rate: f64,
    pub crush_rate_upper: f64,
    /// Median wall seconds of one run (one core).
    pub seconds_per_run: f64,
    /// The distinct failure messages, without their times, joined by " / ".
    pub reasons: String,
}

/// The one-sided 95 % upper bound of a Poisson mean after `k` events:
/// the exact value for k = 0 (ln 20 = 3.0), Wilson–Hilferty beyond.
pub fn poisson_upper_95(k: u64) -> f64 {
    if k == 0 {
        return 20f64.ln();
    }
    let z = 1.6449;
    let m = (k + 1) as f64;
    m * (1.0 - 1.0 / (9.0 * m) + z / (3.0 * m.sqrt())).powi(3)
}

struct RunOutcome {
    error: Option<SimError>,
    time: f64,
    rescued_steps: u64,
    substeps_max: u32,
    seconds: f64,
}

/// One grid point: p0, v0, N, dt, the integrator and lambda.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Point {
    p0: f64,
    v0: f64,
    n: usize,
    dt: f64,
    integrator: Integrator,
    lambda: f64,
}

/// The job a run of the study is: no equilibration, the whole run, and a
/// sampling that asks nothing of the grid (one sample per step, one lag).
fn run_spec(at: Point, seed: u64, t: f64) -> JobSpec {
    let Point { p0, v0, n, .. } = at;
    let mut spec = JobSpec::new(n, v0, p0, seed);
    spec.run.dt = at.dt;
    spec.run.integrator = at.integrator;
    spec.run.t_equil = 0.0;
    spec.run.t_run = t;
    spec.model.lambda_a = at.lambda;
    spec.model.lambda_p = at.lambda;
    spec.observe.dt_sample = at.dt;
    spec.observe.origin_interval = at.dt;
    spec.observe.t_lag_max = Some(at.dt);
    spec
}

/// Every grid point checked as a job would be, except for the stability
/// bounds (p0 and the activity) the study is there to measure: the first
/// point that could not run, and why.
pub fn validate_config(config: &StabilityConfig) -> Result<(), String> {
    if config.seeds == 0 {
        return Err("--seeds needs at least 1".into());
    }
    // `nan` and `inf` parse as numbers but make no spec.
    for (name, values) in [
        ("p0", &config.p0),
        ("v0", &config.v0),
        ("dt", &config.dt),
        ("lambda", &config.lambda),
    ] {
        if let Some(x) = values.iter().find(|x| !x.is_finite()) {
            return Err(format!("{name}: must be a finite number, got {x}"));
        }
    }
    for at in points(config) {
        run_spec(at, 0, config.t_run)
            .validate_except_the_stability_bounds()
            .map_err(|e| {
                format!(
                    "p0 = {}, v0 = {}, N = {}, dt = {}, lambda = {}: {e}",
                    at.p0, at.v0, at.n, at.dt, at.lambda
                )
            })?;
    }
    Ok(())
}

fn run_one(at: Point, seed: u64, t: f64) -> RunOutcome {
    let started = Instant::now();
    let Point { p0, n, .. } = at;
    let spec = run_spec(at, seed, t);
    let mut streams = JobStreams::from_seed(seed);
    let sim = initial_mesh(n, p0, &mut streams)
        .and_then(|mesh| Simulation::new(mesh, spec.dynamics(), streams.noise));
    let mut sim = match sim {
        Ok(sim) => sim,
        Err(e) => {
            return RunOutcome {
                error: Some(e),
                time: 0.0,
                rescued_steps: 0,
                substeps_max: 0,
                seconds: started.elapsed().as_secs_f64(),
            }
        }
    };
    let error = sim.advance(t).err();
    RunOutcome {
        error,
        time: sim.time,
        rescued_steps: sim.rescued_steps,
        substeps_max: sim.substeps_max,
        seconds: started.elapsed().as_secs_f64(),
    }
}

/// The grid's points, in the order of the tables.
fn points(config: &StabilityConfig) -> Vec<Point> {
    let mut points = Vec::new();
    for &p0 in &config.p0 {
        for &v0 in &config.v0 {
            for &n in &config.n {
                for &dt in &config.dt {
                    for &integrator in &config.integrators {
                        for &lambda in &config.lambda {
                            points.push(Point {
                                p0,
                                v0,
                                n,
                                dt,
                                integrator,
                                lambda,
                            });
                        }
                    }
                }
            }
        }
    }
    points
}

/// Runs the grid on the current rayon pool, one run a task.
pub fn stability_study(config: &StabilityConfig) -> Vec<StabilityRow> {
    let points = points(config);
    let runs: Vec<(usize, RunOutcome)> = points
        .iter()
        .enumerate()
        .flat_map(|(i, _)| (0..config.seeds).map(move |s| (i, s)))
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|(i, seed)| (i, run_one(points[i], seed, config.t_run)))
        .collect();
    points
        .iter()
        .enumerate()
        .map(|(i, &at)| {
            let mine: Vec<&RunOutcome> = runs
                .iter()
                .filter(|(j, _)| *j == i)
                .map(|(_, r)| r)
                .collect();
            row(at, &mine)
        })
        .collect()
}

fn row(at: Point, runs: &[&RunOutcome]) -> StabilityRow {
    let Point { p0, v0, n, dt, .. } = at;
    let failed: Vec<&&RunOutcome> = runs.iter().filter(|r| r.error.is_some()).collect();
    let crushes = failed
        .iter()
        .filter(|r| r.error.as_ref().is_some_and(SimError::is_crushed))
        .count() as u64;
    let cell_time: f64 = runs.iter().map(|r| n as f64 * r.time).sum();
    let per_million = |events: f64| {
        if cell_time > 0.0 {
            1e6 * events / cell_time
        } else {
            f64::INFINITY
        }
    };
    let mut reasons: Vec<String> = Vec::new();
    for r in &failed {
        let text = r.error.as_ref().map(|e| e.to_string()).unwrap_or_default();
        // The message up to its numbers, so that one kind of failure is
        // listed once.
        let short: String = text.split(" at t = ").next().unwrap_or(&text).to_string();
        if !reasons.contains(&short) {
            reasons.push(short);
        }
    }
    let mut seconds: Vec<f64> = runs.iter().map(|r| r.seconds).collect();
    seconds.sort_by(f64::total_cmp);
    StabilityRow {
        p0,
        v0,
        n,
        lambda: at.lambda,
        dt,
        integrator: at.integrator.name(),
        runs: runs.len(),
        failed: failed.len(),
        rescued_runs: runs
            .iter()
            .filter(|r| r.error.is_none() && r.rescued_steps > 0)
            .count(),
        rescued_steps: runs.iter().map(|r| r.rescued_steps).sum(),
        substeps_max: runs.iter().map(|r| r.substeps_max).max().unwrap_or(0),
        first_failure: failed.iter().map(|r| r.time).min_by(f64::total_cmp),
        cell_time,
        crush_rate: per_million(crushes as f64),
        crush_rate_upper: per_million(poisson_upper_95(crushes)),
        seconds_per_run: seconds.get(seconds.len() / 2).copied().unwrap_or(0.0),
        reasons: reasons.join(" / "),
    }
}

/// The crush rate against v0, one line per p0 (and n, dt, integrator where
/// the grid has several); a grid point with no crush is drawn at its
/// upper bound, as an error bar down to the axis's floor.
pub fn stability_plot(rows: &[StabilityRow]) -> crate::figures::svg::Plot {
    use crate::figures::svg::{Plot, Series};
    let mut plot = Plot {
        title: "Where the explicit step holds".into(),
        x_label: "v0".into(),
        y_label: "crushes per 10^6 cell-time units (none: 95 % bound)".into(),
        y_log: true,
        ..Plot::default()
    };
    let key = |r: &StabilityRow| (r.p0, r.n, r.dt, r.integrator, r.lambda);
    let mut lines = Vec::new();
    for r in rows {
        let key = key(r);
        if !lines.contains(&key) {
            lines.push(key);
        }
    }
    let several = |f: &dyn Fn(&StabilityRow) -> String| {
        let mut seen: Vec<String> = rows.iter().map(f).collect();
        seen.sort();
        seen.dedup();
        seen.len() > 1
    };
    let (by_n, by_dt, by_int, by_lambda) = (
        several(&|r| r.n.to_string()),
        several(&|r| r.dt.to_string()),
        several(&|r| r.integrator.to_string()),
        several(&|r| r.lambda.to_string()),
    );
    for line in lines {
        let (p0, n, dt, integrator, lambda) = line;
        let mut label = format!("p0 = {p0}");
        if by_n {
            label.push_str(&format!(", N = {n}"));
        }
        if by_dt {
            label.push_str(&format!(", dt = {dt}"));
        }
        if by_int {
            label.push_str(&format!(", {integrator}"));
        }
        if by_lambda {
            label.push_str(&format!(", lambda = {lambda}"));
        }
        let line = |r: &&StabilityRow| key(r) == line && r.cell_time > 0.0;
        plot.series.push(Series {
            label: label.clone(),
            points: rows
                .iter()
                .filter(line)
                .filter(|r| r.failed > 0)
                .map(|r| (r.v0, r.crush_rate, None))
                .collect(),
            connect: true,
            fit_line: false,
        });
        plot.series.push(Series {
            label: format!("{label}: no crush, 95 % bound"),
            points: rows
                .iter()
                .filter(line)
                .filter(|r| r.failed == 0)
                .map(|r| (r.v0, r.crush_rate_upper, None))
                .collect(),
            connect: false,
            fit_line: false,
        });
    }
    plot
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_poisson_bound_is_the_exact_one_where_known() {
        // Exact one-sided 95 % upper limits: 3.00 (k = 0), 4.74 (1), 6.30
        // (2), 15.71 (9).
        for (k, exact) in [(0, 2.996), (1, 4.744), (2, 6.296), (9, 15.71)] {
            let b = poisson_upper_95(k);
            assert!(
                (b - exact).abs() / exact < 0.01,
                "k = {k}: {b} against {exact}"
            );
        }
    }
}
