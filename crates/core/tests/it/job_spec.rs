//! The job schema: defaults, unknown fields, validation messages.

use avmfss_core::job::{JobSpec, Observable};
use avmfss_core::sim::observe::{Centre, Drift};
use avmfss_core::sim::{InitialState, Integrator};

fn parse(value: serde_json::Value) -> Result<JobSpec, String> {
    serde_json::from_value::<JobSpec>(value).map_err(|e| e.to_string())
}

#[test]
fn defaults_are_filled_in() {
    let spec = parse(serde_json::json!({"N": 100, "v0": 0.1, "p0": 3.78, "seed": 7})).unwrap();
    assert_eq!(spec.run.dt, 0.01);
    assert_eq!(spec.run.integrator, Integrator::Euler);
    assert_eq!(spec.observe.k, 4.5);
    assert_eq!(spec.observe.lags_per_decade, 10);
    assert_eq!(spec.model.t1_threshold, 0.01);
    assert_eq!(
        spec.observables,
        vec![Observable::Fs, Observable::Msd, Observable::ShapeIndex]
    );
    spec.validate().unwrap();
    // The echo (a result's spec: every default filled in) names every field.
    let echo = serde_json::to_value(spec.resolved()).unwrap();
    for field in [
        "N",
        "v0",
        "p0",
        "seed",
        "dt",
        "integrator",
        "t_equil",
        "t_run",
        "lambda_a",
        "lambda_p",
        "dr",
        "t1_threshold",
        "temperature",
        "k",
        "displacement",
        "lags_per_decade",
        "dt_sample",
        "t_lag_max",
        "origin_interval",
    ] {
        assert!(echo.get(field).is_some(), "{field} missing from the echo");
    }
}

#[test]
fn a_field_given_twice_is_refused_by_name() {
    let text = br#"{"N": 100, "v0": 0.1, "p0": 3.8, "seed": 1, "seed": 7}"#;
    let e = avmfss_core::campaign::parse_json_as::<JobSpec>(text).unwrap_err();
    assert_eq!(e.field, "seed", "{e}");
    assert!(e.message.contains("duplicate"), "{e}");
    // Inside a section too, and a wrong type by its field.
    let text = br#"{"N": 100, "v0": 0.1, "p0": 3.8, "seed": 1, "dt": 0.01, "dt": 0.02}"#;
    assert_eq!(
        avmfss_core::campaign::parse_json_as::<JobSpec>(text)
            .unwrap_err()
            .field,
        "dt"
    );
    let text = br#"{"N": 100, "v0": 0.1, "p0": 3.8, "seed": 1, "observables": ["fs", 3]}"#;
    assert_eq!(
        avmfss_core::campaign::parse_json_as::<JobSpec>(text)
            .unwrap_err()
            .field,
        "observables[1]"
    );
}

#[test]
fn a_run_shorter_than_a_sample_blames_t_run_not_the_default_lag() {
    let e = parse(serde_json::json!({"N": 16, "v0": 0.1, "p0": 3.8, "seed": 1, "t_run": 0.05}))
        .unwrap()
        .validate()
        .unwrap_err();
    assert_eq!(e.field, "t_run", "{e}");
    let e = parse(serde_json::json!({"N": 16, "v0": 0.1, "p0": 3.8, "seed": 1, "t_lag_max": 0.01}))
        .unwrap()
        .validate()
        .unwrap_err();
    assert_eq!(e.field, "t_lag_max");
    assert!(e.message.contains("raise it"), "{e}");
}

#[test]
fn unknown_fields_are_named() {
    let err =
        parse(serde_json::json!({"N": 100, "v0": 0.1, "p0": 3.78, "seed": 7, "tmperature": 1}))
            .unwrap_err();
    assert!(err.contains("tmperature"), "{err}");
}

#[test]
fn bad_values_name_their_field() {
    let base = serde_json::json!({"N": 100, "v0": 0.1, "p0": 3.78, "seed": 7});
    for (field, value, needle) in [
        ("N", serde_json::json!(101), "even"),
        ("N", serde_json::json!(10), "at least 16"),
        ("N", serde_json::json!(4_000_000), "at most"),
        ("p0", serde_json::json!(0.0), "> 0"),
        ("v0", serde_json::json!(-0.1), ">= 0"),
        ("dt", serde_json::json!(0.0), "a time > 0"),
        ("dt", serde_json::json!(2.0), "at most 0.04"),
        ("dt", serde_json::json!(0.05), "at most 0.04"),
        ("t_run", serde_json::json!(0.0), "> 0"),
        ("dt_sample", serde_json::json!(0.015), "multiple of dt"),
        (
            "origin_interval",
            serde_json::json!(0.25),
            "multiple of dt_sample",
        ),
        ("t_lag_max", serde_json::json!(5000.0), "t_run"),
        ("k", serde_json::json!(-1.0), "wave number"),
        ("lags_per_decade", serde_json::json!(0), "between 1 and 100"),
        ("temperature", serde_json::json!(-1.0), ">= 0"),
        ("temperature", serde_json::json!(0.15), "at most 0.1"),
        ("v0", serde_json::json!(1.6), "at most 1.5"),
        (
            "t1_new_length",
            serde_json::json!(0.01),
            "longer than t1_threshold",
        ),
        (
            "t1_new_length",
            serde_json::json!(0.005),
            "longer than t1_threshold",
        ),
        ("t1_new_length", serde_json::json!(0.5), "at most 0.3"),
        // Above 0.2 the default new edge (1.5 x) would pass 0.3; at 0.6 a
        // job used to fail at its first step.
        ("t1_threshold", serde_json::json!(0.6), "at most 0.2"),
        ("t1_threshold", serde_json::json!(0.25), "at most 0.2"),
    ] {
        let mut v = base.clone();
        v[field] = value;
        let spec = parse(v).unwrap();
        let err = spec.validate().expect_err(field);
        assert_eq!(err.field, field, "{err}");
        assert!(err.message.contains(needle), "{field}: {err}");
    }
}

/// A new edge's length without T1s is a mistake, named as one.
#[test]
fn a_new_edge_length_without_t1s_is_refused() {
    let spec = parse(serde_json::json!({
        "N": 16, "v0": 0.1, "p0": 3.8, "seed": 1, "t1_threshold": 0.0, "t1_new_length": 0.02
    }))
    .unwrap();
    let err = spec.validate().unwrap_err();
    assert_eq!(err.field, "t1_new_length");
    assert!(err.message.contains("leave it out"), "{err}");
}

#[test]
fn a_stop_flag_set_during_a_run_stops_it() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    // Long enough (about a minute) that it cannot finish before the flag.
    let mut spec = avmfss_core::job::JobSpec::new(400, 0.5, 3.8, 3);
    spec.run.t_equil = 5000.0;
    let stop = Arc::new(AtomicBool::new(false));
    let setter = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(200));
            stop.store(true, Ordering::Relaxed);
        })
    };
    let outcome = avmfss_core::job::run_job_until(&spec, &stop);
    setter.join().unwrap();
    assert!(
        matches!(outcome, Err(avmfss_core::job::JobError::Cancelled)),
        "{outcome:?}"
    );
}

#[test]
fn the_longest_lag_follows_a_short_run_unless_given() {
    let short =
        parse(serde_json::json!({"N": 16, "v0": 0.1, "p0": 3.8, "seed": 1, "t_run": 20})).unwrap();
    short.validate().expect("t_run alone is enough");
    assert_eq!(short.lag_max(), 20.0);
    let long = parse(serde_json::json!({"N": 16, "v0": 0.1, "p0": 3.8, "seed": 1})).unwrap();
    assert_eq!(long.lag_max(), 100.0);
    // An explicit value that contradicts t_run is refused, with the way out.
    let wrong = parse(
        serde_json::json!({"N": 16, "v0": 0.1, "p0": 3.8, "seed": 1, "t_run": 20, "t_lag_max": 50}),
    )
    .unwrap();
    let e = wrong.validate().unwrap_err();
    assert_eq!(e.field, "t_lag_max");
    assert!(e.message.contains("leave it out"), "{e}");
    // A result echoes the value used.
    let mut run = short.clone();
    run.run.t_equil = 1.0;
    let result = avmfss_core::job::run_job(&run).unwrap();
    assert_eq!(result.spec.observe.t_lag_max, Some(20.0));
    assert_eq!(*result.lags.last().unwrap(), 20.0);
}

/// The guide's table of job fields, as (field, default) pairs.
fn readme_defaults() -> Vec<(String, String)> {
    let readme = include_str!("../../../../docs/guide.md");
    let table = readme
        .split("| field | default | meaning |")
        .nth(1)
        .expect("the job table in docs/guide.md");
    table
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells[1].to_string(), cells[2].to_string())
        })
        .collect()
}

#[test]
fn the_readme_table_of_defaults_is_the_code_s() {
    let spec = JobSpec::new(16, 0.1, 3.8, 1);
    let echo = serde_json::to_value(spec.resolved()).unwrap();
    let fields = echo.as_object().unwrap();
    let rows = readme_defaults();
    let mut seen = std::collections::BTreeSet::new();
    // Fields left out of the echo while they have their default (so that
    // jobs from before them keep their identity), as the code writes them.
    let left_out: std::collections::BTreeMap<&str, serde_json::Value> = [
        (
            "initial",
            serde_json::to_value(InitialState::default()).unwrap(),
        ),
        ("centre", serde_json::to_value(Centre::default()).unwrap()),
        ("drift", serde_json::to_value(Drift::default()).unwrap()),
        (
            "structure_factor",
            serde_json::json!(spec.observe.structure_factor),
        ),
    ]
    .into_iter()
    .collect();
    for (names, default) in &rows {
        let names: Vec<String> = names
            .split(',')
            .map(|n| n.trim().trim_matches('`').to_string())
            .collect();
        // `lambda_a`, `lambda_p` | 1, 1: one default per name.
        let defaults: Vec<&str> = if names.len() > 1 {
            default.split(',').map(str::trim).collect()
        } else {
            vec![default.as_str()]
        };
        for (i, name) in names.iter().enumerate() {
            seen.insert(name.clone());
            // Fields left out of the echo at their default (the snapshot's)
            // read as null.
            let value = fields
                .get(name.as_str())
                .or(left_out.get(name.as_str()))
                .unwrap_or(&serde_json::Value::Null);
            let given = defaults
                .get(i)
                .or(defaults.first())
                .unwrap()
                .trim_matches('`');
            match given {
                "required" => assert!(["N", "v0", "p0", "seed"].contains(&name.as_str()), "{name}"),
                // Documented as depending on t_run; checked in the test above.
                "min(100, t_run)" => assert_eq!(name, "t_lag_max"),
                "1.5 t1_threshold" => {
                    assert_eq!(name, "t1_new_length");
                    assert_eq!(spec.dynamics().t1.new_length, 1.5 * spec.model.t1_threshold);
                }
                // Known once the job has run; tests/it/snapshot.rs checks it.
                "the job's tau" => {
                    assert_eq!(name, "snapshot_lag");
                    let mut s = spec.clone();
                    s.observe.snapshot = true;
                    assert_eq!(s.resolved().observe.snapshot_lag, None);
                }
                "false" if value.is_null() => {
                    assert_eq!(name, "snapshot");
                    assert!(!spec.observe.snapshot);
                }
                _ => {
                    let documented: serde_json::Value =
                        serde_json::from_str(given).unwrap_or_else(|_| panic!("{name}: {given}"));
                    let same = match (documented.as_f64(), value.as_f64()) {
                        (Some(a), Some(b)) => a == b,
                        _ => documented == *value,
                    };
                    assert!(
                        same,
                        "docs/guide.md says {name} = {given}, the code has {value}"
                    );
                }
            }
        }
    }
    let missing: Vec<&String> = fields.keys().filter(|k| !seen.contains(*k)).collect();
    assert!(
        missing.is_empty(),
        "fields the guide's table lacks: {missing:?}"
    );
}

/// The last lag is the t_lag_max the user wrote whenever it is a multiple of
/// dt_sample in decimals, though 0.3 / 0.1 is 2.9999999999999996 in binary;
/// a t_lag_max between samples ends at the sample below it.
#[test]
fn t_lag_max_is_the_last_lag_when_it_is_a_multiple_of_dt_sample() {
    for (t_lag_max, last) in [(0.3, 3), (0.7, 7), (1.1, 11), (0.35, 3), (2.0, 20)] {
        let spec = parse(serde_json::json!({
            "N": 16, "v0": 0.1, "p0": 3.8, "seed": 1,
            "t_run": 5, "dt_sample": 0.1, "t_lag_max": t_lag_max
        }))
        .unwrap();
        spec.validate().unwrap();
        let lags = spec.sampling_plan().lags;
        assert_eq!(
            lags.last(),
            Some(&last),
            "t_lag_max = {t_lag_max}: {lags:?}"
        );
    }
}

/// Random specs over every field a campaign may set, near and past the
/// bounds: each one validation accepts runs, or fails only in its dynamics
/// (an invariant broken after the start), never for a reason validation
/// could have known (a parameter, the initial mesh, a bad sampling plan).
#[test]
fn every_spec_validation_accepts_runs_or_fails_only_in_its_dynamics() {
    use avmfss_core::job::{run_job, JobError};
    use avmfss_core::sim::SimError;
    use rand_xoshiro::rand_core::{Rng, SeedableRng};

    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(30);
    let mut uniform = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let (mut accepted, mut refused, mut dynamical) = (0, 0, 0);
    while accepted < 150 {
        let mut pick = |options: &[f64]| options[(uniform() * options.len() as f64) as usize];
        let dt = pick(&[0.005, 0.01, 0.02, 0.04, 0.05]);
        let dt_sample = dt * pick(&[1.0, 2.0, 5.0, 10.0]);
        let samples = pick(&[1.0, 3.0, 10.0, 40.0]);
        let t_run = dt_sample * samples;
        let threshold = pick(&[0.0, 0.005, 0.01, 0.05, 0.2, 0.25]);
        let mut spec = serde_json::json!({
            "N": pick(&[16.0, 25.0, 36.0, 64.0]) as u64,
            "p0": 3.5 + 0.7 * pick(&[0.0, 0.3, 0.6, 1.0]),
            "v0": pick(&[0.0, 0.1, 0.5, 1.0, 1.6]),
            "seed": (pick(&[0.0, 1.0, 2.0, 357.0, 9999.0])) as u64,
            "lambda_a": pick(&[0.5, 1.0, 2.0]),
            "lambda_p": pick(&[0.5, 1.0, 2.0]),
            "temperature": pick(&[0.0, 0.01, 0.1, 0.2]),
            "t1_threshold": threshold,
            "initial": if pick(&[0.0, 1.0]) > 0.5 { "relaxed" } else { "voronoi" },
            "integrator": if pick(&[0.0, 1.0]) > 0.5 { "heun" } else { "euler" },
            "dt": dt,
            "dt_sample": dt_sample,
            "t_run": t_run,
            "t_equil": dt * pick(&[0.0, 100.0]),
            "t_lag_max": dt_sample * (samples * pick(&[0.3, 1.0])).ceil(),
            "origin_interval": dt_sample * pick(&[1.0, 4.0]),
            "lags_per_decade": pick(&[1.0, 10.0, 100.0]) as u64,
            "line_tension": pick(&[0.0, 0.0, 1.0, -1.0, 5.0]),
            "dr": pick(&[0.1, 1.0, 10.0]),
            "k": pick(&[1.0, 4.5, 10.0]),
        });
        if threshold > 0.0 && pick(&[0.0, 1.0]) > 0.5 {
            spec["t1_new_length"] = serde_json::json!(threshold * pick(&[0.5, 1.5, 3.0]));
        }
        let spec: JobSpec =
            serde_json::from_value(spec.clone()).unwrap_or_else(|e| panic!("{e}: {spec}"));
        if spec.validate().is_err() {
            refused += 1;
            continue;
        }
        accepted += 1;
        match run_job(&spec) {
            Ok(result) => assert_eq!(result.spec, spec.resolved()),
            // A crush within the first steps is the step's instability,
            // which validation must know, except where the random start
            // has cells too small to survive (p0 >= 3.9).
            Err(JobError::Sim(SimError::Invariant { step, .. }))
                if step >= 10 || spec.p0 >= 3.9 =>
            {
                dynamical += 1
            }
            Err(e) => panic!("a spec validation accepted failed: {e}\n{spec:?}"),
        }
    }
    println!("{accepted} specs accepted ({dynamical} broke an invariant in their dynamics), {refused} refused");
    assert!(refused > 20, "the bounds were tried: {refused} refused");
    assert!(
        dynamical <= 15,
        "{dynamical} of {accepted} broke an invariant in their dynamics"
    );
}
