//! Remote pilot workers over HTTP: exactly once, SIGKILL, stale results, spool.

use std::process::{Child, Stdio};
use std::time::Duration;

use crate::support::{block_on, scratch_dir, stored_jobs, stored_result_texts, wait_until, Server};

/// A pilot process (`avmfss pilot`; the hardening tests start one by its
/// earlier name, `worker`).
fn worker(server: &Server, name: &str, spool: &std::path::Path, extra: &[&str]) -> Child {
    crate::support::avmfss()
        .args([
            "pilot",
            "--server",
            &server.base,
            "--threads",
            "1",
            "--max-idle",
            "3",
            "--name",
            name,
        ])
        .args(["--spool", spool.to_str().unwrap()])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn campaign(name: &str, seeds: u64, t_run: u64) -> String {
    serde_json::json!({
        "name": name, "grid": {"p0": [3.85], "v0": [0.4], "N": [100], "seeds": seeds},
        "run": {"t_equil": 2, "t_run": t_run}, "observe": {"t_lag_max": 50, "origin_interval": 5}
    })
    .to_string()
}

#[test]
fn two_workers_and_the_local_pool_do_every_job_once_even_when_one_is_killed() {
    let dir = scratch_dir("workers");
    let db = dir.join("a.db");
    let server = Server::start(&db, &["--workers", "1", "--lease-secs", "1.5"]);
    let (status, body) = server.post("/api/campaigns", &campaign("pilots", 12, 400));
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    let mut a = worker(&server, "a", &dir.join("spool-a"), &[]);
    let b = worker(&server, "b", &dir.join("spool-b"), &[]);
    // Kill worker a while it holds a lease.
    wait_until("worker a to run a job", Duration::from_secs(60), || {
        let (_, w) = server.get("/api/workers");
        w.as_array()
            .unwrap()
            .iter()
            .any(|w| w["owner"] == "remote:a-t0")
    });
    a.kill().unwrap();
    a.wait().unwrap();
    let c = server.wait_done(id, Duration::from_secs(120));
    assert_eq!(c["jobs"]["done"], 12, "{c}");
    let out = b.wait_with_output().unwrap();
    assert!(out.status.success());
    let jobs = stored_jobs(&db, id);
    let results = stored_result_texts(&db, id);
    assert_eq!(results.len(), 12, "one result per job");
    let by = |prefix: &str| {
        jobs.iter()
            .filter(|j| j.done_by.as_deref().is_some_and(|d| d.starts_with(prefix)))
            .count()
    };
    assert!(by("remote:b") >= 1, "worker b delivered: {jobs:?}");
    assert!(by("local-") >= 1, "the local pool delivered: {jobs:?}");
    assert_eq!(by("remote:a"), 0, "the killed worker delivered nothing");
    assert!(
        jobs.iter().any(|j| j.attempts == 2),
        "the killed worker's job ran again: {jobs:?}"
    );
    assert_eq!(
        String::from_utf8_lossy(&out.stdout)
            .matches("jobs delivered")
            .count(),
        1
    );
}

#[test]
fn foreign_or_repeated_results_are_refused() {
    let dir = scratch_dir("stale");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0", "--lease-secs", "30"]);
    assert_eq!(
        server.post("/api/campaigns", &campaign("stale", 1, 60)).0,
        201
    );
    let (status, lease) = server.post("/api/workers/lease", r#"{"worker": "manual"}"#);
    assert_eq!(status, 200, "{lease}");
    let (status, none) = server.post("/api/workers/lease", r#"{"worker": "other"}"#);
    assert_eq!(status, 204, "one job, leased once: {none}");
    let spec: avmfss::job::JobSpec = serde_json::from_value(lease["spec"].clone()).unwrap();
    let result = avmfss::job::run_job(&spec).unwrap();
    let mut foreign = result.clone();
    foreign.spec.seed += 1;
    let send = |token: &str, r: &avmfss::job::JobResult| {
        server.post(
            "/api/workers/result",
            &serde_json::json!({"hash": lease["hash"], "token": token, "result": r}).to_string(),
        )
    };
    assert_eq!(
        send(lease["token"].as_str().unwrap(), &foreign).0,
        422,
        "a result of another job"
    );
    let (status, refused) = send("not-the-token", &result);
    assert_eq!(
        (status, refused["field"].as_str()),
        (409, Some("token")),
        "a token never issued"
    );
    // With a token issued for the job it is accepted (a late copy counts
    // while the job is not done), and only once.
    let (status, ok) = send(lease["token"].as_str().unwrap(), &result);
    assert_eq!((status, ok["accepted"].as_bool()), (200, Some(true)));
    assert_eq!(
        send(lease["token"].as_str().unwrap(), &result).0,
        409,
        "the same result twice"
    );
    let (status, beat) = server.post(
        "/api/workers/heartbeat",
        &serde_json::json!({"hash": lease["hash"], "token": lease["token"]}).to_string(),
    );
    assert_eq!(
        (status, beat["field"].as_str()),
        (410, Some("hash")),
        "a done job: {beat}"
    );
}

#[test]
fn a_result_that_cannot_be_delivered_is_spooled_and_sent_later() {
    let dir = scratch_dir("spool");
    let db = dir.join("a.db");
    let spool = dir.join("spool");
    let server = Server::process(&db, &["--workers", "0", "--lease-secs", "60"]);
    let (_, body) = server.post("/api/campaigns", &campaign("spool", 1, 1500));
    let id = body["id"].as_i64().unwrap();
    let mut pilot = worker(&server, "p", &spool, &["--retry-for", "1"]);
    server.wait_for_a_lease(Duration::from_secs(30));
    // The server dies while the pilot simulates.
    server.kill();
    let out = pilot.wait().unwrap();
    assert!(out.success());
    let spooled: Vec<_> = std::fs::read_dir(&spool).unwrap().flatten().collect();
    assert_eq!(spooled.len(), 1, "the result waits in the spool");

    // The server is back within the lease: the next pilot start re-sends it.
    let server = Server::process(&db, &["--workers", "0", "--lease-secs", "60"]);
    let again = worker(&server, "q", &spool, &[])
        .wait_with_output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("1 re-sent"),
        "{}",
        String::from_utf8_lossy(&again.stdout)
    );
    let c = server.wait_done(id, Duration::from_secs(10));
    assert_eq!(c["jobs"]["done"], 1);
    assert_eq!(
        std::fs::read_dir(&spool).unwrap().count(),
        0,
        "the spool is emptied"
    );
    let jobs = stored_jobs(&db, id);
    assert_eq!(
        jobs[0].done_by.as_deref(),
        Some("remote:p-t0"),
        "delivered under the original lease"
    );
    assert_eq!(jobs[0].attempts, 1);
}

#[test]
fn a_pilot_at_the_end_of_its_allocation_hands_its_job_back_and_another_continues_it() {
    let dir = scratch_dir("pilot-pause");
    let db = dir.join("a.db");
    let server = Server::start(&db, &["--workers", "0", "--lease-secs", "10"]);
    // One job of several seconds (about 8 s alone); the first pilot has
    // 3 s (it pauses 1 s before its end).
    let (status, body) = server.post("/api/campaigns", &campaign("pause", 1, 20000));
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    let first = worker(&server, "short", &dir.join("spool-a"), &["--max-time", "3"]);
    let out = first.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("0 jobs delivered") && said.contains("1 paused"),
        "{said}"
    );
    let kept = avmfss::service::server::checkpoint_dir(&db);
    let files: Vec<_> = std::fs::read_dir(&kept).unwrap().collect();
    assert_eq!(files.len(), 1, "the checkpoint is kept beside the database");
    let (_, c) = server.get(&format!("/api/campaigns/{id}"));
    assert_eq!(c["jobs"]["queued"], 1, "handed back, queued again: {c}");
    // A second pilot continues it to the end.
    let second = worker(&server, "long", &dir.join("spool-b"), &[]);
    server.wait_done(id, Duration::from_secs(120));
    let out = second.wait_with_output().unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("1 jobs delivered"));
    let results = crate::support::stored_results(&db, id);
    let jobs = stored_jobs(&db, id);
    assert_eq!(
        jobs[0].attempts, 1,
        "a hand-back is not an attempt: {jobs:?}"
    );
    let continued = &results[0];
    assert_eq!(
        crate::support::strip_wall(continued.clone()),
        crate::support::strip_wall(avmfss::job::run_job(&continued.spec).unwrap()),
        "the continued run is the uninterrupted one"
    );
    assert_eq!(
        std::fs::read_dir(&kept).unwrap().count(),
        0,
        "spent checkpoints removed"
    );
}

#[test]
fn a_pilot_killed_mid_job_loses_only_the_time_since_its_last_checkpoint() {
    let dir = scratch_dir("pilot-kill");
    let db = dir.join("a.db");
    let server = Server::start(&db, &["--workers", "0", "--lease-secs", "2"]);
    let (status, body) = server.post("/api/campaigns", &campaign("kill", 1, 4000));
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    let mut first = worker(
        &server,
        "a",
        &dir.join("spool-a"),
        &["--checkpoint-every", "0.5"],
    );
    // Kill it once a periodic checkpoint has reached the server.
    let kept = avmfss::service::server::checkpoint_dir(&db);
    wait_until("a periodic checkpoint", Duration::from_secs(60), || {
        std::fs::read_dir(&kept).is_ok_and(|d| d.count() > 0)
    });
    std::thread::sleep(Duration::from_millis(300));
    first.kill().unwrap();
    first.wait().unwrap();
    let newest = std::fs::read_dir(&kept)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| avmfss::job::checkpoint::Checkpoint::read(&p).unwrap())
        .max_by_key(|c| c.sim.steps)
        .unwrap();
    assert!(newest.sim.steps > 0);
    // Once the lease expires, the next lease carries the newest checkpoint.
    let mut leased = serde_json::Value::Null;
    wait_until("the lease to expire", Duration::from_secs(30), || {
        let (status, body) = server.post("/api/workers/lease", r#"{"worker": "probe"}"#);
        leased = body;
        status == 200
    });
    assert_eq!(
        leased["checkpoint"]["sim"]["steps"].as_u64(),
        Some(newest.sim.steps),
        "the lease carries the newest checkpoint"
    );
    // That lease expires too; a second pilot continues from the checkpoint.
    let second = worker(
        &server,
        "b",
        &dir.join("spool-b"),
        &["--checkpoint-every", "0"],
    );
    server.wait_done(id, Duration::from_secs(120));
    drop(second);
    let results = crate::support::stored_results(&db, id);
    let result = &results[0];
    // Its wall time counts the first pilot's part up to the checkpoint.
    assert!(
        result.wall_seconds >= newest.wall_seconds,
        "{} {}",
        result.wall_seconds,
        newest.wall_seconds
    );
    assert_eq!(
        crate::support::strip_wall(result.clone()),
        crate::support::strip_wall(avmfss::job::run_job(&result.spec).unwrap())
    );
}

/// Runs far shorter than tau, in a campaign that extends them.
const SHORT_RUNS: &str = r#"{"name": "pilot-extend", "grid": {"p0": [3.8], "v0": [0.6], "N": [16], "seeds": 2},
  "run": {"t_equil": 2, "t_run": 3}, "observe": {"t_lag_max": 3, "origin_interval": 0.3},
  "target": {"auto_extend": true}}"#;

#[test]
fn a_pilots_jobs_keep_their_checkpoints_on_the_server_and_a_longer_run_continues_them_after_it_left(
) {
    let dir = scratch_dir("pilot-extend");
    let db = dir.join("a.db");
    let server = Server::start(&db, &["--workers", "0", "--lease-secs", "2"]);
    let (status, body) = server.post("/api/campaigns", SHORT_RUNS);
    assert_eq!(status, 201, "{body}");
    let id = body["id"].as_i64().unwrap();
    // The first pilot runs the grid's two jobs and leaves.
    let out = worker(
        &server,
        "first",
        &dir.join("spool-a"),
        &["--max-leases", "2"],
    )
    .wait_with_output()
    .unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("2 jobs delivered"), "{said}");
    let kept = avmfss::service::server::checkpoint_dir(&db);
    let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs"));
    let grid: Vec<String> = jobs
        .as_array()
        .unwrap()
        .iter()
        .filter(|j| j["extends"].is_null())
        .map(|j| j["hash"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(grid.len(), 2, "{jobs}");
    for hash in &grid {
        for name in avmfss::job::checkpoint::Kept::file_names(hash) {
            assert!(kept.join(&name).exists(), "{name} kept on the server");
        }
    }
    // Both seeds in, the targets queue the longer runs; a lease of one
    // carries the end of the shorter run.
    let mut leased = serde_json::Value::Null;
    wait_until("a longer run to be leased", Duration::from_secs(30), || {
        let (status, body) = server.post("/api/workers/lease", r#"{"worker": "probe"}"#);
        leased = body;
        status == 200
    });
    assert_eq!(leased["spec"]["t_run"], 6.0, "{}", leased["spec"]);
    assert_eq!(leased["keep_checkpoints"], true);
    assert_eq!(
        leased["checkpoint"]["spec"]["t_run"], 3.0,
        "the lease continues the shorter run"
    );
    // The probe's lease expires; a second pilot continues every longer run.
    let second = worker(&server, "second", &dir.join("spool-b"), &[]);
    server.wait_done(id, Duration::from_secs(120));
    assert!(second.wait_with_output().unwrap().status.success());
    let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs"));
    let longer: Vec<&serde_json::Value> = jobs
        .as_array()
        .unwrap()
        .iter()
        .filter(|j| !j["extends"].is_null())
        .collect();
    assert!(longer.len() >= 2, "{jobs}");
    for j in &longer {
        assert_eq!(j["done_by"], "remote:second-t0", "{j}");
        assert!(j["t_run"].as_f64().unwrap() > 3.0, "{j}");
    }
    // Continued or not, each longest run is the run from the start.
    let results = crate::support::stored_results(&db, id);
    let longest = results.iter().map(|r| r.spec.run.t_run).fold(0.0, f64::max);
    let mut checked = 0;
    for r in results.into_iter().filter(|r| r.spec.run.t_run == longest) {
        let fresh = avmfss::job::run_job(&r.spec).unwrap();
        assert_eq!(
            crate::support::strip_wall(r),
            crate::support::strip_wall(fresh)
        );
        checked += 1;
    }
    assert_eq!(checked, 2);
}

#[test]
fn a_pilot_of_another_protocol_version_is_told_both_versions() {
    use avmfss::pilot::protocol::{PROTOCOL_HEADER, PROTOCOL_VERSION};
    let dir = scratch_dir("protocol");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0"]);
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into();
    let lease = |version: Option<&str>, body: &str| {
        let mut request = agent
            .post(format!("{}/api/workers/lease", server.base))
            .header("content-type", "application/json");
        if let Some(v) = version {
            request = request.header(PROTOCOL_HEADER, v);
        }
        let mut response = request.send(body).unwrap();
        let status = response.status().as_u16();
        let answered = response
            .headers()
            .get(PROTOCOL_HEADER)
            .map(|v| v.to_str().unwrap().to_string());
        let body: serde_json::Value = response.body_mut().read_json().unwrap_or_default();
        (status, answered, body)
    };
    // A newer pilot with a field this server does not know hears about the
    // versions, not about the field.
    let newer = (PROTOCOL_VERSION + 1).to_string();
    let (status, answered, body) = lease(Some(&newer), r#"{"worker": "w", "gpus": 4}"#);
    assert_eq!(status, 426, "{body}");
    assert_eq!(body["field"], PROTOCOL_HEADER);
    let message = body["error"].as_str().unwrap();
    assert!(
        message.contains(&format!("version {newer}"))
            && message.contains(&format!("version {PROTOCOL_VERSION}")),
        "{message}"
    );
    assert_eq!(
        answered.as_deref(),
        Some(PROTOCOL_VERSION.to_string().as_str())
    );
    assert_eq!(lease(Some("two"), r#"{"worker": "w"}"#).0, 426);
    assert_eq!(lease(Some("0"), r#"{"worker": "w"}"#).0, 426);
    // This release's pilots and the previous one's (no header) are served.
    assert_eq!(
        lease(Some(&PROTOCOL_VERSION.to_string()), r#"{"worker": "w"}"#).0,
        204
    );
    assert_eq!(lease(None, r#"{"worker": "w"}"#).0, 204);
    // Other routes are not the pilots'.
    let (status, _) = server.get("/api/campaigns");
    assert_eq!(status, 200);
}

/// Makes the server's writes of one kind fail, with a real SQLite error, from
/// the moment it is installed until it is removed: a trigger in the
/// database, written beside the running server.
struct Fault {
    pool: sqlx::SqlitePool,
    name: &'static str,
}

impl Fault {
    /// `when` picks the writes: a `BEFORE UPDATE ON jobs` condition, or
    /// `None` for every insert of a result.
    fn install(db: &std::path::Path, name: &'static str, when: Option<&str>) -> Fault {
        block_on(async {
            let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", db.display()))
                .await
                .unwrap();
            let (event, condition) = match when {
                Some(c) => ("BEFORE UPDATE ON jobs", format!("WHEN {c}")),
                None => ("BEFORE INSERT ON results", String::new()),
            };
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "CREATE TRIGGER {name} {event} {condition} BEGIN SELECT RAISE(ABORT, 'injected fault {name}'); END"
            )))
            .execute(&pool)
            .await
            .unwrap();
            Fault { pool, name }
        })
    }

    fn remove(self) {
        block_on(async {
            sqlx::query(sqlx::AssertSqlSafe(format!("DROP TRIGGER {}", self.name)))
                .execute(&self.pool)
                .await
                .unwrap();
        });
    }
}

#[test]
fn a_pilots_heartbeat_and_delivery_that_fail_to_be_written_are_retried_and_nothing_is_lost_or_doubled(
) {
    survives_failed_writes(true);
}

#[test]
fn the_local_pools_heartbeat_and_delivery_that_fail_to_be_written_are_retried_too() {
    survives_failed_writes(false);
}

/// One job, by a pilot or by the server's own pool: one heartbeat and one
/// delivery fail to be written; the job is done once, under its first lease.
/// (It runs for about 6 s alone, several heartbeats of the 3 s lease.)
fn survives_failed_writes(by_pilot: bool) {
    let dir = scratch_dir("faults");
    let db = dir.join("a.db");
    let workers = if by_pilot { "0" } else { "1" };
    let server = Server::process(&db, &["--workers", workers, "--lease-secs", "3"]);
    let (status, body) = server.post("/api/campaigns", &campaign("faults", 1, 15000));
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    let pilot = by_pilot.then(|| worker(&server, "p", &dir.join("spool"), &["--retry-for", "60"]));
    wait_until("the job to be leased", Duration::from_secs(30), || {
        let (_, w) = server.get("/api/workers");
        !w.as_array().unwrap().is_empty()
    });
    // One heartbeat fails to be written (a lease renewed: running stays
    // running, the expiry moves on); the next, a second later, renews the
    // lease before it runs out.
    let beat = Fault::install(
        &db,
        "fail_heartbeat",
        Some("OLD.state = 'running' AND NEW.state = 'running' AND NEW.lease_expires > OLD.lease_expires"),
    );
    wait_until("a heartbeat to fail", Duration::from_secs(10), || {
        server.logged("injected fault fail_heartbeat") >= 1
    });
    beat.remove();
    // Its result fails to be stored, and is delivered again.
    let delivery = Fault::install(&db, "fail_result", None);
    wait_until("a delivery to fail", Duration::from_secs(120), || {
        server.logged("injected fault fail_result") >= 1
    });
    delivery.remove();
    server.wait_done(id, Duration::from_secs(60));
    if let Some(pilot) = pilot {
        let out = pilot.wait_with_output().unwrap();
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            said.contains("1 jobs delivered") && said.contains("0 results spooled"),
            "{said}"
        );
    }
    let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs"));
    let job = &jobs[0];
    // The lease never ran out (no second attempt) and the result was
    // delivered under it (not as a late copy), once.
    assert_eq!(job["attempts"], 1, "{job}");
    let by = job["done_by"].as_str().unwrap();
    if by_pilot {
        assert_eq!(by, "remote:p-t0", "{job}");
    } else {
        assert!(by.starts_with("local-") && !by.contains("late"), "{job}");
    }
    let results = crate::support::stored_results(&db, id);
    assert_eq!(results.len(), 1);
    assert_eq!(
        crate::support::strip_wall(results[0].clone()),
        crate::support::strip_wall(avmfss::job::run_job(&results[0].spec).unwrap())
    );
}

/// A run that breaks is tried once, by the server's own pool and by a
/// pilot, and fails with its reason: the same seed breaks the same way on
/// any machine (a rare fragile start at the bounds: N = 576, p0 = 4.2,
/// v0 = 0.7, seed 425, at t = 0.08). A lost lease is still retried
/// (`leases.rs`).
#[test]
fn a_run_that_breaks_is_tried_once_with_its_reason() {
    for by_pilot in [false, true] {
        let dir = scratch_dir("breaks");
        let db = dir.join("a.db");
        let workers = if by_pilot { "0" } else { "1" };
        let server = Server::start(&db, &["--workers", workers, "--max-attempts", "3"]);
        let spec = serde_json::json!({
            "name": "breaks", "grid": {"p0": [4.2], "v0": [0.7], "N": [576], "seeds": [425]},
            "run": {"t_equil": 0, "t_run": 2}, "observe": {"t_lag_max": 1, "origin_interval": 0.2}
        });
        let (status, body) = server.post("/api/campaigns", &spec.to_string());
        assert_eq!(status, 201, "{body}");
        let id = body["id"].as_i64().unwrap();
        let pilot = by_pilot.then(|| worker(&server, "p", &dir.join("spool"), &[]));
        let c = server.wait_done(id, Duration::from_secs(60));
        assert_eq!(c["jobs"]["failed"], 1, "pilot {by_pilot}: {c}");
        let (_, jobs) = server.get(&format!("/api/campaigns/{id}/jobs"));
        let job = &jobs[0];
        assert_eq!(job["attempts"], 1, "pilot {by_pilot}: {job}");
        assert!(
            job["error"].as_str().unwrap().contains("positive area"),
            "{job}"
        );
        if let Some(pilot) = pilot {
            let out = pilot.wait_with_output().unwrap();
            assert!(
                String::from_utf8_lossy(&out.stdout).contains("1 failed"),
                "{}",
                String::from_utf8_lossy(&out.stdout)
            );
        }
    }
}
