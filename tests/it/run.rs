//! `avmfss run`: a campaign file to tables and figures; interrupted, it resumes.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use avmfss::store::{CampaignJobState, Store};

use crate::support::{block_on, scratch_dir, stored_jobs};

const TINY: &str = r#"
name = "tiny"
[grid]
p0 = [3.85]
v0 = [0.4, 0.7]
N = [16, 36]
seeds = 2
[run]
t_equil = 2
t_run = 30
[observe]
t_lag_max = 15
origin_interval = 1
"#;

const SLOW: &str = r#"
name = "slow"
[grid]
p0 = [3.85]
v0 = [0.4]
N = [196]
seeds = 8
[run]
t_equil = 5
t_run = 400
[observe]
t_lag_max = 50
origin_interval = 5
"#;

fn avmfss_run(dir: &std::path::Path, file: &str, out: &std::path::Path) -> Command {
    let mut c = crate::support::avmfss();
    c.args([
        "run",
        dir.join(file).to_str().unwrap(),
        "--db",
        dir.join("a.db").to_str().unwrap(),
    ])
    .args([
        "--out",
        out.to_str().unwrap(),
        "--addr",
        "127.0.0.1:0",
        "--workers",
        "2",
    ]);
    c
}

#[test]
fn run_writes_tables_and_figures() {
    let dir = scratch_dir("run");
    std::fs::write(dir.join("tiny.toml"), TINY).unwrap();
    let out = dir.join("out");
    let result = avmfss_run(&dir, "tiny.toml", &out).output().unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(
        result.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&result.stderr)
    );
    assert!(stdout.contains("dashboard: http://127.0.0.1:"), "{stdout}");
    for file in [
        "statepoints.csv",
        "statepoints.json",
        "lengths.csv",
        "lengths.json",
        "fits.csv",
        "fits.json",
        "fs.svg",
        "chi4.svg",
        "tau.svg",
        "chi4_peak.svg",
        "collapse_d.svg",
        "collapse_s.svg",
    ] {
        assert!(out.join(file).exists(), "{file} missing");
    }
    let csv = std::fs::read_to_string(out.join("statepoints.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for column in crate::support::sim::STATEPOINT_COLUMNS {
        assert!(
            header.contains(&column),
            "statepoints.csv lacks {column}: {header:?}"
        );
    }
    assert_eq!(lines.count(), 4);
    let lengths = std::fs::read_to_string(out.join("lengths.csv")).unwrap();
    assert!(
        lengths.starts_with("p0,v0,xi_d,xi_d_err,chi4_inf"),
        "{lengths}"
    );
    let fits = std::fs::read_to_string(out.join("fits.csv")).unwrap();
    assert!(
        fits.starts_with("p0,quantity,exponent_name,exponent"),
        "{fits}"
    );
    let svg = std::fs::read_to_string(out.join("fs.svg")).unwrap();
    assert!(
        svg.matches("class=\"point\"").count() > 10,
        "the Fs figure holds its points"
    );
    // The summary on the terminal names every state point, then the
    // lengths of each v0, or why there are none.
    let rows = |from: &str, to: &str| {
        stdout
            .lines()
            .skip_while(|l| !l.contains(from))
            .take_while(|l| !l.contains(to))
            .filter(|l| l.trim_start().starts_with("3.85"))
            .count()
    };
    assert_eq!(rows("chi4_peak", "xi_s / xi_d"), 4, "{stdout}");
    // This grid cannot collapse (one v0 has a tau): one line says so.
    assert!(
        stdout.contains("p0 = 3.85: no xi_d or xi_s at any v0: a collapse needs"),
        "{stdout}"
    );
    // Every state point's curves, one row per lag with its errors.
    let curves = std::fs::read_to_string(out.join("curves.csv")).unwrap();
    let mut lines = curves.lines();
    assert_eq!(
        lines.next().unwrap(),
        "p0,v0,N,t,fs,fs_err,chi4,chi4_err,msd,msd_err"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    for (v0, n) in [("0.4", "16"), ("0.4", "36"), ("0.7", "16"), ("0.7", "36")] {
        let lags = rows.iter().filter(|r| r[1] == v0 && r[2] == n).count();
        assert!(lags > 5, "{v0} {n}: {lags} lags in curves.csv");
    }
    assert!(
        rows.iter().all(|r| r[4].parse::<f64>().unwrap() <= 1.0),
        "Fs is at most 1"
    );
    // What was run: the spec, the simulator, the run lengths.
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("campaign.json")).unwrap()).unwrap();
    assert_eq!(record["spec"]["name"], "tiny");
    assert_eq!(record["sim_version"], avmfss::sim::SIM_VERSION);
    let lengths = record["run_lengths"].as_array().unwrap();
    assert_eq!(lengths.len(), 4);
    assert!(lengths
        .iter()
        .all(|l| l["t_run"] == serde_json::json!([30.0])));
    assert!(record["finished_at"].as_str().unwrap().ends_with("UTC"));
    // Numbers with the digits their errors allow, empty cells with their
    // reason, the flags counted, and how to see the dashboard again.
    let summary: Vec<&str> = stdout
        .lines()
        .filter(|l| l.trim_start().starts_with("3.85"))
        .collect();
    assert!(
        summary
            .iter()
            .all(|l| !l.contains("e-") && !l.contains("e0")),
        "{stdout}"
    );
    // The flags counted: as many state points as statepoints.csv flags.
    let table = std::fs::read_to_string(out.join("statepoints.csv")).unwrap();
    let mut lines = table.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let codes = header.iter().position(|h| *h == "flag_codes").unwrap();
    let rows: Vec<&str> = lines.collect();
    // The codes are the last column, free of commas (the reasons before
    // it are quoted).
    assert_eq!(codes, header.len() - 1);
    let flagged = rows
        .iter()
        .filter(|r| !r.rsplit(',').next().unwrap().trim_matches('"').is_empty())
        .count();
    if flagged == 0 {
        assert!(stdout.contains("no state point is flagged"), "{stdout}");
    } else {
        let said = format!("* flagged: {flagged} of {} state points (", rows.len());
        assert!(stdout.contains(&said), "{said}\n{stdout}");
    }
    assert!(
        stdout.contains("the dashboard stopped with the run; `avmfss serve --db"),
        "{stdout}"
    );
}

/// 2 v0 x 3 N, 2 seeds: six points for the six unknowns of a collapse of
/// two curves. What the run prints for the lengths must not read as a
/// result: the reference v0 is named as such, and the other's length is
/// undetermined or missing with the collapse's reason.
#[test]
fn a_small_grids_lengths_are_shown_as_undetermined_or_with_the_reason() {
    let dir = scratch_dir("run-small-grid");
    std::fs::write(
        dir.join("small.toml"),
        TINY.replace("N = [16, 36]", "N = [16, 36, 64]")
            .replace("p0 = [3.85]", "p0 = [3.95]")
            .replace("v0 = [0.4, 0.7]", "v0 = [0.55, 0.7]"),
    )
    .unwrap();
    let out = dir.join("out");
    let result = avmfss_run(&dir, "small.toml", &out).output().unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(result.status.success(), "{stdout}");
    let header = stdout
        .lines()
        .position(|l| l.contains("xi_s / xi_d"))
        .expect("a lengths table");
    let rows: Vec<&str> = stdout.lines().skip(header + 1).take(2).collect();
    assert!(
        rows.iter().all(|r| r.trim_start().starts_with("3.95")),
        "{stdout}"
    );
    let lengths = std::fs::read_to_string(out.join("lengths.csv")).unwrap();
    // The xi_d cell of each row: the reference, or not a bare number.
    let firsts: Vec<&str> = rows
        .iter()
        .map(|r| r.split_whitespace().nth(2).unwrap())
        .collect();
    assert_eq!(
        firsts.iter().filter(|w| **w == "1").count(),
        1,
        "one reference v0: {stdout}"
    );
    // The other's length is undetermined, missing, or its row marked as
    // flagged (the collapse's faults are in lengths.csv).
    for row in &rows {
        if !row.contains("1 (the reference v0)") {
            let first = row.split_whitespace().nth(2).unwrap();
            assert!(
                first == "undetermined" || first == "–" || row.ends_with("  *"),
                "{row}\n{lengths}"
            );
        }
    }
    assert!(
        stdout.contains("length rows; the reasons are in lengths.csv"),
        "{stdout}"
    );
    // Every number the table shows is in lengths.csv: each row's v0 has
    // its row there, and a number shown for xi_d is the CSV's, rounded.
    let csv: Vec<Vec<&str>> = lengths
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(csv.len(), 2, "{lengths}");
    for row in &rows {
        let v0 = row.split_whitespace().nth(1).unwrap();
        let line = csv
            .iter()
            .find(|c| c[1] == v0)
            .unwrap_or_else(|| panic!("v0 = {v0} of {row} is not in lengths.csv:\n{lengths}"));
        let shown = row.split_whitespace().nth(2).unwrap();
        if let Ok(x) = shown.parse::<f64>() {
            let stored: f64 = line[2].parse().unwrap();
            assert!(
                (x - stored).abs() <= 0.05 * stored.abs().max(1e-9),
                "{row} shows xi_d = {x}, lengths.csv holds {stored}"
            );
        }
    }
}

#[test]
fn run_with_serve_keeps_the_dashboard_up_until_interrupted() {
    let dir = scratch_dir("run-serve");
    std::fs::write(dir.join("tiny.toml"), TINY).unwrap();
    let out = dir.join("out");
    let mut child = avmfss_run(&dir, "tiny.toml", &out)
        .arg("--serve")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let url = loop {
        let line = rx
            .recv_timeout(Duration::from_secs(120))
            .expect("run --serve says where the dashboard stays");
        if let Some(at) = line.find("stays up at http://") {
            let url = &line[at + "stays up at ".len()..];
            break url.split_whitespace().next().unwrap().to_string();
        }
    };
    assert!(
        out.join("statepoints.csv").exists(),
        "the tables come first"
    );
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into();
    let page = agent.get(&url).call().unwrap();
    assert_eq!(page.status().as_u16(), 200, "{url}");
    Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(
        child.wait().unwrap().success(),
        "Ctrl-C ends a finished run cleanly"
    );
}

#[test]
fn an_interrupted_run_resumes_without_rerunning_finished_jobs() {
    let dir = scratch_dir("resume");
    std::fs::write(dir.join("slow.toml"), SLOW).unwrap();
    let out = dir.join("out");
    let db = dir.join("a.db");
    let mut child = avmfss_run(&dir, "slow.toml", &out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(90);
    let done_before: Vec<String> = loop {
        std::thread::sleep(Duration::from_millis(100));
        let jobs = block_on(async {
            match Store::open(&db).await {
                Ok(store) => store
                    .campaign_jobs(1, Some(CampaignJobState::Done))
                    .await
                    .unwrap_or_default(),
                Err(_) => Vec::new(),
            }
        });
        if jobs.len() >= 2 {
            break jobs.into_iter().map(|j| j.hash).collect();
        }
        assert!(Instant::now() < deadline, "no job finished");
    };
    Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "an interrupted run says so");
    assert!(
        !out.join("statepoints.csv").exists(),
        "no tables from an unfinished run"
    );

    let again = avmfss_run(&dir, "slow.toml", &out).output().unwrap();
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert!(String::from_utf8_lossy(&again.stdout).contains("resuming"));
    let jobs = stored_jobs(&db, 1);
    assert_eq!(jobs.len(), 8);
    assert!(jobs.iter().all(|j| j.state == CampaignJobState::Done));
    for hash in &done_before {
        let job = jobs.iter().find(|j| &j.hash == hash).unwrap();
        assert_eq!(
            job.attempts, 1,
            "a job finished before the interrupt ran again"
        );
    }
    assert!(out.join("statepoints.csv").exists());

    // The file edited: refused with what it changes, as REST refuses a
    // changed spec under a taken name, and nothing is queued...
    std::fs::write(
        dir.join("slow.toml"),
        SLOW.replace("seeds = 8", "seeds = 9"),
    )
    .unwrap();
    let refused = avmfss_run(&dir, "slow.toml", &out).output().unwrap();
    let said = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(
        said.contains("grid.seeds: 8 -> 9") && said.contains("--extend"),
        "{said}"
    );
    let count = || stored_jobs(&db, 1).len();
    assert_eq!(count(), 8);
    // The refusal comes before the pool starts: no server instance ran.
    let instances = || {
        block_on(async {
            let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", db.display()))
                .await
                .unwrap();
            sqlx::query_scalar::<_, i64>("SELECT COUNT(*) FROM server_instances")
                .fetch_one(&pool)
                .await
                .unwrap()
        })
    };
    let before = instances();
    assert!(!avmfss_run(&dir, "slow.toml", &out)
        .output()
        .unwrap()
        .status
        .success());
    assert_eq!(instances(), before, "a refused run started the pool");
    // ...until asked: then only the job it adds runs.
    let extended = avmfss_run(&dir, "slow.toml", &out)
        .arg("--extend")
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&extended.stdout);
    assert!(
        extended.status.success(),
        "{}",
        String::from_utf8_lossy(&extended.stderr)
    );
    assert!(
        said.contains("1 new jobs") && said.contains("grid.seeds: 8 -> 9"),
        "{said}"
    );
    assert_eq!(count(), 9);
}

/// A grid that cannot collapse (one N) says so in one line, not once per
/// cell; and a reason shared by cells of the table is written once.
#[test]
fn a_grid_without_lengths_says_why_once() {
    let dir = scratch_dir("run-no-lengths");
    std::fs::write(
        dir.join("one-n.toml"),
        TINY.replace("N = [16, 36]", "N = [16]"),
    )
    .unwrap();
    let out = dir.join("out");
    let result = avmfss_run(&dir, "one-n.toml", &out).output().unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(result.status.success(), "{stdout}");
    let said: Vec<&str> = stdout
        .lines()
        .filter(|l| l.contains("a collapse needs"))
        .collect();
    assert_eq!(said.len(), 1, "{stdout}");
    assert!(
        said[0].starts_with("p0 = 3.85: no xi_d or xi_s at any v0"),
        "{stdout}"
    );
    assert!(
        !stdout.contains("xi_s / xi_d"),
        "no table of empty cells: {stdout}"
    );
}
