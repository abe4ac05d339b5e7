//! The command line, run as a user runs it.

use avmfss::sim::meshfile::MeshFile;

use crate::support::sim::{finite_difference_forces, max_relative_difference};

fn avmfss(args: &[&str]) -> std::process::Output {
    crate::support::avmfss()
        .args(args)
        .output()
        .expect("the binary runs")
}

#[test]
fn mesh_then_forces_gives_the_gradient_of_the_energy() {
    let dir = crate::support::scratch_dir("cli");
    let path = dir.join("mesh.json");
    let out = avmfss(&[
        "mesh",
        "--n",
        "36",
        "--seed",
        "4",
        "--p0",
        "3.9",
        "--relax",
        "2",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let text = std::fs::read_to_string(&path).unwrap();
    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(value["box"].as_f64().unwrap(), 6.0);
    assert_eq!(value["cells"].as_array().unwrap().len(), 36);
    assert_eq!(value["vertices"].as_array().unwrap().len(), 72);
    let types = value["cell_type"].as_array().unwrap();
    assert_eq!(types.iter().filter(|t| *t == "alpha").count(), 18);
    let a0: Vec<f64> = value["a0"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let p0: Vec<f64> = value["p0"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for (a, p) in a0.iter().zip(&p0) {
        assert!((p - 3.9 * a.sqrt()).abs() < 1e-12);
    }

    let out = avmfss(&["forces", "--mesh", path.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let forces: Vec<[f64; 2]> = serde_json::from_value(printed["forces"].clone()).unwrap();
    let file: MeshFile = serde_json::from_str(&text).unwrap();
    let (mesh, elasticity) = file.into_mesh().unwrap();
    let numeric = finite_difference_forces(&mesh, &elasticity, 1e-6);
    assert!(max_relative_difference(&forces, &numeric) < 1e-6);
    assert!(printed["energy"].as_f64().unwrap() > 0.0);
}

#[test]
fn invalid_arguments_exit_nonzero_with_one_line() {
    let dir = crate::support::scratch_dir("cli");
    let out_path = dir.join("x.json");
    let out_arg = out_path.to_str().unwrap();
    let bad = dir.join("bad.csv");
    std::fs::write(
        &bad,
        "p0,v0,N,value,error\n3.8,0.3,64,2.5,0.1\n3.8,0.4,64,abc,0.1\n",
    )
    .unwrap();
    let bad_csv = bad.to_str().unwrap();
    for (args, needle) in [
        (
            vec!["mesh", "--n", "63", "--seed", "1", "--out", out_arg],
            "even",
        ),
        (
            vec!["mesh", "--n", "8", "--seed", "1", "--out", out_arg],
            "at least 16",
        ),
        (
            vec![
                "mesh", "--n", "64", "--seed", "1", "--p0", "-1", "--out", out_arg,
            ],
            "p0",
        ),
        (
            vec!["mesh", "--n", "64", "--seed", "one", "--out", out_arg],
            "--seed",
        ),
        (
            vec!["bench", "sim", "--n", "64", "--steps", "10", "--dt", "-0.1"],
            "dt",
        ),
        (
            vec![
                "bench",
                "sim",
                "--n",
                "64",
                "--steps",
                "10",
                "--effects",
                "magic",
            ],
            "unknown effect",
        ),
        // Missing arguments are named, on the same line.
        (vec!["mesh", "--seed", "1", "--out", out_arg], "--n <N>"),
        (
            vec!["simulate", "--v0", "0.1", "--p0", "3.8", "--seed", "1"],
            "--n <N>",
        ),
        (
            vec!["simulate", "--v0", "0.1", "--p0", "3.8", "--seed", "1"],
            "avmfss simulate --help",
        ),
        // A near miss keeps the tip of the flag meant, and the help is the
        // innermost subcommand's.
        (
            vec!["analyze", "fit", "--inptu", "x.csv"],
            "tip: a similar argument exists: '--input'",
        ),
        (
            vec!["analyze", "fit", "--inptu", "x.csv"],
            "(see 'avmfss analyze fit --help')",
        ),
        // A value that is not a number is named by its row and column.
        (
            vec!["analyze", "fit", "--input", bad_csv],
            "line 3, column 'value': 'abc' is not a number",
        ),
    ] {
        let out = avmfss(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    assert!(
        !out_path.exists(),
        "a failed command must not write its output"
    );
}

#[test]
fn forces_rejects_a_file_that_is_not_a_tiling() {
    let dir = crate::support::scratch_dir("cli");
    let path = dir.join("bad.json");
    std::fs::write(
        &path,
        r#"{"box": 4.0, "vertices": [[0,0],[1,0],[0,1]], "cells": [[0,1,2]], "cell_type": ["alpha"], "a0": [0.8], "p0": [3.0], "lambda_a": 1, "lambda_p": 1}"#,
    )
    .unwrap();
    let out = avmfss(&["forces", "--mesh", path.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid mesh"));
}

#[test]
fn bench_targets_times_a_round_met_and_one_that_queues_the_next_seeds() {
    let out = avmfss(&["bench", "targets", "--state-points", "40", "--rounds", "1"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    // The 20 state points at 2.5 x their target get 4 seeds each.
    assert!(
        stdout.contains("every target met: ") && stdout.contains(", 0 jobs queued"),
        "{stdout}"
    );
    assert!(
        stdout.contains("20 above their target: ") && stdout.contains(", 80 jobs queued"),
        "{stdout}"
    );
    let out = avmfss(&["bench", "targets", "--rounds", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rounds: must be at least 1"));
}

#[test]
fn serve_refuses_a_lease_too_short_and_no_attempts_before_it_starts() {
    let dir = crate::support::scratch_dir("serve-args");
    let db = dir.join("s.db");
    for (args, said) in [
        (
            &["--lease-secs", "0.1"][..],
            "--lease-secs: must be at least 0.5, got 0.1",
        ),
        (
            &["--lease-secs", "NaN"][..],
            "--lease-secs: must be at least 0.5",
        ),
        (
            &["--max-attempts", "0"][..],
            "--max-attempts: must be at least 1",
        ),
    ] {
        let mut line = vec![
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--db",
            db.to_str().unwrap(),
        ];
        line.extend_from_slice(args);
        // A server that took these would serve for ever: it gets 20 s.
        let mut child = crate::support::avmfss()
            .args(&line)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if std::time::Instant::now() > deadline {
                let _ = child.kill();
                panic!("{args:?}: the server started");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        assert!(!status.success(), "{args:?}");
        let mut stderr = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
        assert!(stderr.contains(said), "{args:?}: {stderr}");
    }
    assert!(!db.exists(), "a refused server created its database");
}

#[test]
fn bench_sim_ends_with_the_figure_of_merit() {
    let out = avmfss(&[
        "bench",
        "sim",
        "--n",
        "64",
        "--steps",
        "200",
        "--effects",
        "all",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.trim().lines().last().unwrap();
    let value: f64 = last
        .strip_prefix("ns_per_vertex_step: ")
        .expect(last)
        .parse()
        .unwrap();
    assert!(value > 0.0 && value.is_finite());
    for effect in ["propulsion", "rotation", "thermal", "tension", "t1"] {
        assert!(stdout.contains(&format!("without {effect}")), "{stdout}");
    }
}

/// The job both simulate tests write as a file, as flags.
const SIMULATE_FLAGS: [&str; 15] = [
    "simulate",
    "--n",
    "36",
    "--v0",
    "0.3",
    "--p0",
    "3.8",
    "--seed",
    "5",
    "--t-equil",
    "2",
    "--t-run",
    "10",
    "--t-lag-max",
    "5",
];

#[test]
fn simulate_from_flags_and_from_a_file_agree() {
    let dir = crate::support::scratch_dir("cli");
    let job = dir.join("job.json");
    std::fs::write(
        &job,
        r#"{"N": 36, "v0": 0.3, "p0": 3.8, "seed": 5, "t_equil": 2, "t_run": 10, "t_lag_max": 5}"#,
    )
    .unwrap();
    let from_file = avmfss(&["simulate", "--job", job.to_str().unwrap()]);
    let from_flags = avmfss(&SIMULATE_FLAGS);
    assert!(from_file.status.success() && from_flags.status.success());
    let strip = |out: &std::process::Output| {
        let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["wall_seconds"] = serde_json::json!(0);
        v["cpu_seconds"] = serde_json::json!(0);
        v
    };
    let (a, b) = (strip(&from_file), strip(&from_flags));
    assert_eq!(a, b);
    assert_eq!(a["spec"]["dt"], 0.01);
    assert_eq!(a["steps"], 1200);

    // The conventions, each a flag of its field's name.
    std::fs::write(
        &job,
        r#"{"N": 36, "v0": 0.3, "p0": 3.8, "seed": 5, "t_equil": 2, "t_run": 10, "t_lag_max": 5,
            "t1_new_length": 0.02, "initial": "relaxed", "centre": "vertex_mean", "drift": "kept",
            "structure_factor": true}"#,
    )
    .unwrap();
    let from_file = avmfss(&["simulate", "--job", job.to_str().unwrap()]);
    let from_flags = avmfss(
        &[
            &SIMULATE_FLAGS[..],
            &[
                "--t1-new-length",
                "0.02",
                "--initial",
                "relaxed",
                "--centre",
                "vertex_mean",
                "--drift",
                "kept",
                "--structure-factor",
            ][..],
        ]
        .concat(),
    );
    assert!(from_file.status.success() && from_flags.status.success());
    let (c, d) = (strip(&from_file), strip(&from_flags));
    assert_eq!(c, d);
    assert_eq!(c["spec"]["centre"], "vertex_mean");
    assert!(c["structure"]["samples"].as_u64().unwrap() > 0);
    assert_ne!(c["sum_msd"], a["sum_msd"]);
}

#[test]
fn a_failed_simulation_prints_nothing_on_stdout() {
    // A valid job whose run crushes a cell: at the bounds, p0 = 4.2 and
    // v0 = 0.7, one of the rare fragile starts (seed 425 at N = 576,
    // t = 0.08; 1 of 500 seeds there).
    let out = avmfss(&[
        "simulate",
        "--n",
        "576",
        "--v0",
        "0.7",
        "--p0",
        "4.2",
        "--seed",
        "425",
        "--dt-sample",
        "0.5",
        "--t-run",
        "3",
        "--t-equil",
        "0",
        "--t-lag-max",
        "1",
        "--origin-interval",
        "1",
    ]);
    assert!(!out.status.success());
    assert!(
        out.stdout.is_empty(),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("simulation failed: invariant"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");

    let out = avmfss(&[
        "simulate",
        "--n",
        "64",
        "--v0",
        "0.1",
        "--p0",
        "3.78",
        "--seed",
        "1",
        "--dt-sample",
        "0.015",
    ]);
    assert!(!out.status.success() && out.stdout.is_empty());
    assert!(String::from_utf8_lossy(&out.stderr).contains("dt_sample"));
}

/// `simulate --help` says what each flag is and its default, and `--N`
/// (the campaign field's spelling) is `--n`.
#[test]
fn simulate_help_describes_every_flag_and_n_is_spelled_both_ways() {
    let help = avmfss(&["simulate", "--help"]);
    let text = String::from_utf8_lossy(&help.stdout);
    // Each flag's line is followed by its description (clap's long help).
    let lines: Vec<&str> = text.lines().map(str::trim_start).collect();
    let flags: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].starts_with("--") && !lines[i].starts_with("--help"))
        .collect();
    assert!(flags.len() >= 20, "{text}");
    for &i in &flags {
        let next = lines.get(i + 1).copied().unwrap_or("");
        assert!(
            !next.is_empty() && !next.starts_with("--"),
            "no description: {}",
            lines[i]
        );
    }
    for default in ["[default: 0.01]", "[default: 1000]", "[default: euler]"] {
        assert!(text.contains(default), "{default} missing:\n{text}");
    }
    let spelled = avmfss(&[
        "simulate",
        "--N",
        "16",
        "--v0",
        "0.1",
        "--p0",
        "3.8",
        "--seed",
        "1",
        "--t-equil",
        "1",
        "--t-run",
        "2",
        "--t-lag-max",
        "1",
    ]);
    assert!(
        spelled.status.success(),
        "{}",
        String::from_utf8_lossy(&spelled.stderr)
    );
}

#[test]
fn calibrate_plans_the_repository_design_and_refuses_an_anchor_outside_its_base() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let anchors = root.join("campaigns/anchors/study-p378.toml");
    let out = avmfss(&["study", "calibrate", anchors.to_str().unwrap(), "--plan"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Five values of lambda and four of the threshold: twenty campaigns of
    // five state points with four seeds each.
    assert_eq!(
        stdout
            .lines()
            .filter(|l| l.starts_with("calibration-lambda-"))
            .count(),
        20,
        "{stdout}"
    );
    assert!(
        stdout.contains("calibration-lambda-0.8-t1_threshold-0.1 "),
        "{stdout}"
    );
    assert!(stdout.contains("total: 20 design points"), "{stdout}");

    let dir = crate::support::scratch_dir("calibrate");
    std::fs::copy(
        root.join("campaigns/calibration.toml"),
        dir.join("base.toml"),
    )
    .unwrap();
    let text = std::fs::read_to_string(&anchors)
        .unwrap()
        .replace("../calibration.toml", "base.toml")
        .replace("v0 = 0.25", "v0 = 0.26");
    std::fs::write(dir.join("anchors.toml"), text).unwrap();
    let out = avmfss(&[
        "study",
        "calibrate",
        dir.join("anchors.toml").to_str().unwrap(),
        "--plan",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("anchor[3].v0") && stderr.contains("v0 0.26"),
        "{stderr}"
    );
}

#[test]
fn run_refuses_a_campaign_planned_past_a_day_without_yes() {
    let dir = crate::support::scratch_dir("long-run");
    let file = dir.join("long.toml");
    std::fs::write(
        &file,
        "name = \"long\"\n[grid]\np0 = [3.8]\nv0 = [0.3]\nN = [1024]\nseeds = 1000\n[run]\nt_run = 100000\n",
    )
    .unwrap();
    let db = dir.join("long.db");
    let out = crate::support::avmfss()
        .args([
            "run",
            file.to_str().unwrap(),
            "--db",
            db.to_str().unwrap(),
            "--workers",
            "2",
        ])
        .env("AVMFSS_COST_MODEL", dir.join("cost-model.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{stdout}");
    assert!(stdout.contains("plan: 1000 jobs"), "{stdout}");
    assert!(stderr.contains("pass --yes to start it"), "{stderr}");
    // Refused before the server opened the database: nothing queued.
    assert!(!db.exists(), "the refused run created {}", db.display());
}
