//! The precision targets on their own: the rule (`decide`) on synthetic
//! state points of known error, and a whole round (`plan`) on runs
//! and jobs as the store would hold them.

use std::collections::HashMap;

use avmfss_core::campaign::{expand, CampaignSpec, ExpandedJob, Target};
use avmfss_core::plan::{CostModel, StatePointCost};
use avmfss_core::targets::{
    decide, plan, Action, Extent, LengthError, Point, Round, RoundInputs, SeedJob, SeedState,
    TargetState,
};

fn point(v0: f64, n: usize, done: usize, tau_rel_err: Option<f64>, job_seconds: f64) -> Point {
    Point {
        p0: 3.8,
        v0,
        n,
        done,
        pending: 0,
        failed: 0,
        job_seconds,
        tau_rel_err,
        chi4_peak_rel_err: None,
        tau_is_lower_bound: false,
        extent: Extent {
            t_run: 1000.0,
            t_lag_max: 100.0,
            tau: None,
            extensions: 0,
            lag_cap: 1e4,
        },
        earlier_seconds: 0.0,
    }
}

/// The seeds a decision adds (none for an extension).
fn seeds(a: Action) -> usize {
    match a {
        Action::Seeds(k) => k,
        Action::Extend { .. } => 0,
    }
}

fn tau_target(err: f64) -> Target {
    Target {
        tau_rel_err: Some(err),
        ..Target::default()
    }
}

#[test]
fn seeds_go_where_the_error_is_and_at_most_double_a_state_point() {
    let t = tau_target(0.02);
    let points = vec![
        // Met: nothing.
        point(0.5, 100, 4, Some(0.015), 1.0),
        // 1.2 x the target with 10 seeds: 10 x 1.44 = 14.4, so 5 more.
        point(0.4, 100, 10, Some(0.024), 1.0),
        // 3 x with 4 seeds would need 36: one batch doubles to 8.
        point(0.3, 100, 4, Some(0.06), 1.0),
        // One seed: no error yet; straight to the fewest trusted (4).
        point(0.2, 100, 1, None, 1.0),
    ];
    let o = decide(&t, &points, &[]);
    let added: Vec<(f64, usize)> = o
        .decisions
        .iter()
        .map(|d| (d.v0, seeds(d.action)))
        .collect();
    let of = |v0: f64| added.iter().find(|a| a.0 == v0).map(|a| a.1);
    assert_eq!(of(0.5), None);
    assert_eq!(of(0.4), Some(5));
    assert_eq!(of(0.3), Some(4));
    assert_eq!(of(0.2), Some(3));
    assert_eq!(o.state, TargetState::Working);
    // Every state point's progress is reported; the met one below 1.
    let met = o.points.iter().find(|p| p.v0 == 0.5).unwrap();
    assert!((met.error_over_target.unwrap() - 0.75).abs() < 1e-12);
}

#[test]
fn every_target_met_is_met_and_pending_jobs_wait() {
    let t = tau_target(0.05);
    let o = decide(&t, &[point(0.5, 64, 8, Some(0.01), 1.0)], &[]);
    assert_eq!((o.state, o.decisions.len()), (TargetState::Met, 0));
    // Above target but with jobs queued: no decision until they are in.
    let mut busy = point(0.5, 64, 8, Some(0.2), 1.0);
    busy.pending = 8;
    let o = decide(&t, &[busy], &[]);
    assert_eq!((o.state, o.decisions.len()), (TargetState::Working, 0));
}

#[test]
fn a_bootstrap_of_few_seeds_or_a_target_seeds_cannot_meet_is_never_met() {
    let t = tau_target(0.05);
    // Three seeds that happen to agree: not trusted, doubled.
    let o = decide(&t, &[point(0.5, 64, 3, Some(0.001), 1.0)], &[]);
    assert_eq!(o.state, TargetState::Working);
    assert_eq!(seeds(o.decisions[0].action), 3);
    assert!(o.points[0].error_over_target.is_none());
    // A tau that is a lower bound: seeds do not make it a value.
    let mut bound = point(0.5, 64, 8, Some(0.001), 1.0);
    bound.tau_is_lower_bound = true;
    let o = decide(&t, &[bound], &[]);
    assert_eq!((o.state, o.decisions.len()), (TargetState::Blocked, 0));
    assert!(o.points[0]
        .worst
        .as_deref()
        .unwrap()
        .contains("lower bound"));
    // Jobs that keep failing get no more seeds, and their time counts.
    let mut failing = point(0.5, 64, 0, None, 2.0);
    failing.failed = 3;
    let o = decide(&t, &[failing], &[]);
    assert_eq!((o.state, o.decisions.len()), (TargetState::Blocked, 0));
    assert!((o.spent_core_hours * 3600.0 - 6.0).abs() < 1e-9);
}

#[test]
fn max_seeds_and_the_budget_bound_what_is_added() {
    let mut t = tau_target(0.01);
    t.max_seeds = Some(10);
    // Needs far more, may get 2 more.
    let o = decide(&t, &[point(0.5, 64, 8, Some(0.05), 1.0)], &[]);
    assert_eq!(seeds(o.decisions[0].action), 2);
    let o = decide(&t, &[point(0.5, 64, 10, Some(0.05), 1.0)], &[]);
    assert_eq!((o.state, o.decisions.len()), (TargetState::MaxSeeds, 0));
    // A budget of 100 core-seconds, 80 spent: 20 jobs of 1 s fit, shared
    // cheapest reduction first: the cheap state point before the dear one.
    let mut t = tau_target(0.01);
    t.budget_core_hours = Some(100.0 / 3600.0);
    let cheap = point(0.5, 16, 40, Some(0.02), 1.0);
    let dear = point(0.4, 1024, 4, Some(0.02), 10.0);
    let o = decide(&t, &[cheap, dear], &[]);
    assert_eq!(o.decisions.len(), 1, "{:?}", o.decisions);
    assert_eq!((o.decisions[0].v0, seeds(o.decisions[0].action)), (0.5, 20));
    assert!(o.decisions[0].reason.contains("budget"));
    assert!((o.projected_core_hours * 3600.0 - 100.0).abs() < 1e-9);
    // Nothing affordable left: the budget is spent.
    t.max_seeds = Some(1000);
    let spent = point(0.5, 16, 100, Some(0.02), 1.0);
    let o = decide(&t, &[spent], &[]);
    assert_eq!((o.state, o.decisions.len()), (TargetState::BudgetSpent, 0));
}

#[test]
fn a_length_above_its_target_gives_seeds_to_its_noisiest_state_point() {
    let t = Target {
        xi_rel_err: Some(0.1),
        ..Target::default()
    };
    let mut quiet = point(0.4, 400, 8, Some(0.01), 1.0);
    quiet.chi4_peak_rel_err = Some(0.02);
    let mut noisy = point(0.4, 64, 8, Some(0.01), 1.0);
    noisy.chi4_peak_rel_err = Some(0.08);
    let other = point(0.5, 64, 8, Some(0.01), 1.0);
    let lengths = [
        LengthError {
            p0: 3.8,
            v0: 0.4,
            rel_err: Some(0.15),
            flagged: false,
        },
        LengthError {
            p0: 3.8,
            v0: 0.5,
            rel_err: Some(0.05),
            flagged: false,
        },
    ];
    let o = decide(&t, &[quiet.clone(), noisy.clone(), other.clone()], &lengths);
    let targeted: Vec<usize> = o.decisions.iter().map(|d| d.n).collect();
    assert_eq!(targeted, [64]);
    // 1.5 x the target: 8 x 2.25 = 18, one batch doubles to 16.
    assert_eq!(seeds(o.decisions[0].action), 8);
    assert!(o.decisions[0].reason.starts_with("xi"));
    // A flagged collapse (the data do not fix the length) draws no seeds.
    let mut flagged = lengths.clone();
    flagged[0].flagged = true;
    let o = decide(&t, &[quiet.clone(), noisy.clone(), other.clone()], &flagged);
    assert!(o.decisions.is_empty(), "{:?}", o.decisions);
    // ... and, above its target, it is not met: the targets are blocked.
    assert_eq!(o.state, TargetState::Blocked, "{:?}", o.points);
    // A flagged length within its target is met.
    flagged[0].rel_err = Some(0.05);
    let o = decide(&t, &[quiet, noisy, other], &flagged);
    assert_eq!(o.state, TargetState::Met, "{:?}", o.points);
}

#[test]
fn auto_extend_lengthens_a_run_too_short_for_its_tau_instead_of_adding_seeds() {
    let mut t = tau_target(0.02);
    t.auto_extend = true;
    // tau = 80: t_run = 1000 < 20 tau and t_lag_max = 100 < 3 tau; its
    // error (2.5 x the target) does not get seeds first.
    let mut short = point(0.5, 100, 8, Some(0.05), 10.0);
    short.extent.tau = Some(80.0);
    let o = decide(&t, std::slice::from_ref(&short), &[]);
    assert_eq!(o.decisions.len(), 1, "{o:?}");
    assert_eq!(
        o.decisions[0].action,
        Action::Extend {
            t_run: 2000.0,
            t_lag_max: 200.0
        }
    );
    assert_eq!(o.state, TargetState::Working);
    // Longer lags start from the end of the equilibration: two runs' cost
    // per seed, on top of the eight spent.
    assert!((o.projected_core_hours - (8.0 * 10.0 + 8.0 * 20.0) / 3600.0).abs() < 1e-12);
    // Lags long enough, the run short: the lags stay.
    let mut run_only = short.clone();
    run_only.extent = Extent {
        t_run: 500.0,
        tau: Some(30.0),
        ..short.extent
    };
    let o = decide(&t, &[run_only], &[]);
    assert_eq!(
        o.decisions[0].action,
        Action::Extend {
            t_run: 1000.0,
            t_lag_max: 100.0
        }
    );
    // Without auto_extend: seeds. Still too short after the last
    // extension: blocked, with no seeds of a biased run.
    let plain = tau_target(0.02);
    assert!(matches!(
        decide(&plain, std::slice::from_ref(&short), &[]).decisions[0].action,
        Action::Seeds(_)
    ));
    let mut spent = short.clone();
    spent.extent.extensions = avmfss_core::targets::MAX_EXTENSIONS;
    let o = decide(&t, &[spent], &[]);
    assert!(o.decisions.is_empty());
    assert_eq!(o.state, TargetState::Blocked);
    // A lower-bound tau that can still be extended is extended.
    let mut bound = short.clone();
    bound.tau_is_lower_bound = true;
    assert!(matches!(
        decide(&t, &[bound], &[]).decisions[0].action,
        Action::Extend { .. }
    ));
    // Short lags that their origin_interval keeps from growing: blocked.
    let mut capped = short.clone();
    capped.extent.lag_cap = 100.0;
    let o = decide(&t, &[capped], &[]);
    assert!(o.decisions.is_empty());
    assert_eq!(o.state, TargetState::Blocked);
    assert!(o.points[0]
        .worst
        .as_deref()
        .unwrap()
        .contains("origin_interval"));
    // A run pending waits; an extension the budget cannot pay is not cut.
    let mut pending = short.clone();
    pending.pending = 1;
    assert!(decide(&t, &[pending], &[]).decisions.is_empty());
    let mut poor = t.clone();
    poor.budget_core_hours = Some(100.0 / 3600.0);
    let o = decide(&poor, &[short], &[]);
    assert!(o.decisions.is_empty());
    assert_eq!(o.state, TargetState::BudgetSpent);
}

/// The jobs of a one-state-point campaign, as `expand` makes them.
fn grid(seeds: u32, t_run: f64, target: &str) -> (Target, Vec<ExpandedJob>) {
    let text = format!(
        r#"{{"name": "round", "grid": {{"p0": [3.8], "v0": [0.5], "N": [16], "seeds": {seeds}}},
          "run": {{"t_equil": 2, "t_run": {t_run}}}, "observe": {{"t_lag_max": 20, "origin_interval": 0.5}},
          "target": {target}}}"#
    );
    let spec: CampaignSpec = avmfss_core::campaign::parse_json(text.as_bytes()).unwrap();
    let jobs = expand(&spec, &Default::default()).unwrap();
    (spec.target, jobs)
}

/// A run as the store sums it: its jobs by state, each done job at 1 s.
fn run(id: i64, jobs: &[ExpandedJob], states: &[SeedState]) -> (StatePointCost, Vec<SeedJob>) {
    let count = |s: SeedState| states.iter().filter(|&&x| x == s).count();
    let cost = StatePointCost {
        spec: serde_json::from_str(&jobs[0].template).unwrap(),
        template: jobs[0].template.to_string(),
        template_id: Some(id),
        jobs: jobs.len(),
        done: count(SeedState::Done),
        failed: count(SeedState::Failed),
        core_seconds: count(SeedState::Done) as f64,
        wall_seconds: count(SeedState::Done) as f64,
        max_seed: jobs.iter().map(|j| j.spec.seed).max().unwrap(),
    };
    let seed_jobs = jobs
        .iter()
        .zip(states)
        .map(|(j, &state)| SeedJob {
            hash: j.hash.clone(),
            seed: j.spec.seed,
            state,
        })
        .collect();
    (cost, seed_jobs)
}

/// A state-point row of the analysis with this tau.
fn row(
    tau: f64,
    tau_err: f64,
    lower_bound: bool,
) -> avmfss_core::analysis::state_point::StatePointRow {
    avmfss_core::analysis::state_point::StatePointRow {
        p0: 3.8,
        v0: 0.5,
        n: 16,
        seeds: 4,
        tau: Some(tau),
        tau_err: Some(tau_err),
        tau_is_lower_bound: lower_bound,
        ..Default::default()
    }
}

fn round(
    target: &Target,
    runs: Vec<(StatePointCost, Vec<SeedJob>)>,
    rows: &[avmfss_core::analysis::state_point::StatePointRow],
) -> Round {
    let mut costs = Vec::new();
    let mut jobs = HashMap::new();
    for (cost, seed_jobs) in runs {
        // Jobs stored without a template have none to key them by.
        if let Some(id) = cost.template_id {
            jobs.insert(id, seed_jobs);
        }
        costs.push(cost);
    }
    plan(&RoundInputs {
        target,
        costs: &costs,
        statepoints: rows,
        lengths: &[],
        model: &CostModel::nominal(),
        now: 1234.0,
    })
    .round(&jobs)
    .unwrap()
}

#[test]
fn a_round_queues_the_next_unused_seeds_of_a_state_point_above_its_target() {
    let (target, jobs) = grid(4, 40.0, r#"{"tau_rel_err": 0.02}"#);
    let done = [SeedState::Done; 4];
    // 5 % against 2 %: 4 x 6.25 seeds needed, one batch doubles them.
    let r = round(
        &target,
        vec![run(1, &jobs, &done)],
        &[row(10.0, 0.5, false)],
    );
    assert_eq!(r.state, TargetState::Working);
    let seeds: Vec<u64> = r.jobs.iter().map(|j| j.spec.seed).collect();
    assert_eq!(seeds, [4, 5, 6, 7]);
    // Each is the grid's job of that seed, bit for bit.
    let (_, eight) = grid(8, 40.0, r#"{"tau_rel_err": 0.02}"#);
    let hashes: Vec<&str> = eight[4..].iter().map(|j| j.hash.as_str()).collect();
    assert_eq!(
        r.jobs.iter().map(|j| j.hash.as_str()).collect::<Vec<_>>(),
        hashes
    );
    assert!(r.extends.is_empty());
    assert_eq!(r.decisions.len(), 1);
    assert_eq!((r.decisions[0].jobs_added, r.decisions[0].at), (4, 1234.0));
    assert!(
        r.decisions[0].reason.contains("tau at 2.50 x its target"),
        "{:?}",
        r.decisions
    );
    // Its error within the target: met, nothing queued.
    let r = round(
        &target,
        vec![run(1, &jobs, &done)],
        &[row(10.0, 0.1, false)],
    );
    assert_eq!((r.state, r.jobs.len()), (TargetState::Met, 0));
}

#[test]
fn a_round_extends_every_done_seed_of_a_run_too_short_and_names_what_each_continues() {
    let (target, jobs) = grid(4, 40.0, r#"{"tau_rel_err": 0.02, "auto_extend": true}"#);
    let states = [
        SeedState::Done,
        SeedState::Failed,
        SeedState::Done,
        SeedState::Done,
    ];
    let (cost, seed_jobs) = run(1, &jobs, &states);
    // tau a lower bound: longer runs and lags, not seeds.
    let r = round(
        &target,
        vec![(cost, seed_jobs.clone())],
        &[row(20.0, 0.1, true)],
    );
    assert_eq!(r.state, TargetState::Working);
    assert_eq!(r.jobs.len(), 3, "the failed seed is not continued");
    for job in &r.jobs {
        assert_eq!(job.spec.run.t_run, 80.0);
        assert_eq!(job.spec.observe.t_lag_max, Some(40.0));
    }
    let parents: Vec<&str> = r.extends.iter().map(|(_, p)| p.as_str()).collect();
    let done: Vec<&str> = [0, 2, 3]
        .iter()
        .map(|&i| seed_jobs[i].hash.as_str())
        .collect();
    assert_eq!(parents, done);
    let children: Vec<&str> = r.extends.iter().map(|(c, _)| c.as_str()).collect();
    assert_eq!(
        children,
        r.jobs.iter().map(|j| j.hash.as_str()).collect::<Vec<_>>()
    );
    assert!(r.decisions[0]
        .reason
        .contains(avmfss_core::targets::EXTENDED));
    assert_eq!(r.decisions[0].jobs_added, 3);
}

#[test]
fn a_round_first_continues_the_seeds_a_shorter_run_holds_and_decides_nothing_else() {
    let target_text = r#"{"tau_rel_err": 0.02, "auto_extend": true}"#;
    let (target, short) = grid(7, 40.0, target_text);
    let (_, long) = grid(4, 80.0, target_text);
    // Seeds 0-3 ran at both lengths; 4 and 5 only at the short one, and 6
    // is still running there.
    let mut states = vec![SeedState::Done; 6];
    states.push(SeedState::Pending);
    let short_run = run(1, &short, &states);
    let long_run = run(2, &long, &[SeedState::Done; 4]);
    let parents: Vec<String> = short_run.1[4..6].iter().map(|j| j.hash.clone()).collect();
    // An error far above the target would otherwise draw seeds.
    let r = round(&target, vec![short_run, long_run], &[row(1.0, 0.5, false)]);
    assert_eq!(r.state, TargetState::Working);
    let seeds: Vec<u64> = r.jobs.iter().map(|j| j.spec.seed).collect();
    assert_eq!(seeds, [4, 5]);
    assert!(r.jobs.iter().all(|j| j.spec.run.t_run == 80.0));
    assert_eq!(
        r.extends.iter().map(|(_, p)| p.clone()).collect::<Vec<_>>(),
        parents
    );
    assert_eq!(r.decisions.len(), 1);
    assert!(
        r.decisions[0].reason.contains("continued"),
        "{:?}",
        r.decisions
    );
    // Once every seed is at the long length, the error decides again:
    // new seeds, at the long length.
    let (_, short) = grid(4, 40.0, target_text);
    let r = round(
        &target,
        vec![
            run(1, &short, &[SeedState::Done; 4]),
            run(2, &long, &[SeedState::Done; 4]),
        ],
        &[row(1.0, 0.5, false)],
    );
    let seeds: Vec<u64> = r.jobs.iter().map(|j| j.spec.seed).collect();
    assert_eq!(seeds, [4, 5, 6, 7], "{:?}", r.decisions);
    assert!(r.jobs.iter().all(|j| j.spec.run.t_run == 80.0));
}

#[test]
fn a_round_reports_what_the_rule_decides_for_every_state_point() {
    let (target, jobs) = grid(
        4,
        40.0,
        r#"{"tau_rel_err": 0.02, "budget_core_hours": 0.001}"#,
    );
    // 4 s spent of a 3.6 s budget: nothing affordable, and it says so.
    let r = round(
        &target,
        vec![run(1, &jobs, &[SeedState::Done; 4])],
        &[row(10.0, 0.5, false)],
    );
    assert_eq!((r.state, r.jobs.len()), (TargetState::BudgetSpent, 0));
    assert_eq!(r.points.len(), 1);
    assert!((r.points[0].error_over_target.unwrap() - 2.5).abs() < 1e-12);
    assert!((r.spent_core_hours * 3600.0 - 4.0).abs() < 1e-9);
}

#[test]
fn a_round_reads_the_jobs_only_of_the_runs_it_continues_or_extends() {
    let plain = r#"{"tau_rel_err": 0.02, "auto_extend": true}"#;
    let (target, short) = grid(4, 40.0, plain);
    let (_, long) = grid(4, 80.0, plain);
    let done = [SeedState::Done; 4];
    let needed = |runs: &[(StatePointCost, Vec<SeedJob>)],
                  rows: &[avmfss_core::analysis::state_point::StatePointRow]| {
        let costs: Vec<StatePointCost> = runs.iter().map(|r| r.0.clone()).collect();
        plan(&RoundInputs {
            target: &target,
            costs: &costs,
            statepoints: rows,
            lengths: &[],
            model: &CostModel::nominal(),
            now: 0.0,
        })
        .jobs_needed()
    };
    // Seeds only: no job is read.
    let one = [run(1, &short, &done)];
    assert!(needed(&one, &[row(1.0, 0.5, false)]).is_empty());
    // An extension reads the run it extends.
    assert_eq!(needed(&one, &[row(20.0, 0.1, true)]), [1]);
    // A state point run at two lengths reads both.
    let two = [run(1, &short, &done), run(2, &long, &done)];
    let mut both = needed(&two, &[row(1.0, 0.5, false)]);
    both.sort();
    assert_eq!(both, [1, 2]);
}

#[test]
fn jobs_stored_without_a_template_count_as_one_run_of_their_length() {
    // An older version stored each job with its own spec: the store sums
    // them one job a run. They are the state point's four seeds at one
    // length, not one seed extended three times.
    let (target, jobs) = grid(4, 40.0, r#"{"tau_rel_err": 0.02}"#);
    let legacy: Vec<(StatePointCost, Vec<SeedJob>)> = jobs
        .iter()
        .enumerate()
        .map(|(i, j)| {
            let (mut cost, _) = run(i as i64, std::slice::from_ref(j), &[SeedState::Done]);
            cost.template_id = None;
            cost.template = serde_json::to_string(&j.spec).unwrap();
            (cost, Vec::new())
        })
        .collect();
    let r = round(&target, legacy.clone(), &[row(10.0, 0.5, false)]);
    assert_eq!(
        (r.points[0].seeds, r.points[0].pending),
        (4, 0),
        "{:?}",
        r.points
    );
    // 2.5 x the target at 4 seeds: 4 more, the next unused numbers.
    let seeds: Vec<u64> = r.jobs.iter().map(|j| j.spec.seed).collect();
    assert_eq!(seeds, [4, 5, 6, 7], "{:?}", r.decisions);
    // A lower bound asks for an extension; with no job of a template to
    // continue, it queues nothing, logs nothing and says why.
    let extending = Target {
        auto_extend: true,
        ..target.clone()
    };
    let r = round(&extending, legacy, &[row(20.0, 0.1, true)]);
    assert!(r.jobs.is_empty() && r.decisions.is_empty(), "{r:?}");
    assert_eq!(r.state, TargetState::Blocked);
    assert!(r.warnings[0].contains("no done job"), "{:?}", r.warnings);
}
