//! The service end to end: a real server process, a real SQLite file, HTTP.

use std::time::Duration;

use avmfss::job::{run_job, JobResult, JobSpec};
use avmfss::store::{CampaignJobState, Store};

use crate::support::{
    block_on, scratch_dir, stored_jobs, stored_results, strip_wall, wait_until, Server,
};

fn small_campaign(name: &str, seeds: u64) -> String {
    serde_json::json!({
        "name": name,
        "description": "a small test campaign",
        "grid": {"p0": [3.8], "v0": [0.3, 0.6], "N": [36], "seeds": seeds},
        "run": {"t_equil": 2, "t_run": 10},
        "observe": {"t_lag_max": 5, "origin_interval": 1}
    })
    .to_string()
}

#[test]
fn a_campaign_runs_to_completion_and_its_results_are_stored() {
    let dir = scratch_dir("complete");
    let db = dir.join("a.db");
    let server = Server::start(&db, &["--workers", "2"]);
    let (status, body) = server.post("/api/campaigns", &small_campaign("complete", 3));
    assert_eq!(status, 201, "{body}");
    assert_eq!(body["job_count"], 6);
    // The answer says what the grid will cost, and what it cannot give
    // (one p0, two v0 of one N: no collapse, no power law).
    assert!(body["core_hours"].as_f64().unwrap() > 0.0, "{body}");
    let warnings = body["warnings"].as_array().unwrap();
    assert!(
        warnings
            .iter()
            .any(|w| w.as_str().unwrap().contains("no collapse")),
        "{body}"
    );
    assert!(!warnings
        .iter()
        .any(|w| w.as_str().unwrap().contains("a long campaign")));
    let id = body["id"].as_i64().unwrap();
    let c = server.wait_done(id, Duration::from_secs(60));
    assert_eq!(c["jobs"]["done"], 6);
    assert_eq!(c["jobs"]["failed"], 0);
    assert_eq!(c["eta_seconds"], 0.0);
    let (_, list) = server.get("/api/campaigns");
    assert_eq!(list.as_array().unwrap().len(), 1);
    let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs?state=done"));
    assert_eq!(jobs.as_array().unwrap().len(), 6);
    assert!(jobs.as_array().unwrap().iter().all(|j| j["attempts"] == 1));
    // Pages of 4 (then 2) rows, each after the last of the page before,
    // are the whole table in order.
    let (_, page) = server.get(&format!("/api/campaigns/{id}/jobs?state=done&limit=4"));
    let page = page.as_array().unwrap().clone();
    assert_eq!(page.len(), 4);
    let last = page[3]["hash"].as_str().unwrap();
    let (_, rest) = server.get(&format!(
        "/api/campaigns/{id}/jobs?state=done&limit=4&after={last}"
    ));
    let rest = rest.as_array().unwrap().clone();
    assert_eq!(rest.len(), 2);
    assert_eq!([page, rest].concat(), *jobs.as_array().unwrap());
    for bad in ["limit=0", "limit=10001", "after=nosuchjob"] {
        let (status, body) = server.get(&format!("/api/campaigns/{id}/jobs?{bad}"));
        assert_eq!(status, 400, "{bad}: {body}");
    }

    // The stored results are what the simulator computes for those specs.
    let results = stored_results(&db, id);
    assert_eq!(results.len(), 6);
    for stored in results {
        let direct = run_job(&stored.spec).unwrap();
        assert_eq!(strip_wall(stored), strip_wall(direct));
    }
}

#[test]
fn resubmission_dedup_extension_and_cancel() {
    let dir = scratch_dir("lifecycle");
    let db = dir.join("a.db");
    let server = Server::process(&db, &["--workers", "2"]);
    let (status, first) = server.post("/api/campaigns", &small_campaign("one", 2));
    assert_eq!(status, 201);
    let id = first["id"].as_i64().unwrap();
    // The same spec again: the same campaign, 200.
    let (status, again) = server.post("/api/campaigns", &small_campaign("one", 2));
    assert_eq!((status, again["id"].as_i64()), (200, Some(id)));
    // Another spec under that name: a conflict naming the way out.
    let (status, conflict) = server.post("/api/campaigns", &small_campaign("one", 3));
    assert_eq!(status, 409, "{conflict}");
    assert!(conflict["error"].as_str().unwrap().contains("extend"));
    server.wait_done(id, Duration::from_secs(60));

    // A second campaign sharing two of its jobs reuses them.
    let (status, second) = server.post("/api/campaigns", &small_campaign("two", 3));
    assert_eq!(status, 201);
    let id2 = second["id"].as_i64().unwrap();
    server.wait_done(id2, Duration::from_secs(60));
    let (_, jobs) = server.get(&format!("/api/campaigns/{id2}/jobs"));
    let jobs = jobs.as_array().unwrap();
    assert_eq!(jobs.len(), 6);
    assert!(
        jobs.iter().all(|j| j["attempts"] == 1),
        "shared jobs must not run again: {jobs:?}"
    );

    // Extending campaign one to 3 seeds adds 2 jobs, both already computed
    // by campaign two: nothing runs again.
    let (status, ext) = server.post(
        &format!("/api/campaigns/{id}/extend"),
        r#"{"grid": {"seeds": 3}}"#,
    );
    assert_eq!(status, 200, "{ext}");
    assert_eq!(
        (ext["job_count"].as_i64(), ext["added"].as_i64()),
        (Some(6), Some(2))
    );
    let c = server.wait_done(id, Duration::from_secs(60));
    assert_eq!(c["jobs"]["done"], 6);
    // A dry run names the jobs it would add and their cost, and stores
    // nothing: the campaign keeps its spec and its jobs.
    let (status, plan) = server.post(
        &format!("/api/campaigns/{id}/extend?dry_run=true"),
        r#"{"grid": {"v0": [0.5]}}"#,
    );
    assert_eq!(status, 200, "{plan}");
    assert_eq!(
        (plan["added"].as_i64(), plan["job_count"].as_i64()),
        (Some(3), Some(9)),
        "{plan}"
    );
    assert_eq!(plan["plan"]["jobs"], 3, "{plan}");
    assert!(plan["plan"]["core_hours"].as_f64().unwrap() > 0.0, "{plan}");
    let (_, after) = server.get(&format!("/api/campaigns/{id}"));
    assert_eq!(after["job_count"], 6, "{after}");
    assert_eq!(
        after["spec"]["grid"]["v0"],
        serde_json::json!([0.3, 0.6]),
        "{after}"
    );
    // Extending with a new v0 queues only the new jobs.
    let (status, ext) = server.post(
        &format!("/api/campaigns/{id}/extend"),
        r#"{"grid": {"v0": [0.5]}}"#,
    );
    assert_eq!(status, 200, "{ext}");
    assert_eq!(ext["added"], 3);
    server.wait_done(id, Duration::from_secs(60));
    let total_results = block_on(async {
        let store = Store::open(&db).await.unwrap();
        let mut all = store.campaign_results(id).await.unwrap();
        all.extend(store.campaign_results(id2).await.unwrap());
        all.sort();
        all.dedup();
        all.len()
    });
    assert_eq!(total_results, 9, "9 distinct jobs, each computed once");
    server.kill();

    // Cancel: with no workers, a cancelled campaign's jobs are never claimed.
    let server = Server::process(&db, &["--workers", "0"]);
    let (status, third) = server.post("/api/campaigns", &small_campaign("three", 6));
    assert_eq!(status, 201);
    let id3 = third["id"].as_i64().unwrap();
    let (status, cancelled) = server.post(&format!("/api/campaigns/{id3}/cancel"), "");
    assert_eq!(status, 200);
    assert_eq!(cancelled["state"], "cancelled");
    // Its jobs not shared with another campaign stay in the queue, counted
    // as cancelled (they will not run for it), none as queued.
    assert_eq!(cancelled["jobs"]["queued"], 0, "{cancelled}");
    let stopped = cancelled["jobs"]["cancelled"].as_i64().unwrap();
    assert!(stopped > 0, "{cancelled}");
    assert_eq!(
        cancelled["job_count"].as_i64().unwrap(),
        stopped + cancelled["jobs"]["done"].as_i64().unwrap(),
        "{cancelled}"
    );
    // The jobs table says the same: those jobs read cancelled, and the
    // state filter finds them (and no queued one).
    let (status, rows) = server.get(&format!("/api/campaigns/{id3}/jobs?state=cancelled"));
    assert_eq!(status, 200, "{rows}");
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len() as i64, stopped, "{rows:?}");
    assert!(rows.iter().all(|j| j["state"] == "cancelled"), "{rows:?}");
    let (_, queued) = server.get(&format!("/api/campaigns/{id3}/jobs?state=queued"));
    assert_eq!(queued.as_array().unwrap().len(), 0, "{queued}");
    // A cancelled campaign takes no more jobs.
    let (status, body) = server.post(
        &format!("/api/campaigns/{id3}/extend"),
        r#"{"grid": {"seeds": 8}}"#,
    );
    assert_eq!(status, 409, "{body}");
    assert!(
        body["error"].as_str().unwrap().contains("cancelled"),
        "{body}"
    );
    block_on(async {
        let store = Store::open(&db).await.unwrap();
        assert!(
            store.claim("test", 10.0).await.unwrap().is_none(),
            "a cancelled campaign's job was claimed"
        );
    });
    // A job it shares with an active campaign still runs: queued, not
    // cancelled, in both.
    let (status, fourth) = server.post("/api/campaigns", &small_campaign("four", 7));
    assert_eq!(status, 201, "{fourth}");
    let (_, after) = server.get(&format!("/api/campaigns/{id3}"));
    let (_, active) = server.get(&format!("/api/campaigns/{}", fourth["id"]));
    let shared = active["jobs"]["queued"].as_i64().unwrap() - 2;
    assert!(shared > 0, "{active}");
    assert_eq!(after["jobs"]["queued"].as_i64(), Some(shared), "{after}");
    assert_eq!(
        after["jobs"]["cancelled"].as_i64(),
        Some(stopped - shared),
        "{after}"
    );
}

#[test]
fn bad_input_gets_a_4xx_that_names_the_field_and_the_server_keeps_answering() {
    let dir = scratch_dir("badinput");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0", "--max-jobs", "50"]);
    let ok =
        serde_json::json!({"name": "x", "grid": {"p0": [3.8], "v0": [0.1], "N": [64], "seeds": 2}});
    let with = |path: &[&str], value: serde_json::Value| {
        let mut v = ok.clone();
        let mut at = &mut v;
        for p in &path[..path.len() - 1] {
            at = &mut at[*p];
        }
        at[path[path.len() - 1]] = value;
        v.to_string()
    };
    let cases: Vec<(String, u16, &str, &str)> = vec![
        ("{\"name\": ".into(), 400, "body", "EOF"),
        ("not json".into(), 400, "body", "expected"),
        (
            with(&["grid", "N"], serde_json::json!([63])),
            422,
            "grid.N[0]",
            "even",
        ),
        (
            with(&["grid", "N"], serde_json::json!([8])),
            422,
            "grid.N[0]",
            "at least 16",
        ),
        (
            with(&["grid", "v0"], serde_json::json!([-0.5])),
            422,
            "grid.v0[0]",
            ">= 0",
        ),
        (
            with(&["grid", "p0"], serde_json::json!([0.0])),
            422,
            "grid.p0[0]",
            "> 0",
        ),
        (
            with(&["grid", "p0"], serde_json::json!([])),
            422,
            "grid.p0",
            "at least one",
        ),
        (
            with(&["grid", "v0"], serde_json::json!(["fast"])),
            422,
            "grid.v0[0]",
            "expected f64",
        ),
        (
            with(&["grid", "seeds"], serde_json::json!(1000)),
            422,
            "grid",
            "limit of 50",
        ),
        (
            with(&["run"], serde_json::json!({"dt": 5.0})),
            422,
            "run.dt",
            "at most 0.04",
        ),
        (
            with(&["run"], serde_json::json!({"dt": -0.01})),
            422,
            "run.dt",
            "a time > 0",
        ),
        (
            with(&["run"], serde_json::json!({"t_run": {"0.2": 100}})),
            422,
            "run.t_run.0.2",
            "not one of",
        ),
        (
            with(&["observe"], serde_json::json!({"k": -1})),
            422,
            "observe.k",
            "wave number",
        ),
        (
            with(&["model"], serde_json::json!({"lamda_a": 1})),
            422,
            "model.lamda_a",
            "unknown field",
        ),
        (
            with(&["colour"], serde_json::json!("red")),
            422,
            "colour",
            "unknown field",
        ),
        (
            serde_json::json!({"grid": {"p0": [3.8], "v0": [0.1], "N": [64], "seeds": 1}})
                .to_string(),
            422,
            "name",
            "missing field `name`",
        ),
        (
            serde_json::json!({"name": "y", "grid": {"p0": [3.8], "v0": [0.1], "N": [64]}})
                .to_string(),
            422,
            "grid.seeds",
            "missing field",
        ),
    ];
    for (body, status, field, needle) in cases {
        let (got, answer) = server.post("/api/campaigns", &body);
        let shown = &body[..body.len().min(120)];
        assert_eq!(got, status, "{shown}: {answer}");
        assert_eq!(answer["field"], field, "{shown}: {answer}");
        assert!(
            answer["error"].as_str().unwrap().contains(needle),
            "{shown}: {answer}"
        );
    }
    // An oversized body: the server reads up to its limit, then answers 413.
    // (A raw socket that stops writing just past the limit, so the client
    // does not race the server's answer with the rest of a large body.)
    {
        use std::io::{Read, Write};
        let address = server.base.trim_start_matches("http://");
        let mut socket = std::net::TcpStream::connect(address).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_secs(20)))
            .unwrap();
        let sent = avmfss::api::BODY_LIMIT + 4096;
        write!(
            socket,
            "POST /api/campaigns HTTP/1.1\r\nHost: {address}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
            4 * avmfss::api::BODY_LIMIT
        )
        .unwrap();
        let _ = socket.write_all(&vec![b' '; sent]);
        let mut answer = vec![0u8; 4096];
        let got = socket.read(&mut answer).unwrap_or(0);
        let answer = String::from_utf8_lossy(&answer[..got]);
        assert!(answer.starts_with("HTTP/1.1 413"), "{answer}");
        assert!(
            answer.contains("\"field\":\"body\"") && answer.contains("larger than"),
            "{answer}"
        );
    }
    let (status, _) = server.get("/api/campaigns/abc");
    assert_eq!(status, 400);
    let (status, answer) = server.get("/api/campaigns/99");
    assert_eq!(status, 404, "{answer}");
    // A state that does not exist is the query's fault, before any
    // campaign is looked up; a real state of a missing campaign is a 404.
    let (status, answer) = server.get("/api/campaigns/1/jobs?state=sleeping");
    assert_eq!(status, 400, "{answer}");
    assert!(
        answer["error"].as_str().unwrap().contains("sleeping"),
        "{answer}"
    );
    let (status, answer) = server.get("/api/campaigns/1/jobs?state=done");
    assert_eq!(status, 404, "{answer}");
    // Nothing was queued, and the server still answers.
    let (status, list) = server.get("/api/campaigns");
    assert_eq!(status, 200);
    assert_eq!(list.as_array().unwrap().len(), 0);
    let (status, _) = server.get("/healthz");
    assert_eq!(status, 200);
}

#[test]
fn a_token_guards_every_change_and_every_pilot_route_but_not_the_reads() {
    let dir = scratch_dir("token");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0", "--token", "s3cret"]);
    let (status, answer) = server.post("/api/campaigns", &small_campaign("t", 1));
    assert_eq!(status, 401, "{answer}");
    let (status, _) = server.post_with("/api/campaigns", &small_campaign("t", 1), Some("wrong"));
    assert_eq!(status, 401);
    let (status, body) =
        server.post_with("/api/campaigns", &small_campaign("t", 1), Some("s3cret"));
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    // Every change and every pilot route: no token, or a near miss, is a
    // 401 that names the header; the token itself passes the guard.
    let routes = [
        "/api/campaigns".to_string(),
        format!("/api/campaigns/{id}/extend"),
        format!("/api/campaigns/{id}/cancel"),
        "/api/workers/lease".to_string(),
        "/api/workers/heartbeat".to_string(),
        "/api/workers/result".to_string(),
        "/api/workers/fail".to_string(),
        "/api/workers/checkpoint".to_string(),
    ];
    for route in &routes {
        for token in [None, Some("s3cre"), Some("s3cret!"), Some("S3CRET")] {
            let (status, body) = server.post_with(route, "{}", token);
            assert_eq!(status, 401, "{route} with {token:?}: {body}");
            assert_eq!(body["field"], "authorization");
        }
        let (status, _) = server.post_with(route, "{}", Some("s3cret"));
        assert_ne!(status, 401, "{route} with the token");
    }
    assert_eq!(server.get("/api/campaigns").0, 200);
    assert_eq!(server.get(&format!("/api/campaigns/{id}")).0, 200);
}

/// Jobs that take a noticeable time (about 0.2 s a job at `t_run` = 150),
/// so a kill lands mid-campaign.
fn slow_campaign(name: &str, t_run: f64) -> String {
    serde_json::json!({
        "name": name,
        "grid": {"p0": [3.85], "v0": [0.4], "N": [196], "seeds": 10},
        "run": {"t_equil": 10, "t_run": t_run},
        "observe": {"t_lag_max": 50, "origin_interval": 5}
    })
    .to_string()
}

#[test]
fn a_killed_server_loses_no_job_and_counts_none_twice() {
    let dir = scratch_dir("crash");
    let db = dir.join("a.db");
    // Leases of an hour from the start: a lease the killed server held
    // would outlive the test, so only recovery can return its jobs.
    let server = Server::process(&db, &["--workers", "2", "--lease-secs", "3600"]);
    let (status, body) = server.post("/api/campaigns", &slow_campaign("crash", 150.0));
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    // Kill -9 while jobs are running and some are done.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let (_, c) = server.get(&format!("/api/campaigns/{id}"));
        if c["jobs"]["done"].as_i64().unwrap() >= 2 && c["jobs"]["running"].as_i64().unwrap() >= 1 {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "{c}");
        std::thread::sleep(Duration::from_millis(20));
    }
    server.kill();
    // Restart on the same file with leases of an hour: the dead server's
    // leases are returned by the new one at start-up (not by expiry, which
    // would take that hour), and the jobs rerun.
    let server = Server::process(&db, &["--workers", "2", "--lease-secs", "3600"]);
    let c = server.wait_done(id, Duration::from_secs(120));
    assert_eq!(c["jobs"]["done"], 10, "{c}");
    let results = stored_results(&db, id);
    assert_eq!(results.len(), 10, "one result per job");
    let mut seeds: Vec<u64> = results.iter().map(|r| r.spec.seed).collect();
    seeds.sort();
    assert_eq!(seeds, (0..10).collect::<Vec<_>>());
    // The same numbers as an uninterrupted run (deterministic simulations).
    let some: Vec<&JobResult> = results.iter().take(3).collect();
    for stored in some {
        let spec: JobSpec = stored.spec.clone();
        assert_eq!(
            strip_wall(stored.clone()),
            strip_wall(run_job(&spec).unwrap())
        );
    }
}

#[test]
fn sigterm_returns_running_jobs_to_the_queue() {
    let dir = scratch_dir("sigterm");
    let db = dir.join("a.db");
    let server = Server::process(&db, &["--workers", "1", "--lease-secs", "30"]);
    // Jobs of about a second: the signal lands inside one, not in the
    // moment between two (where no job runs and nothing is paused).
    let (_, body) = server.post("/api/campaigns", &slow_campaign("term", 800.0));
    let id = body["id"].as_i64().unwrap();
    wait_until("a job to run", Duration::from_secs(60), || {
        server.get(&format!("/api/campaigns/{id}")).1["jobs"]["running"] == 1
    });
    // Into the run, so the checkpoint holds some of it.
    std::thread::sleep(Duration::from_millis(300));
    let status = server.terminate();
    assert!(status.success(), "exit status {status}");
    let jobs = stored_jobs(&db, id);
    assert!(
        jobs.iter()
            .all(|j| j.state == CampaignJobState::Queued || j.state == CampaignJobState::Done),
        "{jobs:?}"
    );
    assert!(
        jobs.iter()
            .filter(|j| j.state == CampaignJobState::Queued)
            .all(|j| j.attempts == 0),
        "a job given back on shutdown must not count as an attempt: {jobs:?}"
    );
    // The running job was paused with a checkpoint beside the database.
    let dir_of_checkpoints = avmfss::service::server::checkpoint_dir(&db);
    let files: Vec<std::path::PathBuf> = std::fs::read_dir(&dir_of_checkpoints)
        .expect("a checkpoint folder")
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    // (It may have paused at its very first step: a checkpoint all the same.)
    let checkpoint = avmfss::job::checkpoint::Checkpoint::read(&files[0]).unwrap();
    let hash = avmfss::job::identity::job_hash(&checkpoint.spec);
    assert!(files[0]
        .file_name()
        .unwrap()
        .to_str()
        .unwrap()
        .starts_with(&hash));
    // A restart continues it: the result is the uninterrupted run's, and
    // the spent checkpoint is removed.
    let server = Server::process(&db, &["--workers", "2", "--lease-secs", "30"]);
    server.wait_done(id, Duration::from_secs(120));
    let results = stored_results(&db, id);
    let continued = results
        .iter()
        .find(|r| avmfss::job::identity::job_hash(&r.spec) == hash)
        .expect("the paused job finished");
    assert_eq!(
        strip_wall(continued.clone()),
        strip_wall(run_job(&continued.spec).unwrap())
    );
    // Its wall time includes the part before the shutdown.
    assert!(continued.wall_seconds >= checkpoint.wall_seconds);
    assert_eq!(std::fs::read_dir(&dir_of_checkpoints).unwrap().count(), 0);
}

#[test]
fn a_submission_planned_past_a_day_says_it_is_long() {
    let dir = scratch_dir("long-campaign");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0"]);
    let long = serde_json::json!({
        "name": "long",
        "grid": {"p0": [3.8], "v0": [0.3], "N": [1024], "seeds": 1000},
        "run": {"t_run": 100000}
    });
    let (status, body) = server.post("/api/campaigns", &long.to_string());
    assert_eq!(status, 201, "{body}");
    assert!(body["core_hours"].as_f64().unwrap() > 24.0, "{body}");
    let warnings = body["warnings"].as_array().unwrap();
    assert!(
        warnings
            .iter()
            .any(|w| w.as_str().unwrap().starts_with("a long campaign")),
        "{body}"
    );
}
