//! One round of a campaign's targets: from its runs, their jobs and its
//! analysis, the jobs to queue, the decisions to log and where the campaign
//! stands. The service reads the campaign's runs, lets the rule decide
//! ([`plan`]), reads the jobs of only the runs the round continues or
//! extends ([`Planned::jobs_needed`]), makes the round ([`Planned::round`])
//! and writes what it queues in one transaction.
//!
//! A state point's runs are its templates, one per run length (more than
//! one once `auto_extend` lengthened them). Seeds added to the grid after
//! a state point's runs were extended ran at the grid's length: each is
//! first continued to the current length, and the targets decide again
//! once they are in.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

use super::{
    decide, Action, Decision, Extent, LengthError, Outcome, Point, PointProgress, SeedJob,
    SeedState, TargetDecision, TargetState,
};
use crate::analysis::campaign::Key;
use crate::analysis::p0::LengthRow;
use crate::analysis::state_point::StatePointRow;
use crate::campaign::{extended_template, jobs_for_seeds, ExpandedJob, Target};
use crate::num::Num;
use crate::plan::{CostModel, StatePointCost, Work};

/// What a round is planned from.
#[derive(Clone, Copy, Debug)]
pub struct RoundInputs<'a> {
    pub target: &'a Target,
    /// The campaign's runs: one per state point and run length.
    pub costs: &'a [StatePointCost],
    /// The analysis's state points and lengths.
    pub statepoints: &'a [StatePointRow],
    pub lengths: &'a [LengthRow],
    /// Prices a run none of whose jobs is done, scaled by what the
    /// campaign's done jobs measured against it.
    pub model: &'a CostModel,
    /// Unix seconds, the time of the decisions.
    pub now: f64,
}

/// What a round queues, and where the campaign stands after it.
#[derive(Clone, Debug, PartialEq)]
pub struct Round {
    pub jobs: Vec<ExpandedJob>,
    /// For each longer run among `jobs`, the job it continues.
    pub extends: Vec<(String, String)>,
    /// One per state point that got jobs.
    pub decisions: Vec<TargetDecision>,
    /// Decisions that could not be carried out, and why.
    pub warnings: Vec<String>,
    pub state: TargetState,
    /// Core-hours spent by the done jobs, and projected with those queued.
    pub spent_core_hours: f64,
    pub projected_core_hours: f64,
    pub points: Vec<PointProgress>,
}

/// A state point's runs: the longest is where new seeds and the next
/// extension go.
struct StatePointRuns<'a> {
    /// A template of the longest run.
    current: &'a StatePointCost,
    /// The jobs done at that length, and their cost, over every stored run
    /// of it (jobs of an older version, stored without a template, are a
    /// run each).
    done: usize,
    core_seconds: f64,
    /// The distinct `t_run`s run so far.
    lengths: Vec<Num>,
    /// Every run, the current one among them.
    all: Vec<&'a StatePointCost>,
    /// Jobs queued or running, and failed, at any length.
    pending: usize,
    failed: usize,
    /// Core-seconds of the shorter runs' finished jobs.
    earlier_seconds: f64,
    max_seed: u64,
}

impl StatePointRuns<'_> {
    fn key(&self) -> Key {
        let s = &self.current.spec;
        Key::new(s.p0, s.v0, s.n)
    }

    fn extensions(&self) -> u32 {
        self.lengths.len() as u32 - 1
    }

    /// The runs shorter than the current one.
    fn shorter(&self) -> impl Iterator<Item = &StatePointCost> + '_ {
        let t_run = self.current.spec.run.t_run;
        self.all
            .iter()
            .copied()
            .filter(move |c| c.spec.run.t_run < t_run)
    }
}

/// A round decided, before its jobs are made: what the rule decided for
/// each state point, and the runs it decided on.
pub struct Planned<'a> {
    now: f64,
    groups: Vec<StatePointRuns<'a>>,
    points: Vec<Point>,
    outcome: Outcome,
}

/// Stands every state point against the campaign's targets and decides.
pub fn plan<'a>(inputs: &RoundInputs<'a>) -> Planned<'a> {
    let groups = runs_by_state_point(inputs.costs);
    let points = target_points(&groups, inputs);
    let outcome = decide(inputs.target, &points, &length_errors(inputs.lengths));
    Planned {
        now: inputs.now,
        groups,
        points,
        outcome,
    }
}

impl Planned<'_> {
    /// The runs whose jobs making the round reads (by template number):
    /// every run of a state point run at more than one length (seeds of
    /// its shorter runs may be behind), and the current run of each state
    /// point the rule extends. [`Planned::round`] takes any other run as
    /// having no jobs it needs, so the store reads these only.
    pub fn jobs_needed(&self) -> Vec<i64> {
        let extended: BTreeSet<Key> = self
            .outcome
            .decisions
            .iter()
            .filter(|d| matches!(d.action, Action::Extend { .. }))
            .map(|d| Key::new(d.p0, d.v0, d.n))
            .collect();
        let mut needed: Vec<i64> = Vec::new();
        for g in &self.groups {
            if g.lengths.len() > 1 {
                needed.extend(g.all.iter().filter_map(|c| c.template_id));
            } else if extended.contains(&g.key()) {
                needed.extend(g.current.template_id);
            }
        }
        needed
    }

    /// Makes the round from the jobs of the runs [`Planned::jobs_needed`]
    /// names, by template number, by seed. Fails only on a stored
    /// template that does not parse.
    pub fn round(self, jobs: &HashMap<i64, Vec<SeedJob>>) -> Result<Round, serde_json::Error> {
        let Planned {
            now,
            groups,
            points,
            outcome,
        } = self;
        let mut round = Round {
            jobs: Vec::new(),
            extends: Vec::new(),
            decisions: Vec::new(),
            warnings: Vec::new(),
            state: outcome.state,
            spent_core_hours: outcome.spent_core_hours,
            projected_core_hours: outcome.projected_core_hours,
            points: outcome.points,
        };
        for g in groups.iter().filter(|g| g.lengths.len() > 1) {
            round.continue_seeds_behind(g, jobs, now)?;
        }
        if !round.jobs.is_empty() {
            // The decisions wait for the continued seeds' results.
            round.state = TargetState::Working;
            return Ok(round);
        }
        let by_key: BTreeMap<Key, &StatePointRuns<'_>> =
            groups.iter().map(|g| (g.key(), g)).collect();
        for d in &outcome.decisions {
            if let Some(g) = by_key.get(&Key::new(d.p0, d.v0, d.n)) {
                round.carry_out(d, g, jobs, now)?;
            }
        }
        if round.jobs.is_empty()
            && round.state == TargetState::Working
            && points.iter().all(|p| p.pending == 0)
        {
            // Every decision fell through (a longer run no job can have):
            // nothing is working.
            round.state = TargetState::Blocked;
        }
        Ok(round)
    }
}

impl Round {
    fn log(&mut self, d: &Decision, jobs: usize, now: f64) {
        self.decisions.push(TargetDecision {
            at: now,
            p0: d.p0,
            v0: d.v0,
            n: d.n,
            jobs_added: jobs as i64,
            reason: d.reason.clone(),
        });
    }

    /// Continues to the current length the seeds a state point's shorter
    /// runs hold, done, that its current run has no job for.
    fn continue_seeds_behind(
        &mut self,
        g: &StatePointRuns<'_>,
        jobs: &HashMap<i64, Vec<SeedJob>>,
        now: f64,
    ) -> Result<(), serde_json::Error> {
        let behind = seeds_behind(g, jobs);
        if behind.is_empty() {
            return Ok(());
        }
        let seeds: Vec<u64> = behind.iter().map(|b| b.0).collect();
        let longer = jobs_for_seeds(&g.current.template, &seeds)?;
        for (job, (_, parent)) in longer.iter().zip(&behind) {
            self.extends.push((job.hash.clone(), parent.clone()));
        }
        self.jobs.extend(longer);
        let s = &g.current.spec;
        let reason = format!(
            "seeds of a shorter run continued to this state point's t_run = {}",
            s.run.t_run
        );
        let d = Decision {
            p0: s.p0,
            v0: s.v0,
            n: s.n,
            action: Action::Seeds(seeds.len()),
            reason,
        };
        self.log(&d, seeds.len(), now);
        Ok(())
    }

    /// The jobs of one decision: the next unused seeds, or every done
    /// seed continued to the longer run.
    fn carry_out(
        &mut self,
        d: &Decision,
        g: &StatePointRuns<'_>,
        jobs: &HashMap<i64, Vec<SeedJob>>,
        now: f64,
    ) -> Result<(), serde_json::Error> {
        let c = g.current;
        let count = match d.action {
            Action::Seeds(add) => {
                let seeds: Vec<u64> = (1..=add as u64)
                    .map_while(|k| g.max_seed.checked_add(k))
                    .collect();
                self.jobs.extend(jobs_for_seeds(&c.template, &seeds)?);
                seeds.len()
            }
            Action::Extend { t_run, t_lag_max } => {
                let template = match extended_template(&c.template, t_run, t_lag_max) {
                    Ok(t) => t,
                    Err(e) => {
                        self.warnings.push(format!(
                            "p0 = {}, v0 = {}, N = {}: cannot extend: {e}",
                            d.p0, d.v0, d.n
                        ));
                        return Ok(());
                    }
                };
                let done: Vec<&SeedJob> = jobs_of(c, jobs)
                    .iter()
                    .filter(|j| j.state == SeedState::Done)
                    .collect();
                if done.is_empty() {
                    // Jobs of an older version, stored without a template:
                    // nothing here to continue.
                    self.warnings.push(format!(
                        "p0 = {}, v0 = {}, N = {}: no done job of its template to extend",
                        d.p0, d.v0, d.n
                    ));
                    return Ok(());
                }
                let seeds: Vec<u64> = done.iter().map(|j| j.seed).collect();
                let longer = jobs_for_seeds(&template, &seeds)?;
                for (job, parent) in longer.iter().zip(&done) {
                    self.extends.push((job.hash.clone(), parent.hash.clone()));
                }
                self.jobs.extend(longer);
                seeds.len()
            }
        };
        self.log(d, count, now);
        Ok(())
    }
}

/// The jobs of one run (none for a run stored without a template).
fn jobs_of<'a>(run: &StatePointCost, jobs: &'a HashMap<i64, Vec<SeedJob>>) -> &'a [SeedJob] {
    run.template_id
        .and_then(|id| jobs.get(&id))
        .map_or(&[], Vec::as_slice)
}

/// The campaign's runs grouped by state point, in the grid's order.
fn runs_by_state_point(costs: &[StatePointCost]) -> Vec<StatePointRuns<'_>> {
    let mut groups: BTreeMap<Key, StatePointRuns<'_>> = BTreeMap::new();
    for c in costs {
        let pending = c.jobs - c.done - c.failed;
        let s = &c.spec;
        let t_run = s.run.t_run;
        let Some(g) = groups.get_mut(&Key::new(s.p0, s.v0, s.n)) else {
            groups.insert(
                Key::new(s.p0, s.v0, s.n),
                StatePointRuns {
                    current: c,
                    done: c.done,
                    core_seconds: c.core_seconds,
                    lengths: vec![Num(t_run)],
                    all: vec![c],
                    pending,
                    failed: c.failed,
                    earlier_seconds: 0.0,
                    max_seed: c.max_seed,
                },
            );
            continue;
        };
        g.all.push(c);
        g.pending += pending;
        g.failed += c.failed;
        g.max_seed = g.max_seed.max(c.max_seed);
        if !g.lengths.contains(&Num(t_run)) {
            g.lengths.push(Num(t_run));
        }
        let current = g.current.spec.run.t_run;
        if t_run == current {
            g.done += c.done;
            g.core_seconds += c.core_seconds;
        } else if t_run > current {
            g.earlier_seconds += g.core_seconds;
            g.current = c;
            g.done = c.done;
            g.core_seconds = c.core_seconds;
        } else {
            g.earlier_seconds += c.core_seconds;
        }
    }
    groups.into_values().collect()
}

/// The targets' view of each state point: its jobs, its errors, its run's
/// extent and what a job of it costs (measured, else priced by the model
/// as the campaign's done jobs correct it).
fn target_points(groups: &[StatePointRuns<'_>], inputs: &RoundInputs<'_>) -> Vec<Point> {
    let correction = StatePointCost::correction(inputs.costs, inputs.model);
    let rows: BTreeMap<Key, &StatePointRow> = inputs
        .statepoints
        .iter()
        .map(|r| (Key::new(r.p0, r.v0, r.n), r))
        .collect();
    groups
        .iter()
        .map(|g| {
            let c = g.current;
            let s = &c.spec;
            let row = rows.get(&g.key()).copied();
            Point {
                p0: s.p0,
                v0: s.v0,
                n: s.n,
                done: g.done,
                pending: g.pending,
                failed: g.failed,
                job_seconds: if g.done > 0 {
                    g.core_seconds / g.done as f64
                } else {
                    correction.factor * inputs.model.seconds(Work::of(s))
                },
                tau_rel_err: row.and_then(|r| relative(r.tau, r.tau_err)),
                chi4_peak_rel_err: row.and_then(|r| relative(r.chi4_peak, r.chi4_peak_err)),
                tau_is_lower_bound: row.is_some_and(|r| r.tau_is_lower_bound),
                extent: Extent {
                    t_run: s.run.t_run,
                    t_lag_max: s.lag_max(),
                    tau: row.and_then(|r| r.tau),
                    extensions: g.extensions(),
                    lag_cap: s.lag_max_allowed(),
                },
                earlier_seconds: g.earlier_seconds,
            }
        })
        .collect()
}

/// The targets' view of each length: the larger relative error of `xi_d`
/// and `xi_s`, and whether the collapse is flagged.
fn length_errors(lengths: &[LengthRow]) -> Vec<LengthError> {
    lengths
        .iter()
        .map(|l| {
            let (d, s) = (relative(l.xi_d, l.xi_d_err), relative(l.xi_s, l.xi_s_err));
            LengthError {
                p0: l.p0,
                v0: l.v0,
                flagged: !l.flags.is_empty(),
                rel_err: match (d, s) {
                    (Some(d), Some(s)) => Some(d.max(s)),
                    (one, other) => one.or(other),
                },
            }
        })
        .collect()
}

/// A value's relative error, when both are known.
fn relative(value: Option<f64>, error: Option<f64>) -> Option<f64> {
    match (value, error) {
        (Some(v), Some(e)) if v > 0.0 => Some(e / v),
        _ => None,
    }
}

/// The seeds a state point's shorter runs hold, done, that its current
/// run has no job for, each with its longest done run's job; a seed with a
/// shorter run still pending waits for it.
fn seeds_behind(g: &StatePointRuns<'_>, jobs: &HashMap<i64, Vec<SeedJob>>) -> Vec<(u64, String)> {
    let have: HashSet<u64> = jobs_of(g.current, jobs).iter().map(|j| j.seed).collect();
    let mut best: BTreeMap<u64, (f64, &str)> = BTreeMap::new();
    let mut busy = HashSet::new();
    for c in g.shorter() {
        for job in jobs_of(c, jobs).iter().filter(|j| !have.contains(&j.seed)) {
            match job.state {
                SeedState::Done => {
                    let t = c.spec.run.t_run;
                    if best.get(&job.seed).is_none_or(|b| b.0 < t) {
                        best.insert(job.seed, (t, &job.hash));
                    }
                }
                SeedState::Failed => {}
                SeedState::Pending => {
                    busy.insert(job.seed);
                }
            }
        }
    }
    best.into_iter()
        .filter(|(seed, _)| !busy.contains(seed))
        .map(|(seed, (_, hash))| (seed, hash.to_string()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job::JobSpec;
    use crate::plan::NOMINAL_NS_PER_VERTEX_STEP;

    fn cost(n: usize, t_run: f64, jobs: usize, done: usize, core_seconds: f64) -> StatePointCost {
        let mut spec = JobSpec::new(n, 0.3, 3.8, 0);
        spec.run.t_run = t_run;
        StatePointCost {
            template: serde_json::to_string(&spec).unwrap(),
            template_id: None,
            spec,
            jobs,
            done,
            failed: 0,
            core_seconds,
            wall_seconds: core_seconds,
            max_seed: jobs as u64,
        }
    }

    fn points_of(costs: &[StatePointCost], model: &CostModel) -> Vec<Point> {
        let inputs = RoundInputs {
            target: &Target::default(),
            costs,
            statepoints: &[],
            lengths: &[],
            model,
            now: 0.0,
        };
        target_points(&runs_by_state_point(costs), &inputs)
    }

    #[test]
    fn a_state_point_without_a_finished_job_is_priced_at_what_the_finished_ones_cost() {
        // N = 64 has two jobs done in 10 s; N = 256, none: four times the
        // vertices, so four times a job's cost per vertex-step.
        let costs = [cost(64, 100.0, 2, 2, 10.0), cost(256, 100.0, 2, 0, 0.0)];
        let points = points_of(&costs, &CostModel::nominal());
        assert_eq!(points.len(), 2);
        assert!((points[0].job_seconds - 5.0).abs() < 1e-12);
        assert!(
            (points[1].job_seconds - 20.0).abs() < 1e-9,
            "{}",
            points[1].job_seconds
        );
        assert_eq!((points[1].done, points[1].pending), (0, 2));
        // Before anything finished: the nominal cost of a vertex-step.
        let none = [cost(64, 100.0, 2, 0, 0.0)];
        let points = points_of(&none, &CostModel::nominal());
        let expected = NOMINAL_NS_PER_VERTEX_STEP / 1e9 * Work::of(&none[0].spec).vertex_steps;
        assert!((points[0].job_seconds - expected).abs() < 1e-12 * expected);
    }

    #[test]
    fn a_measured_model_prices_an_unfinished_state_point_by_its_terms_as_corrected() {
        // A model whose samples cost as much as the steps: the N = 256
        // point is priced at the model's four times, scaled by what the
        // N = 64 jobs measured against the model (not per vertex-step).
        let model = CostModel {
            ns_per_vertex_step: 30.0,
            ns_per_cell_sample: 3000.0,
            ns_per_cell_lag: 1.0,
            sim_version: String::new(),
        };
        let small = cost(64, 100.0, 2, 2, 10.0);
        let factor = 5.0 / model.seconds(Work::of(&small.spec));
        let costs = [small, cost(256, 100.0, 2, 0, 0.0)];
        let points = points_of(&costs, &model);
        let expected = factor * model.seconds(Work::of(&costs[1].spec));
        assert!((points[1].job_seconds - expected).abs() < 1e-9 * expected);
    }

    #[test]
    fn a_longer_run_is_the_current_one_and_the_shorter_runs_time_is_counted_as_earlier() {
        let costs = [cost(64, 100.0, 2, 2, 10.0), cost(64, 200.0, 2, 1, 9.0)];
        let groups = runs_by_state_point(&costs);
        assert_eq!(groups.len(), 1);
        let points = points_of(&costs, &CostModel::nominal());
        assert_eq!(points[0].extent.t_run, 200.0);
        assert_eq!(points[0].extent.extensions, 1);
        assert_eq!(points[0].earlier_seconds, 10.0);
        assert_eq!((points[0].done, points[0].pending), (1, 1));
    }
}
