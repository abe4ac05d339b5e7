//! The dashboard in a real browser, and its event stream.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::support::{scratch_dir, Server};

/// What the browser test needs beyond the build.
fn browser_available() -> Result<(), String> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    if !std::path::Path::new("/usr/bin/chromium").exists() {
        return Err("no /usr/bin/chromium (apt-get install chromium)".into());
    }
    if !root
        .join("tests/browser/node_modules/playwright-core")
        .exists()
    {
        return Err("no tests/browser/node_modules (cd tests/browser && npm ci)".into());
    }
    Ok(())
}

/// Ignored by the plain test command, so that a machine without chromium
/// reports it as not run rather than passed; `.ci/run` runs it with
/// `--ignored`, and then a missing browser fails it.
#[test]
#[ignore = "needs Debian's chromium and tests/browser's npm packages; run with --ignored"]
fn the_dashboard_shows_a_campaign_finish_live_with_plotted_data() {
    if let Err(why) = browser_available() {
        panic!("the browser test cannot run here: {why}");
    }
    let dir = scratch_dir("browser");
    // No local workers: the jobs wait until the page has loaded (below).
    let server = Server::start(&dir.join("a.db"), &["--workers", "0"]);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let artefacts = root.join("target/test-artefacts");
    std::fs::create_dir_all(&artefacts).unwrap();
    let screenshots = ["dashboard-1400.png", "dashboard-400.png"].map(|f| artefacts.join(f));
    for s in &screenshots {
        let _ = std::fs::remove_file(s);
    }
    let mut node = Command::new("node")
        .arg(root.join("tests/browser/dashboard.mjs"))
        .args([
            &server.base,
            artefacts.to_str().unwrap(),
            dir.join("chromium-profile").to_str().unwrap(),
            &avmfss::figures::FIGURES
                .iter()
                .map(|f| format!("{}:{}", f.name, f.section.name()))
                .collect::<Vec<_>>()
                .join(","),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("node runs");
    let stderr = node.stderr.take().unwrap();
    let stderr = std::thread::spawn(move || std::io::read_to_string(stderr).unwrap_or_default());
    // The pilot starts once the script says the page has loaded, so the
    // page cannot find the campaign done, however fast the machine.
    let mut pilot = None;
    let mut stdout = String::new();
    for line in BufReader::new(node.stdout.take().unwrap()).lines() {
        let line = line.unwrap();
        if line == "page loaded" && pilot.is_none() {
            pilot = Some(
                crate::support::avmfss()
                    .args(["pilot", "--server", &server.base, "--threads", "2"])
                    .args(["--max-idle", "5", "--name", "browser"])
                    .arg("--spool")
                    .arg(dir.join("spool"))
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .expect("the pilot starts"),
            );
        }
        stdout.push_str(&line);
        stdout.push('\n');
    }
    let status = node.wait().unwrap();
    if let Some(mut pilot) = pilot {
        let _ = pilot.kill();
        let _ = pilot.wait();
    }
    assert!(status.success(), "{stdout}\n{}", stderr.join().unwrap());
    let report: serde_json::Value =
        serde_json::from_str(stdout.trim().lines().last().unwrap()).unwrap();
    assert_ne!(report["initial"], "done");
    assert!(report["points"]["fs"].as_u64().unwrap() >= 9, "{report}");
    for s in &screenshots {
        assert!(
            std::fs::metadata(s).unwrap().len() > 10_000,
            "{} was kept",
            s.display()
        );
    }
}

#[test]
fn the_event_stream_delivers_a_progress_event_for_each_finished_job() {
    let dir = scratch_dir("sse");
    let server = Server::process(&dir.join("a.db"), &["--workers", "2"]);
    // Subscribe first, then submit.
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .timeout_global(Some(Duration::from_secs(60)))
        .build()
        .into();
    let response = agent
        .get(format!("{}/api/events", server.base))
        .call()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let reader = BufReader::new(response.into_body().into_reader());
        for line in reader.lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                return;
            }
        }
    });
    std::thread::sleep(Duration::from_millis(200));
    let spec = serde_json::json!({
        "name": "sse", "grid": {"p0": [3.8], "v0": [0.5], "N": [16, 36], "seeds": 4},
        "run": {"t_equil": 1, "t_run": 10}, "observe": {"t_lag_max": 5, "origin_interval": 1}
    });
    let (status, body) = server.post("/api/campaigns", &spec.to_string());
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    let mut done_hashes = std::collections::BTreeSet::new();
    let mut statepoints = 0;
    let mut last_event = String::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while done_hashes.len() < 8 || statepoints == 0 {
        let line = rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .expect("events keep coming");
        if let Some(name) = line.strip_prefix("event: ") {
            last_event = name.to_string();
        } else if let Some(data) = line.strip_prefix("data: ") {
            let v: serde_json::Value = serde_json::from_str(data).unwrap();
            assert_eq!(v["type"], last_event.as_str(), "the event name is its type");
            match last_event.as_str() {
                "job_done" => {
                    assert!(v["campaigns"]
                        .as_array()
                        .unwrap()
                        .contains(&serde_json::json!(id)));
                    assert!(
                        done_hashes.insert(v["hash"].as_str().unwrap().to_string()),
                        "a job reported done twice"
                    );
                }
                "state_point" => statepoints += 1,
                _ => {}
            }
        }
    }
    assert_eq!(done_hashes.len(), 8);
    // The stream ends with the server: a SIGTERM still exits promptly.
    let started = Instant::now();
    assert!(server.terminate().success());
    assert!(started.elapsed() < Duration::from_secs(15));
}
