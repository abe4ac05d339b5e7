//! The service against hostile and broken clients: requests that would take
//! it down, results that would poison its tables, a panic in the analysis,
//! a killed server, a pilot cut off for longer than its lease.

use std::process::Stdio;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use avmfss::job::{run_job, JobResult, JobSpec};
use avmfss::service::live::AnalysisHook;
use avmfss::service::server::ServeConfig;
use serde_json::{json, Value};

use crate::support::{
    scratch_dir, stored_result_texts, stored_results, strip_wall, wait_until, Scratch, Server,
};

fn tiny_campaign(name: &str, seeds: Value) -> String {
    json!({
        "name": name,
        "grid": {"p0": [3.8], "v0": [0.5], "N": [16], "seeds": seeds},
        "run": {"t_equil": 1, "t_run": 10},
        "observe": {"t_lag_max": 5, "origin_interval": 1}
    })
    .to_string()
}

/// Polls `/healthz` until told to stop; returns (answers, failures, slowest).
fn watch_health(
    base: String,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<(u32, u32, Duration)> {
    std::thread::spawn(move || {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(Duration::from_secs(5)))
            .build()
            .into();
        let (mut ok, mut failed, mut slowest) = (0, 0, Duration::ZERO);
        while !stop.load(Ordering::Relaxed) {
            let t = Instant::now();
            match agent.get(format!("{base}/healthz")).call() {
                Ok(_) => ok += 1,
                Err(_) => failed += 1,
            }
            slowest = slowest.max(t.elapsed());
            std::thread::sleep(Duration::from_millis(10));
        }
        (ok, failed, slowest)
    })
}

#[test]
fn bomb_campaigns_are_refused_at_once_and_the_largest_allowed_one_is_accepted() {
    let dir = scratch_dir("bombs");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0"]);
    let stop = Arc::new(AtomicBool::new(false));
    let health = watch_health(server.base.clone(), stop.clone());

    // A count far above the limit: refused before any seed is listed.
    for seeds in [json!(1_000_000u64), json!(u64::MAX)] {
        let (status, body) = server.post("/api/campaigns", &tiny_campaign("bomb", seeds));
        assert_eq!(status, 422, "{body}");
        assert_eq!(body["field"], "grid");
        let error = body["error"].as_str().unwrap();
        assert!(
            error.contains("limit of 100000") && error.contains("split"),
            "{error}"
        );
    }
    // A list at the limit with one seed repeated at its end: found, by position.
    let mut list: Vec<u64> = (0..100_000).collect();
    list[99_999] = 5;
    let (status, body) = server.post("/api/campaigns", &tiny_campaign("dup", json!(list)));
    assert_eq!(status, 422, "{body}");
    assert_eq!(body["field"], "grid.seeds[99999]");
    // Extending by a huge count is refused the same way.
    let (status, small) = server.post("/api/campaigns", &tiny_campaign("small", json!(2)));
    assert_eq!(status, 201, "{small}");
    let (status, body) = server.post(
        &format!("/api/campaigns/{}/extend", small["id"]),
        r#"{"grid": {"seeds": 100000000000}}"#,
    );
    assert_eq!(
        (status, body["field"].as_str()),
        (422, Some("grid")),
        "{body}"
    );

    // 100 000 seeds, exactly the limit: accepted, stored, counted.
    let list: Vec<u64> = (0..100_000).collect();
    let t = Instant::now();
    let (status, body) = server.post("/api/campaigns", &tiny_campaign("limit", json!(list)));
    let took = t.elapsed();
    assert_eq!(status, 201, "{body}");
    assert_eq!(body["job_count"], 100_000);
    let (_, c) = server.get(&format!("/api/campaigns/{}", body["id"]));
    assert_eq!(c["jobs"]["queued"], 100_000);

    stop.store(true, Ordering::Relaxed);
    let (ok, failed, slowest) = health.join().unwrap();
    eprintln!(
        "100 000 jobs accepted in {took:?}; /healthz answered {ok} times, slowest {slowest:?}"
    );
    assert_eq!(failed, 0, "/healthz must answer throughout");
    assert!(ok > 0);
    // The server is alive and still takes campaigns.
    let (status, _) = server.post("/api/campaigns", &tiny_campaign("after", json!(1)));
    assert_eq!(status, 201);
}

/// Leases the one queued job as `worker` and runs it.
fn lease_and_run(server: &Server, worker: &str) -> (Value, JobResult) {
    let (status, lease) = server.post("/api/workers/lease", &json!({"worker": worker}).to_string());
    assert_eq!(status, 200, "{lease}");
    let spec: JobSpec = serde_json::from_value(lease["spec"].clone()).unwrap();
    (lease, run_job(&spec).unwrap())
}

fn deliver(server: &Server, lease: &Value, result: &Value) -> (u16, Value) {
    server.post(
        "/api/workers/result",
        &json!({"hash": lease["hash"], "token": lease["token"], "result": result}).to_string(),
    )
}

#[test]
fn malformed_results_are_refused_by_field_and_the_tables_still_refresh() {
    let dir = scratch_dir("malformed");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0", "--lease-secs", "30"]);
    let (status, body) = server.post("/api/campaigns", &tiny_campaign("bad", json!(2)));
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    let (lease, good) = lease_and_run(&server, "buggy");
    let good = serde_json::to_value(&good).unwrap();

    let mutate = |f: &dyn Fn(&mut Value)| {
        let mut r = good.clone();
        f(&mut r);
        r
    };
    let cases: Vec<(&str, Value)> = vec![
        (
            "result.sum_fs",
            mutate(&|r| {
                let a = r["sum_fs"].as_array_mut().unwrap();
                a.truncate(a.len() - 3);
            }),
        ),
        (
            "result.n[3]",
            mutate(&|r| r["n"][3] = json!(r["n"][2].as_u64().unwrap() + 1)),
        ),
        ("result.sum_fs[0]", mutate(&|r| r["sum_fs"][0] = json!(0.5))),
        (
            "result.sum_fs2[2]",
            mutate(&|r| r["sum_fs2"][2] = json!(-1.0)),
        ),
        (
            "result.sum_msd[4]",
            mutate(&|r| r["sum_msd"][4] = json!(-0.1)),
        ),
        (
            "result.lags",
            mutate(&|r| {
                r["lags"].as_array_mut().unwrap().pop();
            }),
        ),
        ("result.steps", mutate(&|r| r["steps"] = json!(3))),
        (
            "result.sim_version",
            mutate(&|r| r["sim_version"] = json!("avm-0.0.0-0")),
        ),
    ];
    for (field, bad) in &cases {
        let (status, answer) = deliver(&server, &lease, bad);
        assert_eq!(status, 422, "{field}: {answer}");
        assert_eq!(answer["field"], *field, "{answer}");
    }
    // A NaN cannot travel as JSON; a null where a number belongs is a 422 too.
    let (status, answer) = deliver(&server, &lease, &mutate(&|r| r["sum_msd"][1] = Value::Null));
    assert_eq!(status, 422, "{answer}");

    // Nothing was stored, every refusal was counted, the lease is still ours.
    let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs?state=running"));
    let job = &jobs[0];
    assert_eq!(job["bad_results"], cases.len(), "{job}");
    assert!(
        job["bad_result"].as_str().unwrap().contains("sim_version"),
        "{job}"
    );
    let (_, c) = server.get(&format!("/api/campaigns/{id}"));
    assert_eq!(c["bad_results"], cases.len());
    let (status, _) = server.post(
        "/api/workers/heartbeat",
        &json!({"hash": lease["hash"], "token": lease["token"]}).to_string(),
    );
    assert_eq!(status, 200, "a bad result does not cost the lease");

    // The good result is accepted, and the tables follow the next results.
    assert_eq!(deliver(&server, &lease, &good).0, 200);
    let (lease2, second) = lease_and_run(&server, "buggy");
    assert_eq!(
        deliver(&server, &lease2, &serde_json::to_value(&second).unwrap()).0,
        200
    );
    wait_until(
        "the tables to hold both seeds",
        Duration::from_secs(20),
        || {
            let (status, rows) = server.get(&format!("/api/campaigns/{id}/statepoints"));
            status == 200 && rows[0]["seeds"] == 2
        },
    );
}

/// A server without workers whose analysis panics, once, on the first
/// batch that holds seed 1 (while the flag is armed); with its folder,
/// which goes when dropped.
fn server_whose_analysis_panics_at_seed_1(name: &str) -> (Server, Arc<AtomicBool>, Scratch) {
    let dir = scratch_dir(name);
    let armed = Arc::new(AtomicBool::new(true));
    let trigger = armed.clone();
    let hook = AnalysisHook(Arc::new(move |batch| {
        if batch.iter().any(|s| s.seed.seed == 1) && trigger.swap(false, Ordering::SeqCst) {
            panic!("injected fault");
        }
    }));
    let mut config = ServeConfig::new(dir.join("a.db"), "127.0.0.1:0".into(), 0);
    config.analysis_hook = Some(hook);
    (Server::in_process(config), armed, dir)
}

#[test]
fn a_campaign_whose_last_result_breaks_the_analysis_is_done_with_the_error_shown() {
    // Done waits for the tables to hold every result; a failed analysis
    // never will, and must not keep the campaign running for ever.
    let (client, _armed, _dir) = server_whose_analysis_panics_at_seed_1("panic-last");
    let (status, body) = client.post("/api/campaigns", &tiny_campaign("panic-last", json!(2)));
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    for _ in 0..2 {
        let (lease, r) = lease_and_run(&client, "p");
        assert_eq!(
            deliver(&client, &lease, &serde_json::to_value(&r).unwrap()).0,
            200
        );
    }
    wait_until("done, with the error", Duration::from_secs(20), || {
        let (_, c) = client.get(&format!("/api/campaigns/{id}"));
        c["state"] == "done" && c["analysis_error"].is_string()
    });
}

#[test]
fn a_panic_in_the_analysis_is_shown_and_the_last_tables_stay_served() {
    let (client, armed, _dir) = server_whose_analysis_panics_at_seed_1("panic");

    let (status, body) = client.post("/api/campaigns", &tiny_campaign("panic", json!(3)));
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    let seeds_in_table = |client: &Server| {
        let (status, rows) = client.get(&format!("/api/campaigns/{id}/statepoints"));
        assert_eq!(status, 200, "the tables are served throughout: {rows}");
        rows[0]["seeds"].as_u64().unwrap_or(0)
    };
    let (lease, r) = lease_and_run(&client, "p");
    assert_eq!(
        deliver(&client, &lease, &serde_json::to_value(&r).unwrap()).0,
        200
    );
    wait_until("seed 0 in the tables", Duration::from_secs(20), || {
        seeds_in_table(&client) == 1
    });

    // Seed 1 makes the analysis panic: the error is shown on the campaign,
    // the tables stay those of the last good refresh.
    let (lease, r) = lease_and_run(&client, "p");
    assert_eq!(
        deliver(&client, &lease, &serde_json::to_value(&r).unwrap()).0,
        200
    );
    wait_until("the error on the campaign", Duration::from_secs(20), || {
        let (_, c) = client.get(&format!("/api/campaigns/{id}"));
        c["analysis_error"]
            .as_str()
            .is_some_and(|e| e.contains("injected fault"))
    });
    assert!(!armed.load(Ordering::SeqCst));
    assert_eq!(seeds_in_table(&client), 1);
    assert_eq!(client.get("/healthz").0, 200);

    // The next result tries again: everything is folded in, the error goes.
    let (lease, r) = lease_and_run(&client, "p");
    assert_eq!(
        deliver(&client, &lease, &serde_json::to_value(&r).unwrap()).0,
        200
    );
    wait_until("all three seeds", Duration::from_secs(20), || {
        seeds_in_table(&client) == 3
    });
    let (_, c) = client.get(&format!("/api/campaigns/{id}"));
    assert!(c["analysis_error"].is_null(), "{c}");
    assert_eq!(c["results_analysed"], 3);
}

#[test]
fn a_restarted_server_requeues_its_dead_workers_jobs_at_once() {
    let dir = scratch_dir("restart");
    let db = dir.join("a.db");
    let campaign = json!({
        "name": "restart",
        "grid": {"p0": [3.85], "v0": [0.4], "N": [144], "seeds": 6},
        "run": {"t_equil": 5, "t_run": 120},
        "observe": {"t_lag_max": 40, "origin_interval": 5}
    })
    .to_string();
    // Leases of 10 minutes: without recovery, nothing resumes in this test.
    let args = ["--workers", "2", "--lease-secs", "600"];
    let server = Server::process(&db, &args);
    let (status, body) = server.post("/api/campaigns", &campaign);
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    // The workers are read in the same look as the counts: a job that
    // finishes between two requests must not leave the list empty.
    let mut old_owners: Vec<String> = Vec::new();
    wait_until("jobs done and running", Duration::from_secs(60), || {
        let (_, c) = server.get(&format!("/api/campaigns/{id}"));
        let (_, workers) = server.get("/api/workers");
        old_owners = workers
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w["owner"].as_str().unwrap().to_string())
            .collect();
        c["jobs"]["done"].as_i64().unwrap() >= 1 && !old_owners.is_empty()
    });
    assert!(!old_owners.is_empty());
    server.kill();

    let server = Server::process(&db, &args);
    // At once, none of the dead instance's leases is held any more.
    let (_, after) = server.get("/api/workers");
    for w in after.as_array().unwrap() {
        assert!(
            !old_owners.contains(&w["owner"].as_str().unwrap().to_string()),
            "{after}"
        );
    }
    let c = server.wait_done(id, Duration::from_secs(120));
    assert_eq!(c["jobs"]["done"], 6, "{c}");
    let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs"));
    for j in jobs.as_array().unwrap() {
        assert_eq!(
            j["attempts"], 1,
            "a recovered job is not counted twice: {j}"
        );
    }
    // One result per job, and the tables are those of an uninterrupted run:
    // the same as an analysis of the stored results, which equal the
    // simulator's own for their specs.
    let results = stored_results(&db, id);
    assert_eq!(results.len(), 6);
    assert_eq!(
        strip_wall(results[0].clone()),
        strip_wall(run_job(&results[0].spec).unwrap())
    );
    let expected = avmfss::analysis::campaign::CampaignAnalysis::from_samples(
        Default::default(),
        results
            .iter()
            .map(avmfss::analysis::campaign::JobSample::from),
    );
    let expected = serde_json::to_value(expected.statepoints()).unwrap();
    wait_until("the tables to match", Duration::from_secs(20), || {
        server.get(&format!("/api/campaigns/{id}/statepoints")).1 == expected
    });
}

#[test]
fn a_pilot_cut_off_for_three_leases_delivers_its_result_once() {
    let dir = scratch_dir("outage");
    let db = dir.join("a.db");
    let spool = dir.join("spool");
    let args = ["--workers", "0", "--lease-secs", "1"];
    let server = Server::process(&db, &args);
    let campaign = json!({
        "name": "outage", "grid": {"p0": [3.85], "v0": [0.4], "N": [100], "seeds": 1},
        "run": {"t_equil": 2, "t_run": 2500}, "observe": {"t_lag_max": 50, "origin_interval": 5}
    });
    let (_, body) = server.post("/api/campaigns", &campaign.to_string());
    let id = body["id"].as_i64().unwrap();
    let addr = server.base.trim_start_matches("http://").to_string();
    // By its earlier name, which still works.
    let pilot = crate::support::avmfss()
        .args([
            "worker",
            "--server",
            &server.base,
            "--threads",
            "1",
            "--name",
            "p",
        ])
        .args(["--max-idle", "4", "--retry-for", "1"])
        .args(["--spool", spool.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    server.wait_for_a_lease(Duration::from_secs(30));
    // Down for more than three lease lengths while the pilot simulates.
    server.kill();
    std::thread::sleep(Duration::from_millis(3500));
    let server = Server::process_at(&db, &addr, &args);
    let out = pilot.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    let c = server.wait_done(id, Duration::from_secs(30));
    assert_eq!(c["jobs"]["done"], 1);
    let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs"));
    let job = &jobs[0];
    assert_eq!(job["attempts"], 1, "the job ran once: {job}");
    assert_eq!(job["done_by"], "remote:p (late)", "{job}");
    assert!(stdout.contains("1 jobs delivered"), "{stdout}");
    assert_eq!(
        std::fs::read_dir(&spool).unwrap().count(),
        0,
        "the spool is emptied"
    );
    let results = stored_result_texts(&db, id);
    assert_eq!(results.len(), 1);
}

#[test]
fn event_streams_beyond_the_limit_get_a_503() {
    let dir = scratch_dir("sse");
    let server = Server::start(
        &dir.join("a.db"),
        &["--workers", "0", "--max-event-streams", "2"],
    );
    let open = |_: usize| {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .build()
            .into();
        agent
            .get(format!("{}/api/events", server.base))
            .call()
            .unwrap()
    };
    let first = open(0);
    let second = open(1);
    assert_eq!(
        (first.status().as_u16(), second.status().as_u16()),
        (200, 200)
    );
    let mut third = open(2);
    assert_eq!(third.status().as_u16(), 503);
    let body = third.body_mut().read_to_string().unwrap();
    assert!(body.contains("--max-event-streams"), "{body}");
    // A closed stream gives its place back.
    drop(first);
    wait_until("a free stream", Duration::from_secs(20), || {
        open(3).status().as_u16() == 200
    });
    drop(second);
}

#[test]
fn failed_seeds_are_counted_and_flagged_in_the_state_point_table() {
    let dir = scratch_dir("failed-seeds");
    let server = Server::start(
        &dir.join("a.db"),
        &["--workers", "0", "--max-attempts", "1"],
    );
    let spec = json!({
        "name": "failing",
        "grid": {"p0": [3.8], "v0": [0.5, 0.6], "N": [16], "seeds": 2},
        "run": {"t_equil": 1, "t_run": 10},
        "observe": {"t_lag_max": 5, "origin_interval": 1}
    });
    let (status, body) = server.post("/api/campaigns", &spec.to_string());
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    // Jobs are leased in grid order: v0 = 0.5 seeds 0 and 1, then v0 = 0.6.
    let (lease, r) = lease_and_run(&server, "p");
    assert_eq!(
        deliver(&server, &lease, &serde_json::to_value(&r).unwrap()).0,
        200
    );
    for _ in 0..3 {
        let (status, lease) = server.post("/api/workers/lease", r#"{"worker": "p"}"#);
        assert_eq!(status, 200);
        let (status, _) = server.post(
            "/api/workers/fail",
            &json!({"hash": lease["hash"], "token": lease["token"], "error": "a cell was crushed"})
                .to_string(),
        );
        assert_eq!(status, 200);
    }
    let mut rows = Value::Null;
    wait_until(
        "both state points in the table",
        Duration::from_secs(20),
        || {
            rows = server.get(&format!("/api/campaigns/{id}/statepoints")).1;
            rows.as_array()
                .is_some_and(|r| r.len() == 2 && r[1]["seeds_failed"] == 2)
        },
    );
    let (some, all) = (&rows[0], &rows[1]);
    assert_eq!(
        (some["seeds"].as_u64(), some["seeds_failed"].as_u64()),
        (Some(1), Some(1))
    );
    let flags = some["flags"].as_str().unwrap();
    assert!(
        flags.contains("1 of 2 seeds failed: seed 1 (a cell was crushed)")
            && flags.contains("over the survivors"),
        "{flags}"
    );
    assert_eq!(
        (all["seeds"].as_u64(), all["tau"].as_f64()),
        (Some(0), None)
    );
    assert!(
        all["flags"]
            .as_str()
            .unwrap()
            .starts_with("every seed failed: seed 0, 1"),
        "{all}"
    );
}

#[test]
fn an_extension_that_links_finished_jobs_shows_them_and_keeps_run_lengths() {
    let dir = scratch_dir("extend-linked");
    let server = Server::start(&dir.join("a.db"), &["--workers", "2"]);
    let grid = |name: &str, seeds: u64| {
        json!({
            "name": name,
            "grid": {"p0": [3.8], "v0": [0.5], "N": [16], "seeds": seeds},
            "run": {"t_equil": 1, "t_run": {"0.5": 10}},
            "observe": {"t_lag_max": 5, "origin_interval": 1}
        })
        .to_string()
    };
    let (_, a) = server.post("/api/campaigns", &grid("a", 3));
    server.wait_done(a["id"].as_i64().unwrap(), Duration::from_secs(60));
    // B shares A's seed 0; its tables are built with that one.
    let (_, b) = server.post("/api/campaigns", &grid("b", 1));
    let b = b["id"].as_i64().unwrap();
    server.wait_done(b, Duration::from_secs(60));
    wait_until("b's first table", Duration::from_secs(20), || {
        server.get(&format!("/api/campaigns/{b}/statepoints")).1[0]["seeds"] == 1
    });
    // Extended to A's seeds: no job runs, yet the tables must show them.
    let (status, ext) = server.post(
        &format!("/api/campaigns/{b}/extend"),
        r#"{"grid": {"seeds": 3}}"#,
    );
    assert_eq!(status, 200, "{ext}");
    wait_until(
        "the linked results in b's table",
        Duration::from_secs(20),
        || server.get(&format!("/api/campaigns/{b}/statepoints")).1[0]["seeds"] == 3,
    );
    // A v0 keeps its run length; a new v0 may bring its own.
    let (status, refused) = server.post(
        &format!("/api/campaigns/{b}/extend"),
        r#"{"t_run": {"0.50": 20}}"#,
    );
    assert_eq!(
        (status, refused["field"].as_str()),
        (422, Some("t_run.0.50")),
        "{refused}"
    );
    let (status, twice) = server.post(
        &format!("/api/campaigns/{b}/extend"),
        r#"{"grid": {"v0": [0.6]}, "t_run": {"0.6": 10, "0.60": 20}}"#,
    );
    assert_eq!(status, 422, "{twice}");
    let (status, ok) = server.post(
        &format!("/api/campaigns/{b}/extend"),
        r#"{"grid": {"v0": [0.6]}, "t_run": {"0.6": 10}}"#,
    );
    assert_eq!((status, ok["added"].as_u64()), (200, Some(3)), "{ok}");
}
