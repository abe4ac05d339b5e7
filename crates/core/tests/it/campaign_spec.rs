//! Campaign files: TOML and JSON alike, run lengths per v0, job identities.

use avmfss_core::campaign::{expand, parse_json, parse_toml, Limits};
use avmfss_core::job::identity::job_hash;
use avmfss_core::job::JobSpec;

const TOML: &str = r#"
name = "fss"
description = "chi4 against N"

[grid]
p0 = [3.78]
v0 = [0.2, 0.5]
N = [64, 100]
seeds = [3, 4]

[run]
dt = 0.01
t_equil = 10
t_run = { "0.2" = 400, "0.5" = 200 }

[observe]
t_lag_max = 100
"#;

#[test]
fn toml_and_json_give_the_same_campaign() {
    let from_toml = parse_toml(TOML).unwrap();
    let json = serde_json::json!({
        "name": "fss", "description": "chi4 against N",
        "grid": {"p0": [3.78], "v0": [0.2, 0.5], "N": [64, 100], "seeds": [3, 4]},
        "run": {"dt": 0.01, "t_equil": 10, "t_run": {"0.2": 400, "0.5": 200}},
        "observe": {"t_lag_max": 100}
    });
    let from_json = parse_json(json.to_string().as_bytes()).unwrap();
    assert_eq!(from_toml, from_json);
    let jobs = expand(&from_toml, &Limits::default()).unwrap();
    assert_eq!(jobs.len(), 8);
    for job in &jobs {
        let expected = if job.spec.v0 == 0.2 { 400.0 } else { 200.0 };
        assert_eq!(job.spec.run.t_run, expected, "t_run follows the table");
        assert_eq!(job.spec.run.t_equil, 10.0);
    }
    let mut hashes: Vec<&str> = jobs.iter().map(|j| j.hash.as_str()).collect();
    hashes.sort();
    hashes.dedup();
    assert_eq!(hashes.len(), 8, "every job has its own identity");
}

#[test]
fn a_toml_error_names_the_field() {
    let bad = TOML.replace("N = [64, 100]", "N = [64, 101]");
    let spec = parse_toml(&bad).unwrap();
    let err = expand(&spec, &Limits::default()).unwrap_err();
    assert_eq!(err.field, "grid.N[1]");
    let bad = TOML.replace("t_equil = 10", "t_equil = \"long\"");
    let err = parse_toml(&bad).unwrap_err();
    assert_eq!(err.field, "run.t_equil", "{err}");
    let missing = TOML.replace("\"0.5\" = 200", "");
    let err = expand(&parse_toml(&missing).unwrap(), &Limits::default()).unwrap_err();
    assert_eq!(err.field, "run.t_run");
    assert!(err.message.contains("0.5"), "{err}");
    // A syntax error says where, as JSON's do.
    let syntax = TOML.replace("N = [64, 100]", "N = [64 100]");
    let err = parse_toml(&syntax).unwrap_err();
    assert_eq!(err.field, "toml");
    let line = TOML.lines().position(|l| l.starts_with("N = ")).unwrap() + 1;
    assert!(
        err.message.starts_with(&format!("line {line}, column ")),
        "{err}"
    );
    // seeds = 0 is a count, and is answered as one.
    let none = TOML.replace("seeds = [3, 4]", "seeds = 0");
    let err = expand(&parse_toml(&none).unwrap(), &Limits::default()).unwrap_err();
    assert_eq!(err.field, "grid.seeds");
    assert!(err.message.contains("at least 1"), "{err}");
    // A count that is not a whole number is told what seeds may be.
    for bad in ["seeds = -1", "seeds = 1.5", "seeds = \"4\"", "seeds = [-1]"] {
        let err = parse_toml(&TOML.replace("seeds = [3, 4]", bad)).unwrap_err();
        assert_eq!(err.field, "grid.seeds", "{bad}: {err}");
        assert!(err.message.contains("a count of seeds"), "{bad}: {err}");
    }
}

#[test]
fn job_identity_ignores_number_spelling_but_not_values() {
    let a: JobSpec =
        serde_json::from_str(r#"{"N": 64, "v0": 1, "p0": 4, "seed": 2, "dt": 0.01}"#).unwrap();
    let b: JobSpec = serde_json::from_str(r#"{"N": 64, "v0": 1.0, "p0": 4.0, "seed": 2}"#).unwrap();
    assert_eq!(job_hash(&a), job_hash(&b));
    let mut c = b.clone();
    c.seed = 3;
    assert_ne!(job_hash(&b), job_hash(&c));
    let mut d = b.clone();
    d.run.dt = 0.005;
    assert_ne!(job_hash(&b), job_hash(&d));
    let mut e = b.clone();
    e.v0 = -0.0;
    let mut f = b;
    f.v0 = 0.0;
    assert_eq!(job_hash(&e), job_hash(&f), "-0 and 0 are one value");
}

#[test]
fn a_campaign_with_only_short_runs_needs_no_t_lag_max() {
    let spec = parse_json(
        br#"{"name": "short", "grid": {"p0": [3.8], "v0": [0.2, 0.5], "N": [16], "seeds": 1},
             "run": {"t_run": {"0.2": 20, "0.5": 400}}, "observe": {"origin_interval": 2}}"#,
    )
    .unwrap();
    let jobs = expand(&spec, &Limits::default()).unwrap();
    let lag_max: Vec<(f64, Option<f64>)> = jobs
        .iter()
        .map(|j| (j.spec.v0, j.spec.observe.t_lag_max))
        .collect();
    assert_eq!(lag_max, vec![(0.2, Some(20.0)), (0.5, Some(100.0))]);
    // Given explicitly and longer than a run: refused, naming the field.
    let wrong = parse_json(
        br#"{"name": "w", "grid": {"p0": [3.8], "v0": [0.2], "N": [16], "seeds": 1},
             "run": {"t_run": 20}, "observe": {"t_lag_max": 50, "origin_interval": 2}}"#,
    )
    .unwrap();
    let e = expand(&wrong, &Limits::default()).unwrap_err();
    assert_eq!(e.field, "observe.t_lag_max");
    assert!(e.message.contains("at v0 = 0.2"), "{e}");
}

/// A campaign of the calibrated conventions at the accuracy study's p0.
fn auto_campaign(run: &str) -> String {
    format!(
        r#"
name = "auto"
[grid]
p0 = [3.78]
v0 = [0.1, 0.12, 0.16]
N = [64]
seeds = 2
[model]
conventions = "study"
[run]
t_equil = 200
t_run = 12000
{run}
[observe]
dt_sample = 0.16
origin_interval = 10.08
"#
    )
}

#[test]
fn dt_auto_and_its_tolerance_come_together_or_are_refused_by_field() {
    let field = |run: &str| {
        let spec = parse_toml(&auto_campaign(run)).map_err(|e| e.to_string());
        match spec {
            Err(e) => e,
            Ok(spec) => expand(&spec, &Limits::default()).unwrap_err().to_string(),
        }
    };
    let e = field("dt = \"auto\"");
    assert!(
        e.starts_with("run.dt_tolerance") && e.contains("e.g. dt_tolerance = 0.03"),
        "{e}"
    );
    let e = field("dt = 0.01\ndt_tolerance = 0.03");
    assert!(
        e.starts_with("run.dt_tolerance") && e.contains("only with dt = \"auto\""),
        "{e}"
    );
    let e = field("dt = \"auto\"\ndt_tolerance = 1.5");
    assert!(
        e.starts_with("run.dt_tolerance") && e.contains("between 0 and 1"),
        "{e}"
    );
    let e = field("dt = \"fast\"");
    assert!(e.starts_with("run.dt") && e.contains("\"auto\""), "{e}");
    // A tolerance no measured step meets.
    let e = field("dt = \"auto\"\ndt_tolerance = 0.0001");
    assert!(
        e.starts_with("run.dt_tolerance") && e.contains("raise dt_tolerance"),
        "{e}"
    );
}

#[test]
fn dt_auto_gives_each_state_point_its_step_and_keeps_the_default_outside_the_table() {
    let spec = parse_toml(&auto_campaign("dt = \"auto\"\ndt_tolerance = 0.05")).unwrap();
    let choices = avmfss_core::campaign::dt_choices(&spec).unwrap();
    let jobs = expand(&spec, &Limits::default()).unwrap();
    for c in &choices {
        let job = jobs.iter().find(|j| j.spec.v0 == c.v0).unwrap();
        assert_eq!(job.spec.run.dt, c.dt, "{}", c.note);
    }
    // v0 = 0.1 is slower than anything measured: the default, said so.
    let below = &choices[0];
    assert!(!below.measured && below.dt == 0.01, "{}", below.note);
    // Within the table, a measured step, within the tolerance.
    for c in &choices[1..] {
        assert!(c.measured, "{}", c.note);
        assert!(c.bias_bound.unwrap() <= 0.05, "{}", c.note);
    }
    // A job's identity names the step it runs at: the same as a campaign
    // that wrote that step.
    let fixed = parse_toml(&auto_campaign(&format!("dt = {}", choices[1].dt))).unwrap();
    let same = expand(&fixed, &Limits::default()).unwrap();
    let at = |jobs: &[avmfss_core::campaign::ExpandedJob]| {
        jobs.iter()
            .find(|j| j.spec.v0 == 0.12)
            .unwrap()
            .hash
            .clone()
    };
    assert_eq!(at(&jobs), at(&same));
    // The campaign serialises back to what it said.
    let json = serde_json::to_value(&spec).unwrap();
    assert_eq!(json["run"]["dt"], "auto");
    assert_eq!(json["run"]["dt_tolerance"], 0.05);
}

#[test]
fn dt_auto_leaves_other_faults_to_their_own_fields_and_reads_conventions_as_used() {
    // A wrong wave number is the wave number's fault, with the chosen step.
    let text = auto_campaign("dt = \"auto\"\ndt_tolerance = 0.05")
        .replace("[observe]", "[observe]\nk = -1");
    let spec = parse_toml(&text).unwrap();
    let e = expand(&spec, &Limits::default()).unwrap_err();
    assert_eq!(e.field, "observe.k", "{e}");
    // The new edge written out at its default length is the same model.
    let text = auto_campaign("dt = \"auto\"\ndt_tolerance = 0.05").replace(
        "conventions = \"study\"",
        "conventions = \"study\"\nt1_new_length = 0.1995",
    );
    let choices = avmfss_core::campaign::dt_choices(&parse_toml(&text).unwrap()).unwrap();
    assert!(choices[1].measured, "{}", choices[1].note);
    // A field that differs is named.
    let text = auto_campaign("dt = \"auto\"\ndt_tolerance = 0.05").replace(
        "conventions = \"study\"",
        "conventions = \"study\"\nlambda_p = 1",
    );
    let choices = avmfss_core::campaign::dt_choices(&parse_toml(&text).unwrap()).unwrap();
    assert!(
        !choices[1].measured && choices[1].note.contains("lambda_p differ"),
        "{}",
        choices[1].note
    );
}

/// A campaign whose runs hold fewer than 10 time origins cannot measure
/// chi4: refused by the field to change, with the largest interval that
/// would do; one more origin and it expands.
#[test]
fn a_campaign_of_runs_with_too_few_time_origins_is_refused_by_name() {
    let with = |t_run: f64| {
        let text = format!(
            r#"{{"name": "few", "grid": {{"p0": [3.8], "v0": [0.4], "N": [16], "seeds": 1}},
                "run": {{"t_run": {t_run}}}, "observe": {{"origin_interval": 10, "t_lag_max": 20}}}}"#
        );
        expand(&parse_json(text.as_bytes()).unwrap(), &Limits::default())
    };
    let e = with(99.0).unwrap_err();
    assert_eq!(e.field, "observe.origin_interval", "{e:?}");
    assert!(
        e.message.contains("holds 9 time origins") && e.message.contains("at most 9.9"),
        "{e:?}"
    );
    assert!(with(100.0).is_ok());
}
