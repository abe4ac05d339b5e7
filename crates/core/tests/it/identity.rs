//! Jobs that existed before the model's conventions became parameters
//! (`t1_new_length`, `initial`, `centre`, `drift`, `structure_factor`) keep
//! their identity and their result: the fixture holds the specs as the
//! build of commit 0e168aa wrote them (`avmfss simulate --job`) for a
//! default job, one that sets every field the build knew (Heun, two
//! threads, thermal noise, line tension, cage-relative displacements), and
//! one with a snapshot and a subset of the observables. The results were
//! renewed on purpose at `SIM_VERSION` `-3`, whose Lloyd steps change every
//! initial mesh; the second and third specs' v0 were lowered then, from 0.5
//! and 1 to 0.45 and 0.7, to within the activity bound
//! `v0 <= 0.7 sqrt(lambda_a)`.

use avmfss_core::job::identity::{canonical_hash, job_hash};
use avmfss_core::job::{run_job, JobSpec};
use avmfss_core::sim::SIM_VERSION;

const STORED: &str = include_str!("../../../../tests/fixtures/results-before-conventions.json");

#[test]
fn jobs_from_before_keep_their_hash_and_their_result() {
    let stored: Vec<serde_json::Value> = serde_json::from_str(STORED).unwrap();
    assert_eq!(stored.len(), 3);
    for old in stored {
        assert_eq!(old["sim_version"], SIM_VERSION);
        let spec: JobSpec = serde_json::from_value(old["spec"].clone()).unwrap();
        // The hash of the spec as this build reads and writes it is the
        // hash of the JSON the old build wrote: no new field appears.
        assert_eq!(
            job_hash(&spec),
            canonical_hash(SIM_VERSION, &old["spec"]),
            "{}",
            old["spec"]
        );
        let mut new = serde_json::to_value(run_job(&spec).unwrap()).unwrap();
        // The fields that differ between two runs of a spec: the wall time,
        // and the CPU time, which the stored results predate.
        new["wall_seconds"] = old["wall_seconds"].clone();
        assert!(new["cpu_seconds"].as_f64().unwrap() > 0.0);
        new.as_object_mut().unwrap().remove("cpu_seconds");
        assert!(new == old, "the result of {} changed", old["spec"]);
    }
}

/// A convention set to anything but its default is part of the identity;
/// its default written out is not.
#[test]
fn a_convention_given_is_a_job_of_its_own() {
    let base = JobSpec::new(64, 0.3, 3.8, 1).resolved();
    let mut explicit = JobSpec::new(64, 0.3, 3.8, 1);
    explicit.model.t1_new_length = Some(1.5 * explicit.model.t1_threshold);
    assert_eq!(job_hash(&explicit.resolved()), job_hash(&base));
    let mut seen = vec![job_hash(&base)];
    for change in [
        serde_json::json!({"t1_new_length": 0.02}),
        serde_json::json!({"initial": "relaxed"}),
        serde_json::json!({"centre": "vertex_mean"}),
        serde_json::json!({"drift": "kept"}),
        serde_json::json!({"structure_factor": true}),
    ] {
        let mut value = serde_json::to_value(&base).unwrap();
        for (k, v) in change.as_object().unwrap() {
            value[k] = v.clone();
        }
        let spec: JobSpec = serde_json::from_value(value).unwrap();
        let hash = job_hash(&spec);
        assert!(!seen.contains(&hash), "{change} kept the hash");
        seen.push(hash);
        // Its default written out is the job left as it was.
        let mut default = serde_json::to_value(&base).unwrap();
        let defaults = serde_json::json!({
            "t1_new_length": null, "initial": "voronoi", "centre": "centroid",
            "drift": "subtracted", "structure_factor": false
        });
        let key = change.as_object().unwrap().keys().next().unwrap();
        if !defaults[key].is_null() {
            default[key] = defaults[key].clone();
            let spec: JobSpec = serde_json::from_value(default).unwrap();
            assert_eq!(job_hash(&spec), job_hash(&base), "{key} at its default");
        }
    }
}
