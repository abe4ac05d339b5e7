//! What accuracy costs: the integrators' orders, the paired comparison of
//! the study's rungs on data of known bias, and the rule of `dt = "auto"`.

use avmfss::analysis::bootstrap::{generator, normal};
use avmfss::analysis::state_point::{Replicas, StatePointRow};
use avmfss::campaign::{choose_dt, parse_toml, DtRow, DtTable, Model};
use avmfss::sim::{Dynamics, Integrator, Simulation, T1Rule};
use avmfss::study::accuracy::{compare, rung_campaigns, Measured, Rung, RungRun};

use crate::support::sim::simulation;

/// Positions after `time` from the same start, with no noise and no T1s.
fn positions_after(
    start: &Simulation,
    integrator: Integrator,
    dt: f64,
    time: f64,
) -> Vec<[f64; 2]> {
    let mut sim = start.clone();
    sim.set_dynamics(Dynamics {
        integrator,
        dt,
        ..*sim.dynamics()
    })
    .unwrap();
    sim.advance(time).unwrap();
    sim.mesh().positions.clone()
}

fn max_distance(start: &Simulation, a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            let d = start.mesh().torus.delta(*p, *q);
            d[0].hypot(d[1])
        })
        .fold(0.0, f64::max)
}

#[test]
fn heun_converges_as_dt_squared_and_euler_as_dt() {
    // A well relaxed solid (its shortest edge stays near 0.07: an edge close
    // to collapse makes the flow stiff, and both schemes first order), then
    // deterministic dynamics: propulsion with frozen polarities (D_r = 0),
    // no thermal noise, no T1s.
    let mut start = simulation(36, 3.75, 0.0, 17, 50.0);
    start
        .set_dynamics(Dynamics {
            v0: 0.2,
            rotational_diffusion: 0.0,
            temperature: 0.0,
            t1: T1Rule::with_threshold(0.0),
            ..Dynamics::default()
        })
        .unwrap();
    let time = 1.0;
    let reference = positions_after(&start, Integrator::Heun, 1.0 / 32768.0, time);
    let ladder = [0.01, 0.005, 0.0025, 0.00125];
    for (integrator, order) in [(Integrator::Euler, 1.0), (Integrator::Heun, 2.0)] {
        let errors: Vec<f64> = ladder
            .iter()
            .map(|&dt| {
                max_distance(
                    &start,
                    &positions_after(&start, integrator, dt, time),
                    &reference,
                )
            })
            .collect();
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            // Halving dt divides the error by 2^order (with 15% slack).
            assert!(
                ratio >= 0.85 * 2f64.powf(order),
                "{integrator:?}: errors {errors:?} fall by {ratio:.2} per halving, not {}",
                2f64.powf(order)
            );
        }
        assert!(
            errors[0] > 1e-9,
            "{integrator:?}: the test must move the vertices"
        );
    }
}

const RESAMPLES: usize = 400;

/// A state point measured on one rung: tau and its bootstrap replicas
/// `tau * (1 + noise[b])`, the chi4 peak and plateau likewise.
fn measured(v0: f64, tau: f64, err: f64, noise: &[f64], cost: f64) -> Measured {
    let summary = StatePointRow {
        p0: 3.78,
        v0,
        n: 256,
        seeds: 16,
        tau: Some(tau),
        tau_err: Some(err * tau),
        chi4_peak: Some(tau / 100.0),
        chi4_peak_err: Some(err * tau / 100.0),
        fs_plateau: Some(0.8),
        fs_plateau_err: Some(0.01),
        ..StatePointRow::default()
    };
    let replicas = Replicas {
        tau: noise.iter().map(|z| tau * (1.0 + z)).collect(),
        chi4_peak: noise.iter().map(|z| tau / 100.0 * (1.0 + z)).collect(),
        d_eff: vec![f64::NAN; noise.len()],
        fs_plateau: noise.iter().map(|z| 0.8 + z).collect(),
    };
    Measured {
        summary,
        replicas,
        job_core_seconds: cost,
        t1_rate: 0.01,
    }
}

fn ladder() -> Vec<Rung> {
    let mut out = Vec::new();
    for integrator in [Integrator::Euler, Integrator::Heun] {
        for dt in [0.005, 0.01, 0.02, 0.032] {
            out.push(Rung { integrator, dt });
        }
    }
    out
}

/// tau(dt) = 600 (1 + slope dt) for Euler, 600 (1 + slope dt / 2) for Heun.
fn truth(rung: Rung, slope: f64) -> f64 {
    let s = match rung.integrator {
        Integrator::Euler => slope,
        Integrator::Heun => slope / 2.0,
    };
    600.0 * (1.0 + s * rung.dt)
}

#[test]
fn noise_free_lines_come_out_exactly_and_shared_noise_cancels_in_the_pairs() {
    // Every rung's replicas carry the same noise: the seeds are the same,
    // so a ratio's paired error is zero, while each tau has 2 % of its own.
    let mut rng = generator("shared noise");
    let shared: Vec<f64> = (0..RESAMPLES).map(|_| 0.02 * normal(&mut rng)).collect();
    let slope = -3.0;
    let runs: Vec<RungRun> = ladder()
        .into_iter()
        .map(|rung| RungRun {
            rung,
            points: vec![measured(
                0.12,
                truth(rung, slope),
                0.02,
                &shared,
                10.0 * 0.01 / rung.dt,
            )],
        })
        .collect();
    let acc = compare(&runs);
    assert_eq!(acc.reference, "euler dt = 0.005");
    let limit = acc
        .limits
        .iter()
        .find(|l| l.observable == "tau" && l.line)
        .unwrap();
    assert!((limit.value - 600.0).abs() < 1e-9, "{}", limit.value);
    // The limit's spread is the shared noise's (2 % of 600), no more.
    assert!((limit.err / 600.0 - 0.02).abs() < 0.004, "{}", limit.err);
    for rung in ladder() {
        let row = acc
            .rows
            .iter()
            .find(|r| {
                r.observable == "tau" && r.dt == rung.dt && r.integrator == rung.integrator.name()
            })
            .unwrap();
        let bias = truth(rung, slope) / 600.0 - 1.0;
        assert!(
            (row.bias - bias).abs() < 1e-12,
            "{rung:?}: {} vs {bias}",
            row.bias
        );
        assert!(
            row.bias_err < 1e-12,
            "{rung:?}: paired error {}",
            row.bias_err
        );
        let vs_ref = truth(rung, slope) / truth(ladder()[0], slope) - 1.0;
        assert!((row.vs_reference - vs_ref).abs() < 1e-12);
        assert!(row.paired);
        // The cost against Euler at 0.01.
        let cost = (0.01 / rung.dt) / 1.0;
        assert!((row.cost_vs_default - cost).abs() < 1e-12);
    }
    // Two Heun rungs' line meets the same limit.
    let pair = acc
        .limits
        .iter()
        .find(|l| l.observable == "tau" && l.from == "heun, dt 0.01 and 0.02")
        .unwrap();
    assert!(pair.vs_limit.abs() < 1e-12, "{}", pair.vs_limit);
}

#[test]
fn the_paired_bias_interval_covers_the_true_bias_as_often_as_it_claims() {
    // Each rung measured with noise of its own (the worst case for
    // pairing): the central values scatter by 3 %, and the replicas by the
    // same, so the errors are honest. The interval bias +- 2 err must hold
    // the true bias of Euler at 0.032 in about 95 % of 300 campaigns.
    let mut rng = generator("coverage");
    let slope = -3.0;
    let trials = 300;
    let mut covered = 0;
    let mut covered_vs_ref = 0;
    for _ in 0..trials {
        let runs: Vec<RungRun> = ladder()
            .into_iter()
            .map(|rung| {
                let tau = truth(rung, slope) * (1.0 + 0.03 * normal(&mut rng));
                let noise: Vec<f64> = (0..RESAMPLES).map(|_| 0.03 * normal(&mut rng)).collect();
                RungRun {
                    rung,
                    points: vec![measured(0.12, tau, 0.03, &noise, 1.0)],
                }
            })
            .collect();
        let acc = compare(&runs);
        let row = acc
            .rows
            .iter()
            .find(|r| r.observable == "tau" && r.integrator == "euler" && r.dt == 0.032)
            .unwrap();
        let bias = truth(
            Rung {
                integrator: Integrator::Euler,
                dt: 0.032,
            },
            slope,
        ) / 600.0
            - 1.0;
        if (row.bias - bias).abs() <= 2.0 * row.bias_err {
            covered += 1;
        }
        let vs_ref = truth(
            Rung {
                integrator: Integrator::Euler,
                dt: 0.032,
            },
            slope,
        ) / truth(
            Rung {
                integrator: Integrator::Euler,
                dt: 0.005,
            },
            slope,
        ) - 1.0;
        if (row.vs_reference - vs_ref).abs() <= 2.0 * row.vs_reference_err {
            covered_vs_ref += 1;
        }
    }
    for (what, k) in [("bias", covered), ("against the reference", covered_vs_ref)] {
        let rate = k as f64 / trials as f64;
        assert!(
            (0.90..=0.99).contains(&rate),
            "{what}: the 95 % interval covered the truth in {rate:.3} of the campaigns"
        );
    }
}

fn table(rows: &[(f64, f64, f64, f64)]) -> DtTable {
    DtTable {
        sim_version: "test".into(),
        command: "test".into(),
        model: Model::default(),
        rows: rows
            .iter()
            .map(|&(v0, dt, bias, bias_err)| DtRow {
                p0: 3.78,
                v0,
                n: 256,
                integrator: Integrator::Euler,
                dt,
                tau: 600.0,
                bias,
                bias_err,
            })
            .collect(),
    }
}

#[test]
fn auto_dt_takes_the_largest_step_within_the_tolerance_at_both_neighbours() {
    let t = table(&[
        (0.12, 0.005, -0.005, 0.005),
        (0.12, 0.01, -0.01, 0.005),
        (0.12, 0.02, -0.02, 0.005),
        (0.12, 0.032, -0.04, 0.005),
        (0.2, 0.005, -0.002, 0.002),
        (0.2, 0.01, -0.004, 0.002),
        (0.2, 0.02, -0.008, 0.002),
        (0.2, 0.032, -0.013, 0.002),
    ]);
    let m = Model::default();
    let all = |_: f64| true;
    let choose =
        |v0: f64, tol: f64| choose_dt(&t, (3.78, v0), &m, Integrator::Euler, tol, 0.01, all);
    // At a measured v0: its own bounds (|bias| + 2 err).
    let at = choose(0.12, 0.03).unwrap();
    assert_eq!(at.dt, 0.02, "{}", at.note);
    assert!(at.measured && (at.bias_bound.unwrap() - 0.03).abs() < 1e-12);
    assert_eq!(choose(0.2, 0.03).unwrap().dt, 0.032);
    // Between two: the larger bound of the two neighbours.
    let between = choose(0.16, 0.03).unwrap();
    assert_eq!(between.dt, 0.02, "{}", between.note);
    assert!(between.note.contains("0.12 and 0.2"), "{}", between.note);
    // Below and beyond the measured range: the default, said so.
    for v0 in [0.1, 0.3] {
        let c = choose(v0, 0.03).unwrap();
        assert_eq!(c.dt, 0.01);
        assert!(
            !c.measured && c.note.contains("outside the measured range"),
            "{}",
            c.note
        );
    }
    // A tolerance no step meets is an error that names the smallest's.
    let err = choose(0.12, 0.01).unwrap_err();
    assert!(
        err.contains("dt = 0.005") && err.contains("raise dt_tolerance"),
        "{err}"
    );
    // Other conventions, another integrator or p0: the default.
    let other = Model {
        lambda_a: 2.0,
        ..Model::default()
    };
    let c = choose_dt(&t, (3.78, 0.12), &other, Integrator::Euler, 0.03, 0.01, all).unwrap();
    assert!(
        !c.measured && c.note.contains("other model conventions"),
        "{}",
        c.note
    );
    let c = choose_dt(&t, (3.78, 0.12), &m, Integrator::Heun, 0.03, 0.01, all).unwrap();
    assert!(
        !c.measured && c.note.contains("no accuracy measurement for heun"),
        "{}",
        c.note
    );
    let c = choose_dt(&t, (3.9, 0.12), &m, Integrator::Euler, 0.03, 0.01, all).unwrap();
    assert!(!c.measured, "{}", c.note);
    // A step the timings do not admit is passed over, and named.
    let c = choose_dt(&t, (3.78, 0.2), &m, Integrator::Euler, 0.03, 0.01, |dt| {
        dt != 0.032
    })
    .unwrap();
    assert_eq!(c.dt, 0.02);
    assert!(c.note.contains("dt = 0.032 is within too"), "{}", c.note);
}

#[test]
fn a_noisy_large_step_does_not_jump_a_smaller_one_that_fails() {
    let t = table(&[
        (0.12, 0.005, 0.0, 0.005),
        (0.12, 0.01, -0.03, 0.01),
        (0.12, 0.02, -0.01, 0.005),
    ]);
    let c = choose_dt(
        &t,
        (3.78, 0.12),
        &Model::default(),
        Integrator::Euler,
        0.03,
        0.01,
        |_| true,
    )
    .unwrap();
    assert_eq!(c.dt, 0.005, "{}", c.note);
}

#[test]
fn the_stored_table_parses_and_holds_the_study_conventions() {
    let t = DtTable::stored();
    let study = parse_toml(
        "name = \"x\"\n[grid]\np0 = [3.78]\nv0 = [0.12]\nN = [256]\nseeds = 1\n[model]\nconventions = \"study\"\n",
    )
    .unwrap();
    assert_eq!(t.model, study.model);
    assert_eq!(
        t.sim_version,
        avmfss::sim::SIM_VERSION,
        "the simulator changed since the accuracy table was measured: run `avmfss study accuracy` and store its dt_table.toml"
    );
    assert!(!t.rows.is_empty());
    assert!(t
        .rows
        .iter()
        .all(|r| r.bias.is_finite() && r.bias_err > 0.0 && r.tau > 0.0));
    // Round trip: the file is what the study writes.
    let again: DtTable = toml::from_str(&t.to_toml()).unwrap();
    assert_eq!(&again, t);
}

#[test]
fn the_rungs_share_seeds_and_a_sampling_grid_every_step_divides() {
    let base = parse_toml(
        r#"
name = "acc"
[grid]
p0 = [3.78]
v0 = [0.12, 0.16]
N = [64]
seeds = 3
[run]
t_equil = 200
t_run = { "0.12" = 1000, "0.16" = 500 }
[observe]
dt_sample = 0.1
origin_interval = 10
"#,
    )
    .unwrap();
    let specs = rung_campaigns(&base, &ladder()).unwrap();
    assert_eq!(specs.len(), 8);
    for s in &specs {
        // lcm(0.005, 0.01, 0.02, 0.032) = 0.16; 10 rounds to 63 samples.
        assert!(
            (s.observe.dt_sample - 0.16).abs() < 1e-12,
            "{}",
            s.observe.dt_sample
        );
        assert!((s.observe.origin_interval - 10.08).abs() < 1e-9);
        let jobs = avmfss::campaign::expand(s, &Default::default()).unwrap();
        let seeds: Vec<u64> = jobs.iter().map(|j| j.spec.seed).collect();
        assert_eq!(seeds, [0, 1, 2, 0, 1, 2]);
    }
    assert_eq!(specs[3].name, "acc-euler-dt0.032-sample0.16-3seeds");
    let mut targeted = base.clone();
    targeted.target.tau_rel_err = Some(0.05);
    let err = rung_campaigns(&targeted, &ladder()).unwrap_err();
    assert!(err.contains("[target]"), "{err}");
    let twice = [ladder()[0], ladder()[0]];
    assert!(rung_campaigns(&base, &twice)
        .unwrap_err()
        .contains("listed twice"));
    let odd = [Rung {
        integrator: Integrator::Euler,
        dt: 1e-7,
    }];
    assert!(rung_campaigns(&base, &odd)
        .unwrap_err()
        .contains("multiple"));
}

#[test]
fn plan_prints_each_chosen_step_and_the_cost_against_the_default() {
    let dir = crate::support::scratch_dir("auto-plan");
    let file = dir.join("auto.toml");
    std::fs::write(
        &file,
        r#"
name = "auto"
[grid]
p0 = [3.78]
v0 = [0.12, 0.16, 0.3]
N = [256]
seeds = 4
[model]
conventions = "study"
[run]
dt = "auto"
dt_tolerance = 0.05
t_equil = 200
t_run = 4000
[observe]
dt_sample = 0.16
origin_interval = 10.08
t_lag_max = 1000
"#,
    )
    .unwrap();
    let out = crate::support::avmfss()
        .args(["plan", file.to_str().unwrap(), "--workers", "2"])
        .env("AVMFSS_COST_MODEL", dir.join("cost-model.json"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("dt at p0 = 3.78, v0 = 0.12: dt = "),
        "{stdout}"
    );
    assert!(
        stdout.contains("dt at p0 = 3.78, v0 = 0.3: v0 = 0.3 is outside the measured range"),
        "{stdout}"
    );
    let line = stdout
        .lines()
        .find(|l| l.starts_with("dt = \"auto\": "))
        .unwrap_or_else(|| panic!("{stdout}"));
    // A larger step than the default somewhere saves a positive share.
    let saved: f64 = line
        .rsplit_once('(')
        .unwrap()
        .1
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        line.contains("% saved") && saved > 0.0 && saved < 100.0,
        "{line}"
    );
}

#[test]
fn the_study_runs_its_rungs_on_the_pool_and_writes_its_table() {
    let dir = crate::support::scratch_dir("accuracy-study");
    std::fs::write(
        dir.join("base.toml"),
        r#"
name = "tiny-accuracy"
[grid]
p0 = [3.85]
v0 = [0.7]
N = [16]
seeds = 3
[run]
t_equil = 2
t_run = 200
[observe]
t_lag_max = 50
origin_interval = 1
"#,
    )
    .unwrap();
    let out = dir.join("out");
    let run = crate::support::avmfss()
        .args(["study", "accuracy", dir.join("base.toml").to_str().unwrap()])
        .args(["--rungs", "euler:0.01,euler:0.02,heun:0.02", "--seeds", "4"])
        .args([
            "--db",
            dir.join("a.db").to_str().unwrap(),
            "--addr",
            "127.0.0.1:0",
        ])
        .args(["--out", out.to_str().unwrap()])
        .env("AVMFSS_COST_MODEL", dir.join("cost-model.json"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout.contains("tiny-accuracy-heun-dt0.02-sample0.1-4seeds"),
        "{stdout}"
    );
    for file in [
        "accuracy.csv",
        "limits.csv",
        "accuracy.json",
        "tau.svg",
        "t1_rate.svg",
    ] {
        assert!(out.join(file).exists(), "{file}");
    }
    let table: DtTable =
        toml::from_str(&std::fs::read_to_string(out.join("dt_table.toml")).unwrap()).unwrap();
    // A row per rung at the one state point, 4 seeds each, all paired.
    assert_eq!(table.rows.len(), 3, "{table:?}");
    assert!(table
        .command
        .contains("--seeds 4 --rungs euler:0.01,euler:0.02,heun:0.02"));
    let csv = std::fs::read_to_string(out.join("accuracy.csv")).unwrap();
    let tau_rows: Vec<&str> = csv.lines().filter(|l| l.contains(",tau,")).collect();
    assert_eq!(tau_rows.len(), 3);
    assert!(tau_rows.iter().all(|l| l.contains(",4,true,")), "{csv}");
}
