//! Precision targets and cost plans on a real server: a campaign that
//! meets its targets, one whose short runs are extended, and plans checked
//! against measured costs (the rule itself is tested in the core).

use std::time::Duration;

use avmfss::job::run_job;
use serde_json::Value;

use crate::support::{scratch_dir, stored_results, strip_wall, Server};

/// A small campaign whose state points differ in noise: N = 16 is much
/// noisier per seed than N = 64.
const CAMPAIGN: &str = r#"{"name": "targets", "grid": {"p0": [3.8], "v0": [0.6, 0.7], "N": [16, 64], "seeds": 3},
  "run": {"t_equil": 5, "t_run": 120}, "observe": {"t_lag_max": 60, "origin_interval": 2},
  "target": {"tau_rel_err": 0.08, "max_seeds": 64}}"#;

#[test]
fn a_campaign_meets_its_targets_without_seeds_beyond_one_batch_of_need() {
    let dir = scratch_dir("targets");
    let server = Server::start(&dir.join("t.db"), &["--workers", "2"]);
    // The dry run plans the grid and stores nothing.
    let (status, plan) = server.post("/api/campaigns?dry_run=true", CAMPAIGN);
    assert_eq!(status, 200, "{plan}");
    assert_eq!(plan["jobs"], 12);
    assert_eq!(plan["statepoints"].as_array().unwrap().len(), 4);
    assert!(plan["core_hours"].as_f64().unwrap() > 0.0);
    let (_, list) = server.get("/api/campaigns");
    assert_eq!(list.as_array().unwrap().len(), 0, "{list}");
    let (status, body) = server.post("/api/campaigns?dry_run=maybe", CAMPAIGN);
    assert_eq!(
        (status, body["field"].as_str()),
        (400, Some("query")),
        "{body}"
    );

    // A budget below the grid's own predicted cost, and a length target
    // the grid could never measure, are refused.
    let tiny = CAMPAIGN.replace(
        r#""max_seeds": 64"#,
        r#""max_seeds": 64, "budget_core_hours": 1e-9"#,
    );
    let (status, body) = server.post("/api/campaigns", &tiny);
    assert_eq!(
        (status, body["field"].as_str()),
        (422, Some("target.budget_core_hours")),
        "{body}"
    );
    let one_n = CAMPAIGN
        .replace(r#""N": [16, 64]"#, r#""N": [16]"#)
        .replace(r#""tau_rel_err": 0.08"#, r#""xi_rel_err": 0.1"#);
    let (status, body) = server.post("/api/campaigns", &one_n);
    assert_eq!(
        (status, body["field"].as_str()),
        (422, Some("target.xi_rel_err")),
        "{body}"
    );
    let (status, submitted) = server.post("/api/campaigns", CAMPAIGN);
    assert_eq!(status, 201, "{submitted}");
    let id = submitted["id"].as_i64().unwrap();
    let c = server.wait_done(id, Duration::from_secs(240));
    let target = &c["target"];
    assert_eq!(c["target_state"], "met", "{target}");
    for p in target["statepoints"].as_array().unwrap() {
        let over = p["error_over_target"].as_f64().unwrap();
        assert!(over <= 1.0, "{p}");
    }
    // Every decision was taken with the error above target, and the seeds
    // of a state point never more than doubled in one batch: at most one
    // batch beyond what its target needed.
    let decisions = target["decisions"].as_array().unwrap();
    assert!(!decisions.is_empty(), "the noisy state points needed seeds");
    for d in decisions {
        let reason = d["reason"].as_str().unwrap();
        let (before, after) = reason
            .rsplit_once("; ")
            .and_then(|(_, s)| s.strip_suffix(" seeds"))
            .and_then(|s| s.split_once(" -> "))
            .map(|(a, b)| (a.parse::<u64>().unwrap(), b.parse::<u64>().unwrap()))
            .unwrap_or_else(|| panic!("{reason}"));
        assert!(after <= 2 * before, "{reason}");
        assert!(
            reason.contains("x its target") || reason.contains("fewer than"),
            "{reason}"
        );
    }
    // The seeds added are new jobs of the campaign, with the next numbers.
    let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs"));
    let jobs = jobs.as_array().unwrap();
    let added: i64 = decisions
        .iter()
        .map(|d| d["jobs_added"].as_i64().unwrap())
        .sum();
    assert_eq!(jobs.len() as i64, 12 + added);
    let mut seeds: Vec<(String, u64)> = jobs
        .iter()
        .map(|j| {
            (
                format!("{} {}", j["v0"], j["N"]),
                j["seed"].as_u64().unwrap(),
            )
        })
        .collect();
    seeds.sort();
    for w in seeds.windows(2) {
        if w[0].0 == w[1].0 {
            assert_eq!(
                w[1].1,
                w[0].1 + 1,
                "seeds of a state point run on: {seeds:?}"
            );
        }
    }
    // The cost model against what the jobs measured (docs/guide.md quotes
    // the factor; its size depends on how busy the machine is, so only
    // its presence is checked: a test never fails on timing).
    let cost = &c["cost"];
    let factor = cost["factor"].as_f64().unwrap();
    assert!(factor.is_finite() && factor > 0.0, "{cost}");
    assert!(cost["done_measured_core_hours"].as_f64().unwrap() > 0.0);
}

#[test]
fn avmfss_plan_prices_a_campaign_file_and_caches_its_cost_model() {
    let dir = scratch_dir("plan");
    let cache = dir.join("cost-model.json");
    let plan = |args: &[&str]| -> serde_json::Value {
        let out = crate::support::avmfss()
            .args(["plan", "campaigns/demo.toml", "--json"])
            .args(args)
            .env("AVMFSS_COST_MODEL", &cache)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let first = plan(&["--workers", "2"]);
    assert!(cache.exists(), "the calibration is cached");
    let second = plan(&["--slurm-nodes", "3", "--cpus-per-node", "4"]);
    // The same model, read back; 60 jobs in 15 state points of 4 seeds.
    assert_eq!(first["model"], second["model"]);
    assert_eq!(first["jobs"], 60);
    assert_eq!(first["statepoints"].as_array().unwrap().len(), 15);
    assert_eq!(
        (first["cores"].as_u64(), second["cores"].as_u64()),
        (Some(2), Some(12))
    );
    let core_hours = first["core_hours"].as_f64().unwrap();
    let wall = |p: &serde_json::Value| p["wall_hours"].as_f64().unwrap();
    let longest = first["longest_job_seconds"].as_f64().unwrap() / 3600.0;
    assert!((wall(&first) - (core_hours / 2.0).max(longest)).abs() < 1e-12);
    assert!((wall(&second) - (core_hours / 12.0).max(longest)).abs() < 1e-12);
    // A bigger N costs more per job: the model grows with the work.
    let rows = first["statepoints"].as_array().unwrap();
    let cost = |v0: f64, n: u64| {
        rows.iter()
            .find(|r| r["v0"].as_f64() == Some(v0) && r["N"].as_u64() == Some(n))
            .unwrap()["job_core_seconds"]
            .as_f64()
            .unwrap()
    };
    assert!(cost(0.25, 256) > 3.0 * cost(0.25, 64));
}

/// A cost model calibrated at three times the cost (as a calibration taken
/// while the machine was busy would be) learns from the jobs the local
/// workers finish, and `plan` then predicts what they measured and says
/// where its numbers come from. The check is exact, not on timing: the
/// learned factor must be the mean of `ln(measured / predicted)` over the
/// jobs, recomputed here from the stored results.
#[test]
fn a_cost_model_calibrated_three_times_too_high_is_corrected_by_the_jobs_run_here() {
    use avmfss::plan::{CostModel, Work, MIN_LEARNED_SECONDS};
    let dir = scratch_dir("plan-learns");
    let cache = dir.join("cost-model.json");
    let campaign = dir.join("learn.toml");
    // Jobs of about a second: long enough to be learned from.
    std::fs::write(
        &campaign,
        r#"name = "learn"
[grid]
p0 = [3.8]
v0 = [0.4]
N = [144, 196]
seeds = 4
[run]
t_equil = 10
t_run = 1000
[observe]
t_lag_max = 50
"#,
    )
    .unwrap();
    let avmfss = |args: &[&str]| -> std::process::Output {
        let out = crate::support::avmfss()
            .args(args)
            .env("AVMFSS_COST_MODEL", &cache)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        out
    };
    let plan = |json: bool| {
        let mut args = vec!["plan", campaign.to_str().unwrap()];
        if json {
            args.push("--json");
        }
        avmfss(&args).stdout
    };
    // Calibrate, then make the calibration three times too expensive.
    plan(true);
    let mut cached: Value =
        serde_json::from_str(&std::fs::read_to_string(&cache).unwrap()).unwrap();
    for cost in [
        "ns_per_vertex_step",
        "ns_per_cell_sample",
        "ns_per_cell_lag",
    ] {
        let v = cached["model"][cost].as_f64().unwrap();
        cached["model"][cost] = serde_json::json!(3.0 * v);
    }
    std::fs::write(&cache, cached.to_string()).unwrap();
    let calibration: CostModel = serde_json::from_value(cached["model"].clone()).unwrap();
    let first: Value = serde_json::from_slice(&plan(true)).unwrap();
    assert_eq!(first["model_source"]["jobs"], 0, "{first}");
    assert_eq!(first["model_source"]["factor"], 1.0, "{first}");
    // Eight jobs on this machine's workers teach it what they cost.
    let db = dir.join("a.db");
    avmfss(&[
        "run",
        campaign.to_str().unwrap(),
        "--db",
        db.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
        "--addr",
        "127.0.0.1:0",
    ]);
    let results = stored_results(&db, 1);
    assert_eq!(results.len(), 8);
    let learned: Vec<f64> = results
        .iter()
        .filter(|r| r.core_seconds() >= MIN_LEARNED_SECONDS)
        .map(|r| (r.core_seconds() / calibration.seconds(Work::of(&r.spec))).ln())
        .collect();
    let after: Value = serde_json::from_slice(&plan(true)).unwrap();
    assert_eq!(
        after["model_source"]["jobs"].as_u64(),
        Some(learned.len() as u64),
        "{after}"
    );
    assert!(
        learned.len() >= 4,
        "jobs too short to learn from: {results:?}"
    );
    let factor = (learned.iter().sum::<f64>() / learned.len() as f64).exp();
    let said = after["model_source"]["factor"].as_f64().unwrap();
    assert!(
        (said / factor - 1.0).abs() < 1e-9,
        "{said} against {factor}"
    );
    // The plan's costs are the calibration's, each term times its factor.
    for (term, cost) in [
        ("step", calibration.ns_per_vertex_step),
        ("sample", calibration.ns_per_cell_sample),
        ("lag", calibration.ns_per_cell_lag),
    ] {
        let name = match term {
            "step" => "ns_per_vertex_step",
            "sample" => "ns_per_cell_sample",
            _ => "ns_per_cell_lag",
        };
        // (A calibration can put a term at 0: then it stays 0.)
        let corrected = after["model"][name].as_f64().unwrap();
        let said = after["model_source"]["factors"][term].as_f64().unwrap();
        assert!(
            (corrected - said * cost).abs() <= 1e-9 * corrected.abs().max(1e-12),
            "{term}: {corrected} against {said} x {cost}"
        );
    }
    // The jobs' CPU time is what it learned: they ran on one thread each,
    // so their CPU seconds are at most their wall seconds.
    assert!(results
        .iter()
        .all(|r| r.cpu_seconds > 0.0 && r.cpu_seconds <= r.wall_seconds * 1.01 + 0.01));
    let said = String::from_utf8_lossy(&plan(false)).to_string();
    assert!(
        said.contains("cost model: calibrated")
            && said.contains(&format!("by the {} jobs finished here", learned.len())),
        "{said}"
    );
    // A server's dry run prices the campaign as `plan` does: both read the
    // cache as the finished jobs left it (a server that read it before
    // they finished, as this one did at its start, reads it again).
    let server = crate::support::Server::process_with(
        &dir.join("b.db"),
        "127.0.0.1:0",
        &["--workers", "0"],
        &[("AVMFSS_COST_MODEL", cache.as_path())],
    );
    let body = r#"{"name": "learn", "grid": {"p0": [3.8], "v0": [0.4], "N": [144, 196], "seeds": 4},
        "run": {"t_equil": 10, "t_run": 1000}, "observe": {"t_lag_max": 50}}"#;
    let first: Value = server.post("/api/campaigns?dry_run=true", body).1;
    let (status, created) = server.post("/api/campaigns", body);
    assert_eq!(status, 201, "{created}");
    let view = format!("/api/campaigns/{}", created["id"]);
    let predicted = |path: &str| -> f64 {
        let (status, v) = server.get(path);
        assert_eq!(status, 200, "{v}");
        let v = if v.is_array() { v[0].clone() } else { v };
        v["cost"]["predicted_core_hours"].as_f64().unwrap()
    };
    let viewed = predicted(&view);
    let mut cached: Value =
        serde_json::from_str(&std::fs::read_to_string(&cache).unwrap()).unwrap();
    cached["learned"]["ln_factor"] = serde_json::json!(0.5f64.ln());
    std::fs::write(&cache, cached.to_string()).unwrap();
    let (status, dry) = server.post("/api/campaigns?dry_run=true", body);
    assert_eq!(status, 200, "{dry}");
    let planned: Value = serde_json::from_slice(&plan(true)).unwrap();
    assert_eq!(
        dry["core_hours"], planned["core_hours"],
        "dry run {dry} against plan {planned}"
    );
    assert_ne!(
        dry["core_hours"], first["core_hours"],
        "the server read the cache again"
    );
    // The campaign's views read it again too, and price alike.
    let ratio = dry["core_hours"].as_f64().unwrap() / first["core_hours"].as_f64().unwrap();
    for path in [view.as_str(), "/api/campaigns"] {
        let now = predicted(path);
        assert!(
            (now / viewed / ratio - 1.0).abs() < 1e-9,
            "{path}: {viewed} then {now}, the dry run x{ratio}"
        );
    }
}

/// Runs far shorter than tau: the service continues them, from the kept
/// checkpoints, until they fit or the extensions are used up.
const SHORT_RUNS: &str = r#"{"name": "extend", "grid": {"p0": [3.8], "v0": [0.2, 0.7], "N": [16], "seeds": 4},
  "run": {"t_equil": 2, "t_run": 40}, "observe": {"t_lag_max": 20, "origin_interval": 0.5},
  "target": {"auto_extend": true}}"#;

#[test]
fn auto_extend_continues_short_runs_and_each_is_the_longer_run_bit_for_bit() {
    let dir = scratch_dir("extend");
    let db = dir.join("e.db");
    let server = Server::start(&db, &["--workers", "2"]);
    let (status, submitted) = server.post("/api/campaigns", SHORT_RUNS);
    assert_eq!(status, 201, "{submitted}");
    let id = submitted["id"].as_i64().unwrap();
    let c = server.wait_done(id, Duration::from_secs(240));
    let decisions = c["target"]["decisions"].as_array().unwrap().clone();
    let mut reasons = String::new();
    for d in &decisions {
        let reason = d["reason"].as_str().unwrap();
        assert!(reason.contains(avmfss::targets::EXTENDED), "{reason}");
        assert_eq!(d["jobs_added"], 4, "{d}");
        reasons.push_str(reason);
    }
    // Both ways of continuing were taken: from the end of a run (only
    // t_run short) and from the end of the equilibration (short lags).
    assert!(reasons.contains("t_run < 20 tau"), "{reasons}");
    assert!(reasons.contains("tau is a lower bound"), "{reasons}");
    let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs"));
    assert_eq!(jobs.as_array().unwrap().len(), 4 * (2 + decisions.len()));
    // Each state point is analysed at its longest run, over all four seeds.
    let (_, rows) = server.get(&format!("/api/campaigns/{id}/statepoints"));
    for row in rows.as_array().unwrap() {
        assert_eq!(row["seeds"], 4, "{row}");
        let flags = row["flags"].as_str().unwrap();
        assert!(!flags.contains("another run length"), "{row}");
    }
    // Seeds added to the grid afterwards are continued to the state
    // point's current length, not left at the grid's.
    let (status, body) = server.post(
        &format!("/api/campaigns/{id}/extend"),
        r#"{"grid": {"seeds": 6}}"#,
    );
    assert!(status < 300, "{status} {body}");
    let c = server.wait_done(id, Duration::from_secs(240));
    let caught: Vec<&Value> = c["target"]["decisions"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|d| {
            d["reason"]
                .as_str()
                .unwrap()
                .contains("seeds of a shorter run")
        })
        .collect();
    // Two new seeds at each of two state points (in batches as they finish).
    let caught: i64 = caught
        .iter()
        .map(|d| d["jobs_added"].as_i64().unwrap())
        .sum();
    assert_eq!(caught, 4, "{c}");
    let (_, rows) = server.get(&format!("/api/campaigns/{id}/statepoints"));
    for row in rows.as_array().unwrap() {
        assert_eq!(row["seeds"], 6, "{row}");
        assert!(
            !row["flags"]
                .as_str()
                .unwrap()
                .contains("another run length"),
            "{row}"
        );
    }
    drop(server);
    // Each stored run at its state point's longest, continued or not, is
    // the run from the start.
    let results = stored_results(&db, id);
    let mut longest: Vec<(f64, f64)> = Vec::new();
    for r in &results {
        match longest.iter_mut().find(|l| l.0 == r.spec.v0) {
            Some(l) => l.1 = l.1.max(r.spec.run.t_run),
            None => longest.push((r.spec.v0, r.spec.run.t_run)),
        }
    }
    for r in results {
        if longest.contains(&(r.spec.v0, r.spec.run.t_run)) {
            let fresh = run_job(&r.spec).unwrap();
            assert_eq!(strip_wall(r), strip_wall(fresh));
        }
    }
    // Only the longest runs keep checkpoints: each its end and the end of
    // its equilibration.
    let files: Vec<String> = std::fs::read_dir(avmfss::service::server::checkpoint_dir(&db))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(files.len(), 24, "{files:?}");
    assert_eq!(
        files.iter().filter(|f| f.ends_with("-final.ckpt")).count(),
        12
    );
}
