//! Hard cases on the fluid side: a step that would crush a cell taken again
//! in substeps, the activity bound validation keeps, the starts the Lloyd
//! steps make robust, and the stability study that maps all three.

use avmfss_core::job::{run_job, JobSpec};
use avmfss_core::sim::dynamics::{validate_activity, MAX_SUBSTEPS, MAX_V0_PER_ROOT_LAMBDA};
use avmfss_core::sim::{
    initial_mesh, Dynamics, Integrator, JobStreams, SimError, SimState, Simulation,
};
use avmfss_core::study::stability::{stability_study, validate_config, StabilityConfig};
use rayon::prelude::*;

fn start(n: usize, p0: f64, seed: u64, dynamics: Dynamics) -> Simulation {
    let mut streams = JobStreams::from_seed(seed);
    let mesh = initial_mesh(n, p0, &mut streams).unwrap();
    Simulation::new(mesh, dynamics, streams.noise).unwrap()
}

/// At dt = 0.04 and p0 = 4.5 a few seeds' first steps would crush a cell
/// (the stability map: 6 of 16 at N = 576); the step is taken again in
/// substeps, the run goes on, and it is the same trajectory bit for bit on
/// any thread count and across a checkpoint.
#[test]
fn a_step_that_would_crush_a_cell_goes_on_in_substeps_the_same_on_any_thread_count() {
    let dynamics = |threads| Dynamics {
        v0: 0.5,
        dt: 0.04,
        threads,
        ..Dynamics::default()
    };
    let mut one = start(576, 4.5, 3, dynamics(1));
    one.advance(1.0).expect("substeps save the step");
    assert!(one.rescued_steps >= 1, "no step needed substeps");
    assert!((2..=MAX_SUBSTEPS).contains(&one.substeps_max));
    assert!(one.area_sum_rel_error_max < 1e-9);
    for threads in [2, 4] {
        let mut other = start(576, 4.5, 3, dynamics(threads));
        other.advance(1.0).unwrap();
        assert_eq!(
            other.mesh().positions,
            one.mesh().positions,
            "{threads} threads"
        );
        assert_eq!(other.rescued_steps, one.rescued_steps);
        assert_eq!(other.t1_count, one.t1_count);
    }
    // Split at t = 0.2, after the rescue, through the checkpoint's JSON.
    let mut first = start(576, 4.5, 3, dynamics(1));
    first.advance(0.2).unwrap();
    assert_eq!(
        first.rescued_steps, one.rescued_steps,
        "the rescue comes first"
    );
    let json = serde_json::to_string(&first.state()).unwrap();
    let state: SimState = serde_json::from_str(&json).unwrap();
    let mut resumed = Simulation::resume(state, dynamics(2)).unwrap();
    assert_eq!(resumed.rescued_steps, one.rescued_steps);
    assert_eq!(resumed.substeps_max, one.substeps_max);
    resumed.advance(0.8).unwrap();
    assert_eq!(resumed.mesh().positions, one.mesh().positions);
}

/// A cell pushed flat by activity beyond the bound collapses whatever the
/// step: the run stops, naming the cell and saying that substeps did not
/// help (N = 576, p0 = 4, v0 = 1, seed 6 crushes cell 464 at t = 2.68).
#[test]
fn a_crush_no_substep_avoids_stops_with_the_message_that_says_so() {
    let mut sim = start(
        576,
        4.0,
        6,
        Dynamics {
            v0: 1.0,
            ..Dynamics::default()
        },
    );
    let err = sim
        .advance(5.0)
        .expect_err("beyond the bound this seed crushes");
    assert!(err.is_crushed(), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("positive area") && text.contains("cell 464"),
        "{text}"
    );
    assert!(
        text.contains(&format!("even in {MAX_SUBSTEPS} substeps")),
        "{text}"
    );
    assert!(text.contains("T2"), "{text}");
    assert!(
        validate_activity(sim.dynamics()).is_err(),
        "such a job is refused"
    );
    // Other errors are not taken for a crush.
    assert!(!SimError::parameter("dt", "must be > 0".to_string()).is_crushed());
}

/// The bound is v0 <= 0.7 sqrt(lambda_a), named in the refusal with the
/// modulus that would allow the asked activity; it is checked with the
/// spec, before any step, and not by the simulator the studies use.
#[test]
fn the_activity_bound_refuses_by_name_and_moves_with_the_area_modulus() {
    let spec = |v0: f64, lambda: f64| {
        let mut s = JobSpec::new(64, v0, 4.0, 1);
        (s.model.lambda_a, s.model.lambda_p) = (lambda, lambda);
        s
    };
    assert!(spec(0.7, 1.0).validate().is_ok());
    assert!(spec(0.7 * 0.5_f64.sqrt() - 1e-12, 0.5).validate().is_ok());
    assert!(spec(0.95, 2.0).validate().is_ok());
    for (v0, lambda) in [
        (0.71, 1.0),
        (0.70001, 1.0),
        (0.8, 1.0),
        (0.5, 0.5),
        (1.0, 2.0),
        (0.1, 0.0),
    ] {
        let err = spec(v0, lambda).validate().unwrap_err();
        assert_eq!(err.field, "v0", "v0 = {v0}, lambda = {lambda}");
        assert!(err.message.contains("sqrt(lambda_a)"), "{}", err.message);
        // The modulus it names is enough (rounded up, not to nearest).
        let needed: f64 = err
            .message
            .split("raise lambda_a to at least ")
            .nth(1)
            .and_then(|rest| rest.split(' ').next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("no modulus named: {}", err.message));
        assert!(needed > lambda, "{}", err.message);
        assert!(spec(v0, needed).validate().is_ok(), "{}", err.message);
    }
    assert!(run_job(&spec(0.8, 1.0)).is_err(), "run_job checks it too");
}

/// The reduced campaign: the seeds that broke at N = 576 (1 and 13,
/// within 13-19 steps at p0 3.85-4.0 before the Lloyd steps) at
/// v0 = 0.7 ... 1.0. The accepted state points run all of t_equil 2 and
/// t_run 20; the others are refused by name.
#[test]
fn the_seeds_that_broke_the_fluid_campaign_run_or_are_refused_by_name() {
    let mut specs = Vec::new();
    for p0 in [3.85, 3.9, 3.95, 4.0] {
        for v0 in [0.7, 0.8, 0.9, 1.0] {
            for seed in [1, 13] {
                let mut spec = JobSpec::new(576, v0, p0, seed);
                spec.run.t_equil = 2.0;
                spec.run.t_run = 20.0;
                specs.push(spec);
            }
        }
    }
    let outcomes: Vec<String> = specs
        .par_iter()
        .filter_map(|spec| {
            let name = format!("p0 = {}, v0 = {}, seed {}", spec.p0, spec.v0, spec.seed);
            let accepted = spec.v0 <= MAX_V0_PER_ROOT_LAMBDA;
            match (accepted, run_job(spec)) {
                (true, Ok(r)) if r.steps == 2200 => None,
                (true, Ok(r)) => Some(format!("{name}: {} steps", r.steps)),
                (true, Err(e)) => Some(format!("{name}: {e}")),
                (false, Err(e)) => (!e.to_string().contains("v0: must be at most"))
                    .then(|| format!("{name}: refused for another reason: {e}")),
                (false, Ok(_)) => Some(format!("{name}: accepted beyond the bound")),
            }
        })
        .collect();
    assert!(outcomes.is_empty(), "{outcomes:#?}");
}

/// Every seed 0..999 starts at p0 = 4 at the bound (v0 = 0.7, lambda = 1),
/// at N = 576 and 1024: none breaks in its first time unit. Without the
/// Lloyd steps 16 of these 2000 broke within 0.15 time units, each in a
/// cell drawn at under half its target area. Later crushes stay possible
/// at the bound (the model has no T2): measured 2 of the 2000 within 5 time
/// units (N = 1024, seeds 561 and 773, neither in a small cell), so the
/// test allows at most 4, each one named a crush.
#[test]
fn every_seed_starts_at_the_bound_at_p0_4_and_crushes_stay_rare() {
    let v0 = MAX_V0_PER_ROOT_LAMBDA;
    let runs: Vec<(usize, u64)> = [576, 1024]
        .into_iter()
        .flat_map(|n| (0..1000).map(move |seed| (n, seed)))
        .collect();
    let failed: Vec<(f64, String)> = runs
        .par_iter()
        .filter_map(|&(n, seed)| {
            let mut sim = start(
                n,
                4.0,
                seed,
                Dynamics {
                    v0,
                    ..Dynamics::default()
                },
            );
            let err = sim.advance(5.0).err()?;
            let SimError::Invariant { time, .. } = err else {
                panic!("N = {n}, seed {seed}: {err}");
            };
            assert!(err.is_crushed(), "N = {n}, seed {seed}: {err}");
            Some((time, format!("N = {n}, seed {seed}: {err}")))
        })
        .collect();
    let early: Vec<&String> = failed
        .iter()
        .filter(|(t, _)| *t < 1.0)
        .map(|(_, e)| e)
        .collect();
    assert!(early.is_empty(), "fragile starts: {early:#?}");
    assert!(failed.len() <= 4, "{failed:#?}");
}

/// The study counts what it sees: without activity nothing crushes (and
/// the bound it reports is the Poisson one for no event); far beyond the
/// bound every run stops, early, with the crush named.
#[test]
fn the_stability_study_tells_a_stable_point_from_a_crushing_one() {
    let config = StabilityConfig {
        n: vec![100],
        p0: vec![4.0],
        v0: vec![0.0, 1.5],
        dt: vec![0.02],
        integrators: vec![Integrator::Euler, Integrator::Heun],
        lambda: vec![0.25],
        seeds: 4,
        t_run: 10.0,
    };
    assert_eq!(validate_config(&config), Ok(()));
    // A grid that could not run as jobs is refused before any run.
    for broken in [
        StabilityConfig {
            v0: vec![f64::NAN],
            ..config.clone()
        },
        StabilityConfig {
            t_run: 0.005,
            ..config.clone()
        },
        StabilityConfig {
            seeds: 0,
            ..config.clone()
        },
    ] {
        assert!(validate_config(&broken).is_err(), "{broken:?}");
    }
    let rows = stability_study(&config);
    assert_eq!(rows.len(), 4);
    for row in &rows {
        assert_eq!(row.runs, 4);
        if row.v0 == 0.0 {
            assert_eq!(row.failed, 0, "{row:?}");
            assert_eq!(row.crush_rate, 0.0);
            assert!((row.cell_time - 4.0 * 100.0 * 10.0).abs() < 1e-6);
            // -ln(0.05) events in the cell-time run, per million.
            let upper = 1e6 * -(0.05_f64.ln()) / row.cell_time;
            assert!(
                (row.crush_rate_upper - upper).abs() < 1e-6 * upper,
                "{row:?}"
            );
        } else {
            assert_eq!(row.failed, 4, "{row:?}");
            assert!(row.first_failure.is_some_and(|t| t < 10.0));
            assert!(row.crush_rate > 0.0 && row.crush_rate < row.crush_rate_upper);
            assert!(row.reasons.contains("positive area"), "{}", row.reasons);
        }
    }
}
