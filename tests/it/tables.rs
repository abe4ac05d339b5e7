//! The analysis tables over REST and the offline `analyze` command.

use std::time::Duration;

use avmfss::analysis::bootstrap::{generator, normal};
use avmfss::analysis::campaign::{CampaignAnalysis, JobSample};

use crate::support::{scratch_dir, stored_results, Server};

#[test]
fn tables_follow_the_results_and_equal_a_recomputation() {
    let dir = scratch_dir("tables");
    let db = dir.join("a.db");
    let server = Server::start(&db, &["--workers", "2"]);
    let spec = serde_json::json!({
        "name": "tables",
        "grid": {"p0": [3.85], "v0": [0.5, 0.7], "N": [16, 36], "seeds": 3},
        "run": {"t_equil": 2, "t_run": 30},
        "observe": {"t_lag_max": 15, "origin_interval": 1}
    });
    let (status, body) = server.post("/api/campaigns", &spec.to_string());
    assert_eq!(status, 201);
    let id = body["id"].as_i64().unwrap();
    // Ask before anything is done: the analysis is built, then kept live.
    let (status, _) = server.get(&format!("/api/campaigns/{id}/statepoints"));
    assert_eq!(status, 200);
    server.wait_done(id, Duration::from_secs(60));
    // The live refresh runs after the result is stored; give it a moment.
    let mut rows = serde_json::Value::Null;
    for _ in 0..300 {
        rows = server.get(&format!("/api/campaigns/{id}/statepoints")).1;
        if rows
            .as_array()
            .is_some_and(|r| r.len() == 4 && r.iter().all(|x| x["seeds"] == 3))
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let rows = rows.as_array().unwrap().clone();
    assert_eq!(rows.len(), 4, "{rows:?}");
    for r in &rows {
        for field in crate::support::sim::STATEPOINT_COLUMNS {
            assert!(r.get(field).is_some(), "{field} missing in {r}");
        }
        assert_eq!(r["seeds"], 3);
        assert!(r["chi4_peak"].as_f64().unwrap() > 0.0);
    }
    // The live tables equal an analysis of the stored results from scratch.
    let results = stored_results(&db, id);
    let scratch =
        CampaignAnalysis::from_samples(Default::default(), results.iter().map(JobSample::from));
    let expected = serde_json::to_value(scratch.statepoints()).unwrap();
    assert_eq!(serde_json::Value::Array(rows), expected);

    let (status, curves) = server.get(&format!("/api/campaigns/{id}/curves?p0=3.85&v0=0.7&N=36"));
    assert_eq!(status, 200, "{curves}");
    assert_eq!(curves["t"][0], 0.0);
    assert_eq!(curves["fs"][0], 1.0);
    assert_eq!(
        curves["t"].as_array().unwrap().len(),
        curves["chi4"].as_array().unwrap().len()
    );
    // Lags are the decimals they stand for (k * 0.1 in binary is not),
    // and the last is the t_lag_max asked for.
    let lags = curves["t"].as_array().unwrap();
    for t in lags {
        let t = t.as_f64().unwrap();
        let tenths = (t * 10.0).round();
        assert_eq!(t, tenths / 10.0, "{t} is not a decimal of dt_sample = 0.1");
    }
    assert_eq!(lags.last().unwrap().as_f64(), Some(15.0));
    let (_, csv) = server.get_text(&format!(
        "/api/campaigns/{id}/curves?p0=3.85&v0=0.7&N=36&format=csv"
    ));
    assert!(!csv.contains("00000000"), "{csv}");
    // The same table twice is the same bytes (served from one serialisation).
    assert_eq!(
        server.get_text(&format!("/api/campaigns/{id}/statepoints?format=csv")),
        server.get_text(&format!("/api/campaigns/{id}/statepoints?format=csv"))
    );
    // A campaign is found by its name.
    let (status, named) = server.get("/api/campaigns?name=tables");
    assert_eq!(status, 200);
    assert_eq!(named.as_array().unwrap().len(), 1);
    assert_eq!(named[0]["id"], id);
    assert_eq!(
        server.get("/api/campaigns?name=nothing").1,
        serde_json::json!([])
    );
    let (status, refused) = server.get("/api/campaigns?nmae=tables");
    assert_eq!(
        (status, refused["field"].as_str()),
        (400, Some("query")),
        "{refused}"
    );
    let (status, refused) = server.get("/api/campaigns/tables");
    assert_eq!(status, 400);
    assert!(
        refused["error"].as_str().unwrap().contains("?name="),
        "{refused}"
    );
    let (status, _) = server.get(&format!("/api/campaigns/{id}/curves?p0=3.85&v0=0.7"));
    assert_eq!(status, 400);
    let (status, _) = server.get(&format!("/api/campaigns/{id}/curves?p0=3.85&v0=0.7&N=64"));
    assert_eq!(status, 404);

    let (_, lengths) = server.get(&format!("/api/campaigns/{id}/lengths"));
    let lengths = lengths.as_array().unwrap();
    assert_eq!(lengths.len(), 2, "one row per (p0, v0): {lengths:?}");
    let (_, fits) = server.get(&format!("/api/campaigns/{id}/fits"));
    let fits = fits.as_array().unwrap();
    assert_eq!(
        fits.len(),
        6,
        "tau and chi4_peak two ways, xi_d, d_eff: {fits:?}"
    );
    let tau_fit = fits
        .iter()
        .find(|f| f["quantity"] == "tau" && f["source"] == "N = 36")
        .unwrap();
    assert!(
        tau_fit["note"].as_str().unwrap().contains("not enough"),
        "two v0 cannot fit three parameters: {tau_fit}"
    );
    // Two curves of two sizes cannot fix a master curve: the lengths say why.
    assert!(
        lengths
            .iter()
            .all(|l| l["flags"].as_str().unwrap().contains("no chi4 collapse")),
        "{lengths:?}"
    );

    // CSV: a header with the documented columns, one line per row.
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into();
    let csv = agent
        .get(format!(
            "{}/api/campaigns/{id}/statepoints?format=csv",
            server.base
        ))
        .call()
        .unwrap()
        .body_mut()
        .read_to_string()
        .unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(
        header.starts_with(
            "p0,v0,N,seeds,seeds_failed,tau,tau_err,tau_is_lower_bound,chi4_peak,chi4_peak_err,t_peak"
        ),
        "{header}"
    );
    assert_eq!(lines.count(), 4);
    let (status, answer) = server.get(&format!("/api/campaigns/{id}/statepoints?format=xml"));
    assert_eq!(status, 400, "{answer}");
}

#[test]
fn analyze_collapse_and_fit_read_csv_tables() {
    let dir = scratch_dir("offline");
    let mut rng = generator("offline");
    let mut csv = String::from("p0,v0,N,value,error\n");
    for p0 in [3.75, 3.8] {
        for (v0, xi, plateau) in [(0.3, 6.0, 20.0), (0.4, 4.0, 10.0), (0.6, 2.0, 5.0)] {
            for n in [64, 100, 144, 256, 400, 576, 1024, 1600, 2500] {
                let u = n as f64 / (xi * xi);
                let value = plateau * u / (1.0 + u);
                csv += &format!(
                    "{p0},{v0},{n},{},{}\n",
                    value * (1.0 + 0.01 * normal(&mut rng)),
                    0.01 * value
                );
            }
        }
    }
    // A one-seed row (no error): left out, and said so.
    csv += "3.8,0.4,3600,9.5,0\n";
    let path = dir.join("chi4.csv");
    std::fs::write(&path, &csv).unwrap();
    let out = crate::support::avmfss()
        .args(["analyze", "collapse", "--input", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("v0 = 0.4, N = 3600: p0 = 3.8: no error bar"),
        "{stderr}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["dropped"].as_array().unwrap().len(), 1);
    let collapses = v["collapses"].as_array().unwrap();
    assert_eq!(collapses.len(), 2, "one collapse per p0");
    for c in collapses {
        assert_eq!(c["reference_v0"], 0.6);
        let points = c["points"].as_array().unwrap();
        assert_eq!(points.len(), 3);
        let xi = points[0]["xi"].as_f64().unwrap();
        let err = points[0]["xi_err"].as_f64().unwrap();
        assert!(
            (xi - 3.0).abs() < 3.0 * err + 0.15,
            "xi(0.3)/xi(0.6) should be 3 within its error: {xi} ± {err}"
        );
        assert!(err < 1.0, "an error bar that says nothing: {err}");
        for key in ["v0", "xi", "xi_err", "plateau", "plateau_err"] {
            assert!(points[0].get(key).is_some(), "{key}");
        }
        assert!(c["quality"].as_f64().unwrap().is_finite());
    }

    // Power law rows from tau = 2 (v0^2 - 0.04)^-2.5.
    let mut csv = String::from("p0,v0,value,error\n");
    for v0 in [0.25f64, 0.3, 0.35, 0.4, 0.5, 0.7] {
        let tau = 2.0 * (v0 * v0 - 0.04).powf(-2.5);
        csv += &format!(
            "3.8,{v0},{},{}\n",
            tau * (1.0 + 0.01 * normal(&mut rng)),
            0.01 * tau
        );
    }
    let path = dir.join("tau.csv");
    std::fs::write(&path, &csv).unwrap();
    let out = crate::support::avmfss()
        .args([
            "analyze",
            "fit",
            "--input",
            path.to_str().unwrap(),
            "--quantity",
            "tau",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let f = &v["fits"][0];
    assert_eq!(f["exponent_name"], "gamma");
    assert!((f["exponent"].as_f64().unwrap() - 2.5).abs() < 0.3, "{f}");
    assert!((f["vc"].as_f64().unwrap() - 0.2).abs() < 0.03, "{f}");

    // A table without the columns says which is missing.
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "p0,v0,value\n3.8,0.3,1\n").unwrap();
    let out = crate::support::avmfss()
        .args(["analyze", "collapse", "--input", bad.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no column 'N'"));

    // Two rows of one state point are refused with both row numbers.
    let twice = dir.join("twice.csv");
    std::fs::write(
        &twice,
        "p0,v0,N,value,error\n3.8,0.3,64,1,0.1\n3.8,0.4,64,2,0.1\n3.8,0.30,64,1.2,0.1\n",
    )
    .unwrap();
    let out = crate::support::avmfss()
        .args(["analyze", "collapse", "--input", twice.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("lines 2 and 4 are both p0 = 3.8, v0 = 0.3, N = 64"),
        "{stderr}"
    );
}

/// The flags table holds every flag of the three tables, each with the code
/// of its kind, and each table's `flag_codes` are its rows' kinds; a figure
/// can be asked for one p0, except those that compare p0 values.
#[test]
fn flags_are_listed_by_kind_and_figures_drawn_for_one_p0() {
    let dir = scratch_dir("flags-p0");
    let server = Server::start(&dir.join("a.db"), &["--workers", "2"]);
    let spec = serde_json::json!({
        "name": "flags-p0",
        "grid": {"p0": [3.8, 3.9], "v0": [0.7], "N": [16], "seeds": 2},
        "run": {"t_equil": 1, "t_run": 60},
        "observe": {"t_lag_max": 30, "origin_interval": 1}
    });
    let (status, body) = server.post("/api/campaigns", &spec.to_string());
    assert_eq!(status, 201, "{body}");
    let id = body["id"].as_i64().unwrap();
    server.wait_done(id, Duration::from_secs(60));
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    let table = |route: &str| loop {
        let (status, v) = server.get(&format!("/api/campaigns/{id}/{route}"));
        if status == 200 && (route != "statepoints" || v.as_array().unwrap().len() == 2) {
            return v;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "{route}: {status} {v}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let points = table("statepoints");
    let flags = table("flags");
    let flags = flags.as_array().unwrap();
    let mut kinds = 0;
    let mut matched = 0;
    // z's row of the mct table is its `z` object (it has its p0).
    let z_rows = serde_json::Value::Array(
        table("mct")
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["z"].clone())
            .collect(),
    );
    for (name, rows) in [
        ("statepoints", points),
        ("lengths", table("lengths")),
        ("fits", table("fits")),
        ("mct", z_rows),
    ] {
        for row in rows.as_array().unwrap() {
            let mine: Vec<&serde_json::Value> = flags
                .iter()
                .filter(|f| {
                    f["table"] == name
                        && f["p0"] == row["p0"]
                        && (name == "fits" || name == "mct" || f["v0"] == row["v0"])
                        && (name != "statepoints" || f["N"] == row["N"])
                        && (name != "fits"
                            || (f["quantity"] == row["quantity"] && f["source"] == row["source"]))
                })
                .collect();
            // Every sentence of the row, in order, and the row's codes are
            // their kinds, each once.
            let texts: Vec<&str> = mine.iter().map(|f| f["text"].as_str().unwrap()).collect();
            assert_eq!(
                texts.join("; "),
                row["flags"].as_str().unwrap(),
                "{name}: {row}"
            );
            let mut codes: Vec<&str> = Vec::new();
            for f in &mine {
                let code = f["code"].as_str().unwrap();
                assert!(
                    avmfss::analysis::flags::FlagKind::from_code(code).is_some(),
                    "{code}"
                );
                if !codes.contains(&code) {
                    codes.push(code);
                }
            }
            assert_eq!(
                codes.join(" "),
                row["flag_codes"].as_str().unwrap(),
                "{name}: {row}"
            );
            kinds += codes.len();
            matched += mine.len();
        }
    }
    assert!(kinds > 0, "a one-N grid of short runs is flagged");
    assert_eq!(
        matched,
        flags.len(),
        "every flag row is a flag of a table's row"
    );
    let (status, csv) = server.get_text(&format!("/api/campaigns/{id}/flags?format=csv"));
    assert_eq!(status, 200);
    assert_eq!(csv.lines().count(), flags.len() + 1, "{csv}");
    assert!(
        csv.starts_with("table,p0,v0,N,quantity,source,code,label,fault,text"),
        "{csv}"
    );

    // One p0: half the points of the two; the figures across p0 keep both.
    let points_in = |route: &str| {
        let (status, svg) = server.get_text(route);
        assert_eq!(status, 200, "{route}: {svg}");
        svg.matches(r#"class="point""#).count()
    };
    let base = format!("/api/campaigns/{id}/figures");
    let both = points_in(&format!("{base}/tau.svg"));
    assert_eq!(both, 2);
    assert_eq!(points_in(&format!("{base}/tau.svg?p0=3.8")), 1);
    assert_eq!(
        points_in(&format!("/api/campaigns/{id}/figures/tau?p0=3.9")),
        1
    );
    let (_, fs_one) = server.get_text(&format!("{base}/fs.svg?p0=3.9"));
    assert!(
        !fs_one.contains("p0=3.8"),
        "the other p0 is drawn: {fs_one}"
    );
    assert_eq!(
        points_in(&format!("{base}/vc.svg?p0=3.8")),
        points_in(&format!("{base}/vc.svg"))
    );
    let (status, body) = server.get(&format!("{base}/tau.svg?p0=3.7"));
    assert_eq!(status, 404);
    assert_eq!(body["field"], "p0", "{body}");
    assert!(
        body["error"].as_str().unwrap().contains("3.8, 3.9"),
        "{body}"
    );
    let (status, body) = server.get(&format!("{base}/tau.svg?v0=1"));
    assert_eq!(status, 400, "{body}");
    // One URL per figure: the page links and draws the API's.
    let (status, _) = server.get_text(&format!("/campaigns/{id}/plots/tau.svg"));
    assert_eq!(status, 404);
    let (status, page) = server.get_text(&format!("/campaigns/{id}"));
    assert_eq!(status, 200);
    assert!(
        page.contains(&format!("/api/campaigns/{id}/figures/tau.svg")) && !page.contains("/plots/")
    );
    assert!(page.contains(r#"data-live="true""#), "live by default");
    // ?live=false: a page that draws once and does not follow the events.
    let (status, page) = server.get_text(&format!("/campaigns/{id}?live=false"));
    assert_eq!(status, 200);
    assert!(page.contains(r#"data-live="false""#) && page.contains(r#"data-drawn="false""#));
    let (status, body) = server.get(&format!("/campaigns/{id}?live=maybe"));
    assert_eq!(status, 400, "{body}");
    assert_eq!(body["field"], "live", "{body}");
}
